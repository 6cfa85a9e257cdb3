"""Benchmark of equivariant layers against torch.nn.Linear / nn.Conv1d of the same size, same run.

For the layer sizes of the paper's supp. table 1 (the contact E-CNN: four Conv1d with kernel 3, three
perceptrons) plus the 2048 x 2048 target row, and for C2 and K4 with in/out reps made of regular copies
(``regular(G) * (d // |G|) + trivial * (d % |G|)``), it prints:

- ``build_s``: seconds to construct the layer (orbit basis included);
- ``stored_bytes`` (the layer's basis buffers) and ``bytes_per_entry``, versus the dense
  ``rho_W`` (|G| (mn)^2 * 4 bytes) and dense ``B`` (mn * r * 4 bytes) of supp. table 1;
- ``params`` (trainable weight coefficients, all taps) versus ``dense_params`` (in * out * taps);
- ``train_ratio``: forward + backward time / nn module's, ``eval_ratio``: eval forward (no_grad) time /
  nn module's; trials are interleaved and medians compared (batch 256 by default; at least ``--repeats``
  trials, more for layers whose calls take under ~30 ms, up to 200).

Non-permutation case (``--cases nonperm``, part of the default ``all``): C3, D3 and D4 acting on 700 3-D
vectors (2100 x 2100) by rotation about z (+ the mirror y -> -y for D_n), as vectors and pseudo-vectors. C3
and D3 are not signed permutations and go through the isotypic (Schur) basis; D4's are signed permutations and
keep the orbit basis. Per row: ``path``, ``build_s``, ``params`` vs ``hom_dim`` (the character formula),
``equiv_err`` (max over g of |f(rho_in x) - rho_out f(x)| / max |f(x)|, float32, train mode) and the train /
eval ratios to ``nn.Linear(2100, 2100)``.

EMLP basis case (``--cases emlp``): the measurements behind ``make_emlp(..., basis="auto")``
(:mod:`morphsym.bench.emlp_basis`): orbit vs isotypic EMLP vs MLP across ``--widths``, ``--batches`` and
``--threads``, with the basis the rule picks and its cost against the faster one.

Recurrent and height-map cases (``--cases gru,conv2d``, :mod:`morphsym.bench.rnn_conv2d`): EquivariantGRU vs
nn.GRU (train step over a 24-step sequence, eval forward), a recurrent policy's batch-1 step latency
(EquivariantGRU with an action readout vs nn.GRU + nn.Linear), EquivariantConv2d vs nn.Conv2d on a 17 x 11
height-scan grid (17 x 17 for D4) and the HeightMapEncoder vs the same plain conv stack.

    python benchmarks/layers.py [--quick] [--json] [--groups C2,K4] [--batch 256] [--repeats 9] [--threads N]
                                [--cases perm,nonperm,emlp,gru,conv2d|all] [--widths 128,512] [--batches 1,256]
    morphsym bench layers [...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

from .timing import rep_of_dim, train_eval_times

__all__ = ["LAYERS", "QUICK_LAYERS", "LayerSpec", "rep_of_dim", "bench_layer", "run", "main", "add_arguments"]


@dataclass(frozen=True)
class LayerSpec:
    kind: str  # "conv" or "linear"
    n: int  # input dim
    m: int  # output dim
    kernel: int = 1
    time: int = 1  # sequence length of conv inputs


#: supp. table 1 (Conv1d kernel 3 on the 150-sample window, pooled to 75 before the 64 -> 128 conv) + target row
LAYERS = (
    LayerSpec("conv", 54, 64, 3, 150),
    LayerSpec("conv", 64, 64, 3, 150),
    LayerSpec("conv", 64, 128, 3, 75),
    LayerSpec("conv", 128, 128, 3, 75),
    LayerSpec("linear", 4736, 2048),
    LayerSpec("linear", 2048, 512),
    LayerSpec("linear", 512, 16),
    LayerSpec("linear", 2048, 2048),
)

QUICK_LAYERS = (
    LayerSpec("conv", 54, 64, 3, 32),
    LayerSpec("linear", 512, 512),
    LayerSpec("linear", 512, 16),
)


def make_group(name: str):
    from ..groups import cyclic, dihedral, direct_product, klein4

    key = name.upper()
    if key == "K4":
        return klein4()
    if key in ("C2XC2XC2", "C2^3"):
        return direct_product(klein4(), cyclic(2))
    if len(key) > 1 and key[0] in "CD" and key[1:].isdigit():
        return (cyclic if key[0] == "C" else dihedral)(int(key[1:]))
    raise ValueError(f"unknown group {name!r}; use C2, K4, C2xC2xC2, C<n> or D<n>")


def _train_eval_times(layer, ref, x, repeats: int, device) -> tuple[dict, dict]:
    """Median fwd+bwd and no-grad forward times of ``layer`` and ``ref`` on ``x``, interleaved (keys eq, ref)."""
    return train_eval_times(layer, ref, (x,), repeats, device)



def bench_layer(G, spec: LayerSpec, batch: int = 256, repeats: int = 9, device: str = "cpu",
                timing: bool = True) -> dict:
    """Build one layer and measure it (see the module docstring for the fields)."""
    import torch
    from torch import nn

    from ..nn import EquivariantConv1d, EquivariantLinear

    in_rep, out_rep = rep_of_dim(G, spec.n), rep_of_dim(G, spec.m)
    t0 = time.perf_counter()
    if spec.kind == "conv":
        layer = EquivariantConv1d(in_rep, out_rep, spec.kernel, padding=spec.kernel // 2)
    else:
        layer = EquivariantLinear(in_rep, out_rep)
    build_s = time.perf_counter() - t0
    if spec.kind == "conv":
        ref = nn.Conv1d(spec.n, spec.m, spec.kernel, padding=spec.kernel // 2)
    else:
        ref = nn.Linear(spec.n, spec.m)
    mn = spec.m * spec.n
    r = layer.num_params
    taps = spec.kernel if spec.kind == "conv" else 1
    row = {
        "group": G.name, "kind": spec.kind, "n": spec.n, "m": spec.m, "kernel": taps,
        "build_s": build_s,
        "stored_bytes": layer.stored_bytes(), "bytes_per_entry": layer.stored_bytes() / mn,
        "dense_rhoW_bytes": len(G) * mn * mn * 4, "dense_B_bytes": mn * r * 4,
        "params": r * taps, "dense_params": mn * taps, "param_ratio": r / mn,
    }
    if not timing:
        return row
    layer, ref = layer.to(device), ref.to(device)
    shape = (batch, spec.n, spec.time) if spec.kind == "conv" else (batch, spec.n)
    x = torch.randn(shape, device=device)
    tt, te = _train_eval_times(layer, ref, x, repeats, device)
    row.update({
        "batch": batch, "time": spec.time if spec.kind == "conv" else None,
        "train_s": tt["eq"], "train_ref_s": tt["ref"], "train_ratio": tt["eq"] / tt["ref"],
        "eval_s": te["eq"], "eval_ref_s": te["ref"], "eval_ratio": te["eq"] / te["ref"],
    })
    return row


#: (group, pseudo-vector) cases of the non-permutation benchmark
NONPERM_CASES = (("C3", False), ("D3", False), ("D3", True), ("D4", False), ("D4", True))


def vector_rep(name: str, pseudo: bool = False):
    """(G, rho) for C_n / D_n on R^3: rotation by 2 pi / n about z, D_n also the mirror y -> -y (pseudo: times -1)."""
    import numpy as np

    from ..reps import dense

    G = make_group(name)
    n = len(G) if name[0].upper() == "C" else len(G) // 2
    c, s = np.cos(2 * np.pi / n), np.sin(2 * np.pi / n)
    images = {"r": np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])}
    if name[0].upper() == "D":
        images["s"] = np.diag([1.0, -1.0, 1.0]) * (-1.0 if pseudo else 1.0)
    return G, dense(G, images)


def bench_nonperm(name: str, pseudo: bool, copies: int = 700, batch: int = 256, repeats: int = 9,
                  device: str = "cpu", timing: bool = True) -> dict:
    """One 3 copies x 3 copies layer of a vector / pseudo-vector rep, against nn.Linear of the same size."""
    import torch
    from torch import nn

    from ..nn import EquivariantLinear
    from ..reps import hom_dim

    G, V = vector_rep(name, pseudo)
    R = V * copies
    t0 = time.perf_counter()
    layer = EquivariantLinear(R, R)
    build_s = time.perf_counter() - t0
    d = R.dim
    row = {"group": G.name, "kind": "linear", "rep": "pseudovector" if pseudo else "vector", "n": d, "m": d,
           "path": "orbit" if layer.schur is None else "isotypic", "build_s": build_s,
           "stored_bytes": layer.stored_bytes(), "params": layer.num_params, "hom_dim": hom_dim(R, R),
           "dense_params": d * d}
    x = torch.randn(64, d)
    with torch.no_grad():
        layer.bias_coefficients.normal_()
        y = layer(x)
        err = 0.0
        for g in range(len(G)):
            gx = torch.as_tensor(R.apply(g, x.double().numpy()), dtype=torch.float32)
            gy = torch.as_tensor(R.apply(g, y.double().numpy()), dtype=torch.float32)
            err = max(err, float((layer(gx) - gy).abs().max()))
        row["equiv_err"] = err / max(float(y.abs().max()), 1e-12)
    if not timing:
        return row
    ref = nn.Linear(d, d).to(device)
    layer = layer.to(device)
    xb = torch.randn(batch, d, device=device)
    tt, te = _train_eval_times(layer, ref, xb, repeats, device)
    row.update({"batch": batch, "train_s": tt["eq"], "train_ref_s": tt["ref"], "train_ratio": tt["eq"] / tt["ref"],
                "eval_s": te["eq"], "eval_ref_s": te["ref"], "eval_ratio": te["eq"] / te["ref"]})
    return row


def _print_nonperm(rows: list[dict], out=sys.stdout) -> None:
    print(f"{'G':>3} {'rep':>12} {'n x m':>11} {'path':>8} {'build s':>8} {'params':>9} {'hom_dim':>9} "
          f"{'equiv err':>9} {'train x':>7} {'eval x':>6}", file=out)
    for r in rows:
        tr = f"{r['train_ratio']:.2f}" if "train_ratio" in r else "-"
        ev = f"{r['eval_ratio']:.2f}" if "eval_ratio" in r else "-"
        print(f"{r['group']:>3} {r['rep']:>12} {r['n']:>5}x{r['m']:<5} {r['path']:>8} {r['build_s']:>8.3f} "
              f"{r['params']:>9} {r['hom_dim']:>9} {r['equiv_err']:>9.1e} {tr:>7} {ev:>6}", file=out)


def _fmt_bytes(b: float) -> str:
    for unit, s in (("P", 1e15), ("T", 1e12), ("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if b >= s:
            return f"{b / s:.2f}{unit}"
    return f"{b:.0f}"


def _print_table(rows: list[dict], out=sys.stdout) -> None:
    head = (f"{'G':>3} {'layer':>6} {'n':>5} {'m':>5} {'build s':>8} {'stored':>8} {'B/entry':>7} "
            f"{'dense rhoW':>10} {'dense B':>9} {'params':>9} {'in*out':>9} {'train x':>7} {'eval x':>6}")
    print(head, file=out)
    for r in rows:
        tr = f"{r['train_ratio']:.2f}" if "train_ratio" in r else "-"
        ev = f"{r['eval_ratio']:.2f}" if "eval_ratio" in r else "-"
        print(f"{r['group']:>3} {r['kind']:>6} {r['n']:>5} {r['m']:>5} {r['build_s']:>8.3f} "
              f"{_fmt_bytes(r['stored_bytes']):>8} {r['bytes_per_entry']:>7.2f} "
              f"{_fmt_bytes(r['dense_rhoW_bytes']):>10} "
              f"{_fmt_bytes(r['dense_B_bytes']):>9} {r['params']:>9} {r['dense_params']:>9} {tr:>7} {ev:>6}", file=out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..cli.args import (
        add_device_argument,
        add_list_argument,
        add_progress_argument,
        canonical_group_name,
        positive_int,
    )

    p.add_argument("--quick", action="store_true", help="small layers, batch 64, few repeats (a fast smoke run)")
    p.add_argument("--json", action="store_true", help="print one JSON object per layer and group")
    add_list_argument(p, "--groups", item=canonical_group_name, default=["C2", "K4"], metavar="G",
                      help="groups, comma-separated, any case: C2, K4, C2xC2xC2, C<n>, D<n> (default C2,K4)")
    p.add_argument("--batch", type=positive_int, default=None, help="batch size (default 256; 64 with --quick)")
    p.add_argument("--repeats", type=positive_int, default=None,
                   help="timed trials per module (default 9; 3 with --quick)")
    add_device_argument(p, default="cpu")
    add_list_argument(p, "--threads", item=positive_int, default=None, metavar="N",
                      help="torch intra-op threads, comma-separated (default: torch's; the emlp case: 1 and the "
                           "CPUs); the perm and nonperm cases use the first")
    p.add_argument("--no-timing", action="store_true", help="only build times, storage and parameter counts")
    add_list_argument(p, "--cases", item=lambda t: t.strip().lower(), choices=("all",) + CASES, default=["all"],
                      metavar="CASE",
                      help="comma-separated cases, any case: perm (signed-permutation layers, supp. table 1 sizes), "
                           "nonperm (2100 x 2100 vector layers, C3, D3, D4), emlp (orbit vs isotypic vs MLP CoM "
                           "models across widths, batches and threads: the measurements behind "
                           "make_emlp(basis='auto')), gru (EquivariantGRU vs nn.GRU train step, and a recurrent "
                           "policy's batch-1 step latency), conv2d (EquivariantConv2d and HeightMapEncoder vs "
                           "nn.Conv2d on a height-scan grid; groups C2, K4, D4); all = perm,nonperm (default)")
    add_list_argument(p, "--widths", item=positive_int, default=None, metavar="W",
                      help="emlp case: comma-separated hidden widths (default 64,128,256,512,1024,2048; --quick "
                           "128,512)")
    add_list_argument(p, "--batches", item=positive_int, default=None, metavar="B",
                      help="emlp case: comma-separated batch sizes (default 1,16,256,1024; --quick 1,256)")
    add_progress_argument(p)



CASES = ("perm", "nonperm", "emlp", "gru", "conv2d")


def _cases(text) -> list[str]:
    """--cases as a list (a list, or a comma-separated string), case-insensitive; "all" = perm, nonperm."""
    out = []
    for v in (str(text).split(",") if isinstance(text, str) else list(text)):
        v = v.strip().lower()
        if not v:
            continue
        if v == "all":
            out += ["perm", "nonperm"]
        elif v in CASES:
            out.append(v)
        else:
            raise ValueError(f"unknown --cases value {v!r}; choose from {', '.join(CASES)} or all")
    if not out:
        raise ValueError("--cases is empty")
    return list(dict.fromkeys(out))


def _int_list(text, flag: str) -> list[int]:
    """Positive integers from a list or a comma-separated string, else a ValueError naming ``flag``."""
    try:
        parts = str(text).split(",") if isinstance(text, str) else list(text)
        vals = [int(v) for v in parts if str(v).strip()]
    except ValueError:
        raise ValueError(f"{flag} takes comma-separated positive integers, got {text!r}") from None
    if not vals or any(v < 1 for v in vals):
        raise ValueError(f"{flag} takes comma-separated positive integers, got {text!r}")
    return vals


def _given(args, name: str, default: int) -> int:
    """``args.<name>`` when given (an integer >= 1: a 0 is refused, never replaced by the default), else ``default``."""
    value = getattr(args, name, None)
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"--{name} must be an integer >= 1, got {value!r}")
    return value


def _run_emlp(args, group_names: list[str], threads: list[int] | None) -> None:
    import os

    from ..workers import available_cpus, openmp_wait_policy
    from . import emlp_basis

    widths = _int_list(args.widths, "--widths") if args.widths is not None else list(
        emlp_basis.QUICK[0] if args.quick else emlp_basis.WIDTHS)
    batches = _int_list(args.batches, "--batches") if args.batches is not None else list(
        emlp_basis.QUICK[1] if args.quick else emlp_basis.BATCHES)
    if threads is None:
        threads = [1] if args.quick else list(dict.fromkeys([1, available_cpus()]))
    repeats = _given(args, "repeats", 3 if args.quick else 5)
    if not args.json:
        try:
            load = f"{os.getloadavg()[0]:.1f}"
        except OSError:
            load = "unknown"
        print(f"EMLP basis (make_emlp basis='auto'): CoM models on Solo, train step (Adam) and eval forward, ratios "
              f"to the MLP of the same width, median of interleaved trials; load average {load} at start; OpenMP "
              f"{openmp_wait_policy()}")
        emlp_basis.print_header()

    def on_row(row):
        try:
            row["loadavg"] = os.getloadavg()[0]
        except OSError:
            row["loadavg"] = None
        if args.json:
            print(json.dumps({"case": "emlp", **row}), flush=True)
        else:
            emlp_basis.print_row(row)

    emlp_basis.run_cases(group_names, widths, batches, threads, repeats, on_row=on_row)
    if not args.json:
        print()

def _loadavg() -> float | None:
    import os

    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def _run_rnn_conv2d(args, cases: list[str], groups: list, batch: int, repeats: int, device: str) -> None:
    """The gru and conv2d cases: one row per layer and group, ratios to torch.nn measured side by side."""
    import torch

    from . import rnn_conv2d as rc

    load0 = _loadavg()
    gru_sizes = ((48, 64, 8),) if args.quick else rc.GRU_SIZES
    conv_sizes = rc.CONV2D_SIZES[:1] if args.quick else rc.CONV2D_SIZES
    timing = not args.no_timing
    rows = []
    for G in groups:
        jobs = []
        if "gru" in cases:
            for n, h, t in gru_sizes:
                jobs.append(lambda G=G, n=n, h=h, t=t: rc.bench_gru(G, n, h, t, batch, repeats, device, timing))
                jobs.append(lambda G=G, n=n, h=h: rc.bench_policy(G, n, h, repeats=repeats, device=device,
                                                                   timing=timing))
        if "conv2d" in cases:
            for c_in, c_out in conv_sizes:
                jobs.append(lambda G=G, a=c_in, b=c_out: rc.bench_conv2d(G, a, b, batch, repeats, device, timing))
            jobs.append(lambda G=G: rc.bench_encoder(G, batch=batch, repeats=repeats, device=device, timing=timing))
        for job in jobs:
            row = job()
            row["loadavg"] = _loadavg()
            rows.append(row)
            if args.json:
                print(json.dumps(row), flush=True)
    if rows and not args.json:
        load = ["unknown" if v is None else f"{v:.1f}" for v in (load0, _loadavg())]
        print(f"recurrent and height-map layers vs torch.nn (same run), device {device}, batch {batch} (policy "
              f"rows: 1, one step per call), {torch.get_num_threads()} torch threads, median of >= {repeats} "
              f"interleaved trials; ratios = equivariant / nn; load average {load[0]} at start, {load[1]} at end "
              "(on a loaded machine the ratios are upper bounds)")
        rc.print_rows(rows)
        print()


def run(args) -> int:
    import torch
    from tqdm import tqdm

    layers = QUICK_LAYERS if args.quick else LAYERS
    batch = _given(args, "batch", 64 if args.quick else 256)
    repeats = _given(args, "repeats", 3 if args.quick else 9)
    threads = _int_list(args.threads, "--threads") if args.threads is not None else None
    if threads is not None:
        torch.set_num_threads(threads[0])
    from ..experiments.common import choose_device

    device = str(choose_device(args.device))
    names = args.groups.split(",") if isinstance(args.groups, str) else args.groups
    group_names = [g.strip() for g in names if g.strip()]
    groups = [make_group(g) for g in group_names]
    if not groups:
        raise ValueError("--groups is empty")
    cases = _cases(getattr(args, "cases", "all"))
    if "emlp" in cases:
        _run_emlp(args, group_names, threads)
    jobs = [(G, spec) for G in groups for spec in layers] if "perm" in cases else []
    rows = []
    quiet = args.json or getattr(args, "no_progress", False) or not sys.stderr.isatty()
    for G, spec in tqdm(jobs, desc="bench layers", disable=quiet, file=sys.stderr):
        row = bench_layer(G, spec, batch=batch, repeats=repeats, device=device, timing=not args.no_timing)
        rows.append(row)
        if args.json:
            print(json.dumps(row), flush=True)
    if rows and not args.json:
        print(f"equivariant layers vs torch.nn (same run), device {device}, batch {batch}, "
              f"{torch.get_num_threads()} torch threads, median of >= {repeats} interleaved trials "
              f"(more for fast layers); ratios = equivariant / nn")
        _print_table(rows)
    if "gru" in cases or "conv2d" in cases:
        _run_rnn_conv2d(args, cases, groups, batch, repeats, device)
    if "nonperm" in cases:
        copies = 100 if args.quick else 700
        nrows = []
        for name, pseudo in NONPERM_CASES:
            row = bench_nonperm(name, pseudo, copies=copies, batch=batch, repeats=repeats, device=device,
                                timing=not args.no_timing)
            nrows.append(row)
            if args.json:
                print(json.dumps(row), flush=True)
        if not args.json:
            print(f"\nnon-permutation reps: 3-D vectors x {copies} ({3 * copies} x {3 * copies}), batch {batch}, "
                  f"{torch.get_num_threads()} torch threads; ratios = equivariant / nn.Linear, same run")
            _print_nonperm(nrows)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks/layers.py", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
