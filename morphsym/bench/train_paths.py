"""Benchmark of the equivariant layer's training paths (gather, lift, block lift) against nn.Linear, interleaved.

For each case (group, in, out, batch, reps) it times forward + backward of the same :class:`EquivariantLinear`
forced onto each path it has, and of ``nn.Linear`` of the same size, in turns (median of ``repeats`` trials), and
says which path the cost model (:meth:`EquivariantLinear._train_path`) picks and whether that is the fastest. The
reps: ``regular`` (copies of regular(G) both sides: gather, lift, output-side lift), ``vector`` (copies of C_n / D_n
on 3-D vectors) and ``regular->trivial`` (copies of regular(G) to trivial(G, m)), whose bases the lift does not
cover: gather and the block lift (:mod:`morphsym.nn.blocklift`). ``--emlp`` also times a train step
(Adam) of the CoM experiment's EMLP on Solo (K4, hidden 512) under two values of ``LIFT_ROWS_FACTOR``, next to the
MLP of the same width.

    python benchmarks/train_paths.py [--quick] [--json] [--repeats 25] [--emlp]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

__all__ = ["CASES", "QUICK_CASES", "bench_paths", "bench_emlp_step", "main"]

#: (group, in dim, out dim, batch, reps): the sizes where the old (2.0) and current (1.0) lift factors disagree,
#: others, and block-lift layouts: D4 vectors (300 and 700 copies), K4 regular -> trivial (a wide EMLP's output)
CASES = (("K4", 2048, 512, 256, "regular"), ("K4", 512, 512, 256, "regular"), ("C2", 2048, 512, 256, "regular"),
         ("C2", 256, 256, 256, "regular"), ("K4", 1024, 1024, 256, "regular"), ("C2", 1024, 1024, 1024, "regular"),
         ("D4", 900, 900, 256, "vector"), ("D4", 2100, 2100, 256, "vector"),
         ("K4", 2048, 64, 256, "regular->trivial"), ("K4", 16384, 6, 256, "regular->trivial"))
QUICK_CASES = (("C2", 256, 256, 64, "regular"), ("D4", 300, 300, 64, "vector"))
REPS = ("regular", "vector", "regular->trivial")


def _group(name: str):
    from ..groups import cyclic, klein4

    if name not in ("C2", "K4"):
        raise ValueError(f"unknown group {name!r}; use C2 or K4")
    return cyclic(2) if name == "C2" else klein4()


def _reps(group: str, n: int, m: int, reps: str):
    """(in_rep, out_rep) of dims n, m for a case (module docstring)."""
    from ..reps import regular, trivial

    if reps not in REPS:
        raise ValueError(f"unknown reps {reps!r}; use one of {', '.join(REPS)}")
    if reps == "vector":
        from .layers import vector_rep

        G, V = vector_rep(group)
        if n % 3 or m % 3:
            raise ValueError(f"in and out dims must be multiples of 3 (copies of 3-D vectors), got {n} and {m}")
        return V * (n // 3), V * (m // 3)
    G = _group(group)
    if n % len(G) or (reps == "regular" and m % len(G)):
        raise ValueError(f"in and out dims must be multiples of |G| = {len(G)}, got {n} and {m}")
    return regular(G) * (n // len(G)), (regular(G) * (m // len(G)) if reps == "regular" else trivial(G, m))


def bench_paths(group: str, n: int, m: int, batch: int, reps: str = "regular", repeats: int = 25) -> dict:
    """Median fwd+bwd seconds of each training path and of nn.Linear, and the path the cost model picks."""
    import torch

    from ..nn import EquivariantLinear

    lin = EquivariantLinear(*_reps(group, n, m, reps))
    if lin._lift is None and lin._block is None:
        raise ValueError(f"{group} {n} -> {m} ({reps}) has no lift path and no block-lift path (fewer than the "
                         "minimum number of weight entries, or reps that are not copies of small blocks)")
    chosen = lin._train_path(batch)
    ref = torch.nn.Linear(n, m)
    x = torch.randn(batch, n, requires_grad=True)
    if lin._lift is not None:
        paths = ["gather", "lift"] + (["out_lift"] if lin._out_lift is not None else [])
    else:
        paths = ["gather", "block"]

    def run(p):
        if p == "dense":
            y = ref(x)
        else:
            lin._train_path = lambda rows, p=p: p  # force this path on the instance
            y = lin(x)
        y.sum().backward()

    times: dict[str, list[float]] = {p: [] for p in paths + ["dense"]}
    try:
        for p in paths:  # each forced path must compute y = W x + b and dy/dx of the layer's dense weight
            _check_path(lin, p, x.detach())
        for p in times:
            run(p)  # warm-up
        for _ in range(int(repeats)):
            for p in times:
                t0 = time.perf_counter()
                for _ in range(3):
                    run(p)
                times[p].append((time.perf_counter() - t0) / 3)
    finally:
        lin.__dict__.pop("_train_path", None)
    med = {p: statistics.median(v) for p, v in times.items()}
    fastest = min(paths, key=med.get)
    return {"group": group, "n": n, "m": m, "batch": batch, "reps": reps, "chosen": chosen, "fastest": fastest,
            "chosen_is_fastest": chosen == fastest, "seconds": med,
            "ratio_to_linear": {p: med[p] / med["dense"] for p in paths}}


def _check_path(lin, path: str, x, tol: float = 1e-4) -> None:
    """RuntimeError unless ``lin`` forced onto ``path`` gives x W^T + b and its input gradient W^T 1 (float64 ref)."""
    import torch

    w, b = lin.weight.detach().double(), lin.bias.detach().double()
    lin._train_path = lambda rows, p=path: p
    try:
        xi = x.clone().requires_grad_(True)
        y = lin(xi)
        (gx,) = torch.autograd.grad(y.sum(), [xi])
    finally:
        lin.__dict__.pop("_train_path", None)
    ref_y = x.double() @ w.T + b
    ref_gx = torch.ones_like(ref_y) @ w
    scale = 1.0 + float(ref_y.abs().max())
    err = max(float((y.detach().double() - ref_y).abs().max()), float((gx.double() - ref_gx).abs().max())) / scale
    if not err <= tol:
        raise RuntimeError(f"training path {path!r} disagrees with the layer's dense weight (relative error {err:.2e})")


def bench_emlp_step(hidden: int = 512, batch: int = 256, repeats: int = 20, factors=(2.0, 1.0)) -> dict:
    """Median train-step seconds (Adam) of the CoM EMLP on Solo under each LIFT_ROWS_FACTOR, and of the MLP."""
    import torch

    from ..experiments.com.train import build_com_model
    from ..nn import linear as lin_mod
    from ..observables import observation
    from ..robots import load_robot

    robot = load_robot("solo")
    xs, ys = observation(robot, ["q_js", "v_js"]), observation(robot, ["com_momentum"])
    models = {name: build_com_model(name, xs.rep, ys.rep, hidden) for name in ("mlp", "emlp")}
    opts = {name: torch.optim.Adam(mod.parameters(), 1e-3) for name, mod in models.items()}
    x, y = torch.randn(batch, xs.dim), torch.randn(batch, ys.dim)

    def step(name):
        opts[name].zero_grad()
        ((models[name](x) - y) ** 2).mean().backward()
        opts[name].step()

    variants = [("mlp", None)] + [("emlp", float(f)) for f in factors]
    saved = lin_mod.LIFT_ROWS_FACTOR
    times: dict = {v: [] for v in variants}
    try:
        for name, _ in variants:
            for _ in range(5):
                step(name)
        for _ in range(int(repeats)):
            for v in variants:
                name, f = v
                lin_mod.LIFT_ROWS_FACTOR = saved if f is None else f
                t0 = time.perf_counter()
                for _ in range(10):
                    step(name)
                times[v].append((time.perf_counter() - t0) / 10)
    finally:
        lin_mod.LIFT_ROWS_FACTOR = saved
    med = {("mlp" if f is None else f"emlp/factor={f:g}"): statistics.median(t) for (name, f), t in times.items()}
    return {"hidden": hidden, "batch": batch, "seconds": med,
            "ratio_to_mlp": {k: v / med["mlp"] for k, v in med.items() if k != "mlp"}}


def build_parser(prog: str = "benchmarks/train_paths.py") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one small case, few repeats (a smoke run)")
    ap.add_argument("--json", action="store_true", help="print one JSON object per case")
    from ..cli.args import positive_int

    ap.add_argument("--repeats", type=positive_int, default=None,
                    help="interleaved trials (default 25; 3 with --quick)")
    ap.add_argument("--emlp", action="store_true", help="also time the CoM EMLP train step under both factors")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 25)
    if repeats < 1:
        ap.error(f"--repeats must be >= 1, got {repeats}")
    for case in (QUICK_CASES if args.quick else CASES):
        r = bench_paths(*case, repeats=repeats)
        if args.json:
            print(json.dumps(r))
            continue
        ratios = " ".join(f"{p}={v:.2f}x" for p, v in r["ratio_to_linear"].items())
        verdict = "fastest" if r["chosen_is_fastest"] else f"NOT fastest: {r['fastest']}"
        ms = " ".join(f"{p} {v * 1e3:.2f}" for p, v in r["seconds"].items())
        print(f"{r['group']} {r['reps']:<16} {r['n']:>5} -> {r['m']:<5} batch {r['batch']:<5} ms: {ms}; "
              f"vs nn.Linear: {ratios}; cost model picks {r['chosen']} ({verdict})")
    if args.emlp:
        r = bench_emlp_step(repeats=2 if args.quick else repeats)
        if args.json:
            print(json.dumps(r))
        else:
            s = r["seconds"]
            print("CoM EMLP train step (Solo K4, hidden 512, batch 256): " + ", ".join(
                f"{k} {v * 1e3:.2f} ms" for k, v in s.items()) + "; ratio to MLP: " + ", ".join(
                f"{k} {v:.2f}x" for k, v in r["ratio_to_mlp"].items()))
    return 0
