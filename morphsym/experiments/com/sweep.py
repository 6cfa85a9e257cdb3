"""Sweeps of CoM runs over models x widths x training fractions x seeds, serially, in local worker processes
(``jobs > 1``, multiprocessing spawn, one torch thread each) or on a Ray cluster (``ray_address``).

Every run writes ``out/runs/<run_id>.json``; finished runs are skipped when a sweep is restarted. The sweep
ends by writing ``out/results.csv`` (:data:`~morphsym.experiments.com.train.RESULT_COLUMNS` first) and
``out/sample_efficiency.png``.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

from .. import common
from .dataset import load_dataset
from .train import RESULT_COLUMNS, RunConfig, run_id, run_one

__all__ = ["sweep_configs", "run_sweep", "collect_results"]


def sweep_configs(base: RunConfig, models: Sequence[str], hidden: Sequence[int], fractions: Sequence[float],
                  seeds: Sequence[int], groups: Sequence[str] | None = None) -> list[RunConfig]:
    """The grid (groups x models x hidden x fractions x seeds), each a validated :class:`RunConfig`."""
    groups = list(groups) if groups else [base.group]
    return [replace(base, group=g, model=m, hidden=int(h), fraction=float(f), seed=int(s))
            for g, m, h, f, s in itertools.product(groups, models, hidden, fractions, seeds)]


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def _run_in_worker(cfg_dict: dict, runs_dir: str) -> dict:
    return run_one(RunConfig(**cfg_dict), out_dir=runs_dir)


def _done_row(path: Path, cfg: RunConfig) -> dict | None:
    """The stored result of ``cfg`` if ``path`` holds a finished run with exactly this configuration."""
    try:
        obj = json.loads(path.read_text())
        return obj["result"] if obj["config"] == json.loads(json.dumps(asdict(cfg))) else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def run_sweep(configs: Sequence[RunConfig], out: str | Path, jobs: int = 1, ray_address: str | None = None,
              progress: bool = True, plot: bool = True, title: str | None = None,
              runs_dir: str | Path | None = None) -> list[dict]:
    """Run (or resume) ``configs``; write results.csv and sample_efficiency.png under ``out``; return the rows.

    Run files go to ``runs_dir`` (default ``out/runs``); sweeps sharing it reuse each other's finished runs.
    """
    out = Path(out)
    runs_dir = Path(runs_dir) if runs_dir is not None else out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if int(jobs) < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    # generate/cache each dataset once in this process so that workers only read it
    for spec in dict.fromkeys(c.dataset_spec for c in configs):
        cache = next(c.cache_dir for c in configs if c.dataset_spec == spec)
        load_dataset(spec, cache, progress=progress)
    rows: dict[str, dict] = {}
    todo = []
    for c in configs:
        done = _done_row(runs_dir / f"{run_id(c)}.json", c)
        if done is not None:
            rows[run_id(c)] = done
        else:
            todo.append(c)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(configs), initial=len(configs) - len(todo), desc="runs", unit="run")
    t0 = time.perf_counter()

    def record(row: dict, cfg: RunConfig) -> None:
        rows[run_id(cfg)] = row
        # keep results.csv current, so an interrupted sweep still leaves its finished runs in it
        common.write_results_csv(out / "results.csv", [rows[run_id(c)] for c in configs if run_id(c) in rows],
                                 RESULT_COLUMNS)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(last=f"{cfg.model} h{cfg.hidden} f{cfg.fraction:g}: {row['test_mse']:.3g}")

    if ray_address:
        _run_ray(todo, str(runs_dir), ray_address, record)
    elif int(jobs) == 1:
        datasets = {}
        for c in todo:
            if c.dataset_spec not in datasets:
                datasets = {c.dataset_spec: load_dataset(c.dataset_spec, c.cache_dir, progress=False)}
            record(run_one(c, datasets[c.dataset_spec], out_dir=runs_dir), c)
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(int(jobs), initializer=_worker_init) as pool:
            pending = [(c, pool.apply_async(_run_in_worker, (asdict(c), str(runs_dir)))) for c in todo]
            for c, res in pending:
                record(res.get(), c)
    if bar is not None:
        bar.close()
    ordered = [rows[run_id(c)] for c in configs if run_id(c) in rows]
    common.write_results_csv(out / "results.csv", ordered, RESULT_COLUMNS)
    if plot and ordered:
        from .plots import plot_sample_efficiency

        plot_sample_efficiency(ordered, out / "sample_efficiency.png", title=title)
    if progress:
        print(f"{len(todo)} runs in {time.perf_counter() - t0:.1f} s; results in {out / 'results.csv'}")
    return ordered


def _run_ray(todo: Sequence[RunConfig], runs_dir: str, address: str, record) -> None:
    """Each run a Ray task with one CPU; ``address`` as for ``ray.init`` ("auto", "ray://host:port", "local")."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs the 'ray' package (pip install ray)") from None
    started = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(_ray_task)
        refs = {task.remote(asdict(c), runs_dir): c for c in todo}
        remaining = list(refs)
        while remaining:
            ready, remaining = ray.wait(remaining, num_returns=1)
            for ref in ready:
                record(ray.get(ref), refs[ref])
    finally:
        if started:
            ray.shutdown()


def _ray_task(cfg_dict: dict, runs_dir: str) -> dict:
    _worker_init()
    return run_one(RunConfig(**cfg_dict), out_dir=runs_dir)


def collect_results(out: str | Path) -> list[dict]:
    """The result rows of every run JSON under ``out/runs``."""
    return common.read_run_jsons(Path(out) / "runs")
