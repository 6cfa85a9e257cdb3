"""`morphsym robots [--json] [--no-identify]`: the bundled robot library with each robot's identified group."""

from __future__ import annotations


def register(cli) -> None:
    p = cli.command("robots", help="list the bundled robots with their identified symmetry group (and time)")
    p.add_argument("--json", action="store_true", help="print the list as JSON")
    p.add_argument("--no-identify", action="store_true", help="only list names and URDF paths (fast)")
    p.set_defaults(func=run)


def run(args) -> int:
    import json
    import time

    from tqdm import tqdm

    from morphsym.robots import identify, load_robot
    from morphsym.robots.library import BUNDLED

    rows = []
    it = BUNDLED.values()
    if not args.no_identify:
        it = tqdm(list(it), desc="identifying", unit="robot", leave=False, disable=args.json)
    for entry in it:
        row = {"name": entry.name, "description": entry.description,
               "base": "floating" if entry.floating_base else "fixed"}
        try:
            t0 = time.perf_counter()
            robot = load_robot(entry.name)
            row["joints"] = len(robot.joint_names)
            row["urdf"] = str(robot.urdf_path)
            if not args.no_identify:
                sym = identify(robot, allow_trivial=True)
                row["group"] = sym.group.name
                row["order"] = len(sym.group)
                row["residual"] = max(max(v) for v in sym.residuals.values())
                row["seconds"] = round(time.perf_counter() - t0, 3)
        except (ValueError, FileNotFoundError) as exc:
            row["error"] = str(exc)
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        if "error" in r:
            print(f"{r['name']:<13} error: {r['error']}")
        elif args.no_identify:
            print(f"{r['name']:<13} {r['base']:<8} {r['joints']:>3} joints  {r['urdf']}")
        else:
            print(f"{r['name']:<13} {r['group']:<4} |G|={r['order']:<2} {r['base']:<8} {r['joints']:>3} joints  "
                  f"residual {r['residual']:.1e}  {r['seconds']:.2f} s  {r['description']}")
    return 0
