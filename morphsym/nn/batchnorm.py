"""Equivariant batch normalization, per irrep copy in the isotypic basis.

In the isotypic basis (x = Q z), copy c of irrep psi is a d-vector z_{psi,c} transforming by psi(g). The
statistics that commute with rho are: a mean only on the trivial copies (the G-invariant part of the
empirical mean; the mean of every other copy is set to 0), and one variance per copy,

    var_{psi,c} = mean_batch ||z_{psi,c} - mu_{psi,c}||^2 / d_psi,

so z_{psi,c} -> gamma_{psi,c} (z_{psi,c} - mu_{psi,c}) / sqrt(var_{psi,c} + eps) + beta_{psi,c}, with the
shift beta on trivial copies only. Each step is a scalar per copy or lives on the invariant subspace, hence
BN(rho(g) x) = rho(g) BN(x) in train mode (batch statistics) and in eval mode (running statistics).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..reps import Rep
from .inputs import check_input
from .isocoords import IsotypicCoordinates
from .models import ModelError

__all__ = ["EquivariantBatchNorm"]


class EquivariantBatchNorm(nn.Module):
    """Batch norm on x (batch, rep.dim) or (batch, rep.dim, time) that commutes with ``rep``.

    Like ``nn.BatchNorm1d``: ``momentum`` (None: cumulative average), ``eps``, ``affine`` (``weight``: one
    scale per irrep copy; ``bias``: one shift per trivial copy), ``track_running_stats`` (``running_mean`` on
    the trivial copies, ``running_var`` per copy; the running variance uses the unbiased batch estimate).

    Args:
        rep: the rep of the features.
        eps: added to the variance.
        momentum: the running statistics' update factor; None for a cumulative average.
        affine: learn a scale per irrep copy and a shift per trivial copy.
        track_running_stats: keep running statistics for eval mode.

    Shape:
        input (batch, rep.dim) or (batch, rep.dim, time); output: the same.

    Example:
        >>> import torch
        >>> from morphsym.groups import dihedral
        >>> from morphsym.reps import regular
        >>> R = regular(dihedral(4)) * 8
        >>> bn = EquivariantBatchNorm(R)
        >>> x, g = torch.randn(32, R.dim), torch.as_tensor(R.matrix(5), dtype=torch.float32)
        >>> torch.allclose(bn(x @ g.T), bn(x) @ g.T, atol=1e-5)
        True
    """

    def __init__(self, rep: Rep, eps: float = 1e-5, momentum: float | None = 0.1, affine: bool = True,
                 track_running_stats: bool = True):
        super().__init__()
        if not isinstance(rep, Rep):
            raise ModelError(f"EquivariantBatchNorm needs a morphsym Rep, got {type(rep).__name__}")
        if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
            raise ModelError(f"eps must be a finite number > 0, got {eps!r}")
        if momentum is not None and not (isinstance(momentum, (int, float)) and 0 <= momentum <= 1):
            raise ModelError(f"momentum must be in [0, 1] or None, got {momentum!r}")
        self.rep, self.num_features = rep, rep.dim
        self.eps, self.momentum = float(eps), momentum
        self.affine, self.track_running_stats = bool(affine), bool(track_running_stats)
        self.coords = IsotypicCoordinates(rep)
        self._trivial = [ir.is_trivial for ir in self.coords.irreps]
        self.num_copies = sum(self.coords.multiplicities)
        self.num_trivial = sum(K for t, K in zip(self._trivial, self.coords.multiplicities) if t)
        # None unless affine / track_running_stats (as torch.nn.BatchNorm1d)
        self.weight: nn.Parameter | None
        self.bias: nn.Parameter | None
        self.running_mean: torch.Tensor | None
        self.running_var: torch.Tensor | None
        self.num_batches_tracked: torch.Tensor | None
        if self.affine:
            self.weight = nn.Parameter(torch.ones(self.num_copies))
            self.bias = nn.Parameter(torch.zeros(self.num_trivial))
        else:
            self.register_parameter("weight", None)
            self.register_parameter("bias", None)
        if self.track_running_stats:
            self.register_buffer("running_mean", torch.zeros(self.num_trivial))
            self.register_buffer("running_var", torch.ones(self.num_copies))
            self.register_buffer("num_batches_tracked", torch.tensor(0, dtype=torch.long))
        else:
            self.register_buffer("running_mean", None)
            self.register_buffer("running_var", None)
            self.register_buffer("num_batches_tracked", None)

    def reset_running_stats(self) -> None:
        if self.track_running_stats:
            assert self.running_mean is not None and self.running_var is not None
            assert self.num_batches_tracked is not None
            self.running_mean.zero_()
            self.running_var.fill_(1.0)
            self.num_batches_tracked.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.weight if self.affine else self.running_mean
        check_input("EquivariantBatchNorm", x, self.num_features, None if p is None else p.dtype, layout="channels",
                    what="rep.dim")
        seq = x.dim() == 3
        h = x.transpose(1, 2) if seq else x  # (..., dim)
        parts = self.coords(h)  # (..., d, K) per irrep
        red = tuple(range(h.dim() - 1))  # batch (and time) axes
        use_batch = self.training or not self.track_running_stats
        n = int(torch.Size(h.shape[:-1]).numel())
        if use_batch and n < 2:
            raise ValueError("EquivariantBatchNorm needs more than one value per copy in training mode")
        out, ci, ti = [], 0, 0
        new_mean, new_var = [], []
        for triv, z in zip(self._trivial, parts):
            K, d = z.shape[-1], z.shape[-2]
            if use_batch:
                mu = z.mean(dim=red) if triv else None  # (d=1, K)
                zc = z - mu if triv else z
                var = zc.pow(2).mean(dim=red).sum(dim=0) / d  # (K,)
                if self.training and self.track_running_stats:
                    if mu is not None:  # trivial
                        new_mean.append(mu[0].detach())
                    new_var.append(var.detach() * (n / (n - 1)))
            else:
                assert self.running_mean is not None and self.running_var is not None  # tracked: not use_batch
                mu = self.running_mean[ti:ti + K][None] if triv else None
                zc = z - mu if triv else z
                var = self.running_var[ci:ci + K]
            y = zc * torch.rsqrt(var + self.eps)
            if self.weight is not None and self.bias is not None:  # affine
                y = y * self.weight[ci:ci + K]
                if triv:
                    y = y + self.bias[ti:ti + K]
            out.append(y)
            ci += K
            ti += K if triv else 0
        if new_var:
            assert self.running_mean is not None
            self._update_running(torch.cat(new_mean) if new_mean else self.running_mean[:0], torch.cat(new_var))
        y = self.coords.inverse(out)
        return y.transpose(1, 2) if seq else y

    @torch.no_grad()
    def _update_running(self, mean: torch.Tensor, var: torch.Tensor) -> None:
        assert self.running_mean is not None and self.running_var is not None
        assert self.num_batches_tracked is not None
        self.num_batches_tracked += 1
        m = 1.0 / float(self.num_batches_tracked) if self.momentum is None else float(self.momentum)
        self.running_mean.mul_(1 - m).add_(mean.to(self.running_mean.dtype), alpha=m)
        self.running_var.mul_(1 - m).add_(var.to(self.running_var.dtype), alpha=m)

    def extra_repr(self) -> str:
        return (f"{self.num_features}, group={self.rep.group.name}, copies={self.num_copies}, "
                f"trivial={self.num_trivial}, eps={self.eps}, momentum={self.momentum}, affine={self.affine}")
