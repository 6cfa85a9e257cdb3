"""`morphsym experiment rl`: PPO plain vs augmented vs mirror loss vs equivariant actor-critic (and the recurrent
gru, gru-mirror, equivariant-gru), same budget.

Per (method, seed) a JSON under ``out/runs/`` (``<method>_s<seed>-<budget hash>.json``: row + learning curve) and
the actor's state dict; a rerun with the same budget skips finished runs (resumable; files an older morphsym named
``<method>_s<seed>.json`` are read too). Run files are renamed in under the folder's lock, and ``results.csv`` and
``curves.png`` are rebuilt under it from every run file of this budget, so two processes on one folder lose no
run. Writes ``results.csv``, ``curves.png`` (mean episode return
vs environment steps, mean +- sd over seeds) and ``gait_<method>.png`` (a filmstrip of seed 0's gait from a
state s and from its mirror g_s.s, with the feet of the mirrored run relabelled: identical panels mean the
gait is exactly symmetric).
"""

from __future__ import annotations

import io
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from ..io import atomic_write_bytes, folder_lock, plain_texts, read_json, save_figure, write_csv, write_json
from ..stats import sample_sd
from .layout import LayoutError
from .train import METHODS, Budget, budget_dict, evaluate_policy, train_run

__all__ = ["COLUMNS", "run_experiment", "plot_curves", "plot_gait", "summarize"]

COLUMNS = ["method", "seed", "iterations", "env_steps", "train_return", "return", "episode_length",
           "symmetry_index", "contact_asymmetry", "actor_params", "critic_params", "wall_s"]


def _load_done(path: Path, budget: dict) -> dict | None:
    if not path.is_file():
        return None
    try:
        rec = read_json(path, what="run record")
    except (ValueError, OSError):
        return None
    return rec if isinstance(rec, dict) and rec.get("budget") == budget and "row" in rec else None


def _run_stem(method: str, seed: int, budget: dict) -> str:
    from ..experiments.common import setting_hash

    return f"{method}_s{seed}-{setting_hash(budget)}"


def _find_done(runs: Path, method: str, seed: int, budget: dict) -> dict | None:
    """The finished run of this budget, under its name or the older one without the budget hash."""
    for name in (_run_stem(method, seed, budget), f"{method}_s{seed}"):
        rec = _load_done(runs / f"{name}.json", budget)
        if rec is not None:
            return rec
    return None


def _budget_runs(runs: Path, methods, budget: dict) -> tuple[list[dict], dict]:
    """(rows, {method: [curve, ...]}) of every run file in ``runs`` with this budget, methods in ``methods``
    order first (then any other method), seeds ascending; one per (method, seed)."""
    found: dict[tuple, dict] = {}
    for p in sorted(runs.glob("*.json")) if runs.is_dir() else []:
        rec = _load_done(p, budget)
        if rec is not None and isinstance(rec.get("row"), dict) and "method" in rec["row"]:
            key = (str(rec["row"]["method"]), int(rec["row"].get("seed", 0)))
            if key not in found or "-" in p.stem:  # the newer name wins over the older one
                found[key] = rec
    order = {m: i for i, m in enumerate([*methods, *(m for m in METHODS if m not in methods)])}
    keys = sorted(found, key=lambda k: (order.get(k[0], len(order)), k[0], k[1]))
    curves: dict[str, list] = {}
    for k in keys:
        curves.setdefault(k[0], []).append(found[k].get("curve", []))
    return [found[k]["row"] for k in keys], curves


def run_experiment(methods, seeds, budget: Budget, out, device: str = "cpu", progress: bool = True,
                   plots: bool = True, log=print) -> list[dict]:
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise LayoutError(f"unknown methods {unknown or methods}; choose from {', '.join(METHODS)}")
    budget.validate()
    out = Path(out)
    runs = out / "runs"
    bd = budget_dict(budget)
    films: dict[str, dict] = {}
    for method in methods:
        for seed in seeds:
            path = runs / f"{_run_stem(method, seed, bd)}.json"
            rec = _find_done(runs, method, seed, bd)
            if rec is None:
                t0 = time.perf_counter()
                cb = None
                if progress:
                    def cb(it, c, method=method, seed=seed):
                        if it % 10 == 0 or it == budget.iterations - 1:
                            log(f"  {method} seed {seed} it {it + 1}/{budget.iterations} return "
                                f"{c['mean_return']:.3f} ({c['wall_s']:.0f} s)")
                res = train_run(method, seed, budget, device=device, progress=cb)
                ev = evaluate_policy(res["alg"], budget, seed, device=device)
                tail = [c["mean_return"] for c in res["curve"][-10:] if np.isfinite(c["mean_return"])]
                row = {"method": method, "seed": seed, "iterations": budget.iterations,
                       "env_steps": res["curve"][-1]["env_steps"],
                       "train_return": float(np.mean(tail)) if tail else float("nan"),
                       "return": ev["return"], "episode_length": ev["episode_length"],
                       "symmetry_index": ev["symmetry_index"], "contact_asymmetry": ev["contact_asymmetry"],
                       "actor_params": res["actor_params"], "critic_params": res["critic_params"],
                       "wall_s": round(time.perf_counter() - t0, 1)}
                buf = io.BytesIO()
                torch.save(res["alg"].actor.state_dict(), buf)
                rec = {"budget": bd, "row": row, "curve": res["curve"]}
                with folder_lock(runs):
                    atomic_write_bytes(runs / f"{method}_s{seed}_actor.pt", buf.getvalue())
                    write_json(path, rec)
                if seed == seeds[0] and plots:
                    films[method] = gait_pair(res["alg"], budget, seed, device)
                log(f"{method} seed {seed}: return {row['return']:.3f}, symmetry index {row['symmetry_index']:.3g}, "
                    f"contact asymmetry {row['contact_asymmetry']:.3f} ({row['wall_s']:.0f} s)")
    mine = {(m, int(s)) for m in methods for s in seeds}
    with folder_lock(runs):  # every run of this budget, also those another process finished meanwhile
        rows, curves = _budget_runs(runs, methods, bd)
        write_csv(out / "results.csv", rows, COLUMNS)
        if plots:
            plot_curves(curves, out / "curves.png")
    if plots:
        for method, film in films.items():
            plot_gait(film, out / f"gait_{method}.png", title=f"{method}: {METHODS[method]}")
    return [r for r in rows if (r["method"], int(r["seed"])) in mine]


@torch.no_grad()
def gait_pair(alg, budget: Budget, seed: int, device: str = "cpu", steps: int = 100) -> dict:
    """Roll the deterministic policy out from a state s and from g_s.s (one env each); contacts and poses."""
    from .env import QuadrupedVelocityEnv

    env = QuadrupedVelocityEnv(budget.env_config(2), device=device, seed=20_000 + seed)
    snap = env.snapshot()
    mir = env.mirror_snapshot("g_s", {k: v[:1] for k, v in snap.items()})
    both = {k: (np.concatenate([snap[k][:1], mir[k]]) if isinstance(v, np.ndarray)
                else torch.cat([snap[k][:1], mir[k]])) for k, v in snap.items()}
    env.restore(both)
    actor = alg.get_policy() if hasattr(alg, "get_policy") else alg.actor
    actor.reset()  # a recurrent policy: both runs from the zero state
    obs = env.get_observations()
    sym = env.symmetry
    sag = sym.group.index("g_s")
    R = sym.base_matrix(sag)
    contacts, feet, base = [], [], []
    for _ in range(steps):
        obs, _, dones, _ = env.step(actor(obs))
        if dones.any():
            break
        contacts.append(env.contacts.copy())
        feet.append(env.feet_pos.copy())
        base.append(env.state[:, 1:4].copy())
    actor.reset()
    c, f, b = np.array(contacts), np.array(feet), np.array(base)
    perm = sym.rep_limbs.perms[sag]
    # bring the mirrored run back: feet relabelled by the limb permutation, positions reflected by R
    c[:, 1] = c[:, 1][:, perm]
    f[:, 1] = f[:, 1][:, perm] @ R.T
    b[:, 1] = b[:, 1] @ R.T
    return {"contacts": c, "feet": f, "base": b, "limbs": list(sym.limb_names), "dt": env.cfg.dt}


def plot_gait(film: dict, path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c, f, b = film["contacts"], film["feet"], film["base"]
    T = len(c)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), gridspec_kw={"height_ratios": [1, 1, 1.6]})
    for k, (ax, label) in enumerate(zip(axes[:2], ("from s", "from g_s.s, mirrored back"))):
        ax.imshow(c[:, k].T if T else np.zeros((len(film["limbs"]), 1)), aspect="auto", cmap="Greys",
                  interpolation="nearest", extent=(0, T * film["dt"], len(film["limbs"]) - 0.5, -0.5))
        ax.set_yticks(range(len(film["limbs"])), film["limbs"])
        ax.set_title(f"foot contacts {label}", fontsize=9)
    axes[1].set_xlabel("time (s)")
    ax = axes[2]
    for k, (col, label) in enumerate((("C0", "from s"), ("C3", "from g_s.s, mirrored back"))):
        for t in range(0, T, max(1, T // 6)):
            pts = f[t, k]
            ax.scatter(pts[:, 0], pts[:, 1], s=18, c=col, alpha=0.3 + 0.7 * t / max(T, 1),
                       marker="o" if k == 0 else "x")
        if T:
            ax.plot(b[:, k, 0], b[:, k, 1], color=col, label=label)
    ax.set_aspect("equal")
    ax.set_title("top view: base path and feet (every T/6 steps)", fontsize=9)
    ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    plain_texts(fig)  # names are text, never mathtext (before anything draws)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def plot_curves(curves: dict, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for method, runs in curves.items():
        n = min(len(r) for r in runs)
        steps = np.array([c["env_steps"] for c in runs[0][:n]])
        vals = np.array([[c["mean_return"] for c in r[:n]] for r in runs], dtype=float)
        with warnings.catch_warnings():  # iterations in which no episode finished are NaN for every seed
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(vals, axis=0)  # sample sd (ddof=1) over the seeds; NaN (no band) where one seed is finite
            sd = np.nanstd(vals, axis=0, ddof=1) if len(runs) > 1 else np.zeros_like(mean)
        ax.plot(steps, mean, label=method)
        ax.fill_between(steps, mean - sd, mean + sd, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean episode return (training)")
    ax.legend()
    plain_texts(fig)  # names are text, never mathtext (before anything draws)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def summarize(rows: list[dict]) -> str:
    """A text table: per method, mean +- sd over seeds of return, length, symmetry index, asymmetry, wall time."""
    keys = ("return", "episode_length", "symmetry_index", "contact_asymmetry", "wall_s")
    w = max([12, *(len(str(r["method"])) for r in rows)])
    lines = [f"{'method':<{w}} {'seeds':>5} " + " ".join(f"{k:>22}" for k in keys)]
    for m in dict.fromkeys(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == m]
        cells = []
        for k in keys:
            v = np.array([r[k] for r in sel], dtype=float)
            cells.append(f"{v.mean():.4g} +- {sample_sd(v):.2g}")
        lines.append(f"{m:<{w}} {len(sel):>5} " + " ".join(f"{c:>22}" for c in cells))
    return "\n".join(lines)
