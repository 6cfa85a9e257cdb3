"""Approximate equivariance with residual pathway priors (RPP, Finzi et al. 2021).

Every layer is an exactly equivariant map plus an unconstrained one in parallel,

    y = (W_eq + W_free) x + b_eq + b_free,      W_eq rho_in(g) = rho_out(g) W_eq,

trained under a Gaussian prior that is much tighter on the free path than on the equivariant one:
the penalty added to the (per-sample mean) loss is ``prior * ||W_free, b_free||^2 + eq_prior * ||W_eq, b_eq||^2``
with ``prior >> eq_prior``. The free path starts at zero, so an untrained model is exactly the EMLP, and it
only grows where the data pay for the broken symmetry. The learned *symmetry gap* of a layer is the
relative size of the non-equivariant part of its total weight W = W_eq + W_free,

    gap(W) = ||W - Pi_G W||_F / ||W||_F,      Pi_G W = (1/|G|) sum_g rho_out(g) W rho_in(g)^T,

(0 for an exactly equivariant layer), and ``free_to_equivariant`` is ||W_free||_F / ||W_eq||_F.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from ..reps import Rep, regular
from .basis import check_same_group
from .inputs import check_input
from .linear import EquivariantLinear, check_positive_int
from .models import ModelError, _check_layers, make_activation, register_model, regular_copies

__all__ = ["RPPLinear", "RPPMLP", "DEFAULT_PRIOR", "DEFAULT_EQ_PRIOR", "with_prior", "equivariant_projection"]

DEFAULT_PRIOR = 1e-3  # L2 strength on the free path (per-sample mean loss scale)
DEFAULT_EQ_PRIOR = 0.0  # L2 strength on the equivariant path (0: a flat prior; > 0 costs one more expansion per step)


def _check_strength(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{name} must be a number >= 0, got {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise ModelError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def _act(rep: Rep, g: int, W: torch.Tensor, axis: int) -> torch.Tensor:
    """rho(g) W (axis 0) or W rho(g)^T (axis 1), on W's device and dtype."""
    if rep.is_signed_perm:
        perm = torch.as_tensor(rep.perms[g], device=W.device)
        sign = torch.as_tensor(rep.signs[g], device=W.device, dtype=W.dtype)
        if axis == 0:  # (rho W)[i, :] = s[i] W[p[i], :]
            return sign[:, None] * W[perm]
        return W[:, perm] * sign[None, :]  # (W rho^T)[:, j] = s[j] W[:, p[j]]
    M = torch.as_tensor(rep.matrix(g), device=W.device, dtype=W.dtype)
    return M @ W if axis == 0 else W @ M.t()


def equivariant_projection(W: torch.Tensor, in_rep: Rep, out_rep: Rep) -> torch.Tensor:
    """Pi_G W = (1/|G|) sum_g rho_out(g) W rho_in(g)^T: the orthogonal projection onto Hom_G(in, out).

    Args:
        W: a weight (out_rep.dim, in_rep.dim).
        in_rep: the input rep.
        out_rep: the output rep.

    Returns:
        Pi_G W, the same shape, dtype and device (differentiable).
    """
    check_same_group(in_rep, out_rep)
    if W.shape != (out_rep.dim, in_rep.dim):
        raise ModelError(f"weight of shape {tuple(W.shape)} does not map {in_rep.dim} -> {out_rep.dim}")
    acc = torch.zeros_like(W)
    for g in range(len(in_rep.group)):
        acc = acc + _act(out_rep, g, _act(in_rep, g, W, 1), 0)
    return acc / len(in_rep.group)


class RPPLinear(nn.Module):
    """y = W_eq x + b_eq + W_free x + b_free: an :class:`EquivariantLinear` with an ``nn.Linear`` residual path.

    The equivariant path carries the weaker penalty (``eq_prior`` << ``prior``), so the layer stays
    equivariant unless the data pay for the free path.

    Args:
        in_rep: the input rep.
        out_rep: the output rep.
        bias: biases on both paths.
        prior: L2 strength on the free path (:meth:`prior_penalty`).
        eq_prior: L2 strength on the equivariant path.
        free_std: the free path's init std (0: it starts at zero).

    Shape:
        input (..., in_rep.dim); output (..., out_rep.dim).
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, bias: bool = True, prior: float = DEFAULT_PRIOR,
                 eq_prior: float = DEFAULT_EQ_PRIOR, free_std: float = 0.0):
        super().__init__()
        check_same_group(in_rep, out_rep)
        self.in_rep, self.out_rep = in_rep, out_rep
        self.in_features, self.out_features = in_rep.dim, out_rep.dim
        self.prior = _check_strength("prior", prior)
        self.eq_prior = _check_strength("eq_prior", eq_prior)
        self.free_std = _check_strength("free_std", free_std)
        self.equivariant = EquivariantLinear(in_rep, out_rep, bias=bias)
        self.free = nn.Linear(in_rep.dim, out_rep.dim, bias=bias)
        self.reset_free()

    def reset_free(self) -> None:
        with torch.no_grad():
            if self.free_std > 0:
                self.free.weight.normal_(0.0, self.free_std)
            else:
                self.free.weight.zero_()
            if self.free.bias is not None:
                self.free.bias.zero_()

    def reset_parameters(self, mode: str = "fan_in", nonlinearity: str = "relu", std: float | None = None) -> None:
        """The equivariant path as :meth:`EquivariantLinear.reset_parameters`; the free path back to its init."""
        self.equivariant.reset_parameters(mode=mode, nonlinearity=nonlinearity, std=std)
        self.reset_free()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_input("RPPLinear", x, self.in_features, self.free.weight.dtype)
        w_eq, b_eq = self.equivariant.expanded()
        b = self.free.bias if b_eq is None else (b_eq if self.free.bias is None else b_eq + self.free.bias)
        return F.linear(x, w_eq + self.free.weight, b)  # one matmul for both paths

    def prior_penalty(self) -> torch.Tensor:
        """prior * (||W_free||^2 + ||b_free||^2) + eq_prior * (||W_eq||^2 + ||b_eq||^2) (differentiable)."""
        pen = self.prior * self.free.weight.pow(2).sum()
        if self.free.bias is not None:
            pen = pen + self.prior * self.free.bias.pow(2).sum()
        if self.eq_prior:
            w_eq, b_eq = self.equivariant.expanded()
            pen = pen + self.eq_prior * w_eq.pow(2).sum()
            if b_eq is not None:
                pen = pen + self.eq_prior * b_eq.pow(2).sum()
        return pen

    @torch.no_grad()
    def total_weight(self) -> torch.Tensor:
        """W = W_eq + W_free, (out, in)."""
        return self.equivariant.expanded()[0] + self.free.weight

    @torch.no_grad()
    def symmetry_gap(self) -> dict:
        """``gap`` = ||W - Pi_G W|| / ||W|| of the total weight, ``free_to_equivariant`` = ||W_free|| / ||W_eq||."""
        W = self.total_weight()
        nrm = float(torch.linalg.norm(W))
        gap = float(torch.linalg.norm(W - equivariant_projection(W, self.in_rep, self.out_rep))) / nrm if nrm else 0.0
        eq = float(torch.linalg.norm(self.equivariant.expanded()[0]))
        free = float(torch.linalg.norm(self.free.weight))
        return {"gap": gap, "free_to_equivariant": free / eq if eq else (math.inf if free else 0.0),
                "free_norm": free, "equivariant_norm": eq}

    def extra_repr(self) -> str:
        return (f"{self.in_features} -> {self.out_features}, group={self.in_rep.group.name}, prior={self.prior:g}, "
                f"eq_prior={self.eq_prior:g}")


class RPPMLP(nn.Module):
    """An EMLP whose every linear map is an :class:`RPPLinear`: in_rep -> (regular(G) * hidden_copies, sigma)
    x num_layers -> out_rep. With the free paths at zero it computes exactly the EMLP of the same layout.

    Args:
        in_rep: the input rep.
        out_rep: the output rep.
        hidden_copies: copies of the regular rep per hidden layer.
        num_layers: the number of hidden layers.
        activation: a pointwise activation name.
        prior: L2 strength on every free path.
        eq_prior: L2 strength on every equivariant path.
        free_std: the free paths' init std.

    Shape:
        input (..., in_rep.dim); output (..., out_rep.dim).
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, hidden_copies: int, num_layers: int, activation: str = "relu",
                 prior: float = DEFAULT_PRIOR, eq_prior: float = DEFAULT_EQ_PRIOR, free_std: float = 0.0):
        super().__init__()
        check_same_group(in_rep, out_rep)
        hidden_copies = check_positive_int("hidden_copies", hidden_copies)
        num_layers = _check_layers(num_layers)
        self.in_rep, self.out_rep, self.group = in_rep, out_rep, in_rep.group
        self.hidden_copies, self.num_layers = hidden_copies, num_layers
        self.activation_name = str(activation).lower()
        make_activation(self.activation_name)
        hidden = regular(in_rep.group) * hidden_copies
        chain = [in_rep] + [hidden] * num_layers + [out_rep]
        linears = [RPPLinear(a, b, prior=prior, eq_prior=eq_prior, free_std=free_std)
                   for a, b in zip(chain[:-1], chain[1:])]
        mods: list[nn.Module] = []
        for k, lin in enumerate(linears):
            mods.append(lin)
            if k < len(linears) - 1:
                mods.append(make_activation(self.activation_name))
        self.net = nn.Sequential(*mods)
        self.linears = nn.ModuleList(linears)
        self.reset_parameters()

    @property
    def layers(self) -> list[RPPLinear]:
        """The linear maps in order (hidden layers then the output layer)."""
        return cast(list[RPPLinear], list(self.linears))

    @property
    def prior(self) -> float:
        return self.layers[0].prior

    def set_prior(self, prior: float, eq_prior: float | None = None) -> None:
        """Set the L2 strengths of every layer (e.g. ``c / n_train`` for the MAP of a summed loss)."""
        prior = _check_strength("prior", prior)
        eq_prior = None if eq_prior is None else _check_strength("eq_prior", eq_prior)
        for lin in self.layers:
            lin.prior = prior
            if eq_prior is not None:
                lin.eq_prior = eq_prior

    def reset_parameters(self, mode: str = "fan_in", std: float | None = None) -> None:
        """Equivariant paths initialized like :class:`~morphsym.nn.EMLP` (supp. D.2), free paths at their init."""
        from . import init as _init

        for k, lin in enumerate(self.layers):
            nonlin = "linear" if k == 0 else self.activation_name
            lin.reset_parameters(mode=mode, nonlinearity=nonlin if nonlin in _init.GAMMA else "linear", std=std)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def prior_penalty(self) -> torch.Tensor:
        """Sum of the layers' penalties (add it to the per-sample mean loss while training)."""
        return cast(torch.Tensor, sum(lin.prior_penalty() for lin in self.layers))  # >= 1 layer: never the 0

    @torch.no_grad()
    def symmetry_gap(self) -> dict:
        """Per-layer gaps and, over all layers, ``gap`` = sqrt(sum ||W - Pi W||^2 / sum ||W||^2) and
        ``free_to_equivariant`` = sqrt(sum ||W_free||^2 / sum ||W_eq||^2)."""
        per = [lin.symmetry_gap() for lin in self.layers]
        num = den = free = eq = 0.0
        for lin, p in zip(self.layers, per):
            nrm2 = float(torch.linalg.norm(lin.total_weight())) ** 2
            num += (p["gap"] ** 2) * nrm2
            den += nrm2
            free += p["free_norm"] ** 2
            eq += p["equivariant_norm"] ** 2
        return {"gap": math.sqrt(num / den) if den else 0.0,
                "free_to_equivariant": math.sqrt(free / eq) if eq else (math.inf if free else 0.0),
                "layers": per}

    @property
    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad)


def with_prior(loss_fn: Callable, model: nn.Module) -> Callable:
    """``loss_fn(pred, y) + model.prior_penalty()`` while the model is in training mode, ``loss_fn`` in eval mode
    (so validation and test losses stay comparable across models).

    Args:
        loss_fn: the data loss ``loss_fn(pred, y)``.
        model: a model with ``prior_penalty()`` (an :class:`RPPMLP`).

    Returns:
        The combined loss function.
    """
    if not callable(getattr(model, "prior_penalty", None)):
        raise ModelError(f"{type(model).__name__} has no prior_penalty()")

    def loss(pred, y):
        out = loss_fn(pred, y)
        return out + model.prior_penalty() if model.training else out

    return loss


def _build_rpp(in_rep, out_rep, hidden, num_layers, activation="relu", prior=DEFAULT_PRIOR, eq_prior=DEFAULT_EQ_PRIOR,
               free_std=0.0, **kwargs):
    copies = regular_copies("rpp", in_rep, out_rep, hidden, kwargs)
    return RPPMLP(in_rep, out_rep, copies, num_layers, activation, prior=prior, eq_prior=eq_prior, free_std=free_std)


register_model("rpp", _build_rpp)
