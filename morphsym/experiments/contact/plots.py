"""Figures of the contact experiment: test metrics bar chart (paper Fig. 3 right), sample efficiency, confusion."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ...stats import sample_sd
from ..convergence import capped_note

__all__ = ["plot_metric_bars", "plot_confusion", "plot_sample_efficiency", "plot_all"]

BAR_METRICS = (("acc", "Acc"), ("f1_lf", "LF"), ("f1_rf", "RF"), ("f1_lh", "LH"), ("f1_rh", "RH"),
               ("mean_f1", "mean F1"), ("balanced_acc", "bal. acc"))
LABELS = {"cnn": "CNN", "cnn-aug": "CNN-aug", "ecnn": "E-CNN"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    from ...io import save_figure

    return save_figure(fig, path, dpi=120, bbox_inches="tight")


def plot_metric_bars(rows: Sequence[Mapping], path: str | Path, fraction: float | None = None) -> Path:
    """Grouped bars (mean +- sample sd over seeds) of accuracy and per-leg F1 per model at one training fraction."""
    plt = _plt()
    fraction = max(r["fraction"] for r in rows) if fraction is None else fraction
    sel = [r for r in rows if r["fraction"] == fraction]
    models = list(dict.fromkeys(r["model"] for r in sel))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    width = 0.8 / max(1, len(models))
    xs = np.arange(len(BAR_METRICS))
    for k, m in enumerate(models):
        vals = np.array([[r[key] for key, _ in BAR_METRICS] for r in sel if r["model"] == m])
        ax.bar(xs + (k - (len(models) - 1) / 2) * width, vals.mean(0), width, yerr=sample_sd(vals, axis=0), capsize=2,
               label=f"{LABELS.get(m, m)} (n={len(vals)})")
    ax.set_xticks(xs, [lab for _, lab in BAR_METRICS])
    lo = min(r[key] for r in sel for key, _ in BAR_METRICS)
    ax.set_ylim(max(0.0, lo - 0.1), 1.0)
    ax.set_ylabel("test score")
    note = capped_note(sel)  # a figure built from capped runs says so in its title
    ax.set_title(f"contact-state classification, training fraction {fraction:g}" + (f"\n{note}" if note else ""),
                 fontsize=9 if note else None)
    ax.legend(fontsize=8)
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


def plot_confusion(cm: np.ndarray, path: str | Path, title: str = "") -> Path:
    """Row-normalised 16 x 16 confusion matrix (true state on rows)."""
    plt = _plt()
    cm = np.asarray(cm, dtype=np.float64)
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    im = ax.imshow(norm, vmin=0, vmax=1, cmap="viridis")
    ax.set_xlabel("predicted state y = 8 RF + 4 LF + 2 RH + LH")
    ax.set_ylabel("true state")
    ax.set_xticks(range(cm.shape[1]))
    ax.set_yticks(range(cm.shape[0]))
    ax.tick_params(labelsize=7)
    ax.set_title(title)
    fig.colorbar(im, ax=ax, fraction=0.046, label="recall per true state")
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


def plot_sample_efficiency(rows: Sequence[Mapping], path: str | Path) -> Path:
    """Test accuracy and mean leg F1 versus number of training windows (log-log / semi-log, as Fig. 3)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for m in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == m]
        ns = sorted({r["train_windows"] for r in mine})
        for ax, key in zip(axes, ("acc", "mean_f1")):
            vals = [[r[key] for r in mine if r["train_windows"] == n] for n in ns]
            mean = np.array([np.mean(v) for v in vals])
            std = np.array([sample_sd(v) for v in vals])
            ax.plot(ns, mean, "o-", label=LABELS.get(m, m))
            ax.fill_between(ns, mean - std, mean + std, alpha=0.2)
    axes[0].set_xscale("log")
    axes[0].set_yscale("log")
    axes[1].set_xscale("log")
    axes[0].set_ylabel("test accuracy")
    axes[1].set_ylabel("mean leg F1")
    note = capped_note(rows)
    if note:
        fig.suptitle(note, fontsize=9)
    for ax in axes:
        ax.set_xlabel("training windows")
        ax.legend(fontsize=8)
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


def plot_all(rows: Sequence[Mapping], confusions: Mapping[str, np.ndarray], out_dir: str | Path) -> list[Path]:
    """metrics_bars.png, confusion_<model>.png (largest fraction), sample_efficiency.png (if several)."""
    out = Path(out_dir)
    for r in rows:
        bad = [key for key, _ in BAR_METRICS if not np.isfinite(float(r.get(key, np.nan)))]
        if bad:
            raise ValueError(f"cannot plot the contact metrics: run {r.get('model')} seed={r.get('seed')} "
                             f"fraction={r.get('fraction')} has non-finite {', '.join(bad)}")
    paths = [plot_metric_bars(rows, out / "metrics_bars.png")]
    top = max(r["fraction"] for r in rows)
    for key, cm in confusions.items():
        model, frac = key.split("|")
        if float(frac) == top:
            paths.append(plot_confusion(cm, out / f"confusion_{model}.png",
                                        f"{LABELS.get(model, model)}, test (summed over seeds)"))
    if len({r["fraction"] for r in rows}) > 1:
        paths.append(plot_sample_efficiency(rows, out / "sample_efficiency.png"))
    return paths
