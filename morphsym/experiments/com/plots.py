"""Sample-efficiency plots: test MSE vs number of training samples, mean +- sd over seeds, log-log."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...stats import mean_sd
from ..convergence import capped_note, capped_runs, is_capped

__all__ = ["aggregate", "plot_sample_efficiency", "variant", "capped_runs", "capped_note"]

MODEL_COLORS = {"mlp": "tab:red", "mlp-aug": "tab:orange", "emlp": "tab:blue", "mlp-aug-batch": "tab:brown",
                "mlp-aug-orbit": "tab:olive"}
MODEL_LABELS = {"mlp": "MLP", "mlp-aug": "MLP-aug", "emlp": "EMLP", "mlp-aug-batch": "MLP-aug (per batch)",
                "mlp-aug-orbit": "MLP-aug (orbit)"}


def variant(row: dict) -> str:
    """The model as the summaries name it: ``mlp-aug`` with a non-default augmentation gets it appended
    (``mlp-aug-orbit``, ``mlp-aug-batch``)."""
    model, aug = str(row.get("model")), str(row.get("aug") or "random")
    return f"{model}-{aug}" if model == "mlp-aug" and aug != "random" else model


def aggregate(rows: Sequence[dict], metric: str = "test_mse", keys=("model", "group", "hidden", "n_train"),
              with_capped: bool = False):
    """``{key tuple: (mean, sd, count)}`` of ``metric`` over the rows sharing ``keys`` (sample sd, ddof=1:
    :func:`morphsym.stats.sample_sd`);
    the ``model`` key is the :func:`variant`. ``with_capped=True`` adds a fourth entry: how many of the runs
    hit their epoch cap (:func:`is_capped`)."""
    groups: dict[tuple, list[float]] = defaultdict(list)
    capped: dict[tuple, int] = defaultdict(int)
    for r in rows:
        if metric not in r:
            raise ValueError(f"result rows have no column {metric!r}")
        key = tuple(variant(r) if k == "model" else _norm(r[k]) for k in keys)
        groups[key].append(float(r[metric]))
        capped[key] += int(is_capped(r))
    if with_capped:
        return {k: (*mean_sd(v), len(v), capped[k]) for k, v in groups.items()}
    return {k: (*mean_sd(v), len(v)) for k, v in groups.items()}


def _as_float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _norm(v):
    try:
        f = float(v)
        return int(f) if f.is_integer() else f
    except (TypeError, ValueError):
        return v


def plot_sample_efficiency(rows: Sequence[dict], path: str | Path, title: str | None = None,
                           metric: str = "test_mse") -> Path:
    """One line per (model variant, group, hidden) present, shaded +- sd over seeds; labels show what varies.
    When some runs hit their epoch cap the title says how many (:func:`capped_note`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        raise ValueError("no results to plot")
    bad = [r for r in rows if not np.isfinite(_as_float(r.get(metric)))]
    if bad:
        names = ", ".join(f"{r.get('model')} h{r.get('hidden')} f{r.get('fraction')} s{r.get('seed')}" for r in bad[:3])
        raise ValueError(f"cannot plot {metric}: {len(bad)} of {len(rows)} result rows have a non-finite value "
                         f"({names}{', ...' if len(bad) > 3 else ''}); leave them out (diverged runs?)")
    agg = aggregate(rows, metric)
    lines: dict[tuple, list[tuple[int, float, float]]] = defaultdict(list)
    for (model, group, hidden, n), (m, sd, _) in agg.items():
        lines[(model, group, hidden)].append((n, m, sd))
    groups = sorted({k[1] for k in lines})
    hiddens = sorted({k[2] for k in lines})
    styles = ["-", "--", ":", "-."]
    markers = ["o", "s", "^", "D", "v"]
    fig, ax = plt.subplots(figsize=(6.0, 4.2), dpi=120)
    for (model, group, hidden), pts in sorted(lines.items(), key=lambda kv: (str(kv[0][0]), kv[0][1], kv[0][2])):
        pts.sort()
        n = np.array([p[0] for p in pts], float)
        m = np.array([p[1] for p in pts])
        sd = np.array([p[2] for p in pts])
        label = MODEL_LABELS.get(model, str(model))
        if len(groups) > 1:
            label += f" {group}"
        if len(hiddens) > 1:
            label += f" hc={hidden}"
        color = MODEL_COLORS.get(model)
        ls = styles[groups.index(group) % len(styles)] if len(groups) > 1 else "-"
        mk = markers[hiddens.index(hidden) % len(markers)]
        alpha = 0.45 + 0.55 * (hiddens.index(hidden) + 1) / len(hiddens)
        ax.plot(n, m, ls, marker=mk, color=color, alpha=alpha, label=label, ms=4)
        ax.fill_between(n, np.maximum(m - sd, m * 1e-3), m + sd, color=color, alpha=0.12, lw=0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("training samples")
    ax.set_ylabel("test MSE (standardized, test orbit)" if metric == "test_mse" else metric)
    note = capped_note(rows)  # a figure built from capped runs says so in its title
    full_title = "\n".join(t for t in (title, note) if t)
    if full_title:
        ax.set_title(full_title, fontsize=9 if note else None)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2 if len(lines) > 6 else 1)
    from ...io import plain_texts

    plain_texts(fig)  # names are text, never mathtext (before anything draws)
    fig.tight_layout()
    from ...io import save_figure

    path = save_figure(fig, path)
    plt.close(fig)
    return path
