"""Benchmark behind ``make_emlp(..., basis="auto")``: orbit vs isotypic EMLP vs MLP, across widths, batches, threads.

The models are the CoM experiment's on Solo (``q_js, v_js`` (24) -> ``com_momentum`` (6), 2 hidden layers, elu),
with the robot's K4 or its C2 subgroup (the sagittal reflection). For each (group, hidden width, batch, threads)
it times, interleaved (median of trials), a train step (forward, backward, Adam) and an eval forward (no_grad)
of the MLP, the orbit-basis EMLP and the isotypic EMLP, and prints the ratios to the MLP, which basis
:func:`morphsym.nn.isotypic.choose_basis` picks and whether that is the faster one for the train step.

    morphsym bench layers --cases emlp [--groups K4,C2] [--widths 64,128,...] [--batches 1,16,256] [--threads 1,2]
"""

from __future__ import annotations

import sys

from .timing import median_times

__all__ = ["WIDTHS", "BATCHES", "QUICK", "com_reps", "bench_emlp_case", "run_cases", "print_rows"]

WIDTHS = (64, 128, 256, 512, 1024, 2048)
BATCHES = (1, 16, 256, 1024)
#: (widths, batches) of --quick
QUICK = ((128, 512), (1, 256))


def com_reps(group: str):
    """(in_rep, out_rep) of the CoM experiment on Solo for ``group`` "K4" or "C2" (the sagittal subgroup)."""
    from ..experiments.com.robot import select_group
    from ..observables import observation
    from ..robots import load_robot

    key = str(group).upper()
    if key not in ("K4", "C2"):
        raise ValueError(f"the emlp case uses Solo's K4 or its C2 subgroup, got group {group!r}")
    sym = select_group(load_robot("solo").symmetry, key)
    return observation(sym, ["q_js", "v_js"]).rep, observation(sym, ["com_momentum"]).rep


def bench_emlp_case(group: str, width: int, batch: int, threads: int, repeats: int = 5,
                    min_seconds: float = 0.15, reps=None) -> dict:
    """One row: train / eval seconds of mlp, orbit and isotypic, ratios to mlp, the auto pick and the fastest."""
    import torch

    from ..nn import MLP
    from ..nn.isotypic import IsotypicEMLP, choose_basis
    from ..nn.models import EMLP

    in_rep, out_rep = reps if reps is not None else com_reps(group)
    order = len(in_rep.group)
    if width % order or width < order:
        raise ValueError(f"width {width} is not a positive multiple of |G| = {order}")
    prev = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        torch.manual_seed(0)
        copies = width // order
        models = {"mlp": MLP(in_rep.dim, out_rep.dim, width, 2, "elu"),
                  "orbit": EMLP(in_rep, out_rep, copies, 2, "elu"),
                  "isotypic": IsotypicEMLP(in_rep, out_rep, copies, 2, "elu")}
        opts = {k: torch.optim.Adam(m.parameters(), 1e-3) for k, m in models.items()}
        x, y = torch.randn(batch, in_rep.dim), torch.randn(batch, out_rep.dim)

        def train(k):
            def f():
                opts[k].zero_grad(set_to_none=True)
                torch.nn.functional.mse_loss(models[k](x), y).backward()
                opts[k].step()
            return f

        def evaluate(k):
            def f():
                with torch.no_grad():
                    models[k](x)
            return f

        for m in models.values():
            m.train()
        tt = median_times({k: train(k) for k in models}, repeats, min_seconds)
        for m in models.values():
            m.eval()
        te = median_times({k: evaluate(k) for k in models}, repeats, min_seconds)
        auto = choose_basis(in_rep, copies, out_rep, batch=batch, threads=int(threads))
    finally:
        torch.set_num_threads(prev)
    fastest = min(("orbit", "isotypic"), key=tt.get)
    return {"group": in_rep.group.name, "width": width, "batch": batch, "threads": int(threads),
            "train_s": tt, "eval_s": te,
            "train_ratio": {k: tt[k] / tt["mlp"] for k in ("orbit", "isotypic")},
            "eval_ratio": {k: te[k] / te["mlp"] for k in ("orbit", "isotypic")},
            "auto": auto, "fastest_train": fastest,
            "auto_cost": tt[auto] / tt[fastest]}


def run_cases(groups, widths, batches, threads, repeats: int = 5, on_row=None) -> list[dict]:
    rows = []
    for g in groups:
        reps = com_reps(g)
        for t in threads:
            for w in widths:
                for b in batches:
                    row = bench_emlp_case(g, w, b, t, repeats, reps=reps)
                    rows.append(row)
                    if on_row is not None:
                        on_row(row)
    return rows


def print_header(out=sys.stdout) -> None:
    print(f"{'G':>3} {'thr':>3} {'width':>5} {'batch':>5} {'mlp train ms':>12} {'orbit x':>7} {'iso x':>6} "
          f"{'mlp eval ms':>11} {'orbit x':>7} {'iso x':>6} {'auto':>8} {'fastest':>8} {'auto/best':>9}", file=out)


def print_row(r: dict, out=sys.stdout) -> None:
    print(f"{r['group']:>3} {r['threads']:>3} {r['width']:>5} {r['batch']:>5} {1e3 * r['train_s']['mlp']:>12.3f} "
          f"{r['train_ratio']['orbit']:>7.2f} {r['train_ratio']['isotypic']:>6.2f} {1e3 * r['eval_s']['mlp']:>11.3f} "
          f"{r['eval_ratio']['orbit']:>7.2f} {r['eval_ratio']['isotypic']:>6.2f} {r['auto']:>8} "
          f"{r['fastest_train']:>8} {r['auto_cost']:>9.2f}", file=out, flush=True)


def print_rows(rows: list[dict], out=sys.stdout) -> None:
    print_header(out)
    for r in rows:
        print_row(r, out)
