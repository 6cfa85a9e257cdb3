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
    """One representative row's part: small rows H it meets, its q orbits, and the gathers of Z from x."""

    rows: np.ndarray  # (|H|,) int64 small rows that meet an orbit of this slab
    start: int  # first small orbit of the slab (its coefficients: columns start*k_in .. (start+q)*k_in)
    q: int  # orbits in the slab
    cols: np.ndarray  # (c, |H| q) int64 small columns j, (h, t') row-major; d_in = a zero column (padding)
    sign: np.ndarray | None  # (c, |H| q) float32 +-1 (0 where padded), None when all +1


@dataclass
class BlockLiftPlan:
    """Index plan of the block-lifted product (module docstring). x is handled as x^T (N, d_in, k_in), so each
    gather copies whole k_in-long rows and the index tensors have only |H| q entries per slab."""

    d_out: int
    d_in: int
    k_out: int
    k_in: int
    r: int  # orbits of the small basis
    slabs: list[BlockSlab]
    pad: bool  # some gather reads the zero column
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
    slabs = []
    for rho in np.unique(rep_row):
        orbits = np.flatnonzero(rep_row == rho)
        start, q = int(orbits[0]), int(orbits.size)
        in_slab = (t >= start) & (t < start + q)
        rows = np.flatnonzero(in_slab.any(axis=1))
        entries: list[list[list[tuple[int, float]]]] = [[[] for _ in range(q)] for _ in rows]  # (j, sign) per pair
        for hi, h in enumerate(rows):
            for j in np.flatnonzero(in_slab[h]).tolist():
                entries[hi][t[h, j] - start].append((j, -1.0 if neg[h, j] else 1.0))
        c = max(len(e) for row in entries for e in row)
        cols: np.ndarray = np.full((c, rows.size, q), d_in, np.int64)
        sgn: np.ndarray = np.zeros((c, rows.size, q), np.float32)
        for hi in range(rows.size):
            for tt in range(q):
                for ci, (j, sj) in enumerate(entries[hi][tt]):
                    cols[ci, hi, tt], sgn[ci, hi, tt] = j, sj
        cols, sgn = cols.reshape(c, -1), sgn.reshape(c, -1)
        all_plus = bool(np.all(sgn[cols < d_in] == 1.0))
        slabs.append(BlockSlab(rows, start, q, cols, None if all_plus else sgn))
    pad = any(bool(np.any(s.cols == d_in)) for s in slabs)
    row_seq = np.concatenate([s.rows for s in slabs])
    macs = sum(s.rows.size * k_in * s.q * k_out for s in slabs)
    gathered = sum(s.cols.size * k_in for s in slabs)
    return BlockLiftPlan(d_out, d_in, k_out, k_in, r, slabs, pad, bool(np.array_equal(row_seq, np.arange(d_out))),
                         int(macs), int(gathered))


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
        module.register_buffer(f"block_cols{i}", torch.from_numpy(s.cols.copy()), persistent=False)
        module.register_buffer(f"block_sign{i}", None if s.sign is None else torch.from_numpy(s.sign.copy()),
                               persistent=False)


def block_lift_buffers(module: torch.nn.Module, plan: BlockLiftPlan) -> list[torch.Tensor]:
    """The ``block_*`` buffers :func:`register_block_lift` put on ``module`` (None entries left out)."""
    names = [f"block_{k}{i}" for i in range(len(plan.slabs)) for k in ("rows", "cols", "sign")]
    return [b for b in (getattr(module, k) for k in names) if b is not None]


def _gather(xt: torch.Tensor, cols: torch.Tensor, sign: torch.Tensor | None) -> torch.Tensor:
    """sum_c sign[c] * xt[:, cols[c], :] (N, |H| q, k_in), whole k_in-long rows at a time."""
    z = xt.index_select(1, cols[0])
    if sign is not None:
        z.mul_(sign[0].view(-1, 1))
    for ci in range(1, cols.shape[0]):
        zc = xt.index_select(1, cols[ci])
        z.add_(zc.mul_(sign[ci].view(-1, 1)) if sign is not None else zc)
    return z


def _slab_coefficients(cv: torch.Tensor, s: BlockSlab, k_in: int) -> torch.Tensor:
    """C_rho (k_out, q k_in) in (t', b) column order, the order of Z's columns (a copy only when q > 1)."""
    cs = cv[:, s.start * k_in:(s.start + s.q) * k_in]
    return cs if s.q == 1 else cs.reshape(cs.shape[0], k_in, s.q).transpose(1, 2).reshape(cs.shape[0], -1)


class _BlockLiftedLinear(torch.autograd.Function):
    """y = x W^T + b by a :class:`BlockLiftPlan` (module docstring); backward: two matmuls per slab."""

    @staticmethod
    def forward(ctx, x, coeffs, bias, plan: BlockLiftPlan, rows, cols, sign):
        N = x.shape[0]
        k_in, k_out, d_in = plan.k_in, plan.k_out, plan.d_in
        x3t = x.view(N, k_in, d_in).transpose(1, 2)
        if plan.pad:
            xt = x.new_empty((N, d_in + 1, k_in))
            xt[:, :d_in].copy_(x3t)
            xt[:, d_in].zero_()
        else:
            xt = x3t.contiguous()
        cv = coeffs.view(k_out, k_in * plan.r)
        zs, parts = [], []
        for s, cl, sg in zip(plan.slabs, cols, sign):
            z = _gather(xt, cl, sg).view(N * s.rows.size, s.q * k_in)
            parts.append((z @ _slab_coefficients(cv, s, k_in).t()).view(N, s.rows.size, k_out))
            zs.append(z)
        if plan.rows_cover:
            y3 = torch.cat(parts, 1) if len(parts) > 1 else parts[0]
        else:
            y3 = x.new_zeros((N, plan.d_out, k_out))
            for rw, p in zip(rows, parts):
                y3.index_add_(1, rw, p)
        empty = cv.new_empty(0)
        ctx.save_for_backward(cv, *zs, *rows, *cols, *(empty if sg is None else sg for sg in sign))
        ctx.plan = plan
        return transpose_add(y3, bias, k_out, plan.d_out)

    @staticmethod
    @once_differentiable
    def backward(ctx, gy):
        plan = ctx.plan
        k = len(plan.slabs)
        cv, *rest = ctx.saved_tensors
        zs, rows, cols, signs = rest[:k], rest[k:2 * k], rest[2 * k:3 * k], rest[3 * k:]
        N = gy.shape[0]
        k_in, k_out, d_in = plan.k_in, plan.k_out, plan.d_in
        gY = gy.reshape(N, k_out, plan.d_out).transpose(1, 2).contiguous()
        need_x, need_c = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        gc = cv.new_empty(cv.shape) if need_c else None  # slabs write their columns in place (no concatenation)
        gxt = gy.new_zeros((N, d_in + int(plan.pad), k_in)) if need_x else None
        h0 = 0
        for s, z, rw, cl, sg in zip(plan.slabs, zs, rows, cols, signs):
            nh = s.rows.size
            if plan.rows_cover:
                g = gY[:, h0:h0 + nh].reshape(N * nh, k_out)
                h0 += nh
            else:
                g = gY.index_select(1, rw).view(N * nh, k_out)
            if need_c:  # the slabs partition the coefficient columns
                slab = gc[:, s.start * k_in:(s.start + s.q) * k_in]
                if s.q == 1:
                    torch.mm(g.t(), z, out=slab)
                else:
                    slab.view(k_out, k_in, s.q).copy_((g.t() @ z).view(k_out, s.q, k_in).transpose(1, 2))
            if need_x:
                gz = (g @ _slab_coefficients(cv, s, k_in)).view(N, nh * s.q, k_in)
                for ci in range(cl.shape[0]):
                    gxt.index_add_(1, cl[ci], gz * sg[ci].view(-1, 1) if sg.numel() else gz)
        gx = None
        if need_x:
            gx = gxt[:, :d_in].transpose(1, 2).reshape(N, k_in * d_in)
        gb = gy.sum(0) if ctx.needs_input_grad[2] else None
        return gx, None if gc is None else gc.view(-1), gb, None, None, None, None


def block_lifted_linear(x: torch.Tensor, coeffs: torch.Tensor, bias: torch.Tensor | None, plan: BlockLiftPlan,
                        module: torch.nn.Module) -> torch.Tensor:
    """y = x W^T + b for a 2-D ``x`` (N, k_in d_in), W (never formed) given by ``coeffs`` and the plan whose
    buffers :func:`register_block_lift` put on ``module``."""
    k = range(len(plan.slabs))
    rows = tuple(getattr(module, f"block_rows{i}") for i in k)
    cols = tuple(getattr(module, f"block_cols{i}") for i in k)
    sign = tuple(getattr(module, f"block_sign{i}") for i in k)
    return _BlockLiftedLinear.apply(x, coeffs, bias, plan, rows, cols, sign)
