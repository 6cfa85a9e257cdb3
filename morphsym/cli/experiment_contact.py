"""`morphsym experiment contact`: static-friction contact detection, CNN vs CNN-aug vs E-CNN (paper Fig. 3)."""

from __future__ import annotations

QUICK = {"epochs": 4, "seeds": 1, "max_train_windows": 1200, "max_eval_windows": 600, "lr_cnn": 1e-3, "lr_ecnn": 1e-3}
#: the paper's rates (supp. table 2); the CNN's are Lin et al.'s own, not searched by the paper
FULL = {"lr_cnn": 1e-4, "lr_ecnn": 1e-5}
#: bounds of --sim-duration (seconds per recording): >= 10 s so the validation part holds a window; <= 1 h (about
#: 160 MB per recording) so a typo cannot simulate for days or fill the disk
MIN_SIM_SECONDS, MAX_SIM_SECONDS = 10.0, 3600.0
#: the models of experiments.contact.models.MODEL_NAMES (spelled here so that --help stays fast)
MODELS = ("cnn", "cnn-aug", "ecnn")
#: the stand-in's leg controllers (experiments.contact.sim.CONTROLLERS, spelled here so that --help stays fast)
SIM_CONTROLLERS = ("joint_pd", "balance")
#: the controller of `--sim` without `--sim-controller` (= experiments.contact.sim.DEFAULT_CONTROLLER)
DEFAULT_SIM_CONTROLLER = "balance"


def _sim_duration(text: str) -> float:
    """An argparse ``type``: seconds per simulated recording, finite, in [MIN_SIM_SECONDS, MAX_SIM_SECONDS]."""
    import argparse
    import math

    value = float(text)
    if not (math.isfinite(value) and MIN_SIM_SECONDS <= value <= MAX_SIM_SECONDS):
        raise argparse.ArgumentTypeError(f"must be a number of seconds from {MIN_SIM_SECONDS:g} to "
                                         f"{MAX_SIM_SECONDS:g}, got {text!r}")
    return value


def register(cli) -> None:
    from .args import (
        add_deprecated_alias,
        add_device_argument,
        add_list_argument,
        add_lr_schedule_argument,
        add_lr_search_grid_arguments,
        add_progress_argument,
        fraction,
        positive_float,
        positive_int,
    )

    p = cli.subcommand("experiment", "contact",
                       help="contact-state classification: CNN vs CNN-aug vs E-CNN (paper Fig. 3)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="DIR", help="folder of the 15 real .mat recordings (Lin et al. 2021)")
    src.add_argument("--sim", action="store_true", help="use (generate or reuse) the simulated recordings")
    p.add_argument("--data-dir", default=None,
                   help="simulation folder (default ~/.cache/morphsym/contact_sim/<config hash>)")
    p.add_argument("--sim-duration", type=_sim_duration, default=None,
                   help=f"seconds per simulated recording (default 20; {MIN_SIM_SECONDS:g} to {MAX_SIM_SECONDS:g}: "
                        "at least 10 so that the 15%% validation part holds a window)")
    p.add_argument("--sim-controller", type=str.lower, choices=SIM_CONTROLLERS, default=None,
                   help="leg controller of the simulation: balance (default; stance-force balance: front and hind "
                        "balanced, no falls; the recordings stand, stop, start and change speed) or joint_pd (the "
                        "earlier default: its hind feet carry more of the load in bound, gallop and pronk; see "
                        "docs/experiment_contact.md)")
    add_list_argument(p, "--sim-recordings", default=None, metavar="NAME",
                      help="comma list of simulated recordings to use (default: all; see docs/experiment_contact.md)")
    add_list_argument(p, "--models", item=str.lower, default=list(MODELS), metavar="M",
                      help="comma list of cnn, cnn-aug, ecnn (default all three)")
    p.add_argument("--seeds", type=int, default=None, help="number of seeds 0..N-1 (default 3; --quick 1)")
    add_list_argument(p, "--fractions", item=fraction, default=[1.0], metavar="F",
                      help="comma list of training fractions in (0, 1] (default 1.0)")
    p.add_argument("--out", default="runs/contact", help="output folder: results.csv, plots (default runs/contact)")
    p.add_argument("--max-epochs", dest="epochs", type=positive_int, default=None,
                   help=f"epoch cap (default 60; --quick {QUICK['epochs']})")
    add_deprecated_alias(p, "--epochs", "--max-epochs")
    p.add_argument("--patience", type=positive_int, default=10, help="early-stopping patience in epochs (default 10)")
    add_lr_schedule_argument(p)
    p.add_argument("--batch-size", type=positive_int, default=30, help="mini-batch size in windows (default 30)")
    p.add_argument("--lr-cnn", type=positive_float, default=None,
                   help="Adam lr of CNN and CNN-aug (default 1e-4 as the paper; --quick 1e-3)")
    p.add_argument("--lr-ecnn", type=positive_float, default=None,
                   help="Adam lr of E-CNN (default 1e-5 as the paper; --quick 1e-3)")
    p.add_argument("--lr-search", action="store_true",
                   help="the paper's protocol (supp. E.2): train each model of --lr-search-models on the full "
                        "training set at every rate of --lr-grid / --lr-range, keep the lowest validation loss, "
                        "write OUT/lr_search.csv, then run the experiment with the chosen rates")
    add_list_argument(p, "--lr-search-models", default=["cnn-aug", "ecnn"], metavar="M",
                      help="comma list of the models searched (default cnn-aug,ecnn: the paper kept Lin et al.'s "
                           "rate for the CNN)")
    add_lr_search_grid_arguments(p, 1e-6, 1e-2, "1e-6,1e-2",
                                 "take the rates of the models it lists from an earlier search's lr_search.csv")
    p.add_argument("--max-train-windows", type=positive_int, default=None,
                   help="use at most this many training windows, a strided subsample (default: all; --quick "
                        f"{QUICK['max_train_windows']})")
    p.add_argument("--max-eval-windows", type=positive_int, default=None,
                   help="score at most this many validation / test windows, a strided subsample (default: all; "
                        f"--quick {QUICK['max_eval_windows']})")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="torch CPU threads (default: re-chosen every epoch from the cores other processes leave "
                        "free, unless OMP_NUM_THREADS is set)")
    add_device_argument(p)
    p.add_argument("--quick", action="store_true",
                   help=f"small run: {QUICK['epochs']} epochs, {QUICK['seeds']} seed, <= {QUICK['max_train_windows']} "
                        f"training and {QUICK['max_eval_windows']} val/test windows, lr {QUICK['lr_cnn']:g} for "
                        "every model (enough to learn in a short budget)")
    p.add_argument("--no-plots", action="store_true", help="write results.csv only, no PNG figures")
    add_progress_argument(p, "no progress bars (one line per finished run is printed either way)")
    p.set_defaults(func=run)


def _floats(text, what: str) -> list[float]:
    from .args import floats

    return floats(text, what)


def run(args) -> int:
    from pathlib import Path

    from morphsym.experiments.contact.loader import load_paper_splits, make_splits
    from morphsym.experiments.contact.sim import DEFAULT_SIM_RECORDINGS, generate_sim_dataset, load_sim_dataset
    from morphsym.experiments.contact.symmetry import contact_symmetry
    from morphsym.experiments.contact.train import PAPER_LR, ContactRunConfig, run_experiment

    models = list(dict.fromkeys(args.models))  # cnn,CNN: one model, not a repeated run
    unknown = [m for m in models if m not in MODELS]
    if unknown:  # before the simulation, not after it
        raise ValueError(f"--models: unknown {unknown}; choose from {', '.join(MODELS)}")
    quick = QUICK if args.quick else {}
    if args.lr_search and args.lr_from:
        raise ValueError("--lr-search and --lr-from exclude each other (search anew, or reuse a search)")
    for name in ("lr_cnn", "lr_ecnn"):
        v = getattr(args, name)
        if v is not None and not (v > 0 and v < float("inf")):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number > 0, got {v}")
    from morphsym.experiments.lr_search import lr_grid, parse_lr_range

    grid = lr_grid(args.lr_grid, *parse_lr_range(args.lr_range)) if args.lr_search else None
    seeds = args.seeds if args.seeds is not None else quick.get("seeds", 3)
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    search_models = list(dict.fromkeys(args.lr_search_models))
    unknown = [m for m in search_models if m not in MODELS]
    if args.lr_search and (unknown or not search_models):
        raise ValueError(f"--lr-search-models: unknown {unknown or search_models}; choose from {', '.join(MODELS)}")
    # a rate given by --lr-cnn / --lr-ecnn was silently replaced by the searched or --lr-from one
    fixed = {m: f"--{flag.replace('_', '-')}" for flag, ms in (("lr_cnn", ("cnn", "cnn-aug")), ("lr_ecnn", ("ecnn",)))
             if getattr(args, flag) is not None for m in ms}
    clash = [m for m in search_models if m in fixed] if args.lr_search else []
    if clash:
        raise ValueError(f"{fixed[clash[0]]} fixes the rate of {clash[0]}, which --lr-search searches; drop one")
    # the whole setting is checked (ContactRunConfig), the folders made and the --lr-from table read before the
    # simulation runs (a FIFO at --out failed only after it)
    lr_cnn = args.lr_cnn if args.lr_cnn is not None else quick.get("lr_cnn", FULL["lr_cnn"])
    lr_ecnn = args.lr_ecnn if args.lr_ecnn is not None else quick.get("lr_ecnn", FULL["lr_ecnn"])
    lr = dict(PAPER_LR, **{"cnn": lr_cnn, "cnn-aug": lr_cnn, "ecnn": lr_ecnn})
    if args.lr_from:
        from morphsym.experiments.lr_search import LrTableError, read_lr_table

        table = read_lr_table(args.lr_from)
        unknown = [k for k in table if k not in lr]
        if unknown:
            raise LrTableError(f"{args.lr_from} is not a contact lr_search.csv (keys {unknown} are no contact model)")
        clash = [m for m in table if m in fixed]
        if clash:
            raise ValueError(f"{fixed[clash[0]]} and --lr-from {args.lr_from} both set the rate of {clash[0]}; "
                             "drop one")
        lr.update(table)
    cfg = ContactRunConfig(
        models=models, seeds=list(range(seeds)),
        fractions=list(dict.fromkeys(_floats(args.fractions, "--fractions"))),
        epochs=args.epochs if args.epochs is not None else quick.get("epochs", 60), batch_size=args.batch_size,
        lr=lr, patience=args.patience,
        max_train_windows=_given(args.max_train_windows, quick.get("max_train_windows")),
        max_eval_windows=_given(args.max_eval_windows, quick.get("max_eval_windows")), device=args.device,
        progress=not args.no_progress, threads=args.threads,
        lr_schedule=args.lr_schedule)
    from .args import check_out_dir

    check_out_dir(args.out)

    from morphsym.experiments.common import check_foreign_summary
    from morphsym.experiments.contact.train import _read_contact_runs, check_summary_targets

    check_summary_targets(args.out, models)
    # a table no run file backs, refused before the data are simulated (run_experiment checks again under the lock)
    check_foreign_summary(args.out, _read_contact_runs(Path(args.out) / "runs"))
    if args.sim and args.data_dir is not None:
        check_out_dir(args.data_dir, "--data-dir")
    if not args.sim and args.sim_controller is not None:
        raise ValueError("--sim-controller applies to the simulated recordings (--sim), not to --data")
    if args.sim:
        configs = DEFAULT_SIM_RECORDINGS
        if args.sim_recordings:
            known = {c.name: c for c in DEFAULT_SIM_RECORDINGS}
            wanted = list(dict.fromkeys(args.sim_recordings))
            unknown = [n for n in wanted if n not in known]
            if unknown:
                raise ValueError(f"unknown simulated recordings {unknown}; choose from {', '.join(known)}")
            configs = tuple(known[n] for n in wanted)
        controller = args.sim_controller or DEFAULT_SIM_CONTROLLER
        folder = generate_sim_dataset(args.data_dir, configs=configs, duration=args.sim_duration,
                                      progress=not args.no_progress, controller=controller)
        recs, train_names, test_names = load_sim_dataset(folder)
        splits = make_splits(recs, train_names, test_names)
        print(f"simulated data: {folder} ({len(recs)} recordings, {controller} controller)")
    else:
        splits = load_paper_splits(args.data)
    sym = contact_symmetry("mini_cheetah") if not args.sim else _sim_symmetry(folder)
    print(f"windows: train {len(splits.train)}, val {len(splits.val)}, test {len(splits.test)}; "
          f"symmetry {sym.group.name} ({sym.source})")
    _print_frequencies(splits)
    source = str(Path(folder).resolve()) if args.sim else str(Path(args.data).resolve())
    if grid is not None:
        from morphsym.experiments.contact.train import run_lr_search

        models = search_models
        chosen = run_lr_search(splits, sym, cfg, args.out, grid, models, data_source=source)
        cfg.lr = {**cfg.lr, **chosen}
    rows = run_experiment(splits, sym, cfg, args.out, plots=not args.no_plots, data_source=source)
    _print_table(rows)
    print(f"wrote {args.out}/results.csv")
    return 0


def _given(value, default):
    """The flag's value when given (never replaced because it is falsy), else the default."""
    return default if value is None else value


def _print_frequencies(splits) -> None:
    """The contact-state frequencies of the training and test windows (the majority-class rate first)."""
    import numpy as np

    for name in ("train", "test"):
        y = getattr(splits, name).y
        freq = np.bincount(y, minlength=16) / max(1, len(y))
        top = np.argsort(freq)[::-1][:4]
        print(f"{name} states: majority {top[0]} at {freq[top[0]]:.3f}; top " +
              ", ".join(f"{int(k)}: {freq[k]:.3f}" for k in top) + " (y = 8 RF + 4 LF + 2 RH + LH)")


def _sim_symmetry(folder):
    from morphsym.experiments.contact.sim import sim_symmetry

    return sim_symmetry(folder)


def _print_table(rows) -> None:
    import numpy as np

    from ..stats import sample_sd

    keys = ("acc", "majority_rate", "f1_lf", "f1_rf", "f1_lh", "f1_rh", "mean_f1", "balanced_acc", "gap_front",
            "gap_hind", "epoch_s")
    print("model     fraction  " + "  ".join(f"{k:>12}" for k in keys) + "  capped")
    for m in dict.fromkeys(r["model"] for r in rows):
        for f in sorted({r["fraction"] for r in rows if r["model"] == m}):
            sel = [r for r in rows if r["model"] == m and r["fraction"] == f]
            cells = []
            for k in keys:
                v = np.array([r.get(k, np.nan) for r in sel], dtype=float)
                cells.append(f"{v.mean():6.3f}+-{sample_sd(v):.3f}" if k != "epoch_s" else f"{v.mean():12.1f}")
            capped = sum(r.get("stopped") != "patience" for r in sel)
            print(f"{m:<9} {f:8g}  " + "  ".join(f"{c:>12}" for c in cells) + f"  {capped}/{len(sel)}")
    total = sum(r.get("stopped") != "patience" for r in rows)
    if total:
        print(f"note: {total} of {len(rows)} runs hit their epoch cap (not converged); raise --epochs for converged "
              "numbers")
