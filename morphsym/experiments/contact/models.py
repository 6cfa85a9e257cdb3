"""Contact-state classifiers on (batch, 54, 150) windows: the CNN of Lin et al. (2021) and its C2-equivariant E-CNN.

CNN: [Conv1d(54,64,3,p=1), ReLU, Conv1d(64,64,3,p=1), ReLU, MaxPool(2)], [Conv1d(64,128,3,p=1), ReLU,
Conv1d(128,128,3,p=1), ReLU, MaxPool(2)], flatten (128 x 37 = 4736 for 150 steps), Linear 4736->2048, ReLU,
Dropout(0.5), Linear 2048->512, ReLU, Dropout(0.5), Linear 512->16.

E-CNN: the same widths with every layer G-equivariant, ``f(rho_x(g) x) = rho_y(g) f(x)``: hidden channels are
copies of the regular rep (ReLU and max-pooling over time act per channel, so they commute with channel
permutations), the flattened features carry ``rho_c (x) trivial(T)``, the logits carry the contact-state
permutation rep. Layers are ``morphsym.nn.EquivariantConv1d`` / ``EquivariantLinear``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ...nn import EquivariantConv1d, EquivariantLinear, EquivariantShapeError
from ...nn.inputs import check_input, quiet_while_tracing
from ...nn.linear import check_positive_int
from ...reps import Rep, copies, regular, tensor, trivial

__all__ = ["ContactCNN", "ContactECNN", "build_model", "conv_out_steps", "check_window", "MIN_WINDOW"]

CONV_CHANNELS = (64, 64, 128, 128)
FC_WIDTHS = (2048, 512)


#: shortest window the two (conv, conv, max-pool(2)) blocks leave at least one time step of
MIN_WINDOW = 4


def conv_out_steps(window: int) -> int:
    """Time steps after the two (conv, conv, max-pool(2)) blocks: floor(floor(T / 2) / 2)."""
    return (window // 2) // 2


def check_window(model: str, window) -> int:
    """``window`` as an int if the model can classify windows of that many time steps (>= MIN_WINDOW)."""
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)):
        raise ValueError(f"{model}: window must be an integer number of time steps, got {window!r}")
    if window < MIN_WINDOW:
        raise ValueError(f"{model}: window {window} is too short: its two max-pool(2) blocks need at least "
                         f"{MIN_WINDOW} time steps to leave one")
    return int(window)


@quiet_while_tracing
def _check_batch(model: str, x, channels: int, window: int, dtype: torch.dtype) -> None:
    """Refuse anything but a (batch, channels, window) tensor of ``dtype``, naming the model."""
    if isinstance(x, torch.Tensor) and (x.ndim != 3 or tuple(x.shape[1:]) != (channels, window)):
        raise EquivariantShapeError(f"{model} expects inputs (batch, {channels}, {window}) ({channels} channels, "
                                    f"window = {window} time steps fixed by its flatten layer), got shape "
                                    f"{tuple(x.shape)}")
    check_input(model, x, channels, dtype, layout="conv", what="input channels")


class ContactCNN(nn.Module):
    """The contact CNN of Lin et al. (2021); input (batch, channels, time), output 16 logits."""

    def __init__(self, in_channels: int = 54, window: int = 150, num_classes: int = 16, dropout: float = 0.5,
                 channels=CONV_CHANNELS, fc=FC_WIDTHS):
        super().__init__()
        c1, c2, c3, c4 = channels
        window = check_window("ContactCNN", window)
        in_channels, num_classes = check_positive_int("in_channels", in_channels), check_positive_int(
            "num_classes", num_classes)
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
        _check_batch("ContactCNN", x, self.in_channels, self.window, next(self.parameters()).dtype)
        return self.classifier(self.features(x))


class ContactECNN(nn.Module):
    """C2 (or any G) equivariant version of :class:`ContactCNN`: ``f(rho_x(g) x) = rho_y(g) f(x)``."""

    def __init__(self, rep_x: Rep, rep_y: Rep, window: int = 150, dropout: float = 0.5,
                 channels=CONV_CHANNELS, fc=FC_WIDTHS):
        super().__init__()
        window = check_window("ContactECNN", window)
        G = rep_x.group
        n = len(G)
        for w in tuple(channels) + tuple(fc):
            if w % n:
                raise ValueError(f"hidden width {w} is not a multiple of |G| = {n} (regular-rep copies)")
        Conv, Lin = EquivariantConv1d, EquivariantLinear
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
        _check_batch("ContactECNN", x, self.rep_x.dim, self.window, next(self.parameters()).dtype)
        return self.classifier(self.features(x))


MODEL_NAMES = ("cnn", "cnn-aug", "ecnn")


def build_model(name: str, rep_x: Rep, rep_y: Rep, window: int = 150, **kw) -> nn.Module:
    """``cnn`` and ``cnn-aug`` (same network, augmentation is a training option) or ``ecnn``."""
    if name in ("cnn", "cnn-aug"):
        return ContactCNN(rep_x.dim, window, rep_y.dim, **kw)
    if name == "ecnn":
        return ContactECNN(rep_x, rep_y, window, **kw)
    raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODEL_NAMES)}")
