"""Recurrent and height-map layers against torch.nn of the same size, measured side by side in one run.

Cases of ``morphsym bench layers --cases gru,conv2d``:

- ``gru``: EquivariantGRU vs nn.GRU with the same input and hidden width (regular copies, ``rep_of_dim``) and
  sequence length: train step (forward over the sequence + backward of the summed output) and eval forward;
  and a recurrent policy (GRU + action readout: EquivariantGRU with ``out_rep`` vs nn.GRU + nn.Linear), batch 1,
  one step per call with the state carried: the inference latency of acting in an environment.
- ``conv2d``: EquivariantConv2d vs nn.Conv2d with the same channels on a height-scan grid (17 x 11, 17 x 17 for
  D4, whose quarter turns need a square grid): train step and eval forward; and the HeightMapEncoder.

Ratios are equivariant / plain, medians of interleaved trials (``timing.median_times``); the load average at
start is printed with them, and on a loaded machine they are upper bounds of the overhead.
"""

from __future__ import annotations

import sys

__all__ = ["GRU_SIZES", "CONV2D_SIZES", "grid_rep_of", "bench_gru", "bench_policy", "bench_conv2d", "bench_encoder",
           "print_rows"]

#: (input dim, hidden size, sequence length): a proprioceptive policy's 48 obs and 256-unit memory over rsl_rl's
#: 24-step rollouts, and a wider 240 -> 512
GRU_SIZES = ((48, 256, 24), (240, 512, 24))
#: (in channels, out channels): a height-map stem and a middle layer
CONV2D_SIZES = ((8, 32), (32, 32))


def grid_rep_of(G):
    """The grid action of a height scan for C2 (sagittal mirror y -> -y), K4 (both mirrors), D4 (quarter turns)."""
    import numpy as np

    from ..reps import dense

    names = [G.names[i] for i in G.generator_indices]
    if len(G) == 2:
        images = {names[0]: np.diag([1.0, -1.0])}
    elif len(G) == 4 and len(names) == 2 and G.name.upper().startswith("K"):
        images = {names[0]: np.diag([1.0, -1.0]), names[1]: np.diag([-1.0, 1.0])}
    elif G.name.upper() == "D4":
        images = {names[0]: np.array([[0.0, -1.0], [1.0, 0.0]]), names[1]: np.diag([1.0, -1.0])}
    else:
        raise ValueError(f"the conv2d case has grid actions for C2, K4 and D4, not {G.name}")
    return dense(G, images)


def _grid_shape(grid_rep) -> tuple[int, int]:
    swaps = any(abs(m[0, 0]) < 0.5 for m in grid_rep.matrices())
    return (17, 17) if swaps else (17, 11)


def _sync(device):
    import torch

    return torch.cuda.synchronize if str(device).startswith("cuda") else (lambda: None)


def _ratios(layer, ref, inputs, repeats, device) -> dict:
    """Train step (fwd + bwd of the summed first output) and eval forward times of both, interleaved."""
    from .timing import train_eval_times

    tt, te = train_eval_times(layer, ref, tuple(inputs), repeats, device)
    return {"train_s": tt["eq"], "train_ref_s": tt["ref"], "train_ratio": tt["eq"] / tt["ref"],
            "eval_s": te["eq"], "eval_ref_s": te["ref"], "eval_ratio": te["eq"] / te["ref"]}


def _params(mod) -> int:
    return sum(p.numel() for p in mod.parameters())


def bench_gru(G, n: int, hidden: int, steps: int, batch: int = 256, repeats: int = 9, device: str = "cpu",
              timing: bool = True) -> dict:
    """EquivariantGRU(rep_of_dim(G, n), hidden) vs nn.GRU(n, hidden) on (steps, batch, n)."""
    import torch
    from torch import nn

    from ..nn import EquivariantGRU
    from .timing import rep_of_dim

    layer = EquivariantGRU(rep_of_dim(G, n), hidden).to(device)
    ref = nn.GRU(n, hidden).to(device)
    x = torch.randn(steps, batch, n, device=device)
    row = {"case": "gru", "group": G.name, "layer": "gru", "n": n, "m": hidden, "steps": steps, "batch": batch,
           "params": _params(layer), "dense_params": _params(ref)}
    if timing:
        row.update(_ratios(layer, ref, (x,), repeats, device))
    return row


def _plain_policy(n: int, hidden: int, m: int):
    """nn.GRU(n, hidden) + nn.Linear(hidden, m): (x, h) -> (action, h)."""
    from torch import nn

    class Policy(nn.Module):
        def __init__(self):
            super().__init__()
            self.gru, self.head = nn.GRU(n, hidden), nn.Linear(hidden, m)

        def forward(self, x, h):
            y, h = self.gru(x, h)
            return self.head(y), h

    return Policy()


def bench_policy(G, n: int, hidden: int, m: int = 12, repeats: int = 9, device: str = "cpu",
                 timing: bool = True) -> dict:
    """Batch-1 inference latency per step: EquivariantGRU(out_rep) vs nn.GRU + nn.Linear, state carried."""
    import torch

    from ..nn import EquivariantGRU
    from .timing import _median_times, rep_of_dim

    eq = EquivariantGRU(rep_of_dim(G, n), hidden, out_rep=rep_of_dim(G, m)).to(device).eval()
    ref = _plain_policy(n, hidden, m).to(device).eval()
    row = {"case": "gru", "group": G.name, "layer": "policy b1", "n": n, "m": hidden, "steps": 1, "batch": 1,
           "params": _params(eq), "dense_params": _params(ref)}
    if not timing:
        return row
    x = torch.randn(1, 1, n, device=device)
    sync = _sync(device)
    state = {"eq": torch.zeros(1, 1, hidden, device=device), "ref": torch.zeros(1, 1, hidden, device=device)}

    def step(key, mod):
        def f():
            with torch.no_grad():
                _, state[key] = mod(x, state[key])
            sync()
        return f

    t = _median_times({"eq": step("eq", eq), "ref": step("ref", ref)}, repeats, min_seconds=0.5, max_repeats=2000)
    row.update({"eval_s": t["eq"], "eval_ref_s": t["ref"], "eval_ratio": t["eq"] / t["ref"]})
    return row


def bench_conv2d(G, c_in: int, c_out: int, batch: int = 256, repeats: int = 9, device: str = "cpu",
                 timing: bool = True) -> dict:
    """EquivariantConv2d(3x3) vs nn.Conv2d(3x3, padding 1) with the same channels on the height-scan grid."""
    import torch
    from torch import nn

    from ..nn import EquivariantConv2d
    from .timing import rep_of_dim

    grid = grid_rep_of(G)
    nx, ny = _grid_shape(grid)
    layer = EquivariantConv2d(rep_of_dim(G, c_in), rep_of_dim(G, c_out), 3, grid).to(device)
    ref = nn.Conv2d(c_in, c_out, 3, padding=1).to(device)
    x = torch.randn(batch, c_in, nx, ny, device=device)
    row = {"case": "conv2d", "group": G.name, "layer": f"conv2d {nx}x{ny}", "n": c_in, "m": c_out, "batch": batch,
           "params": _params(layer), "dense_params": _params(ref)}
    if timing:
        row.update(_ratios(layer, ref, (x,), repeats, device))
    return row


def bench_encoder(G, channels=(8, 32, 32), out: int = 32, batch: int = 256, repeats: int = 9,
                  device: str = "cpu", timing: bool = True) -> dict:
    """HeightMapEncoder vs the same stack of nn.Conv2d + ReLU, mean pool and nn.Linear."""
    import torch
    from torch import nn

    from ..nn import HeightMapEncoder
    from .timing import rep_of_dim

    grid = grid_rep_of(G)
    nx, ny = _grid_shape(grid)
    chans = [max(1, c // len(G)) for c in channels]
    enc = HeightMapEncoder(grid, (nx, ny), channels=chans, out_rep=rep_of_dim(G, out)).to(device)
    layers, prev = [], 1
    for c in chans:
        layers += [nn.Conv2d(prev, c * len(G), 3, padding=1), nn.ReLU()]
        prev = c * len(G)
    ref = nn.Sequential(nn.Unflatten(1, (1, nx, ny)), *layers, nn.AdaptiveAvgPool2d(1), nn.Flatten(),
                        nn.Linear(prev, out)).to(device)
    x = torch.randn(batch, nx * ny, device=device)
    row = {"case": "conv2d", "group": G.name, "layer": f"encoder {nx}x{ny}", "n": 1, "m": out, "batch": batch,
           "params": _params(enc), "dense_params": _params(ref)}
    if timing:
        row.update(_ratios(enc, ref, (x,), repeats, device))
    return row


def print_rows(rows: list[dict], out=sys.stdout) -> None:
    print(f"{'G':>3} {'layer':>16} {'n':>5} {'m':>5} {'T':>3} {'batch':>5} {'params':>8} {'dense':>8} "
          f"{'train ms':>9} {'ref ms':>8} {'train x':>7} {'eval ms':>8} {'ref ms':>8} {'eval x':>6}", file=out)
    for r in rows:
        tr = (f"{1e3 * r['train_s']:>9.3f} {1e3 * r['train_ref_s']:>8.3f} {r['train_ratio']:>7.2f}"
              if "train_s" in r else f"{'-':>9} {'-':>8} {'-':>7}")
        ev = (f"{1e3 * r['eval_s']:>8.3f} {1e3 * r['eval_ref_s']:>8.3f} {r['eval_ratio']:>6.2f}"
              if "eval_s" in r else f"{'-':>8} {'-':>8} {'-':>6}")
        print(f"{r['group']:>3} {r['layer']:>16} {r['n']:>5} {r['m']:>5} {r.get('steps') or '-':>3} {r['batch']:>5} "
              f"{r['params']:>8} {r['dense_params']:>8} {tr} {ev}", file=out)
