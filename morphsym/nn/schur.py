"""The isotypic (Schur) form of an equivariant map, shared by the drop-in layers and the isotypic fast path.

With orthogonal changes of basis Q_in, Q_out adapted to the isotypic decompositions
(:func:`morphsym.irreps.isotypic_decomposition`), Schur's lemma makes every equivariant W block-diagonal,
Q_out^T W Q_in = (+)_psi sum_t E_t (x) A_{psi,t}. :class:`SchurMap` computes y = W x + b from a flat
coefficient vector c holding the blocks in an *orthonormal* parameterization (A_{psi,t} = c / sqrt(d_psi),
so W = sum_k c_k B_k with orthonormal B_k), without forming W or a dense nullspace basis: memory O(p^2 + r)
for reps that are copies of a p-dim sigma, O(n^2 + m^2 + r) otherwise (r = dim Hom_G <= m n), and per sample
2 p n + 2 p m multiply-adds for the changes of basis plus sum_psi d_psi T_psi K_out K_in for the blocks.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..irreps import isotypic_decomposition
from ..reps import Rep
from .constants import ExactConstantsMixin

__all__ = ["SchurMap", "block_maps", "block_products"]


class _Layout(ExactConstantsMixin, nn.Module):
    """The change of basis of one rep and its internal tensor layout.

    ``copies`` layout (rep = copies(sigma, k), sigma of dim p): internal tensors are (p, batch, k), and
    Q_sigma (p, p) maps them to the isotypic basis with one matmul. ``dense`` layout: internal tensors are
    (batch, n) and Q is the full (n, n) matrix. ``slabs``: (irrep index, d, m, row offset, K) per irrep present,
    where m is its multiplicity in sigma (dense: m = K) and K its multiplicity in the rep.
    """

    def __init__(self, rep: Rep):
        super().__init__()
        dec = isotypic_decomposition(rep)
        self.rep, self.dim = rep, rep.dim
        self.copies = dec.local is not None
        loc = dec.local if dec.local is not None else dec
        self.k = dec.n_copies
        self.p = dec.period
        self.register_constant("Q", loc.local_Q)
        self.Q_source = loc.local_Q  # float64 (p, p)
        self.Q: torch.Tensor
        self.slabs = [(ir.index, ir.dim, int(m), int(o), int(K)) for (ir, m, o), K in
                      zip(loc.components(), [K for K in dec.multiplicities if K])]
        self.decomposition = dec

    @property
    def uniform(self) -> bool:
        """True when every irrep present is 1-d, occurs once in sigma: the isotypic state is one (p, B, k) tensor."""
        return self.copies and all(d == 1 and m == 1 for _, d, m, _, _ in self.slabs)

    def to_internal(self, x: torch.Tensor) -> torch.Tensor:
        if not self.copies:
            return x
        return x.reshape(x.shape[0], self.k, self.p).permute(2, 0, 1).contiguous()

    def to_api(self, h: torch.Tensor) -> torch.Tensor:
        if not self.copies:
            return h
        return h.permute(1, 2, 0).reshape(h.shape[1], self.dim)

    def to_iso_stacked(self, h: torch.Tensor) -> torch.Tensor:
        """(p, B, k) permutation basis -> (p, B, k) isotypic basis (rows = slabs), one small matmul."""
        p, B, k = h.shape
        return (self.Q.t() @ h.reshape(p, B * k)).view(p, B, k)

    def from_iso_stacked(self, z: torch.Tensor) -> torch.Tensor:
        p, B, k = z.shape
        return (self.Q @ z.reshape(p, B * k)).view(p, B, k)

    def to_iso(self, h: torch.Tensor) -> list[torch.Tensor]:
        """Internal tensor -> one (d, batch, K) tensor per irrep present (coordinate j, batch, copy c)."""
        parts = []
        if self.copies:  # torch.split: one concatenation in backward instead of one zero-padded slice per irrep
            B = h.shape[1]
            chunks = self.to_iso_stacked(h).split([d * m for _, d, m, _, _ in self.slabs], 0)
            for (_, d, m, _, K), s in zip(self.slabs, chunks):
                s = s.view(d, m, B, self.k)
                parts.append(s.permute(0, 2, 1, 3).reshape(d, B, K) if m > 1 else s.view(d, B, K))
        else:
            B = h.shape[0]
            chunks = (h @ self.Q).split([d * K for _, d, _, _, K in self.slabs], 1)
            for (_, d, _, _, K), s in zip(self.slabs, chunks):
                parts.append(s.reshape(B, d, K).transpose(0, 1))
        return parts

    def from_iso(self, parts: list[torch.Tensor]) -> torch.Tensor:
        if self.copies:
            B = parts[0].shape[1]
            rows = []
            for (_, d, m, _, _), y in zip(self.slabs, parts):
                rows.append(y.reshape(d, B, m, self.k).permute(0, 2, 1, 3).reshape(d * m, B, self.k)
                            if m > 1 else y)
            return self.from_iso_stacked(torch.cat(rows, 0) if len(rows) > 1 else rows[0])
        B = parts[0].shape[1]
        z = torch.cat([y.transpose(0, 1).reshape(B, y.shape[0] * y.shape[2]) for y in parts], 1)  # B = 0: no -1
        return z @ self.Q.t()


def block_maps(lin: _Layout, lout: _Layout, irreps) -> list[tuple[int, int, int, int, int, int]]:
    """(irrep index, position in lin's slabs or -1, d, T, K_in, K_out) for every irrep of the output."""
    sin = {s[0]: s for s in lin.slabs}
    order = [s[0] for s in lin.slabs]
    out = []
    for i, d, _, _, Kout in lout.slabs:
        pos_in = order.index(i) if i in sin else -1
        Kin = sin[i][4] if i in sin else 0
        out.append((i, pos_in, d, irreps[i].type_index, Kin, Kout))
    return out


def block_products(lin: _Layout, lout: _Layout, maps, irreps, h: torch.Tensor, blocks: dict, endos: dict,
                   bias: torch.Tensor | None) -> torch.Tensor:
    """Internal layout of in_rep -> internal layout of out_rep through the per-irrep blocks.

    ``blocks[i]``: (T, K_out, K_in); ``endos[i]``: (T, d, d) for T > 1; ``bias``: K_out of the trivial irrep.
    Real-type irreps: one GEMM over the d coordinates, (d B, K_in) @ A^T. Complex / quaternionic ones: one GEMM
    against M = sum_t E_t (x) A_t (d K_out, d K_in), the same multiply-adds as the T separate products.
    """
    parts = lin.to_iso(h)
    B = parts[0].shape[1] if parts else h.shape[1 if lin.copies else 0]
    outs = []
    for i, pos_in, d, T, _, Kout in maps:
        if pos_in < 0:
            y = parts[0].new_zeros(d, B, Kout) if parts else h.new_zeros(d, B, Kout)
        else:
            x, A = parts[pos_in], blocks[i]
            if T == 1:
                y = x @ A[0].t()
            else:
                E = endos[i].to(A.dtype)
                M = torch.einsum("tij,tab->iajb", E, A).reshape(d * Kout, d * A.shape[2])
                y = (x.transpose(0, 1).reshape(B, d * x.shape[2]) @ M.t()).view(B, d, Kout).transpose(0, 1)
        if bias is not None and irreps[i].is_trivial:
            y = y + bias
        outs.append(y)
    return lout.from_iso(outs)


class SchurMap(ExactConstantsMixin, nn.Module):
    """y = W x + b for any orthogonal reps, W and b given by flat orthonormal coefficients (no parameters here).

    ``num_params`` = dim Hom_G(in, out) = sum_psi T_psi K_in K_out; ``bias_size`` = multiplicity of the trivial
    irrep in out_rep (the invariant vectors). Buffers (changes of basis, endomorphism bases) are not persistent.
    """

    def __init__(self, in_rep: Rep, out_rep: Rep):
        super().__init__()
        self.lin, self.lout = _Layout(in_rep), _Layout(out_rep)
        self.irreps = self.lin.decomposition.irreps
        self.maps = block_maps(self.lin, self.lout, self.irreps)
        self.in_features, self.out_features = in_rep.dim, out_rep.dim
        self._slices = []  # (irrep index, start, T, K_out, K_in, 1/sqrt(d)) of each parameter block in c
        o = 0
        for i, pos_in, d, T, Kin, Kout in self.maps:
            if pos_in < 0:
                continue
            self._slices.append((i, o, T, Kout, Kin, 1.0 / math.sqrt(d)))
            o += T * Kout * Kin
            if T > 1:
                self.register_constant(f"endo_{i}", self.irreps[i].endomorphisms)
        self.num_params = o
        triv = [K for i, _, _, _, _, K in self.maps if self.irreps[i].is_trivial]
        self.bias_size = triv[0] if triv else 0

    def blocks(self, c: torch.Tensor) -> dict:
        """The blocks A_{psi} (T, K_out, K_in) as scaled views of the flat coefficients ``c`` (r,)."""
        return {i: c[o:o + T * Ko * Ki].view(T, Ko, Ki) * s if s != 1.0 else c[o:o + T * Ko * Ki].view(T, Ko, Ki)
                for i, o, T, Ko, Ki, s in self._slices}

    def _endos(self) -> dict:
        return {i: getattr(self, f"endo_{i}") for i, _, T, *_ in self._slices if T > 1}

    def forward(self, x: torch.Tensor, c: torch.Tensor, cb: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n) -> (B, m): W x + b with W from ``c`` (r,) and b from ``cb`` (bias_size,) or None."""
        h = self.lin.to_internal(x)
        y = block_products(self.lin, self.lout, self.maps, self.irreps, h, self.blocks(c), self._endos(), cb)
        return self.lout.to_api(y)

    def dense(self, c: torch.Tensor) -> torch.Tensor:
        """W (m, n) from ``c``, by mapping the identity (n samples: about n times a sample's cost, no O(n^3))."""
        eye = torch.eye(self.in_features, dtype=c.dtype, device=c.device)
        return self.forward(eye, c).t()

    def bias_vector(self, cb: torch.Tensor) -> torch.Tensor:
        """b (m,) = Q_out[:, trivial] cb: the invariant vector with coefficients ``cb``."""
        zero_x = cb.new_zeros((1, self.in_features))
        zero_c = cb.new_zeros((self.num_params,))
        return self.forward(zero_x, zero_c, cb)[0]

    def stored_bytes(self) -> int:
        """Bytes of the buffers (changes of basis and endomorphism bases)."""
        return sum(b.numel() * b.element_size() for b in self.buffers())
