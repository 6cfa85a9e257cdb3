"""Summary statistics of repeated runs (seeds), shared by every experiment's tables and plots.

``mean +- sd`` over seeds uses the *sample* standard deviation, ``sd = sqrt(sum (x - mean)^2 / (n - 1))``
(ddof = 1, the unbiased variance estimate; numpy's default ddof = 0 understates it by ``sqrt((n-1)/n)``, 18 %
at three seeds). One run has no spread: its sd is 0 (printed with its ``n``, so it is not mistaken for
agreement between seeds).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["mean_sd", "sample_sd"]


def sample_sd(values: Iterable[float], axis: int | None = None) -> np.ndarray | float:
    """Sample standard deviation (ddof = 1) of ``values`` along ``axis``; 0 where there is a single value."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    n = v.size if axis is None else v.shape[axis]
    if n == 0:
        raise ValueError("sample_sd of no values")
    if n == 1:
        return 0.0 if axis is None else np.zeros(np.delete(v.shape, axis))
    sd = np.std(v, axis=axis, ddof=1)
    return float(sd) if axis is None else sd


def mean_sd(values: Iterable[float]) -> tuple[float, float]:
    """``(mean, sample sd)`` of a non-empty sequence of numbers (see :func:`sample_sd`)."""
    v = np.asarray(list(values), dtype=float)
    if v.size == 0:
        raise ValueError("mean_sd of no values")
    return float(v.mean()), float(sample_sd(v))
