"""`morphsym experiment init [--quick] --out DIR`: the initialization study of supp. D.2 / fig. 8."""

from __future__ import annotations


def register(cli) -> None:
    from .args import add_progress_argument, add_seed_argument, positive_int

    p = cli.subcommand("experiment", "init",
                       help="activation variance through 10-layer MLP / K4-EMLP, four initializations (supp. fig. 8)")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/init_activations.png and DIR/init.csv")
    p.add_argument("--quick", action="store_true", help="smaller batch and fewer initialization draws")
    add_seed_argument(p, "the inputs and the weight draws")
    p.add_argument("--width", type=positive_int, default=256, help="hidden width, a multiple of |G| = 4 (default 256)")
    p.add_argument("--layers", type=positive_int, default=10, help="hidden layers (default 10)")
    add_progress_argument(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses
    from pathlib import Path

    from morphsym.experiments.init_study import InitStudyConfig, run_init_study, write_init_study

    if args.width < 4 or args.width % 4 or args.layers < 1:  # K4: |G| = 4
        raise ValueError(f"--width must be a multiple of |G| = 4 and --layers >= 1, got {args.width} and "
                         f"{args.layers}")
    from .args import check_out_dir, check_width_fits

    check_width_fits("--width", args.width, args.layers, networks=2, bytes_per_weight=4)  # MLP and EMLP, no Adam
    config = InitStudyConfig.quick() if args.quick else InitStudyConfig()
    config = dataclasses.replace(config, seed=args.seed, width=args.width, layers=args.layers)  # checked here
    check_out_dir(args.out)  # fail before the study runs, not after
    result = run_init_study(config, progress=not args.no_progress)
    earlier = [Path(args.out) / n for n in ("init_activations.png", "init.csv") if (Path(args.out) / n).exists()]
    png, csv = write_init_study(result, args.out)
    if earlier:  # one study per folder: say what was replaced
        print(f"replaced the earlier {' and '.join(str(p) for p in earlier)} (use another --out to keep them)")
    print(f"reps: {result.reps_source}; {len(result.rows)} rows in {result.seconds:.1f} s")
    print(f"{'model':5s} {'act':4s} {'init':9s} {'Var(y) layer 1':>15s} {'layer ' + str(config.layers):>10s} "
          f"{'max/min':>8s}")
    groups: dict = {}
    for row in result.rows:
        groups.setdefault((row["model"], row["activation"], row["init"]), []).append(row["variance"])
    for (model, act, init), var in groups.items():
        ratio = max(var) / min(var) if min(var) > 0 else float("inf")
        print(f"{model:5s} {act:4s} {init:9s} {var[0]:15.3g} {var[-1]:10.3g} {ratio:8.3g}")
    print(f"wrote {png} and {csv}")
    return 0
