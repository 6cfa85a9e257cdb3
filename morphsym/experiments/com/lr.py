"""Learning-rate search of the CoM experiment (paper supp. E.2) and the per-model rates of a sweep.

Each model variant of a sweep (robot, group, model, augmentation, width) is trained on the **full** training
split (fraction 1.0, seed 0) once per rate of the grid, with the sweep's epoch cap and patience; the rate
with the lowest validation MSE is chosen. Trials are stored as ``out/lr_search/lr<rate>/<run_id>.json`` (a
restarted search reuses them) and tabulated in ``out/lr_search.csv`` (:mod:`morphsym.experiments.lr_search`).
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from ...io import read_json
from ..lr_search import LrTableError, write_lr_table
from .plots import variant
from .train import RunConfig, legacy_run_id, run_id, run_one

__all__ = ["lr_key", "search_variants", "run_lr_search", "apply_lrs"]


def lr_key(cfg: RunConfig) -> str:
    """Key of a model variant in ``lr_search.csv``: ``robot/group/model/h<hidden>`` (model as
    :func:`~morphsym.experiments.com.plots.variant` names it)."""
    from .dataset import _display_name, _safe

    model = variant({"model": cfg.model, "aug": cfg.aug})
    return f"{_safe(_display_name(cfg.robot))}/{cfg.group}/{model}/h{int(cfg.hidden)}"


def search_variants(configs: Sequence[RunConfig]) -> list[RunConfig]:
    """One full-training-set configuration (fraction 1, seed 0) per model variant of ``configs``."""
    return list({lr_key(c): replace(c, fraction=1.0, seed=0, lr=None) for c in configs}.values())


def _trial_dir(out: Path, lr: float) -> Path:
    return out / "lr_search" / f"lr{lr:.4e}"


def _stored(path: Path, cfg: RunConfig) -> dict | None:
    from .sweep import _identity, _key

    if not path.is_file():
        return None
    try:
        obj = read_json(path, what="run file")
        same = _key(_identity(obj["config"])) == _key(_identity(cfg))
        return dict(obj["result"]) if same else None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"malformed run file {path} ({type(exc).__name__}: {exc}); move it away or delete "
                         "it") from None


def run_lr_search(configs: Sequence[RunConfig], grid: Sequence[float], out: str | Path, jobs: int = 1,
                  log=print) -> dict[str, float]:
    """Train every model variant of ``configs`` at every rate of ``grid`` on the full training split; write
    ``out/lr_search.csv``; return the chosen ``{lr_key: lr}``."""
    from .dataset import load_dataset
    from .sweep import _mkdir, _plain, _resolve_model_hashes, _run_in_worker, _worker_init

    out = Path(out)
    if int(jobs) < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    variants = _resolve_model_hashes(search_variants(configs))
    for spec in dict.fromkeys(c.dataset_spec for c in variants):
        load_dataset(spec, next(c.cache_dir for c in variants if c.dataset_spec == spec), progress=False)
    plan = [(replace(c, lr=float(lr)), _trial_dir(out, float(lr))) for lr in grid for c in variants]
    rows: dict[int, dict] = {}
    todo = []
    for i, (c, d) in enumerate(plan):
        done = _stored(d / f"{run_id(c)}.json", c)
        if done is None:  # a trial an older morphsym stored under the name without the setting
            done = _stored(d / f"{legacy_run_id(c)}.json", c)
        if done is not None:
            rows[i] = done
        else:
            todo.append(i)
    log(f"learning-rate search: {len(variants)} model variant(s) x {len(grid)} rates, {len(plan) - len(todo)} "
        f"trial(s) already done")
    t0 = time.perf_counter()

    def record(i: int, row: dict) -> None:
        rows[i] = row
        c = plan[i][0]
        log(f"[lr {len(rows)}/{len(plan)}] {lr_key(c)} lr {c.lr:.3g}: val_mse {row['val_mse']:.4g}, "
            f"{row['epochs']}/{c.max_epochs} epochs ({row.get('stopped', '?')}), {row['seconds']:.1f} s")

    for _, d in plan:
        _mkdir(d)
    if int(jobs) == 1:
        for i in todo:
            record(i, run_one(plan[i][0], out_dir=plan[i][1]))
    else:
        with mp.get_context("spawn").Pool(int(jobs), initializer=_worker_init) as pool:
            pending = [(i, pool.apply_async(_run_in_worker, (_plain(plan[i][0]), str(plan[i][1])))) for i in todo]
            for i, res in pending:
                record(i, res.get())
    trials = [{"key": lr_key(c), "lr": float(c.lr), "val_loss": float(rows[i]["val_mse"]),
               "epochs": int(rows[i]["epochs"]), "stopped": rows[i].get("stopped", ""),
               "test_mse": float(rows[i]["test_mse"]), "max_epochs": int(c.max_epochs),
               "patience": int(c.patience), "n_train": int(rows[i]["n_train"])}
              for i, (c, _) in enumerate(plan)]
    chosen = write_lr_table(out / "lr_search.csv", trials)
    log(f"learning-rate search: {len(todo)} trial(s) in {time.perf_counter() - t0:.1f} s; chosen rates in "
        f"{out / 'lr_search.csv'}: " + ", ".join(f"{k} {v:.3g}" for k, v in chosen.items()))
    return chosen


def apply_lrs(configs: Sequence[RunConfig], table: Mapping[str, float], source: str = "lr table") -> list[RunConfig]:
    """``configs`` with ``lr`` set from ``table`` (``{lr_key: lr}``): the exact key, else the one rate of the
    same robot and model variant; a variant with no (or an ambiguous) rate is refused."""
    out = []
    for c in configs:
        key = lr_key(c)
        if key in table:
            out.append(replace(c, lr=float(table[key])))
            continue
        robot, _, model, _ = key.split("/")
        same = {v for k, v in table.items()  # a key of another form ("solo", "cnn") is no rate of this variant
                if len(k.split("/")) == 4 and k.split("/")[0] == robot and k.split("/")[2] == model}
        if len(same) != 1:
            why = "no rate" if not same else f"{len(same)} different rates (for other groups / widths)"
            raise LrTableError(f"{source} has {why} for {key}; run --lr-search for it")
        out.append(replace(c, lr=float(same.pop())))
    return out
