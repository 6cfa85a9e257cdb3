"""`morphsym show ROBOT_OR_URDF [--config random|neutral|FILE] [--out orbit.png] [--cayley cayley.png]`."""

from __future__ import annotations


def register(cli) -> None:
    p = cli.command("show", help="render the robot's symmetric configurations g.q side by side (headless PNG)")
    p.add_argument("robot", metavar="ROBOT_OR_URDF", help="bundled robot name or path to a URDF")
    p.add_argument("--config", default="random",
                   help="'random' (default), 'neutral', or a JSON/NPZ file with q (and optionally v)")
    p.add_argument("--out", default="orbit.png", help="output PNG of the orbit (default orbit.png)")
    p.add_argument("--cayley", default=None, metavar="PNG", help="also draw the group's Cayley diagram here")
    p.add_argument("--seed", type=int, default=0, help="seed of the random configuration and velocity")
    p.add_argument("--dpi", type=int, default=100)
    p.set_defaults(func=run)


def run(args) -> int:
    from morphsym.viz.show import show

    res = show(args.robot, config=args.config, out=args.out, cayley=args.cayley, seed=args.seed, dpi=args.dpi)
    sym = res.robot.symmetry
    print(f"{res.robot.name}: G = {sym.group.name} (|G| = {len(sym.group)}), wrote {res.orbit_path}"
          + (f" and {res.cayley_path}" if res.cayley_path else "") + f" in {res.seconds:.1f} s")
    return 0
