"""`morphsym view ROBOT_OR_URDF [--port P]`: interactive web viewer of the robot's symmetric copies."""

from __future__ import annotations


def register(cli) -> None:
    p = cli.command("view", help="serve a local web page where joint sliders move all |G| symmetric copies")
    p.add_argument("robot", metavar="ROBOT_OR_URDF", help="bundled robot name or path to a URDF")
    p.add_argument("--port", type=int, default=8080, help="port to serve on (default 8080)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1, loopback only)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fixed velocity used for the momentum arrows")
    p.set_defaults(func=run)


def run(args) -> int:
    import time

    from morphsym.robots import load_robot
    from morphsym.viz.viewer import OrbitViewer

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    robot = load_robot(args.robot)
    viewer = OrbitViewer(robot, host=args.host, port=args.port, seed=args.seed)
    print(f"{robot.name}: G = {robot.symmetry.group.name}; open http://{args.host}:{viewer.port} (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    return 0
