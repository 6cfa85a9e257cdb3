"""Block-lifted product y = W x for orbit-basis layers between copies of small signed-permutation blocks.

For W: (rho_o)^k_out <- (rho_i)^k_in with the tiled orbit basis (:func:`morphsym.nn.basis.orbit_basis`),
W[(a, h), (b, j)] = s[h, j] c(a, b, t[h, j]) where t, s are the small (d_out x d_in) basis' orbit and sign
(s = 0 for a forced zero). The coefficients of the orbits whose representative lies in small row rho form
one contiguous slab C_rho (k_out, k_in q_rho) of ``c.view(k_out, k_in r)`` (index b q_rho + t'). So

    y[n, a, h] = sum_rho sum_{b, t'} C_rho[a, b q + t'] Z_rho[n, h, b, t'],
    Z_rho[n, h, b, t'] = sum_{j : t[h, j] = start_rho + t'} s[h, j] x[n, b d_in + j]   (h in H_rho),

one gather (per repeat of an orbit in a row) and ONE matmul per representative row, without forming W.
H_rho are the small rows that meet an orbit of that slab; an orbit missing from such a row gathers zero.
It does sum_rho |H_rho| q_rho / (d_out d_in) of the dense product's multiply-adds: 1/3 for D4 acting on
3-D vectors (x, y, z), whose equivariant maps are C_xy (x) I_2 (+) C_z. This covers the layouts the input-side
lift of :class:`~morphsym.nn.basis.LiftPlan` does not (forced zeros, fewer orbits than columns).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.autograd.function import once_differentiable

from ..reps import Rep
from .basis import copy_blocks, orbit_basis_direct

__all__ = ["BlockLiftPlan", "block_lift_plan", "block_lifted_linear", "register_block_lift", "block_lift_buffers",
           "transpose_add"]


@dataclass
class BlockSlab:
    """One representative row's part: rows H (small rows met), q orbits, coefficient offset, gathers."""

    rows: np.ndarray  # (|H|,) int64 small rows that meet an orbit of this slab
    start: int  # first small orbit of the slab (its coefficients: columns start*k_in .. (start+q)*k_in)
    q: int  # orbits in the slab
    index: np.ndarray  # (c, |H| k_in q) int32 into x's columns; n = the appended zero column
    sign: np.ndarray | None  # (c, |H| k_in q) float32 +-1 (0 where padded), None when all +1


@dataclass
class BlockLiftPlan:
    """Index plan of the block-lifted product (module docstring); ``fold`` sums dL/dZ back onto x's columns."""

    d_out: int
    d_in: int
    k_out: int
    k_in: int
    r: int  # orbits of the small basis
    slabs: list[BlockSlab]
    fold: np.ndarray  # (n * f,) int64 into the concatenated signed dL/dZ (+ a zero column at the end)
    fold_width: int  # f: the most Z entries any x column feeds
    pad: bool  # some gather reads the zero column appended to x
    fold_pad: bool  # some fold entry reads the zero column appended to dL/dZ
    rows_cover: bool  # the slabs' rows, in order, are 0 .. d_out - 1 (assemble by concatenation)
    macs_per_row: int  # multiply-adds per input row (sum_rho |H| k_in q k_out)
    gathered_per_row: int  # values gathered per input row (sum_rho c |H| k_in q)


def block_lift_plan(in_rep: Rep, out_rep: Rep) -> BlockLiftPlan | None:
    """A :class:`BlockLiftPlan` when both reps are copies (k_in k_out > 1) of small blocks, else None."""
    bi, bo = copy_blocks(in_rep), copy_blocks(out_rep)
    if bi is None or bo is None or bi[1] * bo[1] <= 1:
        return None  # the layer's basis is not the tiled one
    (rho_i, k_in), (rho_o, k_out) = bi, bo
    d_in, d_out = rho_i.dim, rho_o.dim
    small = orbit_basis_direct(rho_i, rho_o)
    r = small.num_params
    if r == 0:
        return None
    v = small.index.astype(np.int64).reshape(d_out, d_in)
    zero = (v == small.ext_size - 1) if small.has_zero else np.zeros_like(v, bool)
    neg = ((v >= r) & ~zero) if small.has_negative else np.zeros_like(v, bool)
    t = np.where(neg, v - r, v)
    t[zero] = -1
    first = np.full(r, d_out * d_in, np.int64)  # the representative (first row-major entry) of each orbit
    flat = np.arange(d_out * d_in).reshape(d_out, d_in)
    np.minimum.at(first, t[~zero], flat[~zero])
    rep_row = first // d_in
    if np.any(np.diff(rep_row) < 0):  # the tiled numbering needs orbits numbered in representative order
        return None
    n = k_in * d_in
    slabs, positions, offset = [], [], 0
    for rho in np.unique(rep_row):
        orbits = np.flatnonzero(rep_row == rho)
        start, q = int(orbits[0]), int(orbits.size)
        in_slab = (t >= start) & (t < start + q)
        rows = np.flatnonzero(in_slab.any(axis=1))
        per = np.zeros((rows.size, q), np.int64)  # entries of each (row, orbit) pair
        for hi, h in enumerate(rows):
            np.add.at(per[hi], t[h, in_slab[h]] - start, 1)
        c = int(per.max())
        idx = np.full((c, rows.size, k_in, q), n, np.int64)
        sgn = np.zeros((c, rows.size, k_in, q), np.float32)
        for hi, h in enumerate(rows):
            fill = np.zeros(q, np.int64)
            for j in np.flatnonzero(in_slab[h]):
                tt = t[h, j] - start
                idx[fill[tt], hi, :, tt] = np.arange(k_in) * d_in + j
                sgn[fill[tt], hi, :, tt] = -1.0 if neg[h, j] else 1.0
                fill[tt] += 1
        idx, sgn = idx.reshape(c, -1), sgn.reshape(c, -1)
        used = idx < n
        all_plus = bool(np.all(sgn[used] == 1.0))
        slabs.append(BlockSlab(rows, start, q, idx.astype(np.int32), None if all_plus else sgn))
        for ci in range(c):
            ok = np.flatnonzero(used[ci])
            positions.append((idx[ci, ok], offset + ok))
            offset += idx.shape[1]
    cols = np.concatenate([p[0] for p in positions])
    pos = np.concatenate([p[1] for p in positions])
    order = np.argsort(cols, kind="stable")
    cols, pos = cols[order], pos[order]
    count = np.bincount(cols, minlength=n)
    f = max(int(count.max()), 1)
    fold = np.full((n, f), offset, np.int64)  # offset = the zero column after the concatenated dL/dZ
    rank = np.arange(cols.size) - np.repeat(np.cumsum(count) - count, count)
    fold[cols, rank] = pos
    pad = any(bool(np.any(s.index == n)) for s in slabs)
    row_seq = np.concatenate([s.rows for s in slabs])
    macs = sum(s.rows.size * k_in * s.q * k_out for s in slabs)
    gathered = sum(s.index.size for s in slabs)
    return BlockLiftPlan(d_out, d_in, k_out, k_in, r, slabs, fold.reshape(-1).astype(np.int32), f, pad,
                         bool(np.any(count < f)), bool(np.array_equal(row_seq, np.arange(d_out))), int(macs),
                         int(gathered))


def transpose_add(y: torch.Tensor, bias: torch.Tensor | None, k_out: int, d: int) -> torch.Tensor:
    """(N, d, k_out) -> (N, k_out * d) in output order (a * d + h), adding the bias in the same pass."""
    N = y.shape[0]
    yt = y.transpose(1, 2)
    if bias is None:
        return yt.reshape(N, k_out * d)
    out = y.new_empty((N, k_out, d))
    torch.add(yt, bias.view(k_out, d), out=out)
    return out.view(N, k_out * d)


def register_block_lift(module: torch.nn.Module, plan: BlockLiftPlan) -> None:
    """Register the plan's index tensors on ``module`` as non-persistent ``block_*`` buffers (they follow .to())."""
    for i, s in enumerate(plan.slabs):
        module.register_buffer(f"block_rows{i}", torch.from_numpy(s.rows.copy()), persistent=False)
        module.register_buffer(f"block_index{i}", torch.from_numpy(s.index.copy()), persistent=False)
        module.register_buffer(f"block_sign{i}", None if s.sign is None else torch.from_numpy(s.sign.copy()),
                               persistent=False)
    module.register_buffer("block_fold", torch.from_numpy(plan.fold.copy()), persistent=False)


def block_lift_buffers(module: torch.nn.Module, plan: BlockLiftPlan) -> list[torch.Tensor]:
    """The ``block_*`` buffers :func:`register_block_lift` put on ``module`` (None entries left out)."""
    names = [f"block_{k}{i}" for i in range(len(plan.slabs)) for k in ("rows", "index", "sign")] + ["block_fold"]
    return [b for b in (getattr(module, k) for k in names) if b is not None]


def _gather(x_ext: torch.Tensor, index: torch.Tensor, sign: torch.Tensor | None) -> torch.Tensor:
    """sum_c sign[c] * x_ext[:, index[c]] (N, P)."""
    z = x_ext.index_select(1, index[0])
    if sign is not None:
        z.mul_(sign[0])
    for ci in range(1, index.shape[0]):
        zc = x_ext.index_select(1, index[ci])
        z.add_(zc.mul_(sign[ci]) if sign is not None else zc)
    return z


class _BlockLiftedLinear(torch.autograd.Function):
    """y = x W^T + b by a :class:`BlockLiftPlan` (module docstring); backward: two matmuls per slab, one gather."""

    @staticmethod
    def forward(ctx, x, coeffs, bias, plan: BlockLiftPlan, rows, index, sign, fold):
        N = x.shape[0]
        k_in, k_out, r = plan.k_in, plan.k_out, plan.r
        x_ext = torch.cat([x, x.new_zeros((N, 1))], 1) if plan.pad else x
        cv = coeffs.view(k_out, k_in * r)
        zs, parts = [], []
        for s, idx, sg in zip(plan.slabs, index, sign):
            z = _gather(x_ext, idx, sg).view(N * s.rows.size, k_in * s.q)
            cs = cv[:, s.start * k_in:(s.start + s.q) * k_in]
            parts.append((z @ cs.t()).view(N, s.rows.size, k_out))
            zs.append(z)
        if plan.rows_cover:
            y3 = torch.cat(parts, 1) if len(parts) > 1 else parts[0]
        else:
            y3 = x.new_zeros((N, plan.d_out, k_out))
            for rw, p in zip(rows, parts):
                y3.index_add_(1, rw, p)
        ctx.save_for_backward(cv, fold, *zs, *rows, *(sg if sg is not None else fold.new_empty(0) for sg in sign))
        ctx.plan = plan
        return transpose_add(y3, bias, k_out, plan.d_out)

    @staticmethod
    @once_differentiable
    def backward(ctx, gy):
        plan = ctx.plan
        k = len(plan.slabs)
        cv, fold, *rest = ctx.saved_tensors
        zs, rows, signs = rest[:k], rest[k:2 * k], rest[2 * k:]
        N = gy.shape[0]
        k_in, k_out, n = plan.k_in, plan.k_out, plan.k_in * plan.d_in
        gY = gy.reshape(N, k_out, plan.d_out).transpose(1, 2).contiguous()
        need_x, need_c = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        gcs, gzs = [], []
        h0 = 0
        for s, z, rw, sg in zip(plan.slabs, zs, rows, signs):
            nh = s.rows.size
            if plan.rows_cover:
                g = gY[:, h0:h0 + nh].reshape(N * nh, k_out)
                h0 += nh
            else:
                g = gY.index_select(1, rw).view(N * nh, k_out)
            if need_c:  # the slabs partition the coefficient columns in order
                gcs.append(g.t() @ z)
            if need_x:
                gz = (g @ cv[:, s.start * k_in:(s.start + s.q) * k_in]).view(N, -1)
                if sg.numel():
                    gzs.extend(gz * sg[ci] for ci in range(sg.shape[0]))
                else:
                    gzs.extend([gz] * s.index.shape[0])
        gx = None
        if need_x:
            if plan.fold_pad:
                gzs.append(gy.new_zeros((N, 1)))
            gcat = torch.cat(gzs, 1) if len(gzs) > 1 else gzs[0]
            gx = gcat.index_select(1, fold)
            if plan.fold_width > 1:
                gx = gx.view(N, n, plan.fold_width).sum(2)
        gc = None
        if need_c:
            gc = (torch.cat(gcs, 1) if len(gcs) > 1 else gcs[0]).reshape(-1)
        gb = gy.sum(0) if ctx.needs_input_grad[2] else None
        return gx, gc, gb, None, None, None, None, None


def block_lifted_linear(x: torch.Tensor, coeffs: torch.Tensor, bias: torch.Tensor | None, plan: BlockLiftPlan,
                        module: torch.nn.Module) -> torch.Tensor:
    """y = x W^T + b for a 2-D ``x`` (N, k_in d_in), W (never formed) given by ``coeffs`` and the plan whose
    buffers :func:`register_block_lift` put on ``module``."""
    k = range(len(plan.slabs))
    rows = tuple(getattr(module, f"block_rows{i}") for i in k)
    index = tuple(getattr(module, f"block_index{i}") for i in k)
    sign = tuple(getattr(module, f"block_sign{i}") for i in k)
    return _BlockLiftedLinear.apply(x, coeffs, bias, plan, rows, index, sign, module.block_fold)
