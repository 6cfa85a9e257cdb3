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

from ..irreps import real_irreps
from ..reps import Rep, hom_dim, regular
from . import init as _init
from .basis import check_same_group
from .constants import ExactConstantsMixin
from .fingerprint import FingerprintMixin
from .inputs import EquivariantShapeError, check_input
from .linear import MEMORY_CHECK_MIN_ENTRIES, EquivariantLinear, check_positive_int
from .memory import check_fits, format_bytes
from .models import EMLP, ModelError, make_activation, register_model, regular_copies
from .schur import _Layout, block_maps, block_products

__all__ = ["IsotypicLinear", "IsotypicEMLP", "NotEquivariantError", "choose_basis", "make_emlp",
           "ISOTYPIC_MIN_WIDTH", "ISOTYPIC_MIN_BATCH"]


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
        self.reset_parameters()

    def _fingerprint_reps(self) -> dict:
        return {"in_rep": self.in_rep, "out_rep": self.out_rep}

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

    def __init__(self, in_rep: Rep, out_rep: Rep, hidden_copies: int, num_layers: int, activation: str = "relu"):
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

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        linears = self.layers
        check_input("IsotypicEMLP", x, self.in_rep.dim, linears[0]._param_dtype())
        lead = x.shape[:-1]
        first, last = linears[0], linears[-1]
        h = first.lin.to_internal(x.reshape(-1, self.in_rep.dim))
        for k, lin in enumerate(linears):
            h = lin.forward_internal(h)
            if k < len(linears) - 1:
                h = self.act(h)
        return last.lout.to_api(h).reshape(*lead, self.out_rep.dim)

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


#: hidden widths (|G| * hidden_copies) from which the isotypic EMLP's train step beats the orbit-basis EMLP's,
#: per device type and (CPU) torch thread count, at a training batch of at least ``ISOTYPIC_MIN_BATCH``, for groups
#: whose regular rep splits into distinct real 1-d irreps (C2, K4, C2^3: one bmm per layer); other groups (per-irrep
#: products, e.g. C_n, D_n) need ``_GENERAL_WIDTH_FACTOR`` times more. CPU: refitted from ``morphsym bench layers
#: --cases emlp`` (the CoM EMLP on Solo, K4 and C2, widths 64-2048, batches 1-1024, 1 and 2 threads; docs/nn.md):
#: one thread, the isotypic path wins from width 512 at batch >= 256; two threads (it issues ~1.6x as many parallel
#: regions) from 1024. CUDA: not measured, conservative.
ISOTYPIC_MIN_WIDTH: dict[str, int] = {"cpu": 512, "cpu-threads": 1024, "cuda": 2048}
#: batches below this (the control loop's batch 1, small fine-tuning batches) keep the orbit basis: there the orbit
#: EMLP was faster at every width measured (train and eval; its eval caches W, a dense matvec)
ISOTYPIC_MIN_BATCH = 64
#: the training batch assumed when ``choose_basis`` is not told one (the CoM experiment's)
DEFAULT_BATCH = 256
_GENERAL_WIDTH_FACTOR = 3

#: the block product must need at most this fraction of the dense multiply-adds
_MAX_FLOP_RATIO = 0.6


def _flop_ratio(group) -> float:
    """Block multiply-adds / dense multiply-adds for regular(G) * k -> regular(G) * k: sum d^3 / T / |G|^2."""
    return sum(ir.dim ** 3 / ir.type_index for ir in real_irreps(group)) / len(group) ** 2


def choose_basis(in_rep: Rep, hidden_copies: int, out_rep: Rep | None = None, device=None, batch: int | None = None,
                 threads: int | None = None) -> str:
    """"isotypic" where the block-diagonal EMLP is measured to be faster than the orbit one, else "orbit".

    Reps that are not signed permutations always give "isotypic" (the orbit basis does not exist for them).
    Otherwise "isotypic" needs: the block product at most 60% of the dense multiply-adds (sum_psi d^3 / T <=
    0.6 |G|^2), a training ``batch`` (default ``DEFAULT_BATCH``) of at least ``ISOTYPIC_MIN_BATCH``, and the hidden
    width |G| * hidden_copies at least ``ISOTYPIC_MIN_WIDTH`` for the device ("cpu" with one torch thread,
    "cpu-threads" with more; ``threads`` defaults to ``torch.get_num_threads()``), times 3 unless every irrep of G
    is real and 1-d.

    Args:
        in_rep: the input rep.
        hidden_copies: copies of the regular rep per hidden layer.
        out_rep: the output rep (only its kind matters).
        device: the training device (default CPU).
        batch: the training batch size.
        threads: torch's thread count.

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
    if not in_rep.is_signed_perm or (out_rep is not None and not out_rep.is_signed_perm):
        return "isotypic"
    G = in_rep.group
    kind = torch.device(device).type if device is not None else "cpu"
    if kind == "cpu":
        threshold = ISOTYPIC_MIN_WIDTH["cpu" if threads == 1 else "cpu-threads"]
        if batch < ISOTYPIC_MIN_BATCH:
            return "orbit"
    else:
        threshold = ISOTYPIC_MIN_WIDTH.get(kind, ISOTYPIC_MIN_WIDTH["cuda"])
    if not all(ir.dim == 1 and ir.type_index == 1 for ir in real_irreps(G)):
        threshold *= _GENERAL_WIDTH_FACTOR
    if len(G) * hidden_copies >= threshold and _flop_ratio(G) <= _MAX_FLOP_RATIO:
        return "isotypic"
    return "orbit"


def make_emlp(in_rep: Rep, out_rep: Rep, hidden_copies: int, num_layers: int, activation: str = "relu",
              basis: str = "auto", device=None, batch: int | None = None, threads: int | None = None) -> nn.Module:
    """An EMLP with ``basis`` "orbit" (:class:`EMLP`), "isotypic" (:class:`IsotypicEMLP`) or "auto"
    (:func:`choose_basis`, given the training ``batch`` and torch ``threads``); both compute the same function
    class with the same parameter count.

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
        basis = choose_basis(in_rep, hidden_copies, out_rep, device=device, batch=batch, threads=threads)
    if basis == "isotypic":
        return IsotypicEMLP(in_rep, out_rep, hidden_copies, num_layers, activation)
    if basis == "orbit":
        return EMLP(in_rep, out_rep, hidden_copies, num_layers, activation)
    raise ModelError(f"unknown basis {basis!r}; use 'orbit', 'isotypic' or 'auto'")


def _build_emlp(in_rep, out_rep, hidden, num_layers, activation="relu", basis="orbit", **kwargs):
    """The registry's "emlp": ``hidden // |G|`` regular copies, in the ``basis`` "orbit", "isotypic" or "auto"."""
    copies = regular_copies("emlp", in_rep, out_rep, hidden, kwargs)
    if basis == "orbit":
        return EMLP(in_rep, out_rep, copies, num_layers, activation)
    return make_emlp(in_rep, out_rep, copies, num_layers, activation, basis=basis)


register_model("emlp", _build_emlp)
