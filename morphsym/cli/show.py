"""`morphsym show NAME_OR_FILE [--config random|neutral|FILE] [--out orbit.png] [--cayley cayley.png]`.

A robot without a morphological symmetry is drawn alone (the trivial group C1) and the rejected candidates are
listed, exit 0; ``--require-symmetry`` exits 1 instead (after drawing).
"""

from __future__ import annotations

from .identify import add_require_symmetry, require_symmetry_status


def register(cli) -> None:
    from .args import add_identify_arguments, add_seed_argument, positive_int

    p = cli.command("show", help="render the robot's symmetric configurations g.q side by side (headless PNG)")
    p.add_argument("robot", metavar="NAME_OR_FILE", help="bundled robot name or path to a URDF / MJCF")
    add_identify_arguments(p)
    p.add_argument("--config", default="random",
                   help="'random' (default: the mid-range pose plus a small seeded offset), 'neutral' (zero "
                        "angles), or a JSON/NPZ file with q (and optionally v)")
    p.add_argument("--out", default="orbit.png", help="output PNG of the orbit (default orbit.png)")
    p.add_argument("--cayley", default=None, metavar="PNG", help="also draw the group's Cayley diagram here")
    add_seed_argument(p, "the random configuration offset and velocity")
    p.add_argument("--dpi", type=positive_int, default=100,
                   help="resolution of the PNGs in dots per inch (default 100)")
    add_require_symmetry(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from morphsym.robots.spec import rejected_candidates
    from morphsym.viz.show import show

    from .identify import identify_from_args, print_load_notes

    found = identify_from_args(args)  # the identification flags, as `identify` reads them (C1 drawn alone)
    robot = found.robot
    robot.__dict__["symmetry"] = found.sym
    print_load_notes(robot)
    res = show(robot, config=args.config, out=args.out, cayley=args.cayley, seed=args.seed, dpi=args.dpi)
    sym = res.robot.symmetry
    base = "floating base" if res.robot.floating_base else "fixed base"
    print(f"{res.robot.name} ({base}): G = {sym.group.name} (|G| = {len(sym.group)}), wrote {res.orbit_path}"
          + (f" and {res.cayley_path}" if res.cayley_path else "") + f" in {res.seconds:.1f} s")
    if len(sym.group) == 1:
        rejected = rejected_candidates(sym)
        print(f"no morphological symmetry found: all {len(rejected)} candidate actions were rejected "
              "(`morphsym identify` lists each reason); main ones:")
        for c in rejected:
            if c["name"] in ("g_s", "g_t", "g_r"):
                print(f"  {c['name']}: {c['reason']}")
    return require_symmetry_status(args, sym)
