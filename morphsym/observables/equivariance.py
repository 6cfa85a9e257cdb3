"""Group actions on feature-first torch batches, random-g augmentation for a training loop, and the
equivariance error of a model.

Features sit on axis 1 (``(N, d)`` samples or ``(N, C, T)`` channels of a time series), as torch layers expect;
these are thin axis-1 views of :func:`~morphsym.observables.augment` (which acts on the last axis).

* :func:`act` ``rho(g) x``; :func:`orbit` the ``(|G|, N, ...)`` stack of every ``rho(g) x``.
* :class:`RandomGroupAugment` ``(x, y) -> (rho_in(g) x, rho_out(g) y)`` with a fresh uniformly random g per
  sample (a drop-in ``augment`` callable for a training loop; class labels map through an ``(|G|, C)`` table).
* :func:`equivariance_error` ``sqrt(sum_g ||f(rho_in(g) x) - rho_out(g) f(x)||^2 / sum_g ||f(x)||^2)``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..reps import Rep, RepError
from .augmentation import augment
from .spec import ObservationSpec

if TYPE_CHECKING:  # torch is imported when used, so that importing morphsym.observables stays light
    import torch

__all__ = ["act", "orbit", "RandomGroupAugment", "equivariance_error"]


def act(rep: Rep | ObservationSpec, g, x: torch.Tensor) -> torch.Tensor:
    """rho(g) x along axis 1 (features of (B, C) or channels of (B, C, T)); ``g`` an int or a (B,) LongTensor."""
    import torch

    if isinstance(g, torch.Tensor) and g.ndim == 0:
        if g.dtype.is_floating_point or g.dtype.is_complex or g.dtype == torch.bool:
            raise RepError(f"group element index must be an integer, got a tensor of dtype {g.dtype}")
        g = int(g)
    elif isinstance(g, (bool, float, np.floating, np.bool_)):  # 1.7 was truncated to element 1
        raise RepError(f"group element index must be an integer, got {g!r}")
    if not isinstance(x, torch.Tensor):  # a NumPy batch failed inside with "no attribute 'movedim'"
        raise RepError(f"act needs a torch.Tensor batch, got {type(x).__module__}.{type(x).__name__}; convert it with "
                       "torch.as_tensor(x) (or use morphsym.observables.augment on the last axis)")
    if x.ndim < 2 or x.shape[1] != rep.dim:
        raise RepError(f"batch has shape {tuple(x.shape)}; axis 1 must match the rep's dim {rep.dim}")
    return augment(x.movedim(1, -1), rep, g).movedim(-1, 1)


def orbit(rep: Rep | ObservationSpec, x: torch.Tensor) -> torch.Tensor:
    """The orbit of a batch: ``(|G|, N, ...)`` with entry g equal to rho(g) x."""
    import torch

    return torch.stack([act(rep, g, x) for g in range(len(rep.group))])


class RandomGroupAugment:
    """Data augmentation with a fresh uniformly random g per sample: ``(x, y) -> (rho_in(g) x, rho_out(g) y)``.

    Called as ``augment(x, y, generator)``; features on axis 1.

    Args:
        in_rep: the inputs' rep.
        out: a :class:`Rep` on the targets, ``None`` for invariant targets, or an integer array ``(|G|, C)``
            mapping class labels (``y' = out[g, y]``).
    """

    def __init__(self, in_rep: Rep, out: Rep | np.ndarray | None = None):
        import torch

        if isinstance(out, Rep) and out.group != in_rep.group:
            raise RepError("input and output reps must be of the same group")
        self.order = len(in_rep.group)
        self.in_rep, self.out = in_rep, out
        if out is None or isinstance(out, Rep):
            self._labels = None
        else:
            table = np.asarray(out)
            if table.ndim != 2 or table.shape[0] != self.order or not np.issubdtype(table.dtype, np.integer):
                raise RepError(f"label map must be an integer array (|G|={self.order}, classes), got "
                               f"{table.dtype} of shape {table.shape}")
            classes = np.arange(table.shape[1])
            if not np.array_equal(table[0], classes):
                raise RepError("label map row 0 (the identity) must leave every class unchanged")
            bad = [a for a in range(self.order) if not np.array_equal(np.sort(table[a]), classes)]
            if bad:
                raise RepError(f"label map row {bad[0]} is not a permutation of the classes 0..{len(classes) - 1}: "
                               f"{table[bad[0]].tolist()[:16]}")
            self._labels = torch.as_tensor(table, dtype=torch.long)

    def __call__(self, x: torch.Tensor, y: torch.Tensor, generator: torch.Generator | None = None):
        import torch

        g = torch.randint(self.order, (x.shape[0],), generator=generator).to(x.device)
        x = act(self.in_rep, g, x)
        if isinstance(self.out, Rep):
            y = act(self.out, g, y)
        elif self._labels is not None:
            y = self._labels.to(y.device)[g, y]
        return x, y


def _predict(model: torch.nn.Module, x: torch.Tensor, batch_size: int) -> torch.Tensor:
    import torch

    return torch.cat([model(x[i:i + batch_size]) for i in range(0, x.shape[0], batch_size)])


def equivariance_error(model: torch.nn.Module, x: torch.Tensor, in_rep: Rep | ObservationSpec,
                       out_rep: Rep | ObservationSpec, batch_size: int = 8192) -> float:
    """Relative equivariance error sqrt(sum_g ||f(rho_in(g) x) - rho_out(g) f(x)||^2 / sum_g ||f(x)||^2).

    About 1e-7 (float32 round-off) for an exactly equivariant model; of order 1 for an unconstrained one; ``inf``
    when f(x) = 0 but some f(g x) is not, NaN when the model outputs NaN. The model is evaluated in eval mode (its
    mode is restored afterwards).

    Args:
        model: the network f, features on axis 1.
        x: inputs (N, in dim) or (N, in dim, T, ...).
        in_rep: the inputs' rep or spec.
        out_rep: the outputs' rep or spec.
        batch_size: samples per forward pass.

    Returns:
        The relative error over all g and samples.

    Example:
        >>> import torch
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular
        >>> from morphsym.nn import EMLP
        >>> R = regular(klein4())
        >>> equivariance_error(EMLP(R * 2, R, hidden_copies=8, num_layers=1), torch.randn(64, 8), R * 2, R) < 1e-5
        True
    """
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if x.shape[0] == 0:
        raise ValueError("equivariance_error needs at least one sample (x is empty)")
    if in_rep.group != out_rep.group:
        raise RepError("input and output reps must be of the same group")
    import torch

    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            y = _predict(model, x, batch_size)
            num, den = 0.0, 0.0
            for g in range(len(in_rep.group)):
                yg = _predict(model, act(in_rep, g, x), batch_size)
                num += float(((yg - act(out_rep, g, y)) ** 2).sum())
                den += float((y ** 2).sum())
    finally:
        model.train(was_training)
    if math.isnan(num) or math.isnan(den):  # a model that outputs NaN was reported as exactly equivariant (0.0)
        return math.nan
    if den > 0:
        return math.sqrt(num / den)
    return 0.0 if num == 0 else math.inf  # f(x) = 0 but f(g x) != 0: not equivariant at all, never 0
