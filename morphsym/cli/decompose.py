"""`morphsym decompose [DATA] [--raw] [--out PNG] [--json]`: a Mini-Cheetah recording's energy per irrep."""

from __future__ import annotations


def register(cli) -> None:
    p = cli.command("decompose", help="split a real Mini-Cheetah recording into its isotypic components under the "
                                      "robot's C2 and print each field's energy per component")
    p.add_argument("data", nargs="?", default=None, metavar="NPZ",
                   help="recording with q_js (cos, sin), v_js, torques, imu_ori, imu_ang_vel, dt "
                        "(default: the packaged Mini-Cheetah asphalt_road recording)")
    p.add_argument("--raw", action="store_true", help="decompose the raw signal instead of its fluctuation x - mean")
    p.add_argument("--out", default=None, metavar="PNG", help="also draw the energy shares as a bar chart here")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from morphsym.experiments.mini_cheetah_real import decompose_recording, plot_isotypic_energy

    dec = decompose_recording(args.data, center=not args.raw)
    rows = dec.table()
    if args.out:
        plot_isotypic_energy(dec, args.out, title="Mini-Cheetah recording: energy per isotypic component (C2)"
                             + ("" if args.raw else ", about the mean"))
    if args.json:
        print(json.dumps({"irreps": dec.irreps, "samples": dec.n_samples, "centered": not args.raw,
                          "fraction": dec.fraction.tolist(), "fields": rows}))
        return 0
    print(f"{dec.n_samples} frames, {'raw signal' if args.raw else 'about the mean'}; share of each field's energy:")
    print(f"{'field':12s} {'dim':>4s} {'energy':>10s}  " + "  ".join(f"{ir:>8s}" for ir in dec.irreps))
    for r in rows:
        print(f"{r['field']:12s} {r['dim']:4d} {r['energy']:10.4g}  " + "  ".join(f"{r[ir]:8.3f}" for ir in dec.irreps))
    print(f"{'all':12s} {sum(r['dim'] for r in rows):4d} {dec.total_energy:10.4g}  "
          + "  ".join(f"{f:8.3f}" for f in dec.fraction))
    if args.out:
        print(f"wrote {args.out}")
    return 0
