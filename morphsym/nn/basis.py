"""Bases of equivariant linear maps Hom_G(rho_in, rho_out), computed from orbits of weight entries.

For signed-permutation reps the constraint W = rho_out(g) W rho_in(g)^T reads entrywise
``W[i, j] = so_g[i] * si_g[j] * W[po_g[i], pi_g[j]]`` for every g (the same g on both sides). Each orbit
of entries under this action is one free coefficient; an orbit that maps an entry onto its own negative
is forced to zero. The orbits are found in O(|G| m n) time and O(m n) memory (one pass per element,
rows processed in chunks) and stored as ONE int32 array of signed indices into ``ext = [c, -c, 0]``:
``idx[e] = k`` for ``+c_k``, ``r + k`` for ``-c_k`` and ``2 r`` for a forced zero, so ``W = ext[idx]``.

For reps that are not signed permutations, :func:`dense_hom_basis` returns an orthonormal basis of the
nullspace of the stacked constraints ``(rho_out(g) kron rho_in(g) - I) vec(W) = 0`` over the generators.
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
    """A +-1 orbit basis stored as signed indices into ``ext = [c, -c, 0]``.

    ``index``: int32 array (size = number of entries), values in ``[0, 2 r]``; ``num_params``: r;
    ``num_nonzero``: entries not forced to zero, which equals lambda_B = sum of squared basis entries.
    """

    index: np.ndarray
    num_params: int
    num_nonzero: int

    @property
    def lambda_B(self) -> float:
        return float(self.num_nonzero)


def check_same_group(in_rep: Rep, out_rep: Rep) -> None:
    """Raise :class:`BasisError` unless both are reps of the same FiniteGroup object."""
    for name, rep in (("in_rep", in_rep), ("out_rep", out_rep)):
        if not isinstance(rep, Rep):
            raise BasisError(f"{name} must be a morphsym.reps.Rep, got {type(rep).__name__}")
    if in_rep.group is not out_rep.group:
        raise BasisError(f"in_rep and out_rep are reps of different groups ({in_rep.group.name} and "
                         f"{out_rep.group.name}); build both from the same FiniteGroup object")


def _signed_index(best: np.ndarray, sign: np.ndarray) -> tuple[np.ndarray, int, int]:
    """From per-entry orbit minimum ``best`` and sign (0 = forced zero) to the signed int32 index."""
    size = best.shape[0]
    is_param = (best == np.arange(size, dtype=best.dtype)) & (sign != 0)
    number = np.cumsum(is_param, dtype=np.int64) - 1  # parameter number of each representative entry
    r = int(number[-1] + 1) if size else 0
    idx = number[best].astype(np.int32)
    idx[sign < 0] += r
    idx[sign == 0] = 2 * r
    return idx, r, int(np.count_nonzero(sign))


def orbit_basis(in_rep: Rep, out_rep: Rep) -> OrbitBasis:
    """Orbit basis of Hom_G(in, out) for signed-permutation reps, entry e = i * n + j of W (m, n).

    Per element g, the target of entry (i, j) is ``po_g[i] * n + pi_g[j]`` with sign ``so_g[i] si_g[j]``;
    the orbit representative is the minimum target over g, and an orbit is zero when some g reaches the
    representative with both signs.
    """
    check_same_group(in_rep, out_rep)
    if not (in_rep.is_signed_perm and out_rep.is_signed_perm):
        raise BasisError("orbit_basis needs signed-permutation reps; use dense_hom_basis otherwise")
    m, n = out_rep.dim, in_rep.dim
    size = m * n
    if size >= 2**31 - 1:
        raise BasisError(f"weight with m*n = {size} entries exceeds the int32 index range")
    dtype = np.int32 if size < 2**31 else np.int64
    po = out_rep.perms.astype(dtype) * dtype(n)
    pi = in_rep.perms.astype(dtype)
    so, si = out_rep.signs, in_rep.signs
    best = np.empty((m, n), dtype)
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
    idx, r, nnz = _signed_index(best, best_sign)
    return OrbitBasis(idx, r, nnz)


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
    idx, r, nnz = _signed_index(best, best_sign)
    return OrbitBasis(idx, r, nnz)


def dense_hom_basis(in_rep: Rep, out_rep: Rep, max_entries: int = DENSE_FALLBACK_MAX_ENTRIES,
                    atol: float = 1e-8) -> np.ndarray:
    """Orthonormal basis B (m n, r) of {W : rho_out(g) W rho_in(g)^T = W for the generators g}.

    vec(rho_out W rho_in^T) = (rho_out kron rho_in) vec(W) with row-major vec; B spans the nullspace of
    the stacked ``kron - I`` (via SVD). Refuses when m * n exceeds ``max_entries``.
    """
    check_same_group(in_rep, out_rep)
    m, n = out_rep.dim, in_rep.dim
    size = m * n
    if size > max_entries:
        raise BasisError(f"dense equivariant basis for a {m}x{n} weight has m*n = {size} entries, above the "
                         f"dense-fallback limit of {max_entries}; use signed-permutation reps for large layers")
    if size == 0:
        return np.zeros((0, 0))
    gens = in_rep.group.generator_indices or [0]
    eye = np.eye(size)
    C = np.concatenate([np.kron(out_rep.matrix(g), in_rep.matrix(g)) - eye for g in gens], axis=0)
    _, s, vt = np.linalg.svd(C, full_matrices=True)
    tol = max(atol, atol * (s[0] if s.size else 0.0))
    rank = int(np.sum(s > tol))
    return vt[rank:].T.copy()


def dense_invariant_basis(rep: Rep) -> np.ndarray:
    """Orthonormal basis (dim, k) of the invariant vectors of any rep (bias fallback)."""
    from ..reps import invariant_basis

    return invariant_basis(rep)
