"""`morphsym identify NAME_OR_FILE [--json] [--save FILE] [--symmetrize] [--subgroup g_s,...] [--spec FILE]`.

A robot without a morphological symmetry is a result: the trivial group C1 with every rejected candidate and its
reason, exit 0 (``--require-symmetry``: exit 1 instead, after the same output).
"""

from __future__ import annotations

#: exit status of `identify` / `show` with --require-symmetry when only the trivial group is found
EXIT_NO_SYMMETRY = 1


def add_require_symmetry(p) -> None:
    p.add_argument("--require-symmetry", action="store_true",
                   help=f"exit with status {EXIT_NO_SYMMETRY} (after the usual output) when only the trivial group "
                   "C1 is found; by default no symmetry is a result (exit 0)")


#: the CLI reports identification phases on stderr only once a run has taken this long (s), at most once a second
PROGRESS_AFTER_S = 2.0


def stderr_progress(label: str, after: float = PROGRESS_AFTER_S):
    """A ``progress`` callback for :func:`morphsym.robots.identify`: ``morphsym: identify LABEL: MESSAGE (T s)`` on
    stderr, silent for the first ``after`` seconds (small robots print nothing) and then at most once a second."""
    import sys
    import time

    t0 = time.perf_counter()
    last = [float("-inf")]

    def report(message: str) -> None:
        now = time.perf_counter()
        if now - t0 >= after and now - last[0] >= 1.0:
            last[0] = now
            print(f"morphsym: identify {label}: {message} ({now - t0:.0f} s)", file=sys.stderr, flush=True)

    return report


def register(cli) -> None:
    from .args import add_identify_arguments

    p = cli.command("identify", help="identify a robot's discrete morphological symmetry group from its URDF or MJCF")
    p.add_argument("robot", metavar="NAME_OR_FILE",
                   help="bundled robot name (see `morphsym robots`) or URDF / MJCF path")
    add_identify_arguments(p, progress_help="no phase lines on stderr while a large robot is being identified "
                           f"(they start after {PROGRESS_AFTER_S:g} s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--save", metavar="FILE", help="write the symmetry spec (YAML for .yaml/.yml, else JSON)")
    p.add_argument("--symmetrize", action="store_true",
                   help="orbit-average the model so it is exactly G-symmetric and report its residuals")
    p.add_argument("--export", nargs=2, metavar=("FORMAT", "FILE"),
                   help="also write the symmetry in another tool's format: `morphosymm OUT.yaml` (the reference "
                   "implementation's robot config)")
    add_require_symmetry(p)
    p.set_defaults(func=run)


class Identified:
    """What :func:`identify_from_args` found: ``robot``, ``sym``, ``threshold``, ``tolerances``, the MorphoSymm
    cross-check ``report`` (None unless ``--spec`` names a MorphoSymm config), ``t_load`` and ``t_id`` (s)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def check_identify_args(args):
    """The identification flags checked before any work: (threshold, subgroup selection or None)."""
    from morphsym.robots.identification import DEFAULT_THRESHOLD
    from morphsym.robots.symmetry import subgroup_selection
    from morphsym.robots.verification import check_sample_count, check_threshold

    check_sample_count(args.samples, "--samples")
    # `--subgroup ,` must not silently mean the trivial subgroup C1
    subgroup = None if args.subgroup is None else subgroup_selection(args.subgroup, "--subgroup")
    threshold = DEFAULT_THRESHOLD if args.threshold is None else check_threshold(args.threshold, "--threshold")
    return threshold, subgroup


def identify_from_args(args, report_stream=None) -> Identified:
    """Load ``args.robot`` and identify (or, with ``--spec``, verify) its group with the identification flags of
    :func:`.args.add_identify_arguments`: the one code path of every command that identifies. A MorphoSymm
    cross-check report is printed on ``report_stream`` (stdout by default)."""
    import sys
    import time

    from morphsym.robots import identify, load_robot
    from morphsym.robots.morphosymm import cross_check_file
    from morphsym.robots.spec import load_spec
    from morphsym.robots.verification import identification_tolerances

    threshold, subgroup = check_identify_args(args)
    t0 = time.perf_counter()
    robot = load_robot(args.robot, floating_base=args.floating_base, up_axis=args.up_axis)
    t_load = time.perf_counter() - t0
    report = None
    if args.spec:
        report = cross_check_file(args.spec, robot, threshold=args.threshold, n_samples=args.samples,
                                  check_limits=not args.ignore_limits)  # None unless a MorphoSymm config
        if report:
            print(report, file=report_stream or sys.stdout)
        sym = load_spec(args.spec, robot, threshold=threshold, n=args.samples)
        if subgroup is not None:
            sym = sym.subgroup(subgroup)
    else:
        q0 = None
        if args.q0:
            try:
                q0 = [float(x) for x in args.q0.split(",") if x.strip()]
            except ValueError:
                raise ValueError(f"--q0 must be comma-separated numbers, got {args.q0!r}") from None
        sym = identify(robot, threshold=threshold, subgroup=subgroup, n_samples=args.samples, q0=q0,
                       check_limits=not args.ignore_limits, allow_trivial=True, search_q0=not args.no_q0_search,
                       include_kinetic=args.kinetic, approximate=args.approximate,
                       progress=None if args.no_progress else stderr_progress(robot.name))
    tolerances = identification_tolerances(threshold, args.samples, check_limits=not args.ignore_limits,
                                           include_approximate=args.approximate)
    t_id = time.perf_counter() - t0 - t_load
    return Identified(robot=robot, sym=sym, threshold=threshold, tolerances=tolerances, report=report,
                      t_load=t_load, t_id=t_id)


def print_load_notes(robot, stream=None) -> None:
    """The notes loading made about the robot (a floating joint to ``world`` dropped, meshes left out, a detected
    up axis), one ``note:`` line each."""
    import sys

    for note in getattr(robot, "load_notes", ()):
        print(f"note: {note}", file=stream or sys.stdout)


def run(args) -> int:
    import json
    import sys

    from morphsym.robots import symmetrize
    from morphsym.robots.morphosymm import check_export_format, export_reference_config
    from morphsym.robots.spec import save_spec, symmetry_to_dict

    check_identify_args(args)
    if args.export:
        check_export_format(args.export[0])
    found = identify_from_args(args, report_stream=sys.stderr if args.json else sys.stdout)
    robot, sym, threshold, tolerances, report = found.robot, found.sym, found.threshold, found.tolerances, found.report
    t_load, t_id = found.t_load, found.t_id
    source = robot.source
    if args.symmetrize:
        robot = symmetrize(robot, sym)
        sym = robot.symmetry
    if args.save:
        save_spec(sym, args.save, robot_ref=source, tolerances=tolerances, robot=robot)
    if args.export:
        export_reference_config(sym, args.export[1])
    if args.json:
        print_load_notes(found.robot, sys.stderr)
        print(json.dumps(symmetry_to_dict(sym, tolerances), indent=2))
    else:
        print_load_notes(found.robot)
        print(format_summary(robot, sym, t_load, t_id, symmetrized=args.symmetrize, tolerances=tolerances))
        if args.spec and not report:  # a MorphoSymm config prints its own agreement report above
            print(f"verified the spec {args.spec} on the dynamics: every element's residual within the threshold "
                  f"{threshold:g}")
        if args.save:
            print(f"saved the symmetry spec to {args.save}")
        if args.export:
            print(f"exported the symmetry as a MorphoSymm robot config to {args.export[1]}")
    return require_symmetry_status(args, sym)


def require_symmetry_status(args, sym) -> int:
    """0, or EXIT_NO_SYMMETRY (with a line on stderr) when --require-symmetry is set and G is trivial."""
    import sys

    if getattr(args, "require_symmetry", False) and len(sym.group) == 1:
        print(f"morphsym: no morphological symmetry found for {sym.robot_name} (--require-symmetry)", file=sys.stderr)
        return EXIT_NO_SYMMETRY
    return 0


def format_tolerances(tol: dict) -> str:
    """One line: the threshold, the samples and the matching tolerances used."""
    m = tol.get("match", {})
    parts = [f"{k} {m[k]:g}" for k in ("position", "com", "axis", "mass", "inertia", "limits") if k in m]
    ex = tol.get("exactness")
    exact = (f"; approximate: residuals above a gap of {ex['ratio']:g} x ending above {ex['floor']:g}"
             f"{' (in G)' if tol.get('include_approximate') else ''}" if ex else "")
    return (f"tolerances: threshold {tol['threshold']:g} on the relative RMS dynamics residuals over "
            f"{tol['samples']} random states; tree match {', '.join(parts)} (position and CoM relative to the "
            f"robot's size, axis as 1 - |cos|, the rest relative)"
            f"{'' if tol.get('check_limits', True) else '; joint limits ignored'}{exact}")


#: the text output prints the Cayley table up to this group order
CAYLEY_MAX_ORDER = 24


def format_summary(robot, sym, t_load: float, t_id: float, symmetrized: bool = False,
                   tolerances: dict | None = None) -> str:
    from morphsym.robots.identification import LIMITS_REASON
    from morphsym.robots.spec import rejected_candidates

    G = sym.group
    names = sym.joint_names
    base = "floating base" if robot.floating_base else "fixed base"
    lines = [f"{robot.name}: {len(names)} joints, {base} (loaded in {t_load:.2f} s, identified in {t_id:.2f} s)",
             f"group {G.name}, order {len(G)}: elements {', '.join(G.names)}"]
    if getattr(sym, "reference", None) and sym.reference != "zero":
        lines.append(f"reference configuration: {sym.reference} (--q0 {','.join(f'{x:.6g}' for x in sym.q0)})")
    if len(G) <= CAYLEY_MAX_ORDER:
        lines += ["", "Cayley table (row * column):"]
        w = max(len(n) for n in G.names) + 2
        lines.append(" " * w + "".join(n.ljust(w) for n in G.names))
        for a in range(len(G)):
            lines.append(G.names[a].ljust(w) + "".join(G.names[G.table[a, b]].ljust(w) for b in range(len(G))))
    else:
        lines += ["", f"(Cayley table omitted for order > {CAYLEY_MAX_ORDER}; --json lists every element)"]
    for g in G.generators:
        R = sym.base_matrix(g)
        rows = "; ".join(" ".join(f"{x:+.3g}" for x in r) for r in R)
        lines += ["", f"generator {g.name}: base_matrix [{rows}]   (source -> target (sign): "
                  "(g.q)[target] = sign * q[source])"]
        perm, signs = sym.rep_TqQ.perms[g.index], sym.rep_TqQ.signs[g.index]
        wj = max(len(n) for n in names)
        for i in range(len(names)):
            lines.append(f"  {names[perm[i]].ljust(wj)} -> {names[i].ljust(wj)} ({int(signs[i]):+d})")
    lines += ["", "residuals (relative RMS, per element" + (", symmetrized model" if symmetrized else "") + "):"]
    verified = getattr(sym, "verified_elements", None)
    for a, g in enumerate(G.names):
        if verified is not None and g not in verified:
            continue
        r = ", ".join(f"{k.replace('_', ' ')} {v[a]:.2e}" for k, v in sym.residuals.items() if len(v) == len(G))
        lines.append(f"  {g}: {r}")
    if verified is not None:
        lines.append(f"  ({len(verified)} of {len(G)} elements verified: the generators bound the rest)")
    mx = {k: max(x for x in v if x == x) for k, v in sym.residuals.items() if any(x == x for x in v)}
    lines.append("  max: " + ", ".join(f"{k.replace('_', ' ')} {v:.2e}" for k, v in mx.items()))
    trivial = len(G) == 1
    rejected = rejected_candidates(sym)
    if not trivial:
        approx = {a["name"] for a in getattr(sym, "approximate", [])}  # listed on a line of their own
        rejected = [c for c in rejected if c["name"] in ("g_s", "g_t", "g_r") and c["name"] not in approx]
    if rejected:
        lines.append("rejected candidates:" if not trivial else
                     f"no morphological symmetry found: all {len(rejected)} candidate actions were rejected:")
        lines += [f"  {c['name']}: {c['reason']}" for c in rejected]
        if any(c["reason"].startswith(LIMITS_REASON) for c in rejected):
            lines.append("  (--ignore-limits judges the candidates rejected by joint limits on the dynamics only)")
        if trivial and any(c["reason"].startswith("residual") for c in rejected):
            lines.append("  (--threshold above a reported residual accepts that candidate if its asymmetry is "
                         "acceptable to you)")
    if sym.kinetic_only:
        kin = ", ".join(f"{c['name']} (residual {max(c['residuals'].values()):.1e}"
                        + (f", at the {c['reference']} configuration --q0 {','.join(f'{x:.6g}' for x in c['q0'])}"
                           if c.get("q0") is not None else "") + ")" for c in sym.kinetic_only)
        where = ("in G (--kinetic)" if all(c["name"] in G.names for c in sym.kinetic_only)
                 else "not in G; --kinetic builds the group with them")
        lines.append(f"kinetic-energy symmetries broken by gravity ({where}): {kin}")
    if getattr(sym, "approximate", None):
        approx = ", ".join(f"{a['name']} (residual {max(a['residuals'].values()):.1e}, {a['ratio']:.2g} x "
                           f"{a['relative_to']}'s)" for a in sym.approximate)
        where = ("in G (--approximate)" if all(a["in_group"] for a in sym.approximate)
                 else "not in G (--approximate builds the group with them)")
        lines.append(f"approximate symmetries {where}: {approx}")
    if tolerances is not None:
        lines.append(format_tolerances(tolerances))
    return "\n".join(lines)
