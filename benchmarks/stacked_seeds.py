"""Per-run wall time of the CoM experiment's seeds one at a time (``run_one``) against the same seeds trained as one
stacked model (``run_stacked``), with the test MSEs of both (they agree to float32 round-off).

``python benchmarks/stacked_seeds.py [--models mlp,mlp-aug,emlp] [--seeds 3] [--epochs 10] [--hidden 128]
[--samples 20000] [--fraction 0.5] [--repeats 2] [--threads 1]``: Solo K4, every run to its epoch cap
(patience above the cap), so both paths do the same number of optimizer steps. Prints one line per model: the
per-run wall time of each path (best of ``--repeats``, the two paths interleaved), their ratio, and the machine's
load average before and after (a busy machine makes both times upper bounds).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from morphsym.experiments.com import dataset as cds
from morphsym.experiments.com.train import RunConfig, run_one, run_stacked


def _per_run_seconds(fn, n: int) -> tuple[float, list[dict]]:
    """Wall seconds of ``fn()`` divided by the ``n`` runs it trains, and its rows."""
    t = time.perf_counter()
    rows = fn()
    return (time.perf_counter() - t) / n, rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", default="mlp,mlp-aug,emlp")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--samples", type=int, default=20000)
    p.add_argument("--fraction", type=float, default=0.5)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    load0 = os.getloadavg()
    print(f"torch {torch.__version__}, {a.threads} thread(s), {os.cpu_count()} CPUs, device {a.device}; "
          f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    for model in a.models.split(","):
        cfgs = [RunConfig(robot="solo", group="K4", model=model, aug="batch" if model == "mlp-aug" else "random",
                          hidden=a.hidden, samples=a.samples, fraction=a.fraction, seed=s, max_epochs=a.epochs,
                          patience=a.epochs + 1, device=a.device, lr=None) for s in range(a.seeds)]
        ds = cds.load_dataset(cfgs[0].dataset_spec, cfgs[0].cache_dir, progress=False)
        run_one(RunConfig(**{**cfgs[0].__dict__, "max_epochs": 1}), dataset=ds)  # warm-up: imports, caches
        one, stack = [], []
        for _ in range(a.repeats):
            t1, rows1 = _per_run_seconds(lambda cfgs=cfgs, ds=ds: [run_one(c, dataset=ds) for c in cfgs], a.seeds)
            t2, rows2 = _per_run_seconds(lambda cfgs=cfgs, ds=ds: run_stacked(cfgs, dataset=ds), a.seeds)
            one.append(t1)
            stack.append(t2)
        diff = max(abs(r1["test_mse"] - r2["test_mse"]) / r1["test_mse"] for r1, r2 in zip(rows1, rows2))
        print(f"{model:8s} n_train {rows1[0]['n_train']:,} x {a.seeds} seeds, {a.epochs} epochs: per run "
              f"one at a time {min(one):.2f} s, stacked {min(stack):.2f} s, ratio {min(one) / min(stack):.2f}x; "
              f"test MSE {np.mean([r['test_mse'] for r in rows1]):.4f} vs "
              f"{np.mean([r['test_mse'] for r in rows2]):.4f} (largest relative difference {diff:.1e})")
    load1 = os.getloadavg()
    print(f"load average after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
