"""Equivariant standardization: ``z = (x - mu) / s`` that commutes with the group, ``z(g.x) = rho(g) z(x)``.

Raw robot data are badly scaled (joint velocities up to the URDF limit, ~1000 rad/s for some models; momenta
with a std of ~15), and a per-column z-score breaks equivariance (it rescales the coordinates that g swaps by
different factors). :class:`EquivariantStandardizer` keeps it: ``mu`` is fixed by every g (the data mean
projected on the invariant subspace) and ``s`` is one scale per coordinate block that the group maps to itself
(:func:`coordinate_blocks`: the coordinate orbits of a signed-permutation rep), so ``s`` commutes with rho(g).

For an affine field (an :class:`~morphsym.observables.ObservationSpec` with offset x0, e.g. ``q_js`` about
q0 != 0) ``mu - x0`` is projected instead, so that ``g.mu = mu`` and the standardized data transform
*linearly*: ``z(rho(g) (x - x0) + x0) = rho(g) z(x)``, the input an equivariant network expects.

``EquivariantStandardizer(x_spec).fit(x_train).transform(x)`` with ``x_spec`` a Rep or an ObservationSpec, on
NumPy arrays or torch tensors with the features on axis 1 (the class docstring has a runnable example).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..reps import Rep, RepError, invariant_basis
from .fields import ObservableError
from .spec import ObservationSpec

__all__ = ["coordinate_blocks", "EquivariantStandardizer"]


def coordinate_blocks(rep: Rep) -> np.ndarray:
    """Label per coordinate of the finest coordinate partition that every rho(g) maps to itself.

    Coordinates i, j share a block when some rho(g)[i, j] != 0 (closed transitively). For a signed-permutation
    rep these are the coordinate orbits; for a dense rep the blocks of its common block-diagonal structure.

    Args:
        rep: any rep.

    Returns:
        (dim,) labels ``0..B-1`` in first-occurrence order.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import signed_perm
        >>> coordinate_blocks(signed_perm(cyclic(2), {"r": ([1, 0, 2], [1, 1, -1])})).tolist()
        [0, 0, 1]
    """
    d = rep.dim
    parent = np.arange(d)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if rep.is_signed_perm:
        pairs = [(i, int(j)) for p in rep.perms for i, j in enumerate(p) if i != j]
    else:
        nz = np.any(np.abs(rep.matrices()) > 1e-12, axis=0)
        pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(nz)) if i != j]
    for i, j in pairs:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([find(i) for i in range(d)], dtype=np.int64)
    _, labels = np.unique(roots, return_inverse=True)
    return labels.astype(np.int64)


def _rep_and_offset(rep_or_spec) -> tuple[Rep, np.ndarray | None]:
    if isinstance(rep_or_spec, ObservationSpec):
        return rep_or_spec.rep, (np.asarray(rep_or_spec.offset, dtype=np.float64) if rep_or_spec.is_affine
                                 else None)
    if isinstance(rep_or_spec, Rep):
        return rep_or_spec, None
    raise ObservableError(f"expected a Rep or an ObservationSpec, got {type(rep_or_spec).__name__}")


def _to_numpy(x) -> np.ndarray:
    if type(x).__module__.startswith("torch") and hasattr(x, "detach"):
        return x.detach().cpu().numpy()
    return np.asarray(x)


class EquivariantStandardizer:
    """``z = (x - mu) / s`` that commutes with the group action: ``z(g.x) = rho(g) z(x)``.

    ``mu = x0 + B B^T (mean - x0)`` (B from :func:`~morphsym.reps.invariant_basis`, x0 the spec's offset, 0
    for a Rep), so ``g.mu = mu``; ``s`` is one scale per coordinate block (:func:`coordinate_blocks`), the RMS
    deviation from ``mu`` over the block, so ``s`` acts as a scalar on each rho-invariant block. Constant
    blocks keep scale 1. Features sit on axis 1 (``(N, d)`` or ``(N, d, T, ...)``); statistics reduce over all
    other axes.

    Args:
        rep_or_spec: the features' rep or observation spec.
        mean: a saved mean (d,), to rebuild a fitted standardizer (checked to be G-fixed).
        scale: a saved scale (d,), likewise (checked constant on each block).

    Shape:
        ``fit`` / ``transform`` / ``inverse_transform``: x (N, d) or (N, d, T, ...); output like x.

    Example:
        >>> import torch
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import signed_perm
        >>> from morphsym.observables import augment
        >>> rho = signed_perm(cyclic(2), {"r": ([1, 0, 2], [1, 1, -1])})
        >>> x = torch.randn(256, 3) * torch.tensor([1.0, 30.0, 5.0]) + 2.0
        >>> sx = EquivariantStandardizer(rho).fit(x)
        >>> z = sx.transform(x)
        >>> bool((sx.transform(augment(x, rho, "r")) - augment(z, rho, "r")).abs().max() < 1e-5)
        True
    """

    def __init__(self, rep_or_spec: Rep | ObservationSpec, mean=None, scale=None):
        self.rep, self.offset = _rep_and_offset(rep_or_spec)
        self.blocks = coordinate_blocks(self.rep)
        self.mean = None if mean is None else self._checked(mean, "mean")
        self.scale = None if scale is None else self._checked(scale, "scale")
        if self.scale is not None and not np.all(self.scale > 0):
            raise ObservableError("standardizer scale must be > 0 everywhere")
        self._check_equivariant()

    def _check_equivariant(self) -> None:
        """Given statistics must keep z(g.x) = rho(g) z(x): g.mu = mu for every generator g and s constant on
        each coordinate block (else the standardized data are no longer equivariant, without any error)."""
        x0 = np.zeros(self.rep.dim) if self.offset is None else self.offset
        if self.mean is not None:
            tol = 1e-9 * (1.0 + float(np.max(np.abs(self.mean))) if self.rep.dim else 1.0)
            for g in self.rep.group.generators:
                moved = self.rep.apply(g, self.mean - x0) + x0
                err = float(np.max(np.abs(moved - self.mean))) if self.rep.dim else 0.0
                if err > tol:
                    raise ObservableError(f"standardizer mean is not fixed by element {g.name!r} (|g.mu - mu| = "
                                          f"{err:.3g}): the standardized data would not be equivariant")
        if self.scale is not None and self.rep.dim:
            lo = np.full(int(self.blocks.max()) + 1, np.inf)
            hi = np.zeros_like(lo)
            np.minimum.at(lo, self.blocks, self.scale)
            np.maximum.at(hi, self.blocks, self.scale)
            bad = np.flatnonzero(hi - lo > 1e-9 * hi)
            if bad.size:
                coords = np.flatnonzero(self.blocks == bad[0]).tolist()
                raise ObservableError(f"standardizer scale differs within the coordinate block {coords[:8]} that "
                                      f"the group mixes ({lo[bad[0]]:.6g} vs {hi[bad[0]]:.6g}): the standardized "
                                      "data would not be equivariant")

    def _checked(self, values, what: str) -> np.ndarray:
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ObservableError(f"standardizer {what} must be numbers, got {type(values).__name__}") from None
        if arr.shape != (self.rep.dim,):
            raise ObservableError(f"standardizer {what} has shape {arr.shape}, the rep has dim {self.rep.dim}")
        if not np.all(np.isfinite(arr)):
            raise ObservableError(f"standardizer {what} has non-finite entries")
        return arr

    def fit(self, x) -> EquivariantStandardizer:
        """Estimate ``mu`` and ``s`` from samples x (NumPy or torch) with features on axis 1."""
        x = _to_numpy(x)
        if x.ndim < 2 or x.shape[1] != self.rep.dim:
            raise RepError(f"data has {x.shape[1] if x.ndim > 1 else 'no'} features on axis 1, "
                           f"the rep has dim {self.rep.dim}")
        if x.shape[0] == 0:
            raise ObservableError("cannot fit a standardizer on zero samples")
        flat = np.moveaxis(x, 1, -1).reshape(-1, self.rep.dim).astype(np.float64)
        if not np.all(np.isfinite(flat)):
            raise ObservableError("cannot fit a standardizer on data with non-finite values")
        x0 = np.zeros(self.rep.dim) if self.offset is None else self.offset
        basis = invariant_basis(self.rep)
        centred = flat.mean(axis=0) - x0
        mean = x0 + (basis @ (basis.T @ centred) if basis.shape[1] else 0.0)
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below
            sq = ((flat - mean) ** 2).mean(axis=0)
        n_blocks = int(self.blocks.max()) + 1 if self.rep.dim else 0
        block_var = np.bincount(self.blocks, weights=sq, minlength=n_blocks) / np.bincount(self.blocks,
                                                                                            minlength=n_blocks)
        block_scale = np.sqrt(block_var)
        if not np.all(np.isfinite(block_scale)):
            raise ObservableError("cannot fit a standardizer: the data's variance overflows float64 (values "
                                  f"up to {float(np.max(np.abs(flat))):.3g})")
        block_scale[~(block_scale > 1e-12)] = 1.0  # constant blocks are left unscaled
        self.mean, self.scale = mean, block_scale[self.blocks]
        return self

    def _params(self, like):
        if self.mean is None or self.scale is None:
            raise ObservableError("standardizer is not fitted; call fit(x) first")
        if like.ndim < 2 or like.shape[1] != self.rep.dim:
            raise RepError(f"data of shape {tuple(like.shape)}: axis 1 must match the rep's dim {self.rep.dim}")
        shape = (1, self.rep.dim) + (1,) * (like.ndim - 2)
        if type(like).__module__.startswith("torch"):
            import torch

            return (torch.as_tensor(self.mean, dtype=like.dtype, device=like.device).reshape(shape),
                    torch.as_tensor(self.scale, dtype=like.dtype, device=like.device).reshape(shape))
        return self.mean.reshape(shape), self.scale.reshape(shape)

    def transform(self, x):
        """(x - mu) / s, for a NumPy array or torch tensor (kept on its device and dtype)."""
        mu, s = self._params(x)
        return (x - mu) / s

    def inverse_transform(self, z):
        """z * s + mu."""
        mu, s = self._params(z)
        return z * s + mu

    def to_dict(self) -> dict:
        """``{"mean": [...], "scale": [...]}`` (JSON-ready)."""
        if self.mean is None or self.scale is None:
            raise ObservableError("standardizer is not fitted; call fit(x) first")
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, rep_or_spec: Rep | ObservationSpec, d: Mapping) -> EquivariantStandardizer:
        """Inverse of :meth:`to_dict`; sizes, finiteness and positive scales are checked."""
        if not isinstance(d, Mapping) or "mean" not in d or "scale" not in d:
            raise ObservableError("standardizer state must be a mapping with keys 'mean' and 'scale'")
        return cls(rep_or_spec, mean=d["mean"], scale=d["scale"])
