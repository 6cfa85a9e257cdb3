"""Summary statistics of repeated runs (seeds), shared by every experiment's tables and plots.

``mean +- sd`` over seeds uses the *sample* standard deviation, ``sd = sqrt(sum (x - mean)^2 / (n - 1))``
(ddof = 1, the unbiased variance estimate; numpy's default ddof = 0 understates it by ``sqrt((n-1)/n)``, 18 %
at three seeds). One run has no spread: its sd is 0 (printed with its ``n``, so it is not mistaken for
agreement between seeds). A non-finite value (a diverged run) makes the sd NaN, never 0, and the mean
non-finite, so it shows in a table; finite values near the float range are summed scaled by ``max |x|``
(``mean = s * mean(x / s)``), so they never overflow to ``inf``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sized

import numpy as np

from .memory import check_memory

__all__ = ["mean_sd", "sample_sd"]

#: Bytes per value while a sd is computed: the float64 copy and numpy's two temporaries.
_BYTES_PER_VALUE = 3 * 8


def _as_values(fn: str, values) -> np.ndarray:
    """``values`` as a float64 array of real numbers; strings, mappings, scalars and non-numbers are refused."""
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, (Iterable, np.ndarray)):
        raise ValueError(f"{fn} takes a sequence of numbers, not a {type(values).__name__}")
    if not isinstance(values, np.ndarray):
        if isinstance(values, Sized):  # a huge range or list: refuse before numpy copies it
            check_memory(f"{fn} of {len(values):,} values", len(values) * _BYTES_PER_VALUE,
                         f"{_BYTES_PER_VALUE} B per value", "summarise fewer values")
        values = list(values)
    v = np.asarray(values)
    if v.ndim == 0:
        raise ValueError(f"{fn} takes a sequence of numbers, not a 0-d array")
    if v.dtype.kind not in "iuf":  # bool, complex, str, object (None, mixed)
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}.get(v.dtype.kind,
                                                                                           f"{v.dtype} values")
        raise ValueError(f"{fn} takes real numbers, got {what}")
    return v.astype(np.float64, copy=False)


def _scaled_sd(v: np.ndarray, axis: int | None) -> np.ndarray:
    """ddof-1 sd, computed on ``v / max|v|`` (no overflow for finite data); NaN where a value is non-finite."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        scale = np.max(np.abs(v), axis=axis, keepdims=True)
        scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
        sd = np.std(v / scale, axis=axis, ddof=1, keepdims=True) * scale
        sd = np.where(np.all(np.isfinite(v), axis=axis, keepdims=True), sd, np.nan)
    return sd.reshape(()) if axis is None else np.squeeze(sd, axis=axis)


def sample_sd(values: Iterable[float], axis: int | None = None) -> np.ndarray | float:
    """Sample standard deviation (ddof = 1) of ``values`` along ``axis``; 0 where there is a single value
    (NaN where a value is non-finite)."""
    v = _as_values("sample_sd", values)
    if axis is not None:
        if isinstance(axis, bool) or not isinstance(axis, (int, np.integer)):
            raise ValueError(f"sample_sd axis must be an integer or None, not {axis!r}")
        if not -v.ndim <= axis < v.ndim:
            raise ValueError(f"sample_sd axis {axis} is out of range for {v.ndim}-d values")
        axis = int(axis) % v.ndim
    n = v.size if axis is None else v.shape[axis]
    if n == 0:
        raise ValueError("sample_sd of no values")
    if n == 1:
        sd = np.where(np.isfinite(v), 0.0, np.nan)
        return float(sd.reshape(())) if axis is None else np.squeeze(sd, axis=axis)
    sd = _scaled_sd(v, axis)
    return float(sd) if axis is None else sd


def mean_sd(values: Iterable[float]) -> tuple[float, float]:
    """``(mean, sample sd)`` of a non-empty sequence of numbers (see :func:`sample_sd`)."""
    v = _as_values("mean_sd", values)
    if v.ndim != 1:
        raise ValueError(f"mean_sd takes a flat sequence of numbers, got an array of shape {v.shape}")
    if v.size == 0:
        raise ValueError("mean_sd of no values")
    with np.errstate(invalid="ignore", over="ignore"):
        scale = float(np.max(np.abs(v)))
        scale = scale if np.isfinite(scale) and scale > 0 else 1.0
        mean = float(np.mean(v / scale)) * scale
    return mean, float(sample_sd(v))
