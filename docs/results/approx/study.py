"""The approximate-equivariance study's table and figure (docs/limitations.md) from its sweep folders.

    python docs/results/approx/study.py runs/approx2/com-*-f*      # writes results.csv and approx_gap.png here

Reads each folder's results.csv (one robot, one training fraction), writes them concatenated to
``results.csv`` beside this script, prints the markdown table (``test_mse_raw``: mean +- sample sd over seeds,
how many runs stopped early by patience and how many hit their epoch cap; RPP's learned gap) and draws
``approx_gap.png``: each model's test MSE relative to the MLP's of the same seed (ratio - 1) against the robot's
identification residual, one panel per training-set size.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
#: identification residuals of the raw URDFs, the x axis
RESIDUAL = {"hyq": 9.6e-2, "baxter": 3.8e-2, "anymal_c": 2.1e-2, "atlas": 9.3e-3}
NAMES = {"hyq": "HyQ", "baxter": "Baxter", "anymal_c": "ANYmal-C", "atlas": "Atlas"}
MODELS = ("mlp", "mlp-aug", "emlp", "rpp")
LABELS = {"mlp": "MLP", "mlp-aug": "MLP-aug", "emlp": "EMLP", "rpp": "RPP"}
COLORS = {"mlp-aug": "tab:orange", "emlp": "tab:blue", "rpp": "tab:green"}


def read_rows(folders: list[Path]) -> list[dict]:
    rows = []
    for folder in folders:
        with open(folder / "results.csv", newline="") as fh:
            rows += list(csv.DictReader(fh))
    for r in rows:
        if r["robot"] not in RESIDUAL:
            raise ValueError(f"unknown robot {r['robot']!r} in the results")
    return rows


def _mean_sd(values: list[float]) -> tuple[float, float]:
    v = np.asarray(values, float)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else float("nan")


def _fmt(values: list[float]) -> str:
    m, sd = _mean_sd(values)
    return f"{m:.3g}" if not np.isfinite(sd) else f"{m:.3g} +- {sd:.1g}"


def cells(rows: list[dict]) -> dict[tuple, list[dict]]:
    out = defaultdict(list)
    for r in rows:
        out[(r["robot"], int(r["n_train"]), r["model"])].append(r)
    return out


def table(rows: list[dict]) -> str:
    by = cells(rows)
    lines = ["| robot (raw residual) | n_train | " + " | ".join(LABELS[m] for m in MODELS)
             + " | RPP gap | stopped early / capped |",
             "|---" * (len(MODELS) + 4) + "|"]
    for robot in sorted(RESIDUAL, key=RESIDUAL.get, reverse=True):
        for n in sorted({k[1] for k in by if k[0] == robot}):
            runs = {m: by.get((robot, n, m), []) for m in MODELS}
            means = {m: _mean_sd([float(r["test_mse_raw"]) for r in v])[0] for m, v in runs.items() if v}
            best = min(means, key=means.get)
            row = [f"{NAMES[robot]} ({RESIDUAL[robot]:.2g})", f"{n:,}"]
            for m in MODELS:
                v = [float(r["test_mse_raw"]) for r in runs[m]]
                text = f"{_fmt(v)} ({len(v)})" if v else "-"
                row.append(f"**{text}**" if m == best else text)
            gaps = [float(r["symmetry_gap"]) for r in runs["rpp"]]
            row.append(_fmt(gaps) if gaps else "-")
            stops = []
            for m in MODELS:
                early = sum(r["stopped"] == "patience" for r in runs[m])
                stops.append(f"{early}/{len(runs[m]) - early}")
            row.append(" ".join(stops))
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def relative_to_mlp(rows: list[dict]) -> dict[tuple, list[float]]:
    """``{(robot, n_train, model): [test_mse_raw / MLP's of the same seed - 1, ...]}``."""
    mlp = {(r["robot"], int(r["n_train"]), r["seed"]): float(r["test_mse_raw"]) for r in rows if r["model"] == "mlp"}
    out = defaultdict(list)
    for r in rows:
        key = (r["robot"], int(r["n_train"]), r["seed"])
        if r["model"] != "mlp" and key in mlp:
            out[(r["robot"], int(r["n_train"]), r["model"])].append(float(r["test_mse_raw"]) / mlp[key] - 1.0)
    return out


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rel = relative_to_mlp(rows)
    sizes = sorted({k[1] for k in rel})
    fig, axes = plt.subplots(1, len(sizes), figsize=(4.6 * len(sizes), 3.8), sharey=True, squeeze=False)
    for ax, n in zip(axes[0], sizes):
        for j, m in enumerate(MODELS[1:]):
            pts = [(RESIDUAL[rb], *_mean_sd(v)) for (rb, nn, mm), v in rel.items() if nn == n and mm == m]
            if not pts:
                continue
            x, y, sd = (np.array(c) for c in zip(*sorted(pts)))
            shift = 1.0 + 0.05 * (j - 1)  # spread the three models' markers apart
            ax.errorbar(x * shift, 100 * y, yerr=100 * np.nan_to_num(sd), color=COLORS[m], marker="o", capsize=3,
                        label=LABELS[m])
        ax.axhline(0.0, color="tab:red", lw=1, ls="--", label="MLP")
        ax.set_xscale("log")
        ax.set_xlim(6e-3, 1.5e-1)
        ax.set_xticks(list(RESIDUAL.values()), [f"{NAMES[rb]}\n{r:.1e}" for rb, r in RESIDUAL.items()], fontsize=8)
        ax.minorticks_off()
        ax.set_xlabel("identification residual of the raw URDF")
        ax.set_title(f"{n:,} training samples")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("test MSE relative to the MLP (%)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str]) -> int:
    folders = [Path(a) for a in argv]
    if not folders:
        raise SystemExit(__doc__)
    rows = read_rows(folders)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(HERE / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print(table(rows))
    rel = relative_to_mlp(rows)
    print("\nrelative to the MLP (same seed), mean +- sd %:")
    for (rb, n, m), v in sorted(rel.items(), key=lambda kv: (-RESIDUAL[kv[0][0]], kv[0][1], kv[0][2])):
        mean, sd = _mean_sd(v)
        print(f"  {NAMES[rb]:9s} {n:6d} {LABELS[m]:8s} {100 * mean:+6.1f} +- {100 * sd:.1f} ({len(v)})")
    figure(rows, HERE / "approx_gap.png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
