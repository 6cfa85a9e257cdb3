"""Coordinates of a representation in its isotypic basis, grouped by irrep copy (shared by the head and batch norm).

With the isotypic decomposition rho = (+)_psi psi (x) R^{K_psi} (:func:`morphsym.irreps.isotypic_decomposition`),
x = Q z and the coordinates of irrep psi form a (d_psi, K_psi) matrix Z_psi whose column c is copy c of psi:
rho(g) acts as Z_psi -> psi(g) Z_psi, so every column transforms on its own by the orthogonal psi(g). For
rho = copies(sigma, k) only sigma's (p x p) change of basis is applied (one small matmul per sample and copy).
"""

from __future__ import annotations

import torch
from torch import nn

from ..irreps import RealIrrep, isotypic_decomposition
from ..reps import Rep
from .inputs import check_input

__all__ = ["IsotypicCoordinates"]


class IsotypicCoordinates(nn.Module):
    """x (..., dim) <-> [Z_psi (..., d_psi, K_psi) for each irrep psi present], an orthogonal change of basis.

    Args:
        rep: the rep of x.

    Shape:
        forward: x (..., rep.dim) -> one (..., d_psi, K_psi) tensor per irrep present (``irreps``,
        ``multiplicities``); :meth:`inverse` maps them back.
    """

    def __init__(self, rep: Rep):
        super().__init__()
        if not isinstance(rep, Rep):
            raise TypeError(f"expected a morphsym.reps.Rep, got {type(rep).__name__}")
        dec = isotypic_decomposition(rep)
        self.rep, self.dim = rep, rep.dim
        self.copies = dec.local is not None
        loc = dec.local if dec.local is not None else dec
        self.k, self.p = dec.n_copies, dec.period
        # float64 (cast to the input's dtype on use), so .double() modules are exact to float64 round-off
        self.register_buffer("Q", torch.as_tensor(loc.local_Q, dtype=torch.float64), persistent=False)
        self.Q: torch.Tensor
        # per irrep present: (irrep, d, multiplicity in sigma (or in rep when dense), multiplicity K in rep)
        present = [int(K) for K in dec.multiplicities if K]
        self.slabs: list[tuple[RealIrrep, int, int, int]] = [
            (ir, ir.dim, int(m), K) for (ir, m, _), K in zip(loc.components(), present)]

    @property
    def irreps(self) -> list[RealIrrep]:
        return [s[0] for s in self.slabs]

    @property
    def multiplicities(self) -> list[int]:
        return [s[3] for s in self.slabs]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """x (..., dim) -> one (..., d, K) tensor per irrep present (coordinate j, copy c)."""
        check_input("IsotypicCoordinates", x, self.dim, None, what="rep.dim")
        lead = x.shape[:-1]
        x = x.reshape(-1, self.dim)
        B = x.shape[0]
        Q = self.Q.to(x.dtype)
        if self.copies:
            z = x.reshape(B, self.k, self.p) @ Q  # (B, k, p) isotypic coordinates of each copy of sigma
            chunks = z.split([d * m for _, d, m, _ in self.slabs], dim=2)
            # sigma's column j * m + c_local, global copy c = c_local * k + copy
            parts = [s.reshape(B, self.k, d, m).permute(0, 2, 3, 1).reshape(B, d, K)
                     for (_, d, m, K), s in zip(self.slabs, chunks)]
        else:
            chunks = (x @ Q).split([d * K for _, d, _, K in self.slabs], dim=1)
            parts = [s.reshape(B, d, K) for (_, d, _, K), s in zip(self.slabs, chunks)]
        return [p.reshape(*lead, *p.shape[1:]) for p in parts]

    def inverse(self, parts: list[torch.Tensor]) -> torch.Tensor:
        """The inverse of :meth:`forward`: per-irrep (..., d, K) tensors -> x (..., dim)."""
        if len(parts) != len(self.slabs):
            raise ValueError(f"expected {len(self.slabs)} irrep blocks, got {len(parts)}")
        lead = parts[0].shape[:-2]
        Q = self.Q.to(parts[0].dtype)
        # the batch size as -1, not a Python int, so that torch.jit.trace keeps it dynamic
        if self.copies:
            cols = [y.reshape(-1, d, m, self.k).permute(0, 3, 1, 2).reshape(-1, self.k, d * m)
                    for (_, d, m, _), y in zip(self.slabs, parts)]
            x = (torch.cat(cols, dim=2) @ Q.t()).reshape(-1, self.dim)
        else:
            z = torch.cat([y.reshape(-1, d * K) for (_, d, _, K), y in zip(self.slabs, parts)], dim=1)
            x = z @ Q.t()
        return x.reshape(*lead, self.dim)
