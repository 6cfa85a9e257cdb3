"""Invariant features from equivariant ones: isotypic projection + norm pooling, and an invariant MLP.

In the isotypic basis of rho, every copy c of an irrep psi is a d_psi-vector z_{psi,c} that transforms by the
orthogonal psi(g), so its norm is G-invariant. :class:`InvariantHead` returns

    [ z_{trivial,c} for every trivial copy ]  (+)  [ sqrt(||z_{psi,c}||^2 + eps) for every other copy ],

one invariant feature per irrep copy (the trivial copies keep their sign), optionally followed by a linear
map to ``out_dim`` features. Invariance is exact up to float round-off for any orthogonal rep.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..reps import Rep, regular
from .inputs import check_input
from .isocoords import IsotypicCoordinates
from .linear import check_positive_int
from .models import EMLP, ModelError, _check_layers, make_activation, register_model

__all__ = ["InvariantHead", "InvariantMLP"]


class InvariantHead(nn.Module):
    """G-invariant features of x ~ ``in_rep``: trivial copies as they are, norms of the other irrep copies.

    ``num_features`` = number of irrep copies in ``in_rep`` (sum of the multiplicities). With ``out_dim``,
    a final ``nn.Linear(num_features, out_dim)`` (invariant, since its input is). ``eps`` smooths the norm
    at zero (its gradient is 0 there instead of undefined).

    Args:
        in_rep: the input rep.
        out_dim: width of the final linear map; None returns the invariant features.
        bias: bias of the final linear map.
        eps: the norm's smoothing, sqrt(||z||^2 + eps).

    Shape:
        input (..., in_rep.dim); output (..., out_dim or num_features).

    Example:
        >>> import torch
        >>> from morphsym.groups import dihedral
        >>> from morphsym.reps import regular
        >>> R = regular(dihedral(4)) * 8
        >>> head = InvariantHead(R, out_dim=3)
        >>> x, g = torch.randn(4, R.dim), torch.as_tensor(R.matrix(5), dtype=torch.float32)
        >>> torch.allclose(head(x @ g.T), head(x), atol=1e-5)
        True
    """

    def __init__(self, in_rep: Rep, out_dim: int | None = None, bias: bool = True, eps: float = 1e-12):
        super().__init__()
        if not isinstance(in_rep, Rep):
            raise ModelError(f"InvariantHead needs a morphsym Rep, got {type(in_rep).__name__}")
        if not (isinstance(eps, (int, float)) and 0 <= eps < 1):
            raise ModelError(f"eps must be a number in [0, 1), got {eps!r}")
        self.in_rep, self.group, self.eps = in_rep, in_rep.group, float(eps)
        self.coords = IsotypicCoordinates(in_rep)
        self.in_features = in_rep.dim
        self.num_features = sum(self.coords.multiplicities)
        self.feature_irreps = [ir.name for ir, _, _, K in self.coords.slabs for _ in range(K)]
        self.linear = None
        if out_dim is not None:
            self.linear = nn.Linear(self.num_features, check_positive_int("out_dim", out_dim), bias=bias)
        self.out_features = self.num_features if out_dim is None else int(out_dim)

    def pool(self, x: torch.Tensor) -> torch.Tensor:
        """(..., in_rep.dim) -> (..., num_features): trivial coordinates and per-copy norms, irrep by irrep."""
        check_input("InvariantHead", x, self.in_features, None if self.linear is None else self.linear.weight.dtype)
        feats = []
        for (ir, _, _, _), z in zip(self.coords.slabs, self.coords(x)):
            if ir.is_trivial:
                feats.append(z[..., 0, :])
            else:
                feats.append(torch.sqrt(z.pow(2).sum(dim=-2) + self.eps) if self.eps else z.norm(dim=-2))
        return torch.cat(feats, dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.pool(x)
        return f if self.linear is None else self.linear(f)

    def extra_repr(self) -> str:
        return f"{self.in_features} -> {self.out_features}, group={self.group.name}, features={self.num_features}"


class InvariantMLP(nn.Module):
    """f(x) = MLP_head(InvariantHead(sigma(EMLP body(x)))): an equivariant body of ``num_layers`` hidden layers
    of ``regular(G) * hidden_copies``, norm pooling, then one linear map to ``out_dim`` invariant outputs.

    Args:
        in_rep: the input rep.
        out_dim: the number of invariant outputs.
        hidden_copies: copies of the regular rep per hidden layer.
        num_layers: the number of hidden layers of the body.
        activation: a pointwise activation name.

    Shape:
        input (..., in_rep.dim); output (..., out_dim).
    """

    def __init__(self, in_rep: Rep, out_dim: int, hidden_copies: int, num_layers: int, activation: str = "relu"):
        super().__init__()
        num_layers = _check_layers(num_layers)
        if num_layers < 1:
            raise ModelError("InvariantMLP needs num_layers >= 1 (the head pools the last hidden layer)")
        hidden_copies = check_positive_int("hidden_copies", hidden_copies)
        self.in_rep, self.group = in_rep, in_rep.group
        hidden = regular(in_rep.group) * hidden_copies
        self.body = EMLP(in_rep, hidden, hidden_copies, num_layers - 1, activation)
        self.act = make_activation(activation)
        self.head = InvariantHead(hidden, out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_input("InvariantMLP", x, self.in_rep.dim, self.body.linears[0].coefficients.dtype)
        return self.head(self.act(self.body(x)))


def _is_trivial(rep: Rep) -> bool:
    """rho(g) = I for every g."""
    return bool(np.allclose(rep.matrices(), np.eye(rep.dim)[None]))


def _build_imlp(in_rep, out_rep, hidden, num_layers, activation="relu", **kwargs):
    if kwargs:
        raise ModelError(f"imlp takes no options {sorted(kwargs)}")
    if not isinstance(in_rep, Rep):
        raise ModelError("imlp needs in_rep as a morphsym Rep")
    if isinstance(out_rep, Rep):
        if not _is_trivial(out_rep):
            raise ModelError("imlp computes invariant outputs: out_rep must be trivial (or give an int)")
        out_dim = out_rep.dim
    else:
        out_dim = check_positive_int("out_dim", out_rep)
    order = len(in_rep.group)
    hidden = check_positive_int("hidden", hidden)
    if hidden < order:
        raise ModelError(f"imlp hidden width {hidden} is smaller than |G| = {order}; need at least one regular copy")
    return InvariantMLP(in_rep, out_dim, hidden // order, num_layers, activation)


register_model("imlp", _build_imlp)
