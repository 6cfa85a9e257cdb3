"""Classification metrics of the contact experiment, from integer states y = 8 RF + 4 LF + 2 RH + LH.

- ``acc``: fraction of windows whose 16-state prediction is exact;
- per-leg F1 of the binary contact of each leg, F1 = 2 TP / (2 TP + FP + FN) (contact = positive class);
- ``balanced_acc``: mean over the states present in the targets of the per-state recall;
- symmetric-leg gaps ``|F1_LF - F1_RF|`` and ``|F1_LH - F1_RH|`` (paper supp. E.5).
"""

from __future__ import annotations

import numpy as np

from .symmetry import LEG_NAMES, state_bits

__all__ = ["contact_metrics", "confusion_matrix", "leg_f1", "balanced_accuracy", "METRIC_COLUMNS"]

NUM_STATES = 16
METRIC_COLUMNS = ("acc", "f1_lf", "f1_rf", "f1_lh", "f1_rh", "mean_f1", "balanced_acc", "gap_front", "gap_hind")


def _check(y_true, y_pred):
    y_true = np.asarray(y_true, dtype=np.int64).reshape(-1)
    y_pred = np.asarray(y_pred, dtype=np.int64).reshape(-1)
    if y_true.shape != y_pred.shape:
        raise ValueError(f"y_true has {y_true.size} labels, y_pred {y_pred.size}")
    if y_true.size == 0:
        raise ValueError("no labels to score")
    for name, y in (("y_true", y_true), ("y_pred", y_pred)):
        if y.min() < 0 or y.max() >= NUM_STATES:
            raise ValueError(f"{name} has states outside 0..{NUM_STATES - 1}")
    return y_true, y_pred


def confusion_matrix(y_true, y_pred, num_classes: int = NUM_STATES) -> np.ndarray:
    """C[i, j] = number of windows with true state i predicted as j."""
    y_true, y_pred = _check(y_true, y_pred)
    return np.bincount(y_true * num_classes + y_pred, minlength=num_classes ** 2).reshape(num_classes, num_classes)


def f1_binary(t: np.ndarray, p: np.ndarray) -> float:
    """F1 of the positive class; 1.0 when there are neither positives nor predicted positives."""
    tp = int(np.sum(t & p))
    fp = int(np.sum(~t & p))
    fn = int(np.sum(t & ~p))
    return 1.0 if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn)


def leg_f1(y_true, y_pred) -> dict[str, float]:
    """Per-leg F1 of the binary contact, keyed by leg name (RF, LF, RH, LH)."""
    y_true, y_pred = _check(y_true, y_pred)
    bt, bp = state_bits(y_true).astype(bool), state_bits(y_pred).astype(bool)
    return {leg: f1_binary(bt[:, k], bp[:, k]) for k, leg in enumerate(LEG_NAMES)}


def balanced_accuracy(y_true, y_pred) -> float:
    """Mean per-state recall over the states that occur in ``y_true``."""
    cm = confusion_matrix(y_true, y_pred)
    support = cm.sum(axis=1)
    present = support > 0
    return float(np.mean(np.diag(cm)[present] / support[present]))


def contact_metrics(y_true, y_pred) -> dict[str, float]:
    """All metrics of the experiment (keys :data:`METRIC_COLUMNS`)."""
    y_true, y_pred = _check(y_true, y_pred)
    f1 = leg_f1(y_true, y_pred)
    return {
        "acc": float(np.mean(y_true == y_pred)),
        "f1_lf": f1["LF"], "f1_rf": f1["RF"], "f1_lh": f1["LH"], "f1_rh": f1["RH"],
        "mean_f1": float(np.mean(list(f1.values()))),
        "balanced_acc": balanced_accuracy(y_true, y_pred),
        "gap_front": abs(f1["LF"] - f1["RF"]),
        "gap_hind": abs(f1["LH"] - f1["RH"]),
    }
