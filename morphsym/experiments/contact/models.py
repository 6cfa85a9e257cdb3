"""Contact-state classifiers on (batch, 54, 150) windows: the CNN of Lin et al. (2021) and its C2-equivariant E-CNN.

CNN: [Conv1d(54,64,3,p=1), ReLU, Conv1d(64,64,3,p=1), ReLU, MaxPool(2)], [Conv1d(64,128,3,p=1), ReLU,
Conv1d(128,128,3,p=1), ReLU, MaxPool(2)], flatten (128 x 37 = 4736 for 150 steps), Linear 4736->2048, ReLU,
Dropout(0.5), Linear 2048->512, ReLU, Dropout(0.5), Linear 512->16.

E-CNN: the same widths with every layer G-equivariant, ``f(rho_x(g) x) = rho_y(g) f(x)``: hidden channels are
copies of the regular rep (ReLU and max-pooling over time act per channel, so they commute with channel
permutations), the flattened features carry ``rho_c (x) trivial(T)``, the logits carry the contact-state
permutation rep. Layers come from ``morphsym.nn`` when importable; else from :class:`ProjectedLinear` /
:class:`ProjectedConv1d`, a small adapter that projects a free weight onto the equivariant subspace,
``W = (1/|G|) sum_g rho_out(g) W_free rho_in(g)^T``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ...reps import Rep, copies, regular, tensor, trivial

__all__ = ["ContactCNN", "ContactECNN", "ProjectedLinear", "ProjectedConv1d", "build_model", "conv_out_steps"]

CONV_CHANNELS = (64, 64, 128, 128)
FC_WIDTHS = (2048, 512)


def conv_out_steps(window: int) -> int:
    """Time steps after the two (conv, conv, max-pool(2)) blocks: floor(floor(T / 2) / 2)."""
    return (window // 2) // 2


class ContactCNN(nn.Module):
    """The contact CNN of Lin et al. (2021); input (batch, channels, time), output 16 logits."""

    def __init__(self, in_channels: int = 54, window: int = 150, num_classes: int = 16, dropout: float = 0.5,
                 channels=CONV_CHANNELS, fc=FC_WIDTHS):
        super().__init__()
        c1, c2, c3, c4 = channels
        self.in_channels, self.window = in_channels, window
        self.features = nn.Sequential(
            nn.Conv1d(in_channels, c1, 3, padding=1), nn.ReLU(), nn.Conv1d(c1, c2, 3, padding=1), nn.ReLU(),
            nn.MaxPool1d(2, 2),
            nn.Conv1d(c2, c3, 3, padding=1), nn.ReLU(), nn.Conv1d(c3, c4, 3, padding=1), nn.ReLU(),
            nn.MaxPool1d(2, 2),
        )
        self.flat_dim = c4 * conv_out_steps(window)
        self.classifier = nn.Sequential(
            nn.Flatten(), nn.Linear(self.flat_dim, fc[0]), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(fc[0], fc[1]), nn.ReLU(), nn.Dropout(dropout), nn.Linear(fc[1], num_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 3 or x.shape[1] != self.in_channels or x.shape[2] != self.window:
            raise ValueError(f"expected input (batch, {self.in_channels}, {self.window}), got {tuple(x.shape)}")
        return self.classifier(self.features(x))


# ------------------------------------------------------------------ projection adapter (until morphsym.nn lands)
def _gather_tables(rep: Rep) -> tuple[torch.Tensor, torch.Tensor]:
    if not rep.is_signed_perm:
        raise ValueError(f"the projection adapter needs signed-permutation reps, got {rep!r}")
    return torch.as_tensor(rep.perms, dtype=torch.long), torch.as_tensor(rep.signs.astype(np.float32))


class _Projected(nn.Module):
    """Shared part: buffers of rho_in / rho_out and the Reynolds projection of (out, in, ...) weights."""

    def _setup(self, in_rep: Rep, out_rep: Rep):
        if in_rep.group is not out_rep.group:
            raise ValueError("in_rep and out_rep must be reps of the same group object")
        self.in_rep, self.out_rep = in_rep, out_rep
        pi, si = _gather_tables(in_rep)
        po, so = _gather_tables(out_rep)
        self.register_buffer("p_in", pi, persistent=False)
        self.register_buffer("s_in", si, persistent=False)
        self.register_buffer("p_out", po, persistent=False)
        self.register_buffer("s_out", so, persistent=False)

    def project_weight(self, w: torch.Tensor) -> torch.Tensor:
        """(1/|G|) sum_g rho_out(g) W rho_in(g)^T; for signed perms an entry gather per g."""
        total = torch.zeros_like(w)
        shape = (-1, 1) + (1,) * (w.ndim - 2)
        for g in range(self.p_in.shape[0]):
            # (rho_out W rho_in^T)[i, j] = s_out[i] s_in[j] W[p_out[i], p_in[j]]
            wg = w[self.p_out[g]][:, self.p_in[g]]
            total = total + wg * self.s_out[g].view(shape) * self.s_in[g].view((1, -1) + (1,) * (w.ndim - 2))
        return total / self.p_in.shape[0]

    def project_bias(self, b: torch.Tensor) -> torch.Tensor:
        return torch.stack([b[self.p_out[g]] * self.s_out[g] for g in range(self.p_out.shape[0])]).mean(0)


class ProjectedLinear(_Projected):
    """ADAPTER: G-equivariant linear map ``y = W x + b`` with W, b projected onto the equivariant subspace."""

    def __init__(self, in_rep: Rep, out_rep: Rep, bias: bool = True):
        super().__init__()
        self._setup(in_rep, out_rep)
        base = nn.Linear(in_rep.dim, out_rep.dim, bias=bias)
        self.weight = nn.Parameter(base.weight.detach() * np.sqrt(len(in_rep.group)))
        self.bias = nn.Parameter(base.bias.detach()) if bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = self.project_bias(self.bias) if self.bias is not None else None
        return nn.functional.linear(x, self.project_weight(self.weight), b)


class ProjectedConv1d(_Projected):
    """ADAPTER: G-equivariant Conv1d on (batch, channels, time); channels carry in_rep / out_rep."""

    def __init__(self, in_rep: Rep, out_rep: Rep, kernel_size: int, stride: int = 1, padding: int = 0,
                 bias: bool = True):
        super().__init__()
        self._setup(in_rep, out_rep)
        base = nn.Conv1d(in_rep.dim, out_rep.dim, kernel_size, stride=stride, padding=padding, bias=bias)
        self.stride, self.padding = stride, padding
        self.weight = nn.Parameter(base.weight.detach() * np.sqrt(len(in_rep.group)))
        self.bias = nn.Parameter(base.bias.detach()) if bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = self.project_bias(self.bias) if self.bias is not None else None
        return nn.functional.conv1d(x, self.project_weight(self.weight), b, stride=self.stride,
                                    padding=self.padding)


def _layer_classes(prefer_library: bool = True):
    if prefer_library:
        try:
            from ...nn import EquivariantConv1d, EquivariantLinear

            return EquivariantConv1d, EquivariantLinear, "morphsym.nn"
        except ImportError:
            pass
    return ProjectedConv1d, ProjectedLinear, "adapter"


class ContactECNN(nn.Module):
    """C2 (or any G) equivariant version of :class:`ContactCNN`: ``f(rho_x(g) x) = rho_y(g) f(x)``."""

    def __init__(self, rep_x: Rep, rep_y: Rep, window: int = 150, dropout: float = 0.5,
                 channels=CONV_CHANNELS, fc=FC_WIDTHS, prefer_library: bool = True):
        super().__init__()
        G = rep_x.group
        n = len(G)
        for w in tuple(channels) + tuple(fc):
            if w % n:
                raise ValueError(f"hidden width {w} is not a multiple of |G| = {n} (regular-rep copies)")
        Conv, Lin, self.layer_source = _layer_classes(prefer_library)
        reg = regular(G)
        hid = [copies(reg, w // n) for w in channels]
        self.rep_x, self.rep_y, self.window = rep_x, rep_y, window
        self.features = nn.Sequential(
            Conv(rep_x, hid[0], 3, padding=1), nn.ReLU(), Conv(hid[0], hid[1], 3, padding=1), nn.ReLU(),
            nn.MaxPool1d(2, 2),
            Conv(hid[1], hid[2], 3, padding=1), nn.ReLU(), Conv(hid[2], hid[3], 3, padding=1), nn.ReLU(),
            nn.MaxPool1d(2, 2),
        )
        steps = conv_out_steps(window)
        rep_flat = tensor(hid[3], trivial(G, steps))  # flatten index c * steps + t
        self.flat_dim = rep_flat.dim
        fc_reps = [copies(reg, w // n) for w in fc]
        self.classifier = nn.Sequential(
            nn.Flatten(), Lin(rep_flat, fc_reps[0]), nn.ReLU(), nn.Dropout(dropout),
            Lin(fc_reps[0], fc_reps[1]), nn.ReLU(), nn.Dropout(dropout), Lin(fc_reps[1], rep_y),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 3 or x.shape[1] != self.rep_x.dim or x.shape[2] != self.window:
            raise ValueError(f"expected input (batch, {self.rep_x.dim}, {self.window}), got {tuple(x.shape)}")
        return self.classifier(self.features(x))


MODEL_NAMES = ("cnn", "cnn-aug", "ecnn")


def build_model(name: str, rep_x: Rep, rep_y: Rep, window: int = 150, **kw) -> nn.Module:
    """``cnn`` and ``cnn-aug`` (same network, augmentation is a training option) or ``ecnn``."""
    if name in ("cnn", "cnn-aug"):
        return ContactCNN(rep_x.dim, window, rep_y.dim, **{k: v for k, v in kw.items() if k != "prefer_library"})
    if name == "ecnn":
        return ContactECNN(rep_x, rep_y, window, **kw)
    raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODEL_NAMES)}")
