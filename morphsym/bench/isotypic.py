"""Benchmark: isotypic (block-diagonal) EMLP vs an nn.Linear MLP of the same widths, same run, same device.

Model: ``num_layers`` = 3 hidden layers of width w = |G| * copies between in_rep = out_rep = regular(G) * copies,
i.e. 4 linear maps of size w x w (the "4-layer EMLP of width w"), ReLU. Timed: ``fwd`` = forward under
no_grad; ``train`` = forward + sum-loss + backward (grads set to None each step). Trials of dense and
isotypic are interleaved and the minima compared: ratio = isotypic time / dense time (< 1: faster).

    python -m morphsym.bench.isotypic [--json] [--quick] [--device cuda] [--sweep]
    morphsym bench layers --isotypic [--json]

``--json`` prints one object per line with keys ``group``, ``width``, ``batch``, ``train_ratio``, ``fwd_ratio``.
``--sweep`` also times the orbit-basis EMLP over widths (where the isotypic path starts to pay).
On CPU, when the load average exceeds the number of cores, timing uses 1 thread unless ``--threads`` is given
(a note goes to stderr).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import torch
from torch import nn
from tqdm import tqdm

GROUPS = ("K4", "C2", "C2xC2xC2")


def make_group(name: str):
    """K4, C2, C2xC2xC2 (or any C<n> / D<n>) by name, in any case."""
    from .layers import make_group as by_name

    return by_name(name)


def dense_mlp(width: int, num_layers: int) -> nn.Module:
    mods: list[nn.Module] = []
    for k in range(num_layers + 1):
        mods.append(nn.Linear(width, width))
        if k < num_layers:
            mods.append(nn.ReLU())
    return nn.Sequential(*mods)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _step(model: nn.Module, x: torch.Tensor, train: bool, device: torch.device) -> float:
    _sync(device)
    t0 = time.perf_counter()
    if train:
        model(x).sum().backward()
        for p in model.parameters():
            p.grad = None
    else:
        with torch.no_grad():
            model(x)
    _sync(device)
    return time.perf_counter() - t0


def compare(models: dict[str, nn.Module], x: torch.Tensor, repeats: int, device: torch.device,
            warmup: int = 1) -> dict[str, dict[str, float]]:
    """Minimum seconds over ``repeats`` trials per model for "fwd" and "train", trials interleaved across
    models (the minimum is the estimate least affected by other load on a shared machine)."""
    out: dict[str, dict[str, float]] = {name: {} for name in models}
    for train in (False, True):
        key = "train" if train else "fwd"
        times: dict[str, list[float]] = {name: [] for name in models}
        for _ in range(warmup):
            for m in models.values():
                _step(m, x, train, device)
        for _ in range(repeats):
            for name, m in models.items():
                times[name].append(_step(m, x, train, device))
        for name in models:
            out[name][key] = min(times[name])
    return out


def bench_case(group_name: str, width: int, batch: int, repeats: int, device: torch.device,
               num_layers: int = 3, with_orbit: bool = False) -> tuple[dict, dict]:
    """Times of the dense MLP, the isotypic EMLP (and optionally the orbit EMLP) for one configuration."""
    from ..nn.isotypic import IsotypicEMLP
    from ..reps import regular

    G = make_group(group_name)
    if width % len(G):
        raise ValueError(f"width {width} is not a multiple of |{G.name}| = {len(G)}")
    copies = width // len(G)
    rep = regular(G) * copies
    models = {"dense": dense_mlp(width, num_layers).to(device),
              "isotypic": IsotypicEMLP(rep, rep, copies, num_layers, "relu").to(device)}
    if with_orbit:
        from ..nn import EMLP

        models["orbit"] = EMLP(rep, rep, copies, num_layers, "relu").to(device)
    x = torch.randn(batch, width, device=device)
    t = compare(models, x, repeats, device)
    row = {"group": G.name, "width": width, "batch": batch,
           "train_ratio": t["isotypic"]["train"] / t["dense"]["train"],
           "fwd_ratio": t["isotypic"]["fwd"] / t["dense"]["fwd"]}
    return row, t


def _oversubscribed() -> bool:
    try:
        return os.getloadavg()[0] > (os.cpu_count() or 1)
    except OSError:  # no load average on this platform
        return False


def _fmt_ms(s: float) -> str:
    return f"{1e3 * s:9.2f}"


def build_parser(prog: str = "python -m morphsym.bench.isotypic") -> argparse.ArgumentParser:
    """The benchmark's arguments; ``prog`` is the command the user typed (``morphsym bench layers --isotypic``)."""
    from ..cli.args import (
        add_device_argument,
        add_list_argument,
        add_progress_argument,
        canonical_group_name,
        positive_int,
    )

    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    ap.add_argument("--quick", action="store_true", help="small run: width 256, batch 64")
    add_device_argument(ap, default="cpu")
    add_list_argument(ap, "--groups", item=canonical_group_name, default=list(GROUPS), metavar="G",
                      help="groups to time, comma-separated, any case (default " + ",".join(GROUPS) + ")")
    add_list_argument(ap, "--widths", item=positive_int, default=None, metavar="N",
                      help="hidden widths, comma-separated (default 2048; 256 with --quick; 64..2048 with --sweep)")
    add_list_argument(ap, "--batches", item=positive_int, default=None, metavar="N",
                      help="batch sizes, comma-separated (default 256,4096; 64 with --quick; 256 with --sweep)")
    ap.add_argument("--repeats", type=positive_int, default=None,
                    help="timed trials per model, the minimum is reported (default 3 for the largest cases, else 5; "
                         "3 with --quick)")
    ap.add_argument("--threads", type=positive_int, default=None,
                    help="torch CPU threads (default: torch's choice, or 1 when the load average exceeds the cores)")
    ap.add_argument("--sweep", action="store_true", help="widths 64..2048 at batch 256, with the orbit EMLP too")
    add_progress_argument(ap)
    return ap


def main(argv: list[str] | None = None, prog: str = "python -m morphsym.bench.isotypic") -> int:
    args = build_parser(prog).parse_args(argv)
    from ..experiments.common import choose_device

    device = choose_device(args.device)  # "auto": CUDA, then MPS, then CPU; an unavailable device is an error
    if args.sweep:
        widths, batches = [64, 128, 256, 512, 1024, 2048], [256]
    elif args.quick:
        widths, batches = [256], [64]
    else:
        widths, batches = [2048], [256, 4096]
    widths = widths if args.widths is None else args.widths  # a given list is never replaced (argparse: non-empty)
    batches = batches if args.batches is None else args.batches
    prev_threads = torch.get_num_threads()
    try:
        return _run(args, device, widths, batches)
    finally:
        torch.set_num_threads(prev_threads)


def _run(args, device: torch.device, widths: list[int], batches: list[int]) -> int:
    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    elif device.type == "cpu" and _oversubscribed():
        # with other jobs holding the cores every parallel region can wait a scheduler quantum, which
        # penalizes the path with more (smaller) kernels; one thread measures the work instead
        print(f"morphsym bench: load average {os.getloadavg()[0]:.1f} exceeds {os.cpu_count()} cores; timing "
              "with 1 thread (pass --threads N to override)", file=sys.stderr)
        torch.set_num_threads(1)
    torch.manual_seed(0)
    if not args.json:
        cols = ("group       width  batch  dense_fwd_ms  iso_fwd_ms  dense_train_ms  iso_train_ms  fwd_ratio  "
                "train_ratio")
        print(f"device={device} threads={torch.get_num_threads()} torch={torch.__version__}")
        print(cols + ("  orbit_train_ms  iso/orbit_train" if args.sweep else ""))
    cases = [(g, w, b) for g in args.groups for w in widths for b in batches]
    for group, width, batch in tqdm(cases, desc="isotypic bench", leave=False,
                                    disable=True if args.no_progress else None):
        reps = args.repeats if args.repeats is not None else (
            3 if batch * width >= 4096 * 2048 else 5 if not args.quick else 3)
        row, t = bench_case(group, width, batch, reps, device, with_orbit=args.sweep)
        if args.json:
            print(json.dumps(row), flush=True)
            continue
        line = (f"{row['group']:<10} {width:6d} {batch:6d} {_fmt_ms(t['dense']['fwd'])}    "
                f"{_fmt_ms(t['isotypic']['fwd'])}  {_fmt_ms(t['dense']['train'])}      "
                f"{_fmt_ms(t['isotypic']['train'])}   {row['fwd_ratio']:8.3f}  {row['train_ratio']:10.3f}")
        if args.sweep:
            line += (f"  {_fmt_ms(t['orbit']['train'])}      "
                     f"{t['isotypic']['train'] / t['orbit']['train']:8.3f}")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except ValueError as exc:
        print(f"morphsym.bench.isotypic: error: {exc}", file=sys.stderr)
        sys.exit(2)
