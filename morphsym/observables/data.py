"""Consistent input/target augmentation for ``torch.utils.data``: the same g transforms x and y.

* :class:`AugmentedDataset` wraps a dataset of ``(x, y)`` pairs and returns ``(rho_x(g) x, rho_y(g) y)`` with a
  fresh uniformly random g per item (a ``(time, dim)`` window shares one g over time).
* :func:`augment_collate` builds a ``collate_fn`` that stacks a batch and augments it in one batched call per
  tensor (one g per batch row, the same for x and y) - the fast path.

A target rep may be ``None`` (invariant target, left unchanged) or ``"label"`` paired with a permutation rep
via ``y_rep=("label", rep)`` for integer class targets (e.g. the 16 contact states).
:func:`augment_npz` does the same offline for arrays stored in an NPZ file (one g per row, shared by all keys).
"""

from __future__ import annotations

import sys

import numpy as np

from .augmentation import augment, augment_labels, random_elements
from .fields import ObservableError

__all__ = ["AugmentedDataset", "augment_collate", "augment_pair", "augment_npz"]


def _group_of(rep_or_spec):
    group = getattr(rep_or_spec, "group", None)
    if group is None:
        raise ObservableError(f"expected a Rep or an ObservationSpec, got {type(rep_or_spec).__name__}")
    return group


def _apply_target(y, y_rep, g):
    if y_rep is None:
        return y
    if isinstance(y_rep, tuple) and len(y_rep) == 2 and y_rep[0] == "label":
        return augment_labels(y, y_rep[1], g)
    return augment(y, y_rep, g)


def _target_group(y_rep):
    if y_rep is None:
        return None
    if isinstance(y_rep, tuple) and len(y_rep) == 2 and y_rep[0] == "label":
        return y_rep[1].group
    return _group_of(y_rep)


def _check_groups(x_rep, y_rep):
    gy = _target_group(y_rep)
    if gy is not None and gy is not _group_of(x_rep):
        raise ObservableError(f"input and target reps belong to different groups ({_group_of(x_rep).name} and "
                              f"{gy.name}); build both from the same robot")


def augment_pair(x, y, x_rep, y_rep, g):
    """(rho_x(g) (x - x0) + x0, rho_y(g) y) with the same element(s) g for input and target.

    Args:
        x: inputs (..., x dim).
        y: targets (..., y dim), or class indices with ``y_rep=("label", rep)``.
        x_rep: the inputs' Rep or ObservationSpec.
        y_rep: the targets' Rep / ObservationSpec, ``("label", rep)``, or None (targets unchanged).
        g: one element or per-sample indices (as :func:`~.augmentation.augment`).

    Returns:
        ``(x_aug, y_aug)``.
    """
    _check_groups(x_rep, y_rep)
    return augment(x, x_rep, g), _apply_target(y, y_rep, g)


class AugmentedDataset:
    """A ``torch.utils.data.Dataset`` of ``(rho_x(g) x, rho_y(g) y)`` with an independent random g per item.

    ``generator``: a ``np.random.Generator`` or seed. In ``DataLoader`` workers each worker reseeds from its own
    torch worker seed, so workers (and epochs) do not repeat the same elements.
    Set ``return_g=True`` to also return the element index.

    Args:
        dataset: a dataset of ``(x, y)`` items.
        x_rep: the inputs' Rep or ObservationSpec.
        y_rep: the targets' Rep / ObservationSpec, ``("label", rep)``, or None.
        generator: a ``np.random.Generator`` or seed.
        return_g: items are ``(x, y, g)``.
    """

    def __init__(self, dataset, x_rep, y_rep=None, generator=None, return_g: bool = False):
        _check_groups(x_rep, y_rep)
        self.dataset = dataset
        self.x_rep = x_rep
        self.y_rep = y_rep
        self.group = _group_of(x_rep)
        self.rng = generator if isinstance(generator, np.random.Generator) else np.random.default_rng(generator)
        self._seed_entropy = int(self.rng.integers(0, 2 ** 63 - 1))
        self._worker_id = None
        self.return_g = return_g

    def __len__(self) -> int:
        return len(self.dataset)

    def _worker_rng(self) -> np.random.Generator:
        """In a DataLoader worker, a generator seeded from that worker's torch seed (workers must not repeat g)."""
        torch = sys.modules.get("torch")
        info = torch.utils.data.get_worker_info() if torch is not None else None
        if info is not None and self._worker_id != info.id:
            self._worker_id = info.id
            self.rng = np.random.default_rng([self._seed_entropy, info.seed])
        return self.rng

    def __getitem__(self, i):
        item = self.dataset[i]
        if not (isinstance(item, (tuple, list)) and len(item) == 2):
            raise ObservableError(f"AugmentedDataset expects (x, y) items, got {type(item).__name__}")
        x, y = item
        g = int(self._worker_rng().integers(0, len(self.group)))
        xa, ya = augment(x, self.x_rep, g), _apply_target(y, self.y_rep, g)
        return (xa, ya, g) if self.return_g else (xa, ya)


def augment_collate(x_rep, y_rep=None, generator=None, return_g: bool = False, base_collate=None):
    """A ``collate_fn``: stack the batch, then augment x and y with one shared random g per batch row.

    ``generator``: a ``torch.Generator`` (CPU); in ``DataLoader`` workers each worker derives its own from it and
    its worker seed. ``base_collate`` defaults to ``default_collate``.

    Args:
        x_rep: the inputs' Rep or ObservationSpec.
        y_rep: the targets' Rep / ObservationSpec, ``("label", rep)`` (class indices), or None.
        generator: a CPU ``torch.Generator``.
        return_g: batches are ``(x, y, g)``.
        base_collate: the collate function applied first.

    Returns:
        The ``collate_fn`` for a ``torch.utils.data.DataLoader``.
    """
    _check_groups(x_rep, y_rep)
    group = _group_of(x_rep)
    state = {"worker": None, "gen": generator}

    def _generator():
        import torch

        info = torch.utils.data.get_worker_info()
        if info is None:
            return generator if generator is not None else torch.default_generator
        if state["worker"] != info.id:  # a worker process: its own stream, not a copy of the parent's
            base = generator.initial_seed() if generator is not None else 0
            state["worker"], state["gen"] = info.id, torch.Generator().manual_seed((base + info.seed) % 2 ** 63)
        return state["gen"]

    def collate(batch):
        from torch.utils.data import default_collate

        xb, yb = (base_collate or default_collate)(batch)[:2]
        g = random_elements(group, xb.shape[0], generator=_generator(), device=xb.device)
        xa, ya = augment(xb, x_rep, g), _apply_target(yb, y_rep, g)
        return (xa, ya, g) if return_g else (xa, ya)

    return collate


def augment_npz(src, dst, reps: dict, g=None, generator=None, g_key: str = "g_index") -> np.ndarray:
    """Augment the arrays of an NPZ file row by row with one g per row shared by all keys; write ``dst``.

    Args:
        src: the NPZ file read.
        dst: the NPZ file written (atomically).
        reps: array name -> Rep / ObservationSpec, ``("label", rep)`` or ``None`` (copied unchanged); arrays not
            named are copied.
        g: element indices (rows,) or one element; random when omitted.
        generator: a ``np.random.Generator`` or seed for the random elements.
        g_key: the name the indices are stored under in ``dst``.

    Returns:
        The (rows,) element indices.
    """
    from ..io import load_npz, save_npz

    arrays = load_npz(src)
    missing = [k for k in reps if k not in arrays]
    if missing:
        raise ObservableError(f"{src}: no arrays named {missing}; it holds {sorted(arrays)}")
    if g_key in arrays:
        raise ObservableError(f"{src} already has an array {g_key!r}; choose another g_key")
    named = [k for k, r in reps.items() if r is not None]
    if not named:
        raise ObservableError("give at least one array name with a representation")
    first = reps[named[0]]
    for k in named[1:]:
        _check_groups(first, reps[k])
    rows = {arrays[k].shape[0] if arrays[k].ndim else None for k in named}
    n = next(iter(rows)) if len(rows) == 1 else None
    if n is None:
        raise ObservableError(f"arrays {named} must share their first (row) axis, got lengths {sorted(map(str, rows))}")
    group = _target_group(first)
    if g is None:
        g = random_elements(group, n, generator)
    elif not isinstance(g, (str, int, np.integer)) and not hasattr(g, "group"):
        g = np.asarray(g)
        if g.shape != (n,):
            raise ObservableError(f"g must have one element index per row ({n},), got shape {g.shape}")
    out = dict(arrays)
    for k in named:
        out[k] = _apply_target(arrays[k], reps[k], g)
    g_arr = np.broadcast_to(np.asarray(group.index(g) if np.ndim(g) == 0 else g, dtype=np.int64), (n,)).copy()
    out[g_key] = g_arr
    save_npz(dst, **out)
    return g_arr
