"""`morphsym view NAME_OR_FILE [--port P]`: interactive web viewer of the robot's symmetric copies."""

from __future__ import annotations


def register(cli) -> None:
    from .args import add_identify_arguments, add_seed_argument

    p = cli.command("view", help="serve a local web page where joint sliders move all |G| symmetric copies")
    p.add_argument("robot", metavar="NAME_OR_FILE", help="bundled robot name or path to a URDF / MJCF")
    add_identify_arguments(p)
    p.add_argument("--port", type=int, default=8080, help="port to serve on (default 8080)")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to bind (default 127.0.0.1, loopback only; another address prints a warning)")
    add_seed_argument(p, "the fixed velocity used for the momentum arrows")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys
    import time
    import warnings

    from morphsym.viz.viewer import OrbitViewer

    from .identify import check_identify_args, identify_from_args, print_load_notes

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    from morphsym.viz.viewer import PublicHostWarning, is_loopback_host

    from .args import base_text

    check_identify_args(args)
    _check_bindable(args.host, args.port)  # an unresolvable or foreign --host made the server retry forever
    found = identify_from_args(args)  # the identification flags, as `identify` reads them
    robot = found.robot
    robot.__dict__["symmetry"] = found.sym
    print_load_notes(robot)
    if not is_loopback_host(args.host):
        print(f"morphsym: warning: --host {args.host} is not a loopback address: the viewer is served to every "
              f"machine that can reach this one (requests whose Host/Origin is not this server are refused)",
              file=sys.stderr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PublicHostWarning)  # said above, once, as a CLI warning
        viewer = OrbitViewer(robot, host=args.host, port=args.port, seed=args.seed)
    print(f"{robot.name} ({base_text(robot.floating_base)}): G = {robot.symmetry.group.name}; "
          f"open http://{args.host}:{viewer.port} (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    return 0


def _check_bindable(host: str, port: int) -> None:
    """Refuse a ``--host`` that does not resolve or is not an address of this machine (a test bind to port 0)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise ValueError(f"--host {host}: cannot resolve it ({exc.strerror or exc})") from None
    family, _, _, _, addr = infos[0]
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind((addr[0], 0))
    except OSError as exc:
        raise ValueError(f"--host {host}: cannot serve on it ({exc.strerror or exc}); give an address of this "
                         "machine (127.0.0.1 for this machine only)") from None
