"""Equivariant layers computed block-diagonally in the isotypic basis (Schur's lemma).

With orthogonal changes of basis Q_in, Q_out adapted to the isotypic decompositions
(:func:`morphsym.irreps.isotypic_decomposition`), every equivariant W reads

    Q_out^T W Q_in = (+)_psi  sum_t E_t (x) A_{psi,t},   A_{psi,t} of shape (k_out,psi, k_in,psi),

one block per irrep psi (E_t: a basis of End_G(psi), T_psi = 1, 2 or 4 terms). The parameters are the
blocks A (their count is dim Hom_G = sum_psi T_psi k_in k_out) and the bias lives on the trivial block.

Cost model, for rho = regular(G) * k of width n = k |G| (the hidden layers of an EMLP):
dense W costs n^2 multiply-adds per sample; the blocks cost sum_psi d_psi T_psi (m_psi k)^2 with
m_psi = d_psi / T_psi, i.e. n^2 / |G| for abelian groups with real 1-d irreps (C2, K4, C2^3). The change of
basis before and after each block product, needed because pointwise activations act in the permutation
basis, is one (|G| x |G|) matmul on a (|G|, batch * k) view: 2 |G| n per sample each way.
Hidden activations are kept internally in a (|G|, batch, k) layout (element-major) so that every step is
a contiguous matmul / bmm; the layout is converted back to (batch, n) only at the network's edges.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..reps import Rep, hom_dim, regular
from . import init as _init
from .basis import check_same_group
from .constants import ExactConstantsMixin
from .fingerprint import FingerprintMixin
from .inputs import EquivariantShapeError, check_input
from .linear import MEMORY_CHECK_MIN_ENTRIES, EquivariantLinear, check_positive_int
from .memory import check_fits, format_bytes
from .models import EMLP, EVAL_BLOCKS, ModelError, make_activation, register_model, regular_copies
from .planner import EMLP_PATHS, emlp_basis, emlp_path
from .schur import _Layout, block_maps, block_products

__all__ = ["IsotypicLinear", "IsotypicEMLP", "NotEquivariantError", "choose_basis", "make_emlp", "DEFAULT_BATCH",
           "EXPAND_MAX_ENTRIES"]


class NotEquivariantError(ValueError):
    """Raised when a dense weight loaded into an isotypic layer is not equivariant."""


def _is_regular_copies(layout: _Layout) -> bool:
    G = layout.rep.group
    if layout.p != len(G) or not layout.rep.is_signed_perm:
        return False
    reg = regular(G)
    return bool(np.array_equal(layout.rep.perms[:, :layout.p], reg.perms)
                and np.all(layout.rep.signs[:, :layout.p] == 1))


def _period_dim(rep: Rep) -> int:
    """Dimension of sigma when rep = copies(sigma, k), else rep.dim (the size of its change of basis)."""
    from ..irreps import _copies_of

    cs = _copies_of(rep)
    return rep.dim if cs is None else cs[0].dim


#: IsotypicLinear keeps the constants of its differentiable dense expansion (:meth:`IsotypicLinear.expanded_weight`)
#: when they have at most this many entries (p_out p_in R: copies of small reps, or small dense reps)
EXPAND_MAX_ENTRIES = 1 << 21


class IsotypicLinear(FingerprintMixin, ExactConstantsMixin, nn.Module):
    """y = W x + b with W rho_in(g) = rho_out(g) W, computed as per-irrep block products.

    Same function class and parameter count as :class:`~morphsym.nn.EquivariantLinear` (dim Hom_G(in, out)
    weights plus the invariant bias); acts on the last dimension like ``nn.Linear``. Parameters: ``blocks``
    (one stacked (|G|, k_out, k_in) tensor in the uniform case, else ``block_<i>`` of shape (T, k_out, k_in)
    for irrep i) and ``bias`` (k_out of the trivial irrep).

    Args:
        in_rep: the input rep (any orthogonal rep).
        out_rep: the output rep, of the same group.
        bias: learn an invariant bias.

    Shape:
        input (..., in_rep.dim); output (..., out_rep.dim).
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, bias: bool = True):
        super().__init__()
        check_same_group(in_rep, out_rep)
        self.in_rep, self.out_rep = in_rep, out_rep
        self.in_features, self.out_features = in_rep.dim, out_rep.dim
        if in_rep.dim * out_rep.dim >= MEMORY_CHECK_MIN_ENTRIES:
            r = hom_dim(in_rep, out_rep)
            p_in, p_out = (_period_dim(rep) for rep in (in_rep, out_rep))
            q = 12 * (p_in ** 2 + p_out ** 2)
            check_fits(f"IsotypicLinear {in_rep.dim} -> {out_rep.dim} ({in_rep.group.name})", 8 * r + q,
                       f"{r} block coefficients and gradients {format_bytes(8 * r)}, changes of basis "
                       f"{format_bytes(q)}", "use fewer copies, or order a wide rep as copies of a small one")
        self.lin, self.lout = _Layout(in_rep), _Layout(out_rep)
        irreps = self.lin.decomposition.irreps
        self.irreps = irreps
        self.uniform = (self.lin.uniform and self.lout.uniform
                        and [s[0] for s in self.lin.slabs] == [s[0] for s in self.lout.slabs])
        # (irrep index, position in in-slabs or -1, d, T, K_in, K_out) per out slab
        self._maps = block_maps(self.lin, self.lout, irreps)
        if self.uniform:
            kin, kout = self.lin.k, self.lout.k
            self.blocks = nn.Parameter(torch.empty(len(self._maps), kout, kin))
        else:
            for i, pos_in, _, T, Kin, Kout in self._maps:
                if pos_in >= 0:
                    self.register_parameter(f"block_{i}", nn.Parameter(torch.empty(T, Kout, Kin)))
                    if T > 1:
                        self.register_constant(f"endo_{i}", irreps[i].endomorphisms)
        triv = [K for i, _, _, _, _, K in self._maps if irreps[i].is_trivial]
        self.bias = nn.Parameter(torch.zeros(triv[0])) if bias and triv else None
        self.num_params = sum(T * Kin * Kout for _, pin, _, T, Kin, Kout in self._maps if pin >= 0)
        self.num_bias_params = 0 if self.bias is None else int(self.bias.numel())
        self._regular_in_out = _is_regular_copies(self.lin) and _is_regular_copies(self.lout)
        R = sum(T * s_o[2] * self.lin.slabs[pin][2] for (i, pin, _, T, _, _), s_o in zip(self._maps, self.lout.slabs)
                if pin >= 0)
        self.expandable = self.lout.p * self.lin.p * R <= EXPAND_MAX_ENTRIES
        if self.expandable:
            self._expansion_constants()
        self.reset_parameters()

    def _fingerprint_reps(self) -> dict:
        return {"in_rep": self.in_rep, "out_rep": self.out_rep}

    def _param_tensors_first(self) -> torch.Tensor:
        return next(v for v in self._parameters.values() if v is not None)

    def _param_dtype(self) -> torch.dtype | None:
        """The dtype of the blocks (None for a map with no parameters: Hom_G = 0 and no bias)."""
        p = next((v for v in self._parameters.values() if v is not None), None)
        return None if p is None else p.dtype

    # ------------------------------------------------------------------ parameters
    def _block(self, i: int) -> torch.Tensor:
        return getattr(self, f"block_{i}")

    @property
    def hom_dim(self) -> int:
        return hom_dim(self.in_rep, self.out_rep)

    def reset_parameters(self, mode: str = "fan_in", nonlinearity: str = "relu", std: float | None = None) -> None:
        """The orbit layer's rule (supp. D.2, :meth:`EquivariantLinear.reset_parameters`), bias 0.

        Between copies of the regular rep every entry orbit has |G| elements, the orbit rule is an isotropic
        Gaussian on Hom_G and equals N(0, 1 / (gamma T k)) per block entry (k = k_in for fan_in, k_out for
        fan_out); for other signed-permutation reps an orbit-basis weight is sampled and projected onto the
        blocks. For any other rep the orbit layer's basis is orthonormal (EquivariantLinear's isotypic path),
        so its rule is the isotropic Gaussian with Var = s^2, s = sqrt(m / (r gamma)) (fan_in) per orthonormal
        coordinate: s^2 / d_psi per block entry (a block entry's basis element has squared norm d_psi).
        """
        if mode not in _init.MODES:
            raise _init.InitError(f"unknown init mode {mode!r}; use one of {_init.MODES}")
        g = _init.gamma(nonlinearity)
        signed = self.in_rep.is_signed_perm and self.out_rep.is_signed_perm
        if signed and not (self._regular_in_out and std is None):
            ref = EquivariantLinear(self.in_rep, self.out_rep, bias=False)
            ref.reset_parameters(mode=mode, nonlinearity=nonlinearity, std=std)
            with torch.no_grad():
                self.load_dense(ref.weight.detach().double())
        else:
            s_orth = std if std is not None else _init.equivariant_std(
                self.out_features, self.in_features, float(self.num_params), mode, nonlinearity)
            with torch.no_grad():
                for j, (i, pos_in, d, T, Kin, Kout) in enumerate(self._maps):
                    if pos_in < 0:
                        continue
                    if signed:  # regular copies, orbit rule
                        s = std if std is not None else 1.0 / math.sqrt(g * T * (Kin if mode == "fan_in" else Kout))
                    else:
                        s = s_orth / math.sqrt(d)
                    (self.blocks[j] if self.uniform else self._block(i)).normal_(0.0, s)
        if self.bias is not None:
            with torch.no_grad():
                self.bias.zero_()

    # ------------------------------------------------------------------ forward
    def forward_internal(self, h: torch.Tensor) -> torch.Tensor:
        """Internal layout of in_rep -> internal layout of out_rep (see ``_Layout``)."""
        if self.uniform:
            z = self.lin.to_iso_stacked(h)
            w = self.blocks.transpose(1, 2)
            if self.bias is not None:
                b = F.pad(self.bias.view(1, 1, -1), (0, 0, 0, 0, 0, w.shape[0] - 1))
                y = torch.baddbmm(b, z, w)
            else:
                y = torch.bmm(z, w)
            return self.lout.from_iso_stacked(y)
        return block_products(self.lin, self.lout, self._maps, self.irreps, h,
                              {i: self._block(i) for i, pin, *_ in self._maps if pin >= 0},
                              {i: getattr(self, f"endo_{i}") for i, pin, _, T, *_ in self._maps if pin >= 0 and T > 1},
                              self.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_input("IsotypicLinear", x, self.in_features, self._param_dtype())
        lead = x.shape[:-1]
        h = self.lin.to_internal(x.reshape(-1, self.in_features))
        return self.lout.to_api(self.forward_internal(h)).reshape(*lead, self.out_features)

    # ------------------------------------------------------------------ dense expansion (differentiable)
    def _expansion_constants(self) -> None:
        """S (U, R) and the index J (p_out p_in,) with W[(g, h)] = (S @ A)[J[g, h]] (see :meth:`expanded_weight`).

        Per side, P_psi[q, j, mu] = Q[q, offset + j m + mu] (q a coordinate of sigma, j one of psi, mu a copy of
        psi in sigma); S[(g, h), (psi, t, mu_o, mu_i)] = sum_{i,j} P^out_psi[g, i, mu_o] E_t[i, j] P^in_psi[h, j, mu_i],
        of which only the U distinct rows are kept (between regular reps W is a group convolution: U = |G|).
        Built once in float64 and kept exact under dtype moves.
        """
        po, pi = self.lout.p, self.lin.p
        cols, order = [], []
        for i, pos_in, d, T, _, _ in self._maps:
            if pos_in < 0:
                continue
            _, _, mo, oo, _ = next(s for s in self.lout.slabs if s[0] == i)
            _, _, mi, oi, _ = self.lin.slabs[pos_in]
            Po = self.lout.Q_source[:, oo:oo + d * mo].reshape(po, d, mo)
            Pi = self.lin.Q_source[:, oi:oi + d * mi].reshape(pi, d, mi)
            E = np.asarray(self.irreps[i].endomorphisms, dtype=np.float64)[:T]
            cols.append(np.einsum("gim,tij,hjn->ghtmn", Po, E, Pi).reshape(po * pi, T * mo * mi))
            order.append((i, T, mo, mi))
        self._expand_order = order
        S = np.concatenate(cols, 1) if cols else np.zeros((po * pi, 0))
        _, first, inverse = np.unique(np.round(S, 12), axis=0, return_index=True, return_inverse=True)
        self.register_constant("expand_S", S[first])
        self.expand_S: torch.Tensor
        self._expand_shape = (len(first), S.shape[1])  # Python ints: no tensor-sized branch under torch.jit.trace
        self._expand_index = torch.as_tensor(inverse.reshape(-1), dtype=torch.long)  # moved on use, not a buffer
        triv = [s for s in self.lout.slabs if self.irreps[s[0]].is_trivial]
        if self.bias is not None and triv:
            _, _, m0, o0, _ = triv[0]
            self.register_constant("expand_bias", self.lout.Q_source[:, o0:o0 + m0].T)  # (m0, p_out)
            self.expand_bias: torch.Tensor
            self._expand_bias_rows = m0

    def _stacked_blocks(self) -> torch.Tensor:
        """The blocks as one (R, k_out k_in) matrix, rows (psi, t, mu_o, mu_i) as in ``expand_S``."""
        ko, ki = self.lout.k, self.lin.k
        if self.uniform:
            return self.blocks.reshape(self.blocks.shape[0], ko * ki)
        parts = []
        for i, T, mo, mi in self._expand_order:
            A = self._block(i)
            if mo > 1 or mi > 1:
                A = A.view(T, mo, ko, mi, ki).permute(0, 1, 3, 2, 4)
            parts.append(A.reshape(T * mo * mi, ko * ki))
        return torch.cat(parts, 0) if len(parts) > 1 else parts[0]

    def expanded_weight(self, element_major: tuple[bool, bool] = (False, False)
                        ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(W (m, n), b (m,)) in the parameters' dtype, differentiable in the blocks: W = sum_r A_r (x) S_r.

        With rep = copies(sigma, k), W[(a, g), (b, h)] = sum_r A_r[a, b] S_r[g, h]: one GEMM (U, R) @ (R, k_out k_in),
        one gather of its U rows into the p_out p_in blocks and one transpose. ``element_major`` (rows, columns):
        order that side's coordinates (g, a) (coordinate of sigma first) instead of the rep's (a, g); the
        transpose then moves runs of k_in contiguous values (the dense path's internal layout).
        """
        if not self.expandable:
            raise EquivariantShapeError(f"{self.in_features} -> {self.out_features}: the expansion constants would "
                                        f"exceed {EXPAND_MAX_ENTRIES} entries; use dense_weight()")
        ko, ki, po, pi = self.lout.k, self.lin.k, self.lout.p, self.lin.p
        S = self.expand_S
        rows_e, cols_e = element_major
        U, R = self._expand_shape
        if R == 0:
            W = S.new_zeros(self.out_features, self.in_features, dtype=self._param_dtype())
        else:
            A = self._stacked_blocks()
            B = S.to(A.dtype) @ A
            if U != po * pi:
                if self._expand_index.device != B.device:
                    self._expand_index = self._expand_index.to(B.device)
                B = B.index_select(0, self._expand_index)
            W = B.view(po, pi, ko, ki)
            perm = (0 if rows_e else 2, 2 if rows_e else 0, 1 if cols_e else 3, 3 if cols_e else 1)
            if perm != (0, 1, 2, 3) and not (ko == 1 and ki == 1):
                W = W.permute(*perm)
            W = W.reshape(self.out_features, self.in_features)
        b = None
        if self.bias is not None and hasattr(self, "expand_bias"):
            m0 = self._expand_bias_rows
            eb = self.expand_bias.to(self.bias.dtype)
            b = (eb.t() @ self.bias.view(m0, ko)) if rows_e else (self.bias.view(m0, ko).t() @ eb)
            b = b.reshape(self.out_features)
        return W, b

    # ------------------------------------------------------------------ dense <-> blocks
    def _block_list(self):
        """(irrep index, A (T, K_out, K_in)) for every parameter block."""
        if self.uniform:
            return [(m[0], self.blocks[j:j + 1]) for j, m in enumerate(self._maps)]
        return [(i, self._block(i)) for i, pin, *_ in self._maps if pin >= 0]

    def _cols(self, layout: _Layout, i: int) -> np.ndarray:
        dec = layout.decomposition
        d, K, o = dec.irreps[i].dim, int(dec.multiplicities[i]), int(dec.offsets[i])
        return np.arange(o, o + d * K)

    def dense_weight(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(W (m, n), b (m,)) in the permutation bases, float64: W = Q_out (+)_psi sum_t E_t (x) A_t Q_in^T."""
        Qi = torch.as_tensor(self.lin.decomposition.Q)
        Qo = torch.as_tensor(self.lout.decomposition.Q)
        W = torch.zeros(self.out_features, self.in_features, dtype=torch.float64)
        for i, A in self._block_list():
            E = torch.as_tensor(self.irreps[i].endomorphisms)
            M = sum(torch.kron(E[t], A[t].detach().double().cpu()) for t in range(A.shape[0]))
            W += Qo[:, self._cols(self.lout, i)] @ M @ Qi[:, self._cols(self.lin, i)].t()
        b = None
        if self.bias is not None:
            b = Qo[:, self._cols(self.lout, 0)] @ self.bias.detach().double().cpu()
        return W, b

    @torch.no_grad()
    def load_dense(self, weight: torch.Tensor, bias: torch.Tensor | None = None, rtol: float = 1e-5) -> None:
        """Set the blocks from a dense equivariant weight (m, n) (and invariant bias): A_t = <E_t, M>_F / d.

        Raises :class:`NotEquivariantError` if ``weight`` (or ``bias``) is not equivariant within ``rtol``.
        """
        W = torch.as_tensor(weight).detach().double().cpu()
        if W.shape != (self.out_features, self.in_features):
            raise EquivariantShapeError(f"dense weight must have shape {(self.out_features, self.in_features)}, "
                                        f"got {tuple(W.shape)}")
        Qi = torch.as_tensor(self.lin.decomposition.Q)
        Qo = torch.as_tensor(self.lout.decomposition.Q)
        for i, A in self._block_list():
            d = self.irreps[i].dim
            E = torch.as_tensor(self.irreps[i].endomorphisms)
            M = Qo[:, self._cols(self.lout, i)].t() @ W @ Qi[:, self._cols(self.lin, i)]
            M = M.reshape(d, A.shape[1], d, A.shape[2])
            A.copy_(torch.einsum("tij,iajb->tab", E, M) / d)
        W_back, _ = self.dense_weight()
        scale = max(float(W.norm()), 1e-12)
        if float((W_back - W).norm()) > rtol * scale:
            raise NotEquivariantError(f"dense weight is not G-equivariant: relative residual "
                                      f"{float((W_back - W).norm()) / scale:.2e} after projection onto Hom_G")
        if bias is not None:
            if self.bias is None:
                raise EquivariantShapeError("this IsotypicLinear has no bias (or out_rep has no invariant vectors)")
            bvec = torch.as_tensor(bias).detach().double().cpu()
            Qt = Qo[:, self._cols(self.lout, 0)]
            coef = Qt.t() @ bvec
            if float((Qt @ coef - bvec).norm()) > rtol * max(float(bvec.norm()), 1e-12):
                raise NotEquivariantError("bias is not invariant under out_rep")
            self.bias.copy_(coef.to(self.bias.dtype))

    @classmethod
    def from_linear(cls, layer: EquivariantLinear) -> IsotypicLinear:
        """An IsotypicLinear computing exactly the same function as an orbit-basis EquivariantLinear."""
        out = cls(layer.in_rep, layer.out_rep, bias=layer.bias is not None)
        with torch.no_grad():
            w, b = layer.expanded()
            out.load_dense(w, b)
        return out

    def extra_repr(self) -> str:
        return (f"{self.in_features} -> {self.out_features}, group={self.in_rep.group.name}, params={self.num_params}"
                f", uniform={self.uniform}, bias={self.bias is not None}")


class _CachedExpansion(torch.autograd.Function):
    """The folded (W, b) of every layer as outputs of the parameters: forward returns the cache, backward
    differentiates the expansion (``expand()``) at the same parameters."""

    @staticmethod
    def forward(ctx, expand, folded, n_params, *params):
        ctx.expand = expand
        ctx.save_for_backward(*params)
        out = []
        for w, b in folded:
            out.append(w.view_as(w))
            out.append(b.view_as(b) if b is not None else w.new_zeros(0))
        return tuple(out)

    @staticmethod
    def backward(ctx, *grads):
        params = ctx.saved_tensors
        with torch.enable_grad():
            outs, gouts = [], []
            for k, (w, b) in enumerate(ctx.expand()):
                for t, g in ((w, grads[2 * k]), (b, grads[2 * k + 1])):
                    if t is not None and g is not None:
                        outs.append(t)
                        gouts.append(g)
            want = [p for p in params if p.requires_grad]
            got = iter(torch.autograd.grad(outs, want, gouts, allow_unused=True))
        return (None, None, None) + tuple(next(got) if p.requires_grad else None for p in params)


class IsotypicEMLP(FingerprintMixin, nn.Module):
    """The EMLP of :class:`~morphsym.nn.EMLP` (in_rep -> (regular(G) * hidden_copies, sigma) x num_layers ->
    out_rep) with every map an :class:`IsotypicLinear`; hidden activations stay in the internal
    (|G|, batch, copies) layout, where the pointwise sigma is applied in the permutation basis.
    :meth:`from_emlp` copies an orbit-basis EMLP's function exactly.

    Args:
        in_rep: the input rep.
        out_rep: the output rep.
        hidden_copies: copies of the regular rep per hidden layer.
        num_layers: the number of hidden layers.
        activation: a pointwise activation name.

    Shape:
        input (..., in_rep.dim); output (..., out_rep.dim).
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, hidden_copies: int, num_layers: int, activation: str = "relu",
                 path: str = "auto", threads: int | None = None):
        super().__init__()
        check_same_group(in_rep, out_rep)
        hidden_copies = check_positive_int("hidden_copies", hidden_copies)
        if isinstance(num_layers, bool) or not isinstance(num_layers, int) or num_layers < 0:
            raise ModelError(f"num_layers (number of hidden layers) must be an integer >= 0, got {num_layers!r}")
        self.in_rep, self.out_rep, self.group = in_rep, out_rep, in_rep.group
        self.hidden_copies, self.num_layers = hidden_copies, num_layers
        self.hidden_rep = regular(in_rep.group) * hidden_copies
        self.activation_name = str(activation).lower()
        self.act = make_activation(self.activation_name)
        chain = [in_rep] + [self.hidden_rep] * num_layers + [out_rep]
        self.linears = nn.ModuleList([IsotypicLinear(a, b) for a, b in zip(chain[:-1], chain[1:])])
        self.path = path
        self.threads = None if threads is None else check_positive_int("threads", threads)
        self._fold: list[tuple[torch.Tensor, torch.Tensor | None]] | None = None
        self._fold_key: tuple | None = None
        self._plans: dict = {}  # (rows, gradient needed, dtype, device) -> path: the planner asked once per key
        self.reset_parameters()

    @property
    def layers(self) -> list[IsotypicLinear]:
        """The linear maps in order (hidden layers then the output layer)."""
        return cast(list[IsotypicLinear], list(self.linears))

    def _fingerprint_reps(self) -> dict:
        return {"in_rep": self.in_rep, "hidden_rep": self.hidden_rep, "out_rep": self.out_rep}

    @property
    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def reset_parameters(self, mode: str = "fan_in", std: float | None = None) -> None:
        """As :meth:`EMLP.reset_parameters`: gamma of the nonlinearity feeding each layer (1 for the first)."""
        for k, lin in enumerate(self.layers):
            nonlin = "linear" if k == 0 else self.activation_name
            lin.reset_parameters(mode=mode, nonlinearity=nonlin if nonlin in _init.GAMMA else "linear", std=std)

    @property
    def path(self) -> str:
        """"auto" (the planner's choice per call, :func:`morphsym.nn.planner.emlp_path`), "blocks" or "dense"."""
        return self._path

    @path.setter
    def path(self, value: str) -> None:
        if value not in EMLP_PATHS:
            raise ModelError(f"unknown path {value!r}; use one of {EMLP_PATHS}")
        self._path = value

    def _param_tensors(self) -> list[torch.Tensor]:
        return [p for lin in self.linears for p in lin._parameters.values() if p is not None]

    def _needs_grad(self) -> bool:
        return torch.is_grad_enabled() and any(p.requires_grad for p in self._param_tensors())

    def chosen_path(self, rows: int) -> str:
        """The path a call on ``rows`` samples runs: ``path`` if set, else the planner's (shapes, group, dtype,
        device, mode, ``threads`` given at construction or torch's count: never the machine's load)."""
        return self.chosen_path_for(rows)

    def chosen_path_for(self, rows: int, training: bool | None = None) -> str:
        """The path of a call on ``rows`` samples with (``training=True``: train mode, gradients) or without a
        gradient step (``False``: inference); None: as the module is now."""
        if self._path != "auto":
            return self._path
        training = (self.training and self._needs_grad()) if training is None else bool(training)
        key = (rows, training)  # dtype and device: the plans are dropped on every move (_apply)
        path = self._plans.get(key)
        if path is None:
            if len(self._plans) >= 4096:  # many distinct batch sizes: start over rather than grow without bound
                self._plans.clear()
            p = self.layers[0]._param_tensors_first()
            path = self._plans[key] = emlp_path(
                self.group, self.in_rep.dim, self.hidden_rep.dim, self.out_rep.dim, self.num_layers, int(rows),
                training=training, dtype=p.dtype, device=p.device, threads=self.threads,
                expandable=all(lin.expandable for lin in self.layers))
        return path

    def _fold_key_now(self) -> tuple:
        """Identity, version counter and storage of every parameter (dtype and device moves clear the fold), and
        whether inference mode is on (its tensors cannot be used by autograd outside it)."""
        return (torch.is_inference_mode_enabled(),) + tuple((id(p), p._version, p.data_ptr())
                                                            for p in self._param_tensors())

    def folded(self) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        """The layers' dense (W, b), expanded once (:meth:`IsotypicLinear.expanded_weight`) and cached until a
        parameter changes (version counter, storage), ``train()`` or a device / dtype move."""
        key = self._fold_key_now()
        fold = self._fold
        if fold is None or self._fold_key != key:
            with torch.no_grad():
                fold = self._dense_weights()
            self._fold, self._fold_key = fold, key
        return fold

    def clear_cache(self) -> None:
        """Drop the folded weights (needed only after edits through ``.data``, which bypass versioning)."""
        self._fold = None
        self._fold_key = None

    def train(self, mode: bool = True):
        self.clear_cache()
        return super().train(mode)

    def _apply(self, fn, *args, **kwargs):
        self.clear_cache()
        self._plans = {}
        return super()._apply(fn, *args, **kwargs)

    def _dense_weights(self) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        """Every layer's (W, b), hidden coordinates element-major (the network's input and output as the reps')."""
        layers = self.layers
        last = len(layers) - 1
        return [lin.expanded_weight((k < last, k > 0)) for k, lin in enumerate(layers)]

    def _forward_dense(self, x: torch.Tensor, grad: bool) -> torch.Tensor:
        """The network as dense F.linear maps: W expanded from the blocks per call (differentiable) or, when no
        gradient reaches the parameters (``grad`` False), folded once and cached."""
        if torch.jit.is_tracing():  # native ops only, nothing frozen as a constant (as EquivariantLinear)
            weights = self._dense_weights()
        elif not grad:
            try:
                weights = self.folded()
            except RuntimeError:  # parameters without storage (batched by torch.func.vmap): expand afresh
                weights = self._dense_weights()
        elif self.training:
            weights = self._dense_weights()
        else:  # eval mode with gradients: the cached fold, its backward through the expansion
            params = self._param_tensors()
            flat = _CachedExpansion.apply(self._dense_weights, self.folded(), len(params), *params)
            weights = [(flat[2 * k], flat[2 * k + 1] if lin.bias is not None else None)
                       for k, lin in enumerate(self.layers)]
        h = x
        last = len(weights) - 1
        for k, (w, b) in enumerate(weights):
            h = F.linear(h, w, b)
            if k < last:
                h = self.act(h)
        return h

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        linears = self.layers
        check_input("IsotypicEMLP", x, self.in_rep.dim, linears[0]._param_dtype())
        grad = self._needs_grad()
        if torch.jit.is_tracing():  # one shape-generic graph: the block path unless a path is set
            path = "blocks" if self._path == "auto" else self._path
        else:
            path = self.chosen_path_for(x.numel() // max(self.in_rep.dim, 1), self.training and grad)
        if path == "dense":
            return self._forward_dense(x, grad)
        lead = x.shape[:-1]
        first, last = linears[0], linears[-1]
        x2 = x.reshape(-1, self.in_rep.dim)
        if self._edges_dense():
            return self._forward_edges_dense(x2).reshape(*lead, self.out_rep.dim)
        h = first.lin.to_internal(x2)
        for k, lin in enumerate(linears):
            h = lin.forward_internal(h)
            if k < len(linears) - 1:
                h = self.act(h)
        return last.lout.to_api(h).reshape(*lead, self.out_rep.dim)

    def _edges_dense(self) -> bool:
        """Whether the block path runs its first and last maps as dense products into and out of the internal
        (|G|, batch, copies) layout (hidden layers between copies of the regular rep, both edges expandable)."""
        first, last = self.layers[0], self.layers[-1]
        return bool(self.num_layers >= 1 and first.expandable and last.expandable and first.lout.copies
                and last.lin.copies)

    def _forward_edges_dense(self, x: torch.Tensor) -> torch.Tensor:
        """Block path with dense edges: h_1[g] = x W_1[g]^T + b_1[g] as one batched product over g (straight into
        the internal layout, no change of basis of the input), block products between hidden layers, and
        y = sum_g h_L[g] W_L[:, g]^T + b_L (one batched product and a sum over g)."""
        layers = self.layers
        first, last = layers[0], layers[-1]
        p, k = first.lout.p, first.lout.k
        w1, b1 = first.expanded_weight((True, False))
        w1 = w1.view(p, k, -1).transpose(1, 2)
        xb = x.unsqueeze(0).expand(p, -1, -1)
        h = torch.bmm(xb, w1) if b1 is None else torch.baddbmm(b1.view(p, 1, k), xb, w1)
        for lin in layers[1:-1]:
            h = lin.forward_internal(self.act(h))
        wl, bl = last.expanded_weight((False, True))
        y = torch.bmm(self.act(h), wl.view(-1, p, k).permute(1, 2, 0)).sum(0)
        return y if bl is None else y + bl

    @classmethod
    def from_emlp(cls, emlp: EMLP) -> IsotypicEMLP:
        """An IsotypicEMLP computing exactly the same function as an orbit-basis EMLP."""
        out = cls(emlp.in_rep, emlp.out_rep, emlp.hidden_copies, emlp.num_layers, emlp.activation_name)
        with torch.no_grad():
            for src, dst in zip(emlp.layers, out.layers):
                assert isinstance(src, EquivariantLinear)  # every map of an EMLP is one
                w, b = src.expanded()
                dst.load_dense(w, b)
        return out


#: the training batch assumed when ``choose_basis`` / ``make_emlp`` are not told one (the CoM experiment's)
DEFAULT_BATCH = 256


def choose_basis(in_rep: Rep, hidden_copies: int, out_rep: Rep | None = None, device=None, batch: int | None = None,
                 threads: int | None = None, num_layers: int = 2, dtype=None) -> str:
    """"isotypic" or "orbit": the model :func:`morphsym.nn.planner.emlp_basis` picks for training ``batch``
    (default ``DEFAULT_BATCH``) samples per step; ``threads`` defaults to ``torch.get_num_threads()``.

    Reps that are not signed permutations always give "isotypic" (the orbit basis does not exist for them).

    Args:
        in_rep: the input rep.
        hidden_copies: copies of the regular rep per hidden layer.
        out_rep: the output rep (its dimension and whether it is a signed permutation).
        device: the training device (default CPU).
        batch: the training batch size.
        threads: torch's thread count.
        num_layers: the number of hidden layers.
        dtype: the parameters' dtype (part of the planner's interface).

    Returns:
        ``"isotypic"`` or ``"orbit"``.
    """
    if not isinstance(in_rep, Rep):
        raise ModelError(f"in_rep must be a morphsym Rep, got {type(in_rep).__name__}")
    if out_rep is not None:
        if not isinstance(out_rep, Rep):
            raise ModelError(f"out_rep must be a morphsym Rep, got {type(out_rep).__name__}")
        check_same_group(in_rep, out_rep)
    hidden_copies = check_positive_int("hidden_copies", hidden_copies)
    batch = DEFAULT_BATCH if batch is None else check_positive_int("batch", batch)
    threads = torch.get_num_threads() if threads is None else check_positive_int("threads", threads)
    out = in_rep if out_rep is None else out_rep
    signed = bool(in_rep.is_signed_perm and out.is_signed_perm)
    G = in_rep.group
    return emlp_basis(G, in_rep.dim, len(G) * hidden_copies, out.dim, num_layers, batch, signed, dtype=dtype,
                      device=device, threads=threads)


def make_emlp(in_rep: Rep, out_rep: Rep, hidden_copies: int, num_layers: int, activation: str = "relu",
              basis: str = "auto", device=None, batch: int | None = None, threads: int | None = None) -> nn.Module:
    """An EMLP with ``basis`` "orbit" (:class:`EMLP`), "isotypic" (:class:`IsotypicEMLP`) or "auto" (the model
    :func:`choose_basis` picks for training batches of ``batch`` with ``threads`` torch threads; an IsotypicEMLP
    then picks its path per call, :mod:`morphsym.nn.planner`); all compute the same function class with the same
    parameter count.

    Args:
        in_rep: the input rep.
        out_rep: the output rep.
        hidden_copies: copies of the regular rep per hidden layer.
        num_layers: the number of hidden layers.
        activation: a pointwise activation name.
        basis: ``"orbit"``, ``"isotypic"`` or ``"auto"``.
        device: the training device, for ``"auto"``.
        batch: the training batch size, for ``"auto"``.
        threads: torch's thread count, for ``"auto"``.

    Returns:
        An :class:`EMLP` or an :class:`IsotypicEMLP`.

    Example:
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular
        >>> R = regular(klein4())
        >>> type(make_emlp(R * 4, R, hidden_copies=8, num_layers=2, basis="isotypic")).__name__
        'IsotypicEMLP'
    """
    if basis == "auto":
        if isinstance(num_layers, bool) or not isinstance(num_layers, int) or num_layers < 0:
            raise ModelError(f"num_layers (number of hidden layers) must be an integer >= 0, got {num_layers!r}")
        basis = choose_basis(in_rep, hidden_copies, out_rep, device=device, batch=batch, threads=threads,
                             num_layers=num_layers)
    if basis == "isotypic":
        return IsotypicEMLP(in_rep, out_rep, hidden_copies, num_layers, activation, threads=threads)
    if basis == "orbit":
        return EMLP(in_rep, out_rep, hidden_copies, num_layers, activation)
    raise ModelError(f"unknown basis {basis!r}; use 'orbit', 'isotypic' or 'auto'")


def _build_emlp(in_rep, out_rep, hidden, num_layers, activation="relu", basis="orbit", batch=None, threads=None,
                **kwargs):
    """The registry's "emlp": ``hidden // |G|`` regular copies, in the ``basis`` "orbit", "isotypic" or "auto" (the
    planner's model for training batches of ``batch`` with ``threads`` torch threads, :func:`make_emlp`)."""
    copies = regular_copies("emlp", in_rep, out_rep, hidden, kwargs)
    if basis == "orbit":
        return EMLP(in_rep, out_rep, copies, num_layers, activation)
    return make_emlp(in_rep, out_rep, copies, num_layers, activation, basis=basis, batch=batch, threads=threads)


def _blocks_from_group_convolution(lin: IsotypicLinear, W: torch.Tensor) -> None:
    """Set ``lin``'s blocks from an equivariant W (m, n) between copies of the regular rep (the rep's coordinate
    order): W[(a, g), (b, h)] = B_u[a, b] for the U distinct blocks u of the group convolution, and B = S A with S
    (U, R) square and invertible here, so A = S^-1 B (no n x n change of basis)."""
    ko, ki, po, pi = lin.lout.k, lin.lin.k, lin.lout.p, lin.lin.p
    U, R = lin._expand_shape
    first = lin.__dict__.get("_expand_first")
    if first is None:
        idx = lin._expand_index.tolist()
        first = lin.__dict__["_expand_first"] = [idx.index(u) for u in range(U)]
    W4 = W.reshape(ko, po, ki, pi)
    B = torch.stack([W4[:, e // pi, :, e % pi] for e in first]).reshape(U, ko * ki)
    A = torch.linalg.solve(lin.expand_S.to(W.dtype), B)
    with torch.no_grad():
        if lin.uniform:
            lin.blocks.copy_(A.view(R, ko, ki))
        else:
            row = 0
            for i, T, mo, mi in lin._expand_order:
                part = A[row:row + T * mo * mi].view(T, mo, mi, ko, ki).permute(0, 1, 3, 2, 4)
                lin._block(i).copy_(part.reshape(T, mo * ko, mi * ki))
                row += T * mo * mi


def _emlp_eval_blocks(emlp: EMLP, x: torch.Tensor, folded) -> torch.Tensor | None:
    """An eval-mode EMLP call through the block path when :func:`morphsym.nn.planner.emlp_path` prefers it: the
    folded orbit weights projected once (per fold) onto an IsotypicEMLP's blocks (the same function), else None."""
    if emlp.num_layers < 2:
        return None
    rows = x.numel() // max(emlp.in_rep.dim, 1)
    plans = emlp.__dict__.setdefault("_eval_plans", {})
    path = plans.get(rows)
    if path is None:
        if len(plans) >= 4096:
            plans.clear()
        path = plans[rows] = emlp_path(emlp.group, emlp.in_rep.dim, emlp.hidden_rep.dim, emlp.out_rep.dim,
                                       emlp.num_layers, rows, training=False)
    if path != "blocks":
        return None
    shadow = emlp.__dict__.get("_iso_shadow")
    if shadow is None or emlp.__dict__.get("_iso_shadow_key") != emlp._fold_key:
        w0 = folded[0][0]
        if shadow is None:
            shadow = IsotypicEMLP(emlp.in_rep, emlp.out_rep, emlp.hidden_copies, emlp.num_layers,
                                  emlp.activation_name, path="blocks")
        shadow = shadow.to(dtype=w0.dtype, device=w0.device).eval()
        if not all(lin.expandable and (not lin._regular_in_out or lin._expand_shape[0] == lin._expand_shape[1])
                   for lin in shadow.layers):
            return None
        for lin, (w, b) in zip(shadow.layers, folded):
            if lin._regular_in_out:  # between regular copies: the group convolution's blocks, no n x n basis
                _blocks_from_group_convolution(lin, w)
                if lin.bias is not None and b is not None:
                    eb = lin.expand_bias.to(b.dtype)  # (m0, p): bias[mu, c] = sum_g P0[g, mu] b[c, g]
                    with torch.no_grad():
                        lin.bias.copy_((eb @ b.view(lin.lout.k, lin.lout.p).t()).reshape(-1))
            else:
                lin.load_dense(w.detach().double(), None if b is None else b.detach().double(), rtol=1e-4)
        emlp.__dict__["_iso_shadow"], emlp.__dict__["_iso_shadow_key"] = shadow, emlp._fold_key
    with torch.no_grad():
        return shadow(x)


EVAL_BLOCKS[0] = _emlp_eval_blocks


register_model("emlp", _build_emlp)
