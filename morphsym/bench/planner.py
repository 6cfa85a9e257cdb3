"""Benchmark of the EMLP planner (:mod:`morphsym.nn.planner`): every exact path against the plain MLP, one run.

For each cell (group, torch threads, mode, hidden width, batch) it builds the MLP of the same widths, the
orbit-basis :class:`~morphsym.nn.EMLP`, the :class:`~morphsym.nn.isotypic.IsotypicEMLP` forced to its "blocks"
and to its "dense" path, and notes what ``make_emlp(..., basis="auto", batch=B, threads=t)`` builds and runs
(model and path: the planner's choice, from shapes, group, dtype, device and threads only). Train = one step
(forward, MSE, backward, Adam); eval = a forward in eval mode under ``no_grad``. Models are built once per
(group, width) and reused across threads, modes and batches; the variants' calls are interleaved and medians
compared; ratios are to the MLP, ``auto/best`` is the chosen path's time over the fastest
variant's. The load average (``/proc/loadavg``) is printed before and after; timings under load are upper bounds.

Models: C2 and K4 are the CoM experiment's on Solo (``q_js, v_js`` (24) -> ``com_momentum`` (6)); D4 maps
regular(D4) * 3 -> regular(D4); ``C3-vec`` (a rep that is no signed permutation) maps 8 rotated 3-D vectors to 2,
with hidden regular(C3) copies (widths rounded down to a multiple of 3). ELU; 2 hidden layers (the targets' RL
model: 3 hidden layers of 256).

    morphsym bench planner [--groups C2,K4,D4,C3-vec] [--threads 1,2] [--modes train,eval] [--widths 128,512,2048]
                           [--batches 1,16,256,4096] [--max-gmacs 8] [--targets-only | --no-targets] [--json]
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

__all__ = ["GROUPS", "TARGETS", "bench_cell", "run", "add_arguments"]

GROUPS = ("C2", "K4", "D4", "C3-vec")
#: (name, group, threads, mode, width, hidden layers, batch, bound on auto / MLP)
TARGETS = (
    ("train K4 w512 b256", "K4", 2, "train", 512, 2, 256, 0.70),
    ("train K4 w2048 b256", "K4", 2, "train", 2048, 2, 256, 0.40),
    ("eval K4 256x3 b4096", "K4", 1, "eval", 256, 3, 4096, 0.75),
    ("eval K4 256x3 b1", "K4", 1, "eval", 256, 3, 1, 1.10),
)
VARIANTS = ("mlp", "orbit", "blocks", "dense")


def group_reps(name: str):
    """(in_rep, out_rep) of the benchmark model for ``name`` (one of :data:`GROUPS`, any case)."""
    import numpy as np

    from ..groups import cyclic, dihedral
    from ..reps import dense, regular

    key = str(name).upper()
    if key in ("K4", "C2"):
        from .emlp_basis import com_reps

        return com_reps(key)
    if key == "D4":
        R = regular(dihedral(4))
        return R * 3, R
    if key == "C3-VEC":
        C3 = cyclic(3)
        c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
        V = dense(C3, {C3.names[1]: np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])})
        return V * 8, V * 2
    raise ValueError(f"unknown benchmark group {name!r}; use one of {', '.join(GROUPS)}")


def _medians(fns: dict, min_trials: int, min_seconds: float) -> dict[str, float]:
    """Median seconds per call of each function, calls interleaved (two warm-up calls each)."""
    once = {}
    for k, f in fns.items():
        f()
        t0 = time.perf_counter()
        f()
        once[k] = time.perf_counter() - t0
    trials = max(min_trials, min(200, int(min_seconds / max(sum(once.values()), 1e-6))))
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(trials):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def build_models(group: str, width: int, num_layers: int = 2, reps=None) -> dict:
    """The cell's variants: "mlp", "orbit" (signed-permutation reps only), "blocks" and "dense" (IsotypicEMLP with
    that path forced), seed 0; the "orbit" and "auto" entries' shapes are those ``make_emlp`` gets."""
    import torch

    from ..nn import MLP
    from ..nn.isotypic import IsotypicEMLP
    from ..nn.models import EMLP

    in_rep, out_rep = reps if reps is not None else group_reps(group)
    copies = max(1, int(width) // len(in_rep.group))
    torch.manual_seed(0)
    models = {"mlp": MLP(in_rep.dim, out_rep.dim, copies * len(in_rep.group), num_layers, "elu")}
    if in_rep.is_signed_perm and out_rep.is_signed_perm:
        models["orbit"] = EMLP(in_rep, out_rep, copies, num_layers, "elu")
    for path in ("blocks", "dense"):
        models[path] = IsotypicEMLP(in_rep, out_rep, copies, num_layers, "elu", path=path)
    return models


def auto_choice(models: dict, batch: int, threads: int, training: bool) -> str:
    """What ``make_emlp(..., basis="auto", batch=batch, threads=threads)`` builds and runs for such a call:
    "orbit", or the IsotypicEMLP's path ("blocks" / "dense")."""
    from ..nn.isotypic import choose_basis

    iso = models["blocks"]
    basis = choose_basis(iso.in_rep, iso.hidden_copies, iso.out_rep, batch=batch, threads=threads,
                         num_layers=iso.num_layers)
    if basis == "orbit":
        return "orbit"
    forced = iso.path
    try:
        iso.path = "auto"
        return iso.chosen_path_for(batch, training=training)
    finally:
        iso.path = forced


def bench_cell(group: str, threads: int, mode: str, width: int, batch: int, num_layers: int = 2,
               min_trials: int = 5, min_seconds: float = 0.4, reps=None, models: dict | None = None) -> dict:
    """One cell: seconds per call of every variant, ratios to the MLP, the auto choice and its cost."""
    import torch
    import torch.nn.functional as F

    models = build_models(group, width, num_layers, reps) if models is None else models
    iso = models["blocks"]
    in_dim, out_dim, width = iso.in_rep.dim, iso.out_rep.dim, iso.hidden_rep.dim
    prev = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        torch.manual_seed(0)
        x, y = torch.randn(batch, in_dim), torch.randn(batch, out_dim)
        for m in models.values():
            m.train(mode == "train")
        if mode == "train":
            opts = {k: torch.optim.Adam(m.parameters(), 1e-3) for k, m in models.items()}

            def call(k):
                def f():
                    opts[k].zero_grad(set_to_none=True)
                    F.mse_loss(models[k](x), y).backward()
                    opts[k].step()
                return f
        else:
            def call(k):
                def f():
                    with torch.no_grad():
                        models[k](x)
                return f
        t = _medians({k: call(k) for k in models}, min_trials, min_seconds)
        picked = auto_choice(models, batch, threads, mode == "train")
    finally:
        torch.set_num_threads(prev)
    best = min((k for k in t if k != "mlp"), key=t.get)
    return {"group": group, "threads": int(threads), "mode": mode, "width": width, "layers": num_layers,
            "batch": batch, "seconds": t, "ratio": {k: t[k] / t["mlp"] for k in t if k != "mlp"},
            "auto": picked, "auto_ratio": t[picked] / t["mlp"], "best": best, "auto_over_best": t[picked] / t[best]}


def com_epochs(hidden: int = 512, epochs: int = 3, samples: int = 20000, threads: int = 2) -> dict:
    """Seconds per epoch of the CoM experiment's EMLP (Solo, K4, ``hidden``, batch 256, the experiment's data and
    training loop) built in the orbit basis (the default before the planner) and as the experiment builds it now
    (``basis="auto"``); epochs alternate between the two (``epochs`` each, median reported)."""
    import torch

    from ..experiments import common
    from ..experiments.com.dataset import load_dataset
    from ..experiments.com.train import RunConfig, prepare_run
    from ..nn.models import build_model

    cfg = RunConfig(model="emlp", hidden=int(hidden), samples=int(samples), max_epochs=1, patience=100)
    ds = load_dataset(cfg.dataset_spec, cfg.cache_dir, progress=False)
    run = prepare_run(cfg, ds, torch.device("cpu"))
    torch.manual_seed(0)
    models = {"orbit": build_model("emlp", ds.in_rep, ds.out_rep, int(hidden), cfg.num_layers, cfg.activation,
                                   basis="orbit"), "auto": run.model}
    tcfg = run.train_config
    tcfg.max_epochs, tcfg.threads = 1, int(threads)
    seconds = {k: [] for k in models}
    prev = torch.get_num_threads()
    try:
        for _ in range(int(epochs)):
            for k, m in models.items():
                res = common.train(m, run.train, run.val, run.loss_fn, tcfg, generator=torch.Generator().manual_seed(0))
                seconds[k].append(res.seconds)
    finally:
        torch.set_num_threads(prev)
    auto = run.model
    path = auto.chosen_path_for(cfg.batch_size, training=True) if hasattr(auto, "chosen_path_for") else "orbit"
    med = {k: statistics.median(v) for k, v in seconds.items()}
    return {"hidden": int(hidden), "n_train": int(run.n_train), "batch": cfg.batch_size, "threads": int(threads),
            "epoch_s": med, "auto_model": type(auto).__name__, "auto_path": path, "ratio": med["auto"] / med["orbit"]}


def _header(out) -> None:
    print(f"{'G':>6} {'thr':>3} {'mode':>5} {'width':>5} {'L':>1} {'batch':>5} {'mlp ms':>9} {'orbit':>6} "
          f"{'blocks':>6} {'dense':>6} {'auto':>6} {'auto x':>6} {'best':>6} {'auto/best':>9}", file=out)


def _row(r: dict, out) -> None:
    ratio = r["ratio"]
    cells = " ".join(f"{ratio[k]:>6.2f}" if k in ratio else f"{'-':>6}" for k in ("orbit", "blocks", "dense"))
    print(f"{r['group']:>6} {r['threads']:>3} {r['mode']:>5} {r['width']:>5} {r['layers']:>1} {r['batch']:>5} "
          f"{1e3 * r['seconds']['mlp']:>9.3f} {cells} {r['auto']:>6} {r['auto_ratio']:>6.2f} {r['best']:>6} "
          f"{r['auto_over_best']:>9.2f}", file=out, flush=True)


def _machine() -> dict:
    import torch

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=os.path.dirname(os.path.abspath(__file__)), timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {"date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "commit": commit or "unknown",
            "torch": torch.__version__, "cpus": os.cpu_count(), "load": _load()}


def _load() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "unknown"


def _macs(width: int, layers: int, batch: int, mode: str) -> float:
    return batch * width * width * max(layers - 1, 1) * (3 if mode == "train" else 1)


def run(args, out=None) -> int:
    """Targets first (with C2 and D4 alongside), then the grid; one JSON object per cell with ``--json``."""
    out = sys.stdout if out is None else out
    info = _machine()
    print(f"# morphsym bench planner: {info['date']}, commit {info['commit']}, torch {info['torch']}, "
          f"{info['cpus']} CPUs, load average {info['load']}", file=out, flush=True)
    reps = {g: group_reps(g) for g in args.groups}
    rows = []

    def emit(r):
        rows.append(r)
        if args.json:
            print(json.dumps(r), file=out, flush=True)
        else:
            _row(r, out)

    if not args.no_targets:
        print("# targets: ratio of the auto choice to the MLP (C2, D4 alongside)", file=out)
        if not args.json:
            _header(out)
        for name, g, thr, mode, w, layers, b, bound in TARGETS:
            for grp in dict.fromkeys([g] + [x for x in ("C2", "D4") if x in reps]):
                r = bench_cell(grp, thr, mode, w, b, layers, reps=reps.get(grp) or group_reps(grp))
                r["target"] = name
                if grp == g:
                    r["bound"], r["holds"] = bound, bool(r["auto_ratio"] <= bound)
                emit(r)
                if grp == g and not args.json:
                    print(f"#   {name}: auto {r['auto_ratio']:.2f}x the MLP, target <= {bound:.2f}x: "
                          f"{'holds' if r['holds'] else 'MISSED'}", file=out, flush=True)
    if not args.targets_only:
        print(f"# grid (cells over {args.max_gmacs:g} GMAC per call skipped), load average {_load()}", file=out)
        if not args.json:
            _header(out)
        for g in args.groups:
            for w in args.widths:
                cells = [(thr, mode, b) for thr in args.threads for mode in args.modes for b in args.batches
                         if _macs(w, 2, b, mode) <= args.max_gmacs * 1e9]
                models = build_models(g, w, 2, reps[g]) if cells else None
                for thr, mode, b in cells:
                    emit(bench_cell(g, thr, mode, w, b, 2, reps=reps[g], models=models))
    if args.com_epochs:
        for thr in args.threads:
            c = com_epochs(args.com_hidden, args.com_epochs, threads=thr)
            if args.json:
                print(json.dumps({"case": "com", **c}), file=out, flush=True)
            else:
                print(f"# experiment com (Solo K4, hc {c['hidden']}, {c['n_train']} training samples, batch "
                      f"{c['batch']}, {thr} threads): s/epoch orbit {c['epoch_s']['orbit']:.3f}, as built now "
                      f"({c['auto_model']}, {c['auto_path']}) {c['epoch_s']['auto']:.3f}: {c['ratio']:.2f}x; "
                      f"load average {_load()}", file=out, flush=True)
    worst = max((r["auto_over_best"] for r in rows), default=float("nan"))
    print(f"# worst auto/best {worst:.2f} over {len(rows)} cells; load average {_load()} at the end", file=out)
    return 0


def add_arguments(p) -> None:
    from ..cli.args import add_list_argument, positive_float, positive_int

    add_list_argument(p, "--groups", item=_group_item, default=list(GROUPS), metavar="G",
                      help="comma-separated, any case: C2, K4 (Solo's CoM models), D4, C3-vec (default all)")
    add_list_argument(p, "--threads", item=positive_int, default=[1, 2], metavar="N",
                      help="torch intra-op threads, comma-separated (default 1,2)")
    add_list_argument(p, "--modes", item=str.lower, choices=("train", "eval"), default=["train", "eval"],
                      metavar="MODE", help="train (step: forward, backward, Adam) and/or eval (no_grad forward)")
    add_list_argument(p, "--widths", item=positive_int, default=[128, 512, 2048], metavar="W",
                      help="hidden widths, comma-separated (default 128,512,2048)")
    add_list_argument(p, "--batches", item=positive_int, default=[1, 16, 256, 4096], metavar="B",
                      help="batch sizes, comma-separated (default 1,16,256,4096)")
    p.add_argument("--max-gmacs", type=positive_float, default=8.0,
                   help="skip grid cells whose MLP call needs more than this many billion multiply-adds "
                        "(default 8: keeps the default grid to a few minutes on 2 cores)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--targets-only", action="store_true", help="only the target cells")
    g.add_argument("--no-targets", action="store_true", help="only the grid")
    p.add_argument("--com-epochs", type=int, default=0, metavar="N",
                   help="also time N epochs each (alternating) of the CoM experiment's EMLP, orbit basis vs as the "
                        "experiment builds it (default 0: skip; needs the cached 20000-sample Solo data set or "
                        "Pinocchio to build it)")
    p.add_argument("--com-hidden", type=positive_int, default=512, help="hidden width of --com-epochs (default 512)")
    p.add_argument("--json", action="store_true", help="one JSON object per cell")


def _group_item(text: str) -> str:
    key = text.strip().upper()
    for g in GROUPS:
        if g.upper() == key:
            return g
    raise ValueError(f"unknown group {text!r}; use one of {', '.join(GROUPS)}")
