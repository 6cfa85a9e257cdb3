"""The paper's learning-rate protocol (supp. E.2): a log-spaced grid, each rate trained on the full training set,
the rate with the lowest validation loss chosen per model; the table of trials is ``lr_search.csv``.

Shared by the CoM and contact experiments: :func:`lr_grid`, :func:`choose`, :func:`write_lr_table` and
:func:`read_lr_table` (``--lr-from FILE``). ``lr_search.csv`` has one row per (model key, rate) trial with the
columns of :data:`LR_COLUMNS` first; ``chosen`` is 1 on the row picked for its key.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["PAPER_GRID_SIZE", "MAX_LR", "lr_grid", "parse_lr_range", "choose", "write_lr_table", "read_lr_table",
           "LR_COLUMNS", "LrTableError"]

#: the paper's grid: 20 log-spaced learning rates (its range is not stated; each experiment sets a default)
PAPER_GRID_SIZE = 20
LR_COLUMNS = ["key", "lr", "val_loss", "chosen", "epochs", "stopped"]
#: the largest learning rate accepted anywhere: Adam moves each weight by about lr per step, so a larger rate is no
#: rate (from about 3e38 on, torch's Adam step fails with a RuntimeError instead of training)
MAX_LR = 1e3


class LrTableError(ValueError):
    """An ``lr_search.csv`` that cannot be used (unreadable, malformed, or without a rate for a model)."""


def lr_grid(size: int = PAPER_GRID_SIZE, low: float = 1e-5, high: float = 1e-1) -> list[float]:
    """``size`` learning rates log-spaced from ``low`` to ``high`` (both included; one value when size is 1)."""
    size = int(size)
    if size < 1:
        raise ValueError(f"--lr-grid must be >= 1, got {size}")
    if size > 1000:
        raise ValueError(f"--lr-grid {size} is too many trials (at most 1000)")
    low, high = float(low), float(high)
    if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high <= MAX_LR):
        raise ValueError(f"--lr-range must be two finite rates 0 < LOW <= HIGH <= {MAX_LR:g}, got {low:g},{high:g}")
    if size == 1:
        return [low]
    return [float(v) for v in np.geomspace(low, high, size)]


def parse_lr_range(text) -> tuple[float, float]:
    """``"LOW,HIGH"`` (or a parsed pair) -> (low, high), validated as for :func:`lr_grid`."""
    parts = [t.strip() for t in str(text).split(",") if t.strip()] if isinstance(text, str) else list(text)
    try:
        vals = [float(t) for t in parts]
    except (TypeError, ValueError):
        raise ValueError(f"--lr-range must be LOW,HIGH (two numbers), got {text!r}") from None
    if len(vals) != 2:
        raise ValueError(f"--lr-range must be LOW,HIGH (two numbers), got {text!r}")
    lr_grid(2, *vals)
    return vals[0], vals[1]


def choose(trials: Sequence[Mapping]) -> dict[str, float]:
    """``{key: lr}``: per key the rate with the lowest finite ``val_loss`` (ties: the smaller rate).
    A key whose every trial diverged is refused."""
    best: dict[str, tuple[float, float]] = {}
    keys = list(dict.fromkeys(str(t["key"]) for t in trials))
    for t in trials:
        v, lr = float(t["val_loss"]), float(t["lr"])
        if not math.isfinite(v):
            continue
        k = str(t["key"])
        if k not in best or (v, lr) < best[k]:
            best[k] = (v, lr)
    missing = [k for k in keys if k not in best]
    if missing:
        raise LrTableError(f"every learning rate diverged for {', '.join(missing)}; widen or lower --lr-range")
    return {k: lr for k, (_, lr) in best.items()}


def write_lr_table(path: str | Path, trials: Sequence[Mapping]) -> dict[str, float]:
    """Write ``lr_search.csv`` (every trial, ``chosen`` marked); returns the chosen ``{key: lr}``."""
    from ..io import write_csv

    chosen = choose(trials)
    rows = [{**t, "chosen": int(float(t["lr"]) == chosen[str(t["key"])])} for t in trials]
    extra = [k for k in dict.fromkeys(k for r in rows for k in r) if k not in LR_COLUMNS]
    write_csv(path, rows, fieldnames=LR_COLUMNS + extra)
    return chosen


def read_lr_table(path: str | Path) -> dict[str, float]:
    """The chosen ``{key: lr}`` of an ``lr_search.csv`` (``--lr-from``); malformed files are refused."""
    from ..io import read_regular_text

    path = Path(path)
    text = read_regular_text(path, max_bytes=16 * 1024 ** 2, what="learning-rate table")
    reader = csv.DictReader(io.StringIO(text))
    try:  # a field over csv's 128 kB limit raised _csv.Error, no ValueError
        fieldnames, rows = reader.fieldnames, list(reader)
    except csv.Error as exc:
        raise LrTableError(f"{path}, line {reader.line_num + 1}: not a CSV ({exc})") from None
    need = {"key", "lr", "chosen"}
    if fieldnames is None or not need <= set(fieldnames):
        raise LrTableError(f"{path}: not an lr_search.csv (needs columns {', '.join(sorted(need))})")
    out: dict[str, float] = {}
    for n, row in enumerate(rows, start=2):
        if str(row.get("chosen", "")).strip() not in ("1", "True", "true"):
            continue
        try:
            lr = float(row["lr"])
        except (TypeError, ValueError):
            raise LrTableError(f"{path}, line {n}: lr {row.get('lr')!r} is not a number") from None
        if not (math.isfinite(lr) and 0 < lr <= MAX_LR):
            raise LrTableError(f"{path}, line {n}: lr {lr!r} must be a finite number > 0 (at most {MAX_LR:g})")
        key = str(row["key"])
        if key in out and out[key] != lr:
            raise LrTableError(f"{path}: two chosen rates for {key} ({out[key]:g} and {lr:g})")
        out[key] = lr
    if not out:
        raise LrTableError(f"{path}: no chosen learning rate (no row with chosen = 1)")
    return out
