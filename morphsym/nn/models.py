"""Equivariant and plain multilayer perceptrons, and a registry to build them by name.

``EMLP(in_rep, out_rep, hidden_copies, num_layers)``: in_rep -> [regular(G) * hidden_copies -> sigma] x
num_layers -> out_rep, every map an :class:`EquivariantLinear`. Pointwise activations commute with the
permutation matrices of the regular rep, so the whole network satisfies f(rho_in(g) x) = rho_out(g) f(x);
with a trivial out_rep the output is invariant. ``MLP`` has the same layout with ``nn.Linear``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from ..reps import Rep, regular
from . import init as _init
from .basis import check_same_group
from .fingerprint import CheckedLoadMixin, FingerprintMixin
from .inputs import check_input
from .linear import EquivariantLinear, check_positive_int

__all__ = ["ModelError", "ACTIVATIONS", "EMLP", "MLP", "MODEL_REGISTRY", "build_model", "register_model",
           "make_activation"]


class ModelError(ValueError):
    """Raised for an unknown model name, activation or basis, or inconsistent sizes."""


ACTIVATIONS: dict[str, Callable[[], nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "selu": nn.SELU,
    "elu": nn.ELU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "leaky_relu": nn.LeakyReLU,
    "sigmoid": nn.Sigmoid,
    "identity": nn.Identity,
    "linear": nn.Identity,
}

BASES = ("orbit",)


def make_activation(name: str) -> nn.Module:
    """A pointwise activation module by name (see ``ACTIVATIONS``)."""
    try:
        return ACTIVATIONS[str(name).lower()]()
    except KeyError:
        raise ModelError(f"unknown activation {name!r}; known: {sorted(ACTIVATIONS)}") from None


def _check_layers(num_layers) -> int:
    if isinstance(num_layers, bool) or not isinstance(num_layers, int) or num_layers < 0:
        raise ModelError(f"num_layers (number of hidden layers) must be an integer >= 0, got {num_layers!r}")
    return num_layers


class _Perceptron(CheckedLoadMixin, nn.Module):
    """Common layout: linear maps interleaved with one activation; init per supp. D.2."""

    def _finish(self, linears: Sequence[EquivariantLinear | nn.Linear], activation: str) -> None:
        self.activation_name = str(activation).lower()
        make_activation(self.activation_name)  # validate early
        mods: list[nn.Module] = []
        for k, lin in enumerate(linears):
            mods.append(lin)
            if k < len(linears) - 1:
                mods.append(make_activation(self.activation_name))
        self.net = nn.Sequential(*mods)
        self.linears: list[EquivariantLinear | nn.Linear] = list(linears)
        self.reset_parameters()

    @property
    def layers(self) -> list[EquivariantLinear | nn.Linear]:
        """The linear maps in order (hidden layers then the output layer)."""
        return list(self.linears)

    def reset_parameters(self, mode: str = "fan_in", std: float | None = None) -> None:
        """Var(c) = m / (lambda_B gamma) (fan_in) or n / (lambda_B gamma) (fan_out), or a constant ``std``.

        gamma is that of the nonlinearity feeding the layer (1 for the first layer, which sees raw input).
        """
        for k, lin in enumerate(self.layers):
            nonlin = "linear" if k == 0 else self.activation_name
            nonlin = nonlin if nonlin in _init.GAMMA else "linear"
            if isinstance(lin, EquivariantLinear):
                lin.reset_parameters(mode=mode, nonlinearity=nonlin, std=std)
            else:
                s = std if std is not None else _init.equivariant_std(
                    lin.out_features, lin.in_features, float(lin.out_features * lin.in_features), mode, nonlin)
                _init.init_coefficients(lin.weight, s)
                if lin.bias is not None:
                    with torch.no_grad():
                        lin.bias.zero_()

    @property
    def num_params(self) -> int:
        """Number of trainable scalars."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        first = self.linears[0]
        dtype = (first.coefficients if isinstance(first, EquivariantLinear) else first.weight).dtype
        check_input(type(self).__name__, x, first.in_features, dtype,
                    what="in_rep.dim" if isinstance(first, EquivariantLinear) else "in_dim")
        return self.net(x)


#: ``[fn]``: ``fn(emlp, x, folded)`` runs an eval-mode EMLP call through the isotypic block products when the
#: planner prefers them (else returns None); :mod:`morphsym.nn.isotypic` installs it (it builds on this module)
EVAL_BLOCKS: list = [None]


class EMLP(FingerprintMixin, _Perceptron):
    """G-equivariant MLP: in_rep -> (regular(G) * hidden_copies, pointwise sigma) x num_layers -> out_rep.

    ``num_layers`` is the number of hidden layers (0 gives a single equivariant linear map). The same network
    computed block-diagonally in the isotypic basis is :class:`~morphsym.nn.isotypic.IsotypicEMLP`
    (``make_emlp(..., basis="isotypic" | "auto")``). f(rho_in(g) x) = rho_out(g) f(x) for every weight.

    Args:
        in_rep: the input rep.
        out_rep: the output rep (trivial for an invariant output), of the same group.
        hidden_copies: copies of the regular rep per hidden layer (width hidden_copies |G|).
        num_layers: the number of hidden layers (>= 0).
        activation: a pointwise activation (``"relu"``, ``"elu"``, ``"tanh"``, ``"silu"``, ...).
        basis: ``"orbit"`` only (use :func:`~morphsym.nn.make_emlp` for the isotypic basis).

    Shape:
        input (..., in_rep.dim); output (..., out_rep.dim).

    Example:
        >>> import torch
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular, trivial
        >>> G = klein4()
        >>> model = EMLP(regular(G) * 4, trivial(G), hidden_copies=16, num_layers=2)   # a G-invariant scalar
        >>> model(torch.randn(5, 16)).shape
        torch.Size([5, 1])
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, hidden_copies: int, num_layers: int, activation: str = "relu",
                 basis: str = "orbit"):
        super().__init__()
        check_same_group(in_rep, out_rep)
        if basis not in BASES:
            raise ModelError(f"EMLP computes in the orbit basis only (got basis={basis!r}); for the block-diagonal "
                             "isotypic fast path use morphsym.nn.make_emlp(..., basis='isotypic' or 'auto') or "
                             "build_model('emlp', ..., basis=...)")
        self.basis = basis
        hidden_copies = check_positive_int("hidden_copies", hidden_copies)
        num_layers = _check_layers(num_layers)
        self.in_rep, self.out_rep, self.group = in_rep, out_rep, in_rep.group
        self.hidden_copies, self.num_layers = hidden_copies, num_layers
        hidden = regular(in_rep.group) * hidden_copies
        self.hidden_rep = hidden
        chain = [in_rep] + [hidden] * num_layers + [out_rep]
        self._finish([EquivariantLinear(a, b) for a, b in zip(chain[:-1], chain[1:])], activation)

    def _fingerprint_reps(self) -> dict:
        return {"in_rep": self.in_rep, "hidden_rep": self.hidden_rep, "out_rep": self.out_rep}

    def _coefficient_tensors(self) -> list[torch.Tensor]:
        return [p for lin in self.linears for p in lin._parameters.values() if p is not None]

    def folded(self) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        """Every layer's expanded (W, b), cached until a coefficient changes (version counter, storage),
        ``train()`` or a dtype / device move: the eval forward is then the MLP's chain of ``F.linear``."""
        key = (torch.is_inference_mode_enabled(),) + tuple(  # moves: _apply clears; inference tensors stay inside
            (id(p), p._version, p.data_ptr()) for p in self._coefficient_tensors())
        if self.__dict__.get("_fold_key") != key:
            with torch.no_grad():
                self._fold = [lin._expand_weight_and_bias() for lin in self.linears
                              if isinstance(lin, EquivariantLinear)]  # every map of an EMLP is one
            self._fold_key = key
        return self._fold

    def clear_cache(self) -> None:
        """Drop the folded weights (needed only after edits through ``.data``, which bypass versioning)."""
        for name in ("_fold_key", "_fold", "_iso_shadow_key"):
            self.__dict__.pop(name, None)

    def train(self, mode: bool = True):
        self.clear_cache()
        return super().train(mode)

    def _apply(self, fn, *args, **kwargs):
        self.clear_cache()
        return super()._apply(fn, *args, **kwargs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """In eval mode without gradients (and outside ``torch.jit.trace``): the folded weights, one ``F.linear``
        per layer; otherwise the layers themselves (each picks its training path)."""
        if self.training or torch.jit.is_tracing() or (
                torch.is_grad_enabled() and any(p.requires_grad for p in self._coefficient_tensors())):
            return super().forward(x)
        check_input("EMLP", x, self.in_rep.dim, self.linears[0].coefficients.dtype, what="in_rep.dim")
        try:
            weights = self.folded()
        except RuntimeError:  # coefficients without storage (batched by torch.func.vmap): nothing to cache on
            return super().forward(x)
        if EVAL_BLOCKS[0] is not None:  # installed by morphsym.nn.isotypic: the block path where the planner says
            y = EVAL_BLOCKS[0](self, x, weights)
            if y is not None:
                return y
        h = x
        for k, (w, b) in enumerate(weights):
            h = F.linear(h, w, b)
            if k < len(weights) - 1:
                h = self.net[2 * k + 1](h)
        return h


class MLP(_Perceptron):
    """Plain MLP: in_dim -> (hidden, sigma) x num_layers -> out_dim, initialized like EMLP (Kaiming normal).

    Args:
        in_dim: input width.
        out_dim: output width.
        hidden: hidden width.
        num_layers: the number of hidden layers (>= 0).
        activation: a pointwise activation name.

    Shape:
        input (..., in_dim); output (..., out_dim).
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int, num_layers: int, activation: str = "relu"):
        super().__init__()
        in_dim = check_positive_int("in_dim", in_dim)
        out_dim = check_positive_int("out_dim", out_dim)
        hidden = check_positive_int("hidden", hidden)
        num_layers = _check_layers(num_layers)
        self.in_dim, self.out_dim, self.hidden, self.num_layers = in_dim, out_dim, hidden, num_layers
        dims = [in_dim] + [hidden] * num_layers + [out_dim]
        self._finish([nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:])], activation)


def _dim(rep) -> int:
    return rep.dim if isinstance(rep, Rep) else int(rep)


def _build_mlp(in_rep, out_rep, hidden, num_layers, activation="relu", **kwargs):
    if kwargs:
        raise ModelError(f"mlp takes no options {sorted(kwargs)}")
    return MLP(_dim(in_rep), _dim(out_rep), hidden, num_layers, activation)


def regular_copies(name: str, in_rep, out_rep, hidden, options: dict) -> int:
    """The regular copies ``hidden / |G|`` of an equivariant builder ``name`` (hidden features -> copies of the
    regular rep), after refusing unknown ``options``, non-Rep in/out reps, widths below one copy and widths that
    are not a multiple of |G| (the model would have fewer neurons than asked for)."""
    if options:
        raise ModelError(f"{name} takes no options {sorted(options)}")
    if not isinstance(in_rep, Rep) or not isinstance(out_rep, Rep):
        raise ModelError(f"{name} needs in_rep and out_rep as morphsym Reps")
    order = len(in_rep.group)
    hidden = check_positive_int("hidden", hidden)
    if hidden < order:
        raise ModelError(f"{name} hidden width {hidden} is smaller than |G| = {order}; need at least one regular copy")
    if hidden % order:  # 7 with |G| = 4 built 4 neurons while every table said 7
        raise ModelError(f"{name} hidden width {hidden} is not a multiple of |G| = {order} (the hidden layers are "
                         f"copies of the {order}-dimensional regular representation); give {hidden // order * order} "
                         f"or {(hidden // order + 1) * order}")
    return hidden // order


#: builders by name; "emlp" (the orbit- or isotypic-basis EMLP) is registered by :mod:`.isotypic`, which builds on
#: this module, as :mod:`.head` and :mod:`.rpp` register theirs (``morphsym.nn`` imports them all)
MODEL_REGISTRY: dict[str, Callable[..., nn.Module]] = {"mlp": _build_mlp}


def register_model(name: str, builder: Callable[..., nn.Module]) -> None:
    """Add a builder ``builder(in_rep, out_rep, hidden, num_layers, activation, **kw)`` under ``name``.

    Args:
        name: the name :func:`build_model` (and the experiments' ``--models``) will take, case-insensitive.
        builder: the callable building the model.
    """
    MODEL_REGISTRY[str(name).lower()] = builder


def build_model(name: str, in_rep, out_rep, hidden: int, num_layers: int, activation: str = "relu",
                **kwargs) -> nn.Module:
    """Build a registered model: "mlp" (hidden neurons) or "emlp" (hidden // |G| regular copies).

    "emlp" takes ``basis="orbit"`` (default), ``"isotypic"`` or ``"auto"`` (the faster one for the width).

    Args:
        name: a registered model name (``"mlp"``, ``"emlp"``, ``"imlp"``, ``"rpp"``, ...).
        in_rep: the input rep (an MLP uses only its dim).
        out_rep: the output rep.
        hidden: the hidden width in neurons (a multiple of |G| for the equivariant models).
        num_layers: the number of hidden layers.
        activation: a pointwise activation name.
        **kwargs: passed to the model's builder.

    Returns:
        The model; an MLP and an EMLP built with the same arguments have the same width.

    Example:
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular
        >>> R = regular(klein4())
        >>> type(build_model("emlp", R * 4, R, hidden=256, num_layers=3)).__name__
        'EMLP'
    """
    try:
        builder = MODEL_REGISTRY[str(name).lower()]
    except KeyError:
        raise ModelError(f"unknown model {name!r}; registered: {sorted(MODEL_REGISTRY)}") from None
    return builder(in_rep, out_rep, hidden, num_layers, activation, **kwargs)

