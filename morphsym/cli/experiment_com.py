"""`morphsym experiment com`: the CoM momentum regression experiment (MLP vs MLP-aug vs EMLP, paper Fig. 2)."""

from __future__ import annotations

QUICK = {"samples": 5000, "hidden": "64", "fractions": "0.1,1.0", "seeds": 2, "max_epochs": 40, "patience": 10}
FULL = {"hidden": "128", "fractions": "0.05,0.1,0.25,0.5,1.0", "seeds": 3, "max_epochs": 600, "patience": 50}
PAPER_HIDDEN = {"solo": [64, 128, 256, 512], "atlas": [256, 512, 1024]}
#: a lower bound of the bytes per sample while the dataset is generated (12 float64 joint coordinates: Solo's q)
MIN_BYTES_PER_SAMPLE = 12 * 8


def register(cli) -> None:
    from morphsym.experiments.ray_address import ray_address

    from .args import (
        add_base_arguments,
        add_deprecated_alias,
        add_device_argument,
        add_list_argument,
        add_lr_schedule_argument,
        add_lr_search_grid_arguments,
        add_progress_argument,
        canonical_group_name,
        fraction,
        nonnegative_int,
        positive_float,
        positive_int,
    )

    p = cli.subcommand("experiment", "com", help="CoM momentum regression: MLP vs MLP-aug vs EMLP (paper Fig. 2)")
    p.add_argument("--robot", default="solo", help="robot name (solo, atlas, ...) or URDF path (default solo)")
    add_base_arguments(p)
    add_list_argument(p, "--groups", dest="group", item=canonical_group_name, default=None, metavar="G",
                      help="group(s) for the models, comma-separated, any case (e.g. K4,C2); default: the "
                           "robot's group")
    add_deprecated_alias(p, "--group", "--groups")
    add_list_argument(p, "--models", item=str.lower, default=["mlp", "mlp-aug", "emlp"],
                      metavar="M", help="comma list of mlp, mlp-aug, emlp, rpp, any case (default mlp,mlp-aug,emlp)")
    add_list_argument(p, "--hidden", item=positive_int, default=None, metavar="HC",
                      help=f"hidden width(s) hc, comma list (default {FULL['hidden']}; --quick {QUICK['hidden']})")
    add_list_argument(p, "--fractions", item=fraction, default=None, metavar="F",
                      help=f"training fractions of the train split, comma list (default {FULL['fractions']}; "
                           f"--quick {QUICK['fractions']})")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"number of seeds 0..N-1 (default {FULL['seeds']}; --quick {QUICK['seeds']}; "
                        "--figure paper 10)")
    p.add_argument("--out", default=None, help="output folder (default runs/com-<robot>, --quick "
                                               "runs/com-<robot>-quick; --figure paper runs/com-paper)")
    p.add_argument("--dataset-size", dest="samples", type=positive_int, default=None, metavar="N",
                   help=f"dataset size (default: Solo 100k, Atlas 500k; --quick {QUICK['samples']})")
    add_deprecated_alias(p, "--samples", "--dataset-size")
    p.add_argument("--symmetrize", default="model", choices=["model", "orbit", "none"],
                   help="exact equivariance: symmetrized robot model (default), orbit averaging, or raw")
    p.add_argument("--data-seed", type=nonnegative_int, default=0,
                   help="seed of the dataset and its 70/15/15 split (default 0)")
    p.add_argument("--max-epochs", type=positive_int, default=None,
                   help=f"epoch cap (default {FULL['max_epochs']}; --quick {QUICK['max_epochs']})")
    p.add_argument("--patience", type=positive_int, default=None,
                   help=f"early-stopping patience in epochs (default {FULL['patience']}; --quick {QUICK['patience']})")
    p.add_argument("--budget", type=str.lower, choices=("epochs", "steps"), default="epochs",
                   help="epochs (default): --max-epochs and --patience are epochs at every fraction; steps: they "
                        "count full-data epochs, so a run at fraction f trains up to max-epochs / f epochs with "
                        "patience / f, the same optimizer steps at every fraction (the paper's code: "
                        "--budget steps --max-epochs 600 --patience 120)")
    add_lr_schedule_argument(p)
    p.add_argument("--rpp-prior", type=positive_float, default=30.0, metavar="C",
                   help="rpp: strength of the prior on the free path, c in the L2 penalty c / n_train on its "
                        "weights (default 30; larger is closer to the exact EMLP)")
    p.add_argument("--lr", type=positive_float, default=None,
                   help="Adam learning rate of every model (default: the paper's table 2, Solo 2.4e-3, Atlas 1.5e-3)")
    p.add_argument("--lr-search", action="store_true",
                   help="the paper's protocol (supp. E.2): train each model on the full training set at every rate "
                        "of --lr-grid / --lr-range, keep the lowest validation MSE, write OUT/lr_search.csv, "
                        "then run the sweep with the chosen rates")
    add_lr_search_grid_arguments(p, 1e-5, 1e-1, "1e-5,1e-1",
                                 "take each model's rate from an earlier search's lr_search.csv (its 'chosen' rows)")
    add_list_argument(p, "--aug", item=str.lower, choices=("random", "batch", "orbit"), default=["random"],
                      metavar="MODE",
                      help="how mlp-aug augments, comma list of: random (a fresh random g per sample, default), "
                           "batch (one random g per mini-batch, as the paper's code), orbit (the training set "
                           "extended by its whole orbit)")
    p.add_argument("--batch-size", type=positive_int, default=256, help="mini-batch size (default 256)")
    p.add_argument("--layers", dest="num_layers", type=nonnegative_int, default=2, metavar="N",
                   help="hidden layers (default 2)")
    add_deprecated_alias(p, "--num-layers", "--layers")
    p.add_argument("--activation", default="elu", help="pointwise activation (default elu)")
    add_device_argument(p)
    p.add_argument("--jobs", type=positive_int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--stack-seeds", action="store_true",
                   help="train the seeds of each cell as one stacked model (mlp, mlp-aug, emlp at a constant rate; "
                        "one process, so not with --jobs > 1 or --ray)")
    p.add_argument("--ray", type=ray_address, default=None, metavar="ADDRESS",
                   help="run on a Ray cluster: HOST:PORT of its head (GCS), ray://HOST:PORT (Ray client), auto, or "
                        "local (starts a one-CPU local instance); checked to answer before any work (default: no Ray)")
    p.add_argument("--cache", default=None, help="dataset cache folder (default ~/.cache/morphsym/com)")
    p.add_argument("--quick", action="store_true",
                   help="small configuration (5k samples, hc=64, 2 fractions, 2 seeds, 40 epochs)")
    p.add_argument("--figure", choices=["paper"], default=None,
                   help="run the paper's Fig. 2 grid (Solo, Atlas, Solo K4 vs C2 at hc=512), one PNG per panel")
    add_progress_argument(p, "no progress bars; print one line per finished run instead")
    p.add_argument("--no-plots", action="store_true", help="write results.csv only, no PNG figures")
    p.set_defaults(func=run)


def _floats(text, what: str) -> list[float]:
    from .args import floats

    return floats(text, what)


def _ints(text, what: str) -> list[int]:
    from .args import ints

    return ints(text, what)


def run(args) -> int:
    if args.ray:  # a bad address made ray.init retry for minutes; now one line within seconds, before any work
        from morphsym.experiments.ray_address import check_ray_reachable

        check_ray_reachable(args.ray)
    _check_resources(args)
    from morphsym.experiments.com.dataset import DEFAULT_CACHE, DEFAULT_SAMPLES
    from morphsym.experiments.com.sweep import run_sweep, sweep_configs
    from morphsym.experiments.com.train import MODELS, RunConfig

    defaults = QUICK if args.quick else FULL

    def pick(name):
        v = getattr(args, name)
        return v if v is not None else defaults.get(name, FULL.get(name))

    models = list(dict.fromkeys(args.models))  # mlp,MLP: one model
    bad = [m for m in models if m not in MODELS]
    if bad or not models:
        raise ValueError(f"unknown model(s) {bad or models}; choose from {', '.join(MODELS)}")
    fractions = _floats(pick("fractions"), "--fractions")
    seeds = list(range(int(pick("seeds"))))
    if not seeds:
        raise ValueError("--seeds must be >= 1")
    augs = list(dict.fromkeys(args.aug))
    if args.lr_search and args.lr_from:
        raise ValueError("--lr-search and --lr-from exclude each other (search anew, or reuse a search)")
    if args.lr is not None and (args.lr_search or args.lr_from):
        raise ValueError("--lr fixes one rate for every model; it cannot be combined with --lr-search / --lr-from")
    from morphsym.experiments.lr_search import lr_grid, parse_lr_range

    grid = lr_grid(args.lr_grid, *parse_lr_range(args.lr_range)) if args.lr_search else None
    cache = args.cache or str(DEFAULT_CACHE)
    progress = not args.no_progress

    def base(robot: str, group: str | None) -> RunConfig:
        samples = pick("samples")  # an explicit --samples always wins (0 is refused by the parser)
        samples = DEFAULT_SAMPLES.get(robot, 100_000) if samples is None else samples
        return RunConfig(robot=robot, group=group or "full", samples=int(samples), data_seed=args.data_seed,
                         symmetrize=args.symmetrize, lr=args.lr, batch_size=args.batch_size,
                         max_epochs=int(pick("max_epochs")), patience=int(pick("patience")), budget=args.budget,
                         rpp_prior=args.rpp_prior, lr_schedule=args.lr_schedule,
                         num_layers=args.num_layers, activation=args.activation, device=args.device,
                         cache_dir=cache, floating_base=args.floating_base)

    _print_base(["solo", "atlas"] if args.figure == "paper" else [args.robot], args.floating_base)
    if args.figure == "paper":
        return _paper(args, base, models, fractions, seeds, progress, augs, grid)
    groups = list(args.group) if args.group else [None]
    hidden = _ints(pick("hidden"), "--hidden")
    from .args import check_width_fits

    check_width_fits("--hidden", max(hidden), args.num_layers)
    from morphsym.experiments.com.dataset import _display_name, _safe

    # --quick gets its own folder: its setting (5k samples, 40 epochs) would be refused in the full sweep's
    out = args.out or f"runs/com-{_safe(_display_name(args.robot))}{'-quick' if args.quick else ''}"
    args.resume_note = (f"the runs that finished are kept in {out}/runs; run the same command again to resume "
                        "(finished runs are not repeated)")
    cfgs = [c for g in groups for c in sweep_configs(base(args.robot, g), models, hidden, fractions, seeds,
                                                     augs=augs)]
    _prepare_folders(args, out)
    cfgs = _learning_rates(args, cfgs, out, grid)
    rows = run_sweep(cfgs, out, jobs=args.jobs, ray_address=args.ray, progress=progress,
                     title=f"{args.robot} CoM momentum", plot=not args.no_plots, stack_seeds=args.stack_seeds)
    _print_table(rows)
    return 0


def _check_resources(args) -> None:
    """--jobs and --samples, before any dataset is generated or model trained."""
    from morphsym.experiments.com.sweep import check_jobs, check_stack_seeds
    from morphsym.nn.memory import check_fits

    check_jobs(args.jobs, args.ray)  # before the learning-rate search, which spawns workers too
    check_stack_seeds(getattr(args, "stack_seeds", False), args.jobs, args.ray)
    if args.samples is not None:  # 10^12 died in NumPy's MemoryError after the robot was loaded
        check_fits(f"--dataset-size {args.samples:,}", args.samples * MIN_BYTES_PER_SAMPLE,
                   f"at least {MIN_BYTES_PER_SAMPLE} B per sample while the dataset is generated",
                   "use a smaller --samples")


def _prepare_folders(args, out) -> None:
    """Create --cache and the output folder now: a file or FIFO there failed only after the dataset was built."""
    from .args import check_out_dir

    if args.cache is not None:
        check_out_dir(args.cache, "--cache")
    check_out_dir(out)
    from morphsym.experiments.com.sweep import check_summary_targets

    check_summary_targets(out)  # before the dataset and the learning-rate search


def _learning_rates(args, cfgs, out, grid):
    """The sweep's configs with per-model rates from a new search (``grid``) or ``--lr-from``; else as given."""
    from morphsym.experiments.com.lr import apply_lrs, run_lr_search
    from morphsym.experiments.lr_search import read_lr_table

    if grid is not None:
        table = run_lr_search(cfgs, grid, out, jobs=args.jobs)
        return apply_lrs(cfgs, table, f"{out}/lr_search.csv")
    if args.lr_from:
        return apply_lrs(cfgs, read_lr_table(args.lr_from), args.lr_from)
    return cfgs


def _paper(args, base, models, fractions, seeds, progress, augs=None, grid=None) -> int:
    """Fig. 2: left Solo (K4, hc 64..512), middle Atlas (C2, hc 256..1024), right Solo K4 vs C2 at hc=512."""
    from pathlib import Path

    from morphsym.experiments.com.sweep import run_sweep, sweep_configs, write_summary
    from morphsym.experiments.com.train import run_id
    from morphsym.io import atomic_write_bytes, read_regular_file

    out = Path(args.out or "runs/com-paper")
    args.resume_note = (f"the runs that finished are kept in {out}/runs; run the same command again to resume "
                        "(finished runs are not repeated)")
    _prepare_folders(args, out)
    seeds = seeds if args.seeds is not None else list(range(10))  # the paper's 10 seeds
    panels = [
        ("fig2_left_solo", "Solo (K4)", sweep_configs(base("solo", "K4"), models, PAPER_HIDDEN["solo"], fractions,
                                                      seeds, augs=augs)),
        ("fig2_middle_atlas", "Atlas (C2)", sweep_configs(base("atlas", "C2"), models, PAPER_HIDDEN["atlas"],
                                                          fractions, seeds, augs=augs)),
        ("fig2_right_solo_k4_vs_c2", "Solo K4 vs C2, hc=512",
         [c for g in ("K4", "C2") for c in sweep_configs(base("solo", g), models, [512], fractions, seeds,
                                                         augs=augs)]),
    ]
    panels = [(name, title, _learning_rates(args, cfgs, out / name, grid)) for name, title, cfgs in panels]
    # one sweep over the grid's distinct runs (Solo K4 at hc 512 is shared by the left and right panels), so the
    # progress counts the whole grid; then each panel's summary from the shared runs folder
    grid = list({run_id(c): c for _, _, cfgs in panels for c in cfgs}.values())
    run_sweep(grid, out, jobs=args.jobs, ray_address=args.ray, progress=progress, plot=False,
              title="Fig. 2 grid")
    for name, title, cfgs in panels:
        rows = write_summary(cfgs, out / name, out / "runs", title=title, plot=not args.no_plots)
        png = out / name / "sample_efficiency.png"
        if png.exists():
            atomic_write_bytes(out / f"{name}.png", read_regular_file(png, what="figure"))
        print(f"{title}: {out / f'{name}.png'}")
        _print_table(rows)
    return 0


def _print_base(robots, floating_base) -> None:
    """One line per robot: the base it is loaded with (``--fixed-base`` / ``--floating-base`` or its default)."""
    from morphsym.cli.args import base_text
    from morphsym.robots import load_robot

    for name in robots:
        robot = load_robot(name, floating_base=floating_base)
        how = "default" if floating_base is None else ("--floating-base" if floating_base else "--fixed-base")
        print(f"{robot.name}: {base_text(robot.floating_base)} ({how})")


def _print_table(rows) -> None:
    from morphsym.experiments.com.plots import aggregate

    agg = aggregate(rows, with_capped=True)
    print(f"{'model':13s} {'group':5s} {'hc':>5s} {'n_train':>8s}  test MSE (mean +- sd, seeds; runs at the epoch cap)")
    for (model, group, hidden, n), (m, sd, k, capped) in sorted(agg.items()):
        mark = f", {capped} capped" if capped else ""
        print(f"{model:13s} {group:5s} {hidden:5d} {n:8d}  {m:.4g} +- {sd:.2g} ({k}{mark})")
    total = sum(v[3] for v in agg.values())
    if total:
        print(f"note: {total} of {sum(v[2] for v in agg.values())} runs hit their epoch cap (not converged); raise "
              "--max-epochs for converged numbers")
