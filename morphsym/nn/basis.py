"""Bases of equivariant linear maps Hom_G(rho_in, rho_out), computed from orbits of weight entries.

For signed-permutation reps the constraint W = rho_out(g) W rho_in(g)^T reads entrywise
``W[i, j] = so_g[i] * si_g[j] * W[po_g[i], pi_g[j]]`` for every g (the same g on both sides). Each orbit
of entries under this action is one free coefficient; an orbit that maps an entry onto its own negative
is forced to zero. The orbits are found in O(|G| m n) time and O(m n) memory (one pass per element,
rows processed in chunks) and stored as ONE int32 array of signed indices into ``ext = [c, -c, 0]``:
``idx[e] = k`` for ``+c_k``, ``r + k`` for ``-c_k`` and ``2 r`` for a forced zero, so ``W = ext[idx]``.
The parts of ``ext`` that no entry uses are left out (``ext = c`` for permutation reps without forced zeros;
the zero then sits at ``r`` when there are no negative entries), so the common case needs no concatenation.

For reps that are not signed permutations the layers use the isotypic (Schur) basis
(:mod:`morphsym.nn.schur`); :func:`dense_hom_basis`, an orthonormal basis of the nullspace of the stacked
constraints ``(rho_out(g) kron rho_in(g) - I) vec(W) = 0`` over the generators, remains as a reference for tiny
maps (tests, checks) and is refused above ``DENSE_FALLBACK_MAX_ENTRIES``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reps import Rep, RepError

__all__ = [
    "BasisError",
    "OrbitBasis",
    "orbit_basis",
    "coordinate_orbit_basis",
    "dense_hom_basis",
    "DENSE_FALLBACK_MAX_ENTRIES",
    "check_same_group",
]

#: the dense fallback refuses maps with more than this many weight entries (m * n)
DENSE_FALLBACK_MAX_ENTRIES = 4096

#: rows processed together when computing entry orbits (bounds the temporaries to ~chunk * n)
_CHUNK_ENTRIES = 1 << 20


class BasisError(RepError):
    """Raised when a basis cannot be built (mismatched groups, too large for the dense fallback, ...)."""


@dataclass
class OrbitBasis:
    """A +-1 orbit basis stored as signed indices into ``ext = [c, -c (if has_negative), 0 (if has_zero)]``.

    ``index``: int32 array (size = number of entries); ``num_params``: r; ``num_nonzero``: entries not
    forced to zero, which equals lambda_B = sum of squared basis entries.
    """

    index: np.ndarray
    num_params: int
    num_nonzero: int
    has_negative: bool = True
    has_zero: bool = True

    @property
    def ext_size(self) -> int:
        """Length of ``ext``: r (+ r with negative entries) (+ 1 with forced zeros)."""
        return self.num_params * (1 + int(self.has_negative)) + int(self.has_zero)

    @property
    def lambda_B(self) -> float:
        return float(self.num_nonzero)


def check_same_group(in_rep: Rep, out_rep: Rep) -> None:
    """Raise :class:`BasisError` unless both are reps of equal groups (same Cayley table and element names)."""
    for name, rep in (("in_rep", in_rep), ("out_rep", out_rep)):
        if not isinstance(rep, Rep):
            raise BasisError(f"{name} must be a morphsym.reps.Rep, got {type(rep).__name__}")
    if in_rep.group != out_rep.group:
        raise BasisError(f"in_rep and out_rep are reps of different groups ({in_rep.group.name} and "
                         f"{out_rep.group.name}): their Cayley tables or element names differ")


def _signed_index(best: np.ndarray, sign: np.ndarray) -> OrbitBasis:
    """From per-entry orbit minimum ``best`` and sign (0 = forced zero) to the signed int32 index."""
    size = best.shape[0]
    is_param = (best == np.arange(size, dtype=best.dtype)) & (sign != 0)
    number = np.cumsum(is_param, dtype=np.int32) - 1  # parameter number of each representative entry
    r = int(number[-1] + 1) if size else 0
    idx = number[best]
    neg, zero = sign < 0, sign == 0
    has_neg, has_zero = bool(neg.any()), bool(zero.any())
    if has_neg:
        idx[neg] += r
    if has_zero:
        idx[zero] = r * (1 + int(has_neg))
    return OrbitBasis(idx, r, size - int(np.count_nonzero(zero)), has_neg, has_zero)


def orbit_basis(in_rep: Rep, out_rep: Rep) -> OrbitBasis:
    """Orbit basis of Hom_G(in, out) for signed-permutation reps, entry e = i * n + j of W (m, n).

    Per element g, the target of entry (i, j) is ``po_g[i] * n + pi_g[j]`` with sign ``so_g[i] si_g[j]``;
    the orbit representative is the minimum target over g, and an orbit is zero when some g reaches the
    representative with both signs. When both reps are copies of smaller blocks (e.g. regular(G) * k), the
    block basis is computed once and tiled (same numbering, O(mn) with a small constant).

    Args:
        in_rep: a signed-permutation input rep (dim n).
        out_rep: a signed-permutation output rep (dim m), of the same group.

    Returns:
        An ``OrbitBasis``: ``index`` (the orbit of each entry, signed), ``num_params`` r = dim Hom_G(in, out)
        and ``lambda_B``.
    """
    check_same_group(in_rep, out_rep)
    if not (in_rep.is_signed_perm and out_rep.is_signed_perm):
        raise BasisError("orbit_basis needs signed-permutation reps; use dense_hom_basis otherwise")
    if in_rep.dim * out_rep.dim >= 2**31 - 1:
        raise BasisError(f"weight with m*n = {in_rep.dim * out_rep.dim} entries exceeds the int32 index range")
    bi, bo = copy_blocks(in_rep), copy_blocks(out_rep)
    if bi is not None and bo is not None and bi[1] * bo[1] > 1:
        return _tiled_orbit_basis(bi, bo)
    return orbit_basis_direct(in_rep, out_rep)


def _tiled_orbit_basis(blocks_in: tuple[Rep, int], blocks_out: tuple[Rep, int]) -> OrbitBasis:
    """Tile the block basis: orbit (a, b, t) of W[(a, h), (b, j)] has its representative at block row h(t).

    Global numbering follows representative positions (a, h(t), b, j(t)) in row-major order, exactly as
    :func:`orbit_basis_direct` numbers them.
    """
    (rho_i, k_in), (rho_o, k_out) = blocks_in, blocks_out
    d_in, d_out = rho_i.dim, rho_o.dim
    small = orbit_basis_direct(rho_i, rho_o)
    r_s = small.num_params
    if r_s == 0:  # every entry is forced to zero
        return OrbitBasis(np.zeros(k_out * d_out * k_in * d_in, np.int32), 0, 0, False, True)
    v = small.index.astype(np.int64).reshape(d_out, d_in)
    neg = (v >= r_s) & (v < 2 * r_s) if small.has_negative else np.zeros_like(v, bool)
    zero = v == small.ext_size - 1 if small.has_zero else np.zeros_like(v, bool)
    t = np.where(neg, v - r_s, v)
    t[zero] = 0
    rep_pos = np.full(max(r_s, 1), -1, np.int64)  # first (row-major) small entry of each orbit
    flat = np.arange(d_out * d_in)
    ok = ~zero.ravel()
    rep_pos[t.ravel()[ok][::-1]] = flat[ok][::-1]
    rep_row = rep_pos[:r_s] // d_in
    row_start = np.searchsorted(rep_row, np.arange(d_out))  # orbits are numbered in rep order
    row_count = np.bincount(rep_row, minlength=d_out)
    h_t = rep_row[t]
    off = (row_start[h_t] * k_in + (t - row_start[h_t])).astype(np.int32)
    per_b = row_count[h_t].astype(np.int32)
    r = k_out * k_in * r_s
    if r >= 2**31 - 1:
        raise BasisError(f"{r} coefficients exceed the int32 index range")
    off = off + np.where(neg, r, 0).astype(np.int32)
    idx = np.empty((k_out, d_out, k_in, d_in), np.int32)
    np.add(off[None, :, None, :], (np.arange(k_in, dtype=np.int32)[None, None, :, None] * per_b[None, :, None, :]),
           out=idx)
    idx += (np.arange(k_out, dtype=np.int32) * np.int32(k_in * r_s))[:, None, None, None]
    has_neg, has_zero = bool(neg.any()), bool(zero.any())
    if has_zero:
        idx[np.broadcast_to(zero[None, :, None, :], idx.shape)] = r * (1 + int(has_neg))
    nnz = int(np.count_nonzero(~zero)) * k_out * k_in
    return OrbitBasis(idx.reshape(-1), r, nnz, has_neg, has_zero)


def orbit_basis_direct(in_rep: Rep, out_rep: Rep) -> OrbitBasis:
    """:func:`orbit_basis` by the direct pass over group elements (no block tiling)."""
    check_same_group(in_rep, out_rep)
    m, n = out_rep.dim, in_rep.dim
    size = m * n
    if size >= 2**31 - 1:
        raise BasisError(f"weight with m*n = {size} entries exceeds the int32 index range")
    dtype = np.int32 if size < 2**31 else np.int64
    po = out_rep.perms.astype(dtype) * dtype(n)
    pi = in_rep.perms.astype(dtype)
    so, si = out_rep.signs, in_rep.signs
    best: np.ndarray = np.empty((m, n), dtype)
    best_sign = np.empty((m, n), np.int8)
    conflict = np.zeros((m, n), bool)
    rows = max(1, _CHUNK_ENTRIES // max(n, 1))
    for lo in range(0, m, rows):
        hi = min(m, lo + rows)
        b, bs, cf = best[lo:hi], best_sign[lo:hi], conflict[lo:hi]
        np.add(po[0, lo:hi, None], pi[0][None, :], out=b)
        np.multiply(so[0, lo:hi, None], si[0][None, :], out=bs)
        for g in range(1, po.shape[0]):
            t = po[g, lo:hi, None] + pi[g][None, :]
            s = so[g, lo:hi, None] * si[g][None, :]
            lower = t < b
            cf |= (t == b) & (s != bs)
            cf[lower] = False
            np.copyto(b, t, where=lower)
            np.copyto(bs, s, where=lower)
    best, best_sign, conflict = best.ravel(), best_sign.ravel(), conflict.ravel()
    # conflicts are orbit-wide once propagated to the representative
    zero = conflict | conflict[best]
    best_sign[zero] = 0
    return _signed_index(best, best_sign)


def coordinate_orbit_basis(rep: Rep) -> OrbitBasis:
    """Orbit basis of the invariant vectors of a signed-permutation rep (used for biases)."""
    if not rep.is_signed_perm:
        raise BasisError("coordinate_orbit_basis needs a signed-permutation rep")
    perms = rep.perms.astype(np.int32)
    best = perms[0].copy()
    best_sign = rep.signs[0].astype(np.int8).copy()
    conflict = np.zeros(rep.dim, bool)
    for g in range(1, perms.shape[0]):
        t, s = perms[g], rep.signs[g]
        lower = t < best
        conflict |= (t == best) & (s != best_sign)
        conflict[lower] = False
        best[lower] = t[lower]
        best_sign[lower] = s[lower]
    best_sign[conflict | conflict[best]] = 0
    return _signed_index(best, best_sign)


def dense_hom_basis(in_rep: Rep, out_rep: Rep, max_entries: int = DENSE_FALLBACK_MAX_ENTRIES,
                    atol: float = 1e-8) -> np.ndarray:
    """Orthonormal basis B (m n, r) of {W : rho_out(g) W rho_in(g)^T = W for the generators g}.

    vec(rho_out W rho_in^T) = (rho_out kron rho_in) vec(W) with row-major vec; B spans the nullspace of
    the stacked ``kron - I`` (via SVD). Refuses when m * n exceeds ``max_entries``.

    Args:
        in_rep: the input rep (any orthogonal rep).
        out_rep: the output rep.
        max_entries: the largest m n accepted (the SVD is of a (|gens| m n, m n) matrix).
        atol: the nullspace tolerance.

    Returns:
        B (m n, r) with orthonormal columns, r = dim Hom_G(in, out).
    """
    check_same_group(in_rep, out_rep)
    m, n = out_rep.dim, in_rep.dim
    size = m * n
    if size > max_entries:
        raise BasisError(f"dense equivariant basis for a {m}x{n} weight has m*n = {size} entries, above the "
                         f"dense-fallback limit of {max_entries}; EquivariantLinear / EquivariantConv1d handle any "
                         "orthogonal rep through the isotypic basis (morphsym.nn.schur.SchurMap), without this basis")
    if size == 0:
        return np.zeros((0, 0))
    gens = in_rep.group.generator_indices or [0]
    eye = np.eye(size)
    C = np.concatenate([np.kron(out_rep.matrix(g), in_rep.matrix(g)) - eye for g in gens], axis=0)
    _, s, vt = np.linalg.svd(C, full_matrices=True)
    tol = max(atol, atol * (s[0] if s.size else 0.0))
    rank = int(np.sum(s > tol))
    return vt[rank:].T.copy()


def copy_blocks(rep: Rep) -> tuple[Rep, int] | None:
    """``(rho, k)`` when a signed-permutation rep is k copies rho (+) ... (+) rho in copy-major order.

    The smallest block dimension d (a divisor of dim) for which every copy acts like the first is used.
    """
    if not rep.is_signed_perm or rep.dim == 0:
        return None
    n = len(rep.group)
    for d in range(1, rep.dim + 1):
        if rep.dim % d:
            continue
        k = rep.dim // d
        p = rep.perms.reshape(n, k, d) - (np.arange(k) * d)[None, :, None]
        s = rep.signs.reshape(n, k, d)
        if np.all(p == p[:, :1]) and np.all(s == s[:, :1]):
            return Rep(rep.group, perms=p[:, 0], signs=s[:, 0], check=False), k
    return None  # unreachable: d = dim always matches


@dataclass
class LiftPlan:
    """Index plan of the lifted product for W: (rho_o)^k_out <- (rho_i)^k_in with a bijective block basis.

    Each block row h of the small basis holds every orbit t exactly once, at column J[h, t] with sign
    sigma[h, t]. With Z[n, h, b, t] = sigma[h, t] x[n, b * d_in + J[h, t]] (one gather, ``lift_index``),
    y[n, a * d_out + h] = sum_{b, t} C[a, b, t] Z[n, h, b, t] is ONE matmul with C = c.view(k_out, k_in r),
    and dL/dx = sum_h of the gradient on Z gathered back through ``fold_index``.

    When every orbit also meets each block column once (square blocks, e.g. regular -> regular), the
    output-side form applies too: V[n, j, t, a] = sum_b x[n, b, j] C[a, b, t] (one matmul), then
    y[n, a, h] = sum_t sigma[h, t] V[n, J[h, t], t, a] (``out_gather``; its adjoint is ``out_back``).
    It touches N (n + m d_in) values instead of N n d_out, which pays for narrow outputs.
    """

    d_out: int
    d_in: int
    k_out: int
    k_in: int
    r: int
    lift_index: np.ndarray  # (d_out * k_in * r,) int32 into x's columns
    fold_index: np.ndarray  # (d_out * n,) int32 into Z's columns
    sigma: np.ndarray | None  # (d_out * k_in * r,) +-1 or None when all +1
    out_gather: np.ndarray | None = None  # (d_out * r,) int32 into V's (j, t) slabs
    out_back: np.ndarray | None = None  # (d_in * r,) int32 into y's (h) slabs
    out_sigma: np.ndarray | None = None  # (d_out * r,) +-1 or None
    out_sigma_back: np.ndarray | None = None  # (d_in * r,) +-1 or None


def lift_plan(in_rep: Rep, out_rep: Rep) -> LiftPlan | None:
    """A :class:`LiftPlan` when both reps are copies of blocks whose basis is bijective per row, else None."""
    bi, bo = copy_blocks(in_rep), copy_blocks(out_rep)
    if bi is None or bo is None:
        return None
    (rho_i, k_in), (rho_o, k_out) = bi, bo
    d_in, d_out = rho_i.dim, rho_o.dim
    small = orbit_basis(rho_i, rho_o)
    r = small.num_params
    if small.has_zero or r != d_in:
        return None
    idx = small.index.reshape(d_out, d_in).astype(np.int64)
    t = np.where(idx >= r, idx - r, idx)
    sg = np.where(idx >= r, -1, 1)
    if not np.all(np.sort(t, axis=1) == np.arange(r)[None, :]):
        return None
    if not np.array_equal(t[0], np.arange(r)):  # generic numbering = (a, b, t) needs reps in block row 0
        return None
    J = np.argsort(t, axis=1)  # J[h, t] = column of orbit t in row h
    sig = np.take_along_axis(sg, J, axis=1)  # sigma[h, t]
    h_, b_, t_ = np.meshgrid(np.arange(d_out), np.arange(k_in), np.arange(r), indexing="ij")
    lift = (b_ * d_in + J[h_, t_]).reshape(-1)
    sigma = np.broadcast_to(sig[:, None, :], (d_out, k_in, r)).reshape(-1)
    h2, b2, j2 = np.meshgrid(np.arange(d_out), np.arange(k_in), np.arange(d_in), indexing="ij")
    fold = ((h2 * k_in + b2) * r + t[h2, j2]).reshape(-1)
    plan = LiftPlan(d_out, d_in, k_out, k_in, r, lift.astype(np.int32), fold.astype(np.int32),
                    None if np.all(sigma == 1) else sigma.astype(np.float32))
    if d_out == d_in and np.all(np.sort(J, axis=0) == np.arange(d_in)[:, None]):
        H = np.argsort(J, axis=0)  # H[j, t] = the row h with J[h, t] = j
        tt = np.arange(r)[None, :]
        plan.out_gather = (J * r + tt).reshape(-1).astype(np.int32)
        plan.out_back = H.reshape(-1).astype(np.int32)
        if not np.all(sig == 1):
            plan.out_sigma = sig.reshape(-1).astype(np.float32)
            plan.out_sigma_back = np.take_along_axis(sig, H, axis=0).reshape(-1).astype(np.float32)
    return plan
