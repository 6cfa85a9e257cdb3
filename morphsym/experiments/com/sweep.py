"""Sweeps of CoM runs over models x widths x training fractions x seeds, serially, in local worker processes
(``jobs > 1``, multiprocessing spawn, one torch thread each) or on a Ray cluster (``ray_address``).

Every run writes ``out/runs/<run_id>.json``; finished runs are skipped when a sweep is restarted. The sweep
ends by writing ``out/results.csv`` (:data:`~morphsym.experiments.com.train.RESULT_COLUMNS` first) and
``out/sample_efficiency.png`` from **every** run in the runs folder, so a second sweep into the same folder
(other models, widths, groups, seeds) adds to the summary instead of replacing it. A runs folder holds one
experiment *setting* (everything but the grid axes :data:`GRID_FIELDS` and :data:`IGNORED_FIELDS`): a sweep
whose setting differs (another robot model, dataset, epoch cap, ...) is refused before anything runs, so no
run file is overwritten and the summary never mixes incomparable runs.
"""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing as mp
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path

from ...io import folder_lock, parse_json
from .. import common
from .dataset import load_dataset, robot_fingerprint
from .train import (
    GRID_FIELDS,
    IGNORED_FIELDS,
    RESULT_COLUMNS,
    RPP_PRIOR_TIMES_N,
    STACKABLE_MODELS,
    RunConfig,
    legacy_run_id,
    run_id,
    run_one,
    run_stacked,
)

__all__ = ["sweep_configs", "run_sweep", "check_stack_seeds", "collect_results", "write_summary", "GRID_FIELDS",
           "IGNORED_FIELDS", "SweepProgress"]



#: at most this many worker processes per usable CPU (``jobs`` above it is refused, not spawned)
MAX_JOBS_PER_CPU = 4

def sweep_configs(base: RunConfig, models: Sequence[str], hidden: Sequence[int], fractions: Sequence[float],
                  seeds: Sequence[int], groups: Sequence[str] | None = None,
                  augs: Sequence[str] | None = None) -> list[RunConfig]:
    """The grid (groups x models x hidden x fractions x seeds), each a validated :class:`RunConfig`;
    ``mlp-aug`` once per augmentation mode in ``augs`` (default: the base's)."""
    groups = list(groups) if groups else [base.group]
    augs = list(augs) if augs else [base.aug]
    variants = [(m, a) for m in models for a in (augs if m == "mlp-aug" else [base.aug])]
    return [replace(base, group=g, model=m, aug=a, hidden=int(h), fraction=float(f), seed=int(s))
            for g, (m, a), h, f, s in itertools.product(groups, variants, hidden, fractions, seeds)]


def check_jobs(jobs: int, ray_address: str | None = None) -> None:
    """Refuse ``jobs`` < 1, and more than ``MAX_JOBS_PER_CPU`` local worker processes per usable CPU (not on Ray)."""
    from ...workers import available_cpus

    if int(jobs) < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    cpus = available_cpus()
    if not ray_address and int(jobs) > MAX_JOBS_PER_CPU * cpus:  # 100000 spawned a pool of 100000 processes
        raise ValueError(f"--jobs {jobs} is more than {MAX_JOBS_PER_CPU} worker processes per CPU ({cpus} CPUs "
                         f"usable here); give at most {MAX_JOBS_PER_CPU * cpus}")


def check_stack_seeds(stack_seeds: bool, jobs: int, ray_address: str | None = None) -> None:
    """Stacked seeds train in this process: refused with worker processes or Ray."""
    if stack_seeds and (int(jobs) > 1 or ray_address):
        raise ValueError("--stack-seeds trains in one process; it cannot be combined with --jobs > 1 or --ray")


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def _run_in_worker(cfg_dict: dict, runs_dir: str) -> dict:
    return run_one(RunConfig(**cfg_dict), out_dir=runs_dir)


def _plain(cfg: RunConfig | dict) -> dict:
    """A config as the JSON round trip stores it (tuples -> lists, ...); a stored config written before a field
    existed gets that field's default (which reproduces the older behaviour)."""
    if not isinstance(cfg, RunConfig):
        cfg = {**_DEFAULTS, **cfg}
    return parse_json(json.dumps(asdict(cfg) if isinstance(cfg, RunConfig) else cfg))


_DEFAULTS = {"aug": "random", "floating_base": None, "budget": "epochs", "rpp_prior": RPP_PRIOR_TIMES_N,
             "lr_schedule": "constant"}


def _setting(cfg: RunConfig | dict) -> dict:
    return {k: v for k, v in _plain(cfg).items() if k not in GRID_FIELDS and k not in IGNORED_FIELDS}


def _identity(cfg: RunConfig | dict) -> dict:
    return {k: v for k, v in _plain(cfg).items() if k not in IGNORED_FIELDS}


def _key(d: dict) -> str:
    return json.dumps(d, sort_keys=True)


def _check_result(result: dict) -> None:
    """The result fields the summaries read are there, the errors numbers (NaN / inf: a diverged run, kept); a
    null test_mse raised TypeError in the table, ``true`` was averaged as 1."""
    missing = [k for k in ("model", "group", "hidden", "n_train", "test_mse") if k not in result]
    if missing:
        raise ValueError(f"its result has no {missing[0]!r}")
    bad = [k for k in ("test_mse", "val_mse") if k in result and (isinstance(result[k], bool)
                                                                  or not isinstance(result[k], (int, float)))]
    if bad:
        raise ValueError(f"its {bad[0]} is {result[bad[0]]!r}, not a number")


def _read_runs(runs_dir: Path) -> dict[str, dict]:
    """``{file stem: {"config", "result"}}`` of every run file in ``runs_dir`` (none if it does not exist);
    malformed files are refused."""
    runs = {}
    for p in sorted(runs_dir.glob("*.json")) if runs_dir.is_dir() else []:
        try:
            obj = common.read_run_file(p)  # a FIFO named x.json blocked here
            # a run written before lr_schedule existed trained at a constant rate
            runs[p.stem] = {"config": dict(obj["config"]), "result": {"lr_schedule": "constant", **obj["result"]},
                            "path": p}
            _check_result(runs[p.stem]["result"])
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed run file {p} ({type(exc).__name__}: {exc}); move it away or delete "
                             "it") from None
    return runs


def _check_setting(existing: dict[str, dict], configs: Sequence[RunConfig], out: Path) -> None:
    """Refuse when the runs folder holds a run whose setting is not one of the sweep's."""
    settings = {_key(_setting(c)): _setting(c) for c in configs}
    for run in existing.values():
        old = _setting(run["config"])
        if _key(old) in settings:
            continue
        ref = next((v for v in settings.values() if v.get("robot") == old.get("robot")),
                   next(iter(settings.values())))
        diff = [k for k in sorted(set(old) | set(ref)) if old.get(k) != ref.get(k)]
        what = ", ".join(f"{k} {old.get(k)!r} there, {ref.get(k)!r} now" for k in diff[:3])
        raise ValueError(f"{out} already holds runs of another setting ({run['path'].name}: {what}); use "
                         f"another --out, or move {run['path'].parent} away to start over")


def _n_train(cfg: RunConfig) -> int:
    """Training samples of a run (as :func:`~morphsym.experiments.com.train.run_one` and the 70 % split)."""
    return max(1, int(round(float(cfg.fraction) * int(round(0.70 * int(cfg.samples))))))


def _fmt_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class SweepProgress:
    """Progress of a sweep: a bar over runs (counts of the whole grid), the current run's epoch, loss and best
    validation loss, and an ETA; or, with ``bar=False``, one line per finished run.

    ETA: measured seconds per unit of work (n_train x hidden^2 per epoch) times the remaining work, where a
    remaining run is expected to use the mean fraction of its epoch cap that finished runs used (the cap
    itself before any run finished).
    """

    def __init__(self, todo: Sequence[RunConfig], total: int, bar: bool = True, log: Callable[[str], None] | None
                 = None):
        self.total, self.done = int(total), int(total) - len(todo)
        self.remaining = {run_id(c): c for c in todo}
        self.log = log or (lambda line: print(line, flush=True))
        self.t0 = time.perf_counter()
        self.work_done = 0.0
        self.cap_fractions: list[float] = []
        self.current: tuple[RunConfig, int, float] | None = None  # (cfg, epochs so far, best val)
        self.bar = None
        if bar:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, initial=self.done, desc="runs", unit="run", dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]")

    @staticmethod
    def cost(cfg: RunConfig) -> float:
        return float(_n_train(cfg)) * float(cfg.hidden) ** 2

    def eta(self) -> float:
        elapsed = time.perf_counter() - self.t0
        ratio = sum(self.cap_fractions) / len(self.cap_fractions) if self.cap_fractions else 1.0
        partial = 0.0
        remaining = 0.0
        for rid, c in self.remaining.items():
            epochs = max(1.0, ratio * c.epoch_cap)
            if self.current is not None and run_id(self.current[0]) == rid:
                partial = self.cost(c) * self.current[1]
                epochs = max(epochs, self.current[1] + 1.0) - self.current[1]
            remaining += self.cost(c) * epochs
        done = self.work_done + partial
        return elapsed / done * remaining if done > 0 else math.inf

    def epoch(self, cfg: RunConfig, row: dict) -> None:
        best = min(row["val_loss"], self.current[2]) if self.current else row["val_loss"]
        self.current = (cfg, int(row["epoch"]), best)
        if self.bar is not None:
            self.bar.set_postfix_str(f"{cfg.model} h{cfg.hidden} f{cfg.fraction:g} s{cfg.seed}: epoch "
                                     f"{row['epoch']}/{cfg.epoch_cap} loss {row['train_loss']:.3g} best val "
                                     f"{best:.3g}; sweep ETA {_fmt_duration(self.eta())}")

    def start(self, cfg: RunConfig) -> None:
        self.current = (cfg, 0, math.inf)

    def finish(self, cfg: RunConfig, row: dict) -> None:
        self.remaining.pop(run_id(cfg), None)
        epochs = int(row.get("epochs", cfg.epoch_cap))
        self.work_done += self.cost(cfg) * epochs
        self.cap_fractions.append(epochs / max(1, int(cfg.epoch_cap)))
        self.current = None
        self.done += 1
        eta = _fmt_duration(self.eta()) if self.remaining else "0m00s"
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix_str(f"last {cfg.model} h{cfg.hidden} f{cfg.fraction:g}: test_mse "
                                     f"{row['test_mse']:.3g}; sweep ETA {eta}")
        else:
            stop = " (stopped early)" if row.get("stopped_early") else " (hit the epoch cap)"
            self.log(f"[{self.done}/{self.total}] {legacy_run_id(cfg)}: test_mse {row['test_mse']:.4g} val_mse "
                     f"{row.get('val_mse', float('nan')):.4g}, {epochs}/{cfg.epoch_cap} epochs{stop}, "
                     f"{row.get('seconds', 0.0):.1f} s; sweep ETA {eta}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _resolve_model_hashes(configs: Sequence[RunConfig]) -> list[RunConfig]:
    """Fill in every config's ``model_hash`` (one robot load per robot), so that run identity and dataset
    cache keys follow the model's content."""
    memo: dict[tuple, str] = {}
    out = []
    for c in configs:
        if not c.model_hash:
            key = (c.robot, c.floating_base)
            if key not in memo:
                memo[key] = robot_fingerprint(c.robot, c.floating_base)
            c = replace(c, model_hash=memo[key])
        out.append(c)
    return out


def _mkdir(folder: Path) -> None:
    from ...io import FileWriteError

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileWriteError(folder, exc) from None
    if not folder.is_dir():
        raise NotADirectoryError(f"{folder} exists and is not a directory")


def check_summary_targets(out: str | Path) -> None:
    """Refuse now the summary files under ``out`` that exist and are not regular files (a FIFO at results.csv was
    refused only once the first run had trained)."""
    from ...io import check_write_targets

    check_write_targets(*(Path(out) / n for n in ("results.csv", "sample_efficiency.png", "lr_search.csv")))


def run_sweep(configs: Sequence[RunConfig], out: str | Path, jobs: int = 1, ray_address: str | None = None,
              progress: bool = True, plot: bool = True, title: str | None = None,
              runs_dir: str | Path | None = None, lines: bool | None = None,
              stack_seeds: bool = False) -> list[dict]:
    """Run (or resume) ``configs``; write results.csv and sample_efficiency.png under ``out``; return the rows
    of ``configs``.

    Run files go to ``runs_dir`` (default ``out/runs``); sweeps sharing it reuse each other's finished runs.
    The summary files describe every run in ``runs_dir`` (with an explicit, shared ``runs_dir``: every run of
    the same robot, setting, group and width as one of ``configs``). ``progress`` shows a bar with per-epoch
    detail; ``lines`` (default: ``not progress``) prints one line per finished run instead. ``stack_seeds``
    (one process only) trains the pending seeds of each cell as one stacked model (:func:`.train.run_stacked`;
    mlp, mlp-aug and emlp at a constant rate, others one at a time).
    """
    out = Path(out)
    check_jobs(jobs, ray_address)
    check_stack_seeds(stack_seeds, jobs, ray_address)
    check_summary_targets(out)
    shared = runs_dir is not None
    runs_dir = Path(runs_dir) if shared else out / "runs"
    configs = _resolve_model_hashes(configs)

    def check() -> dict[str, dict]:
        existing = _read_runs(runs_dir)
        _check_setting(existing, configs, out)
        if not shared:
            common.check_foreign_summary(out, existing)
        return existing

    check()  # at once, before any data set is built (and again under the folder's lock below)
    # generate/cache each dataset once in this process so that workers only read it (and bad data is refused
    # before the output folder is created)
    for spec in dict.fromkeys(c.dataset_spec for c in configs):
        cache = next(c.cache_dir for c in configs if c.dataset_spec == spec)
        _check_widths([c for c in configs if c.dataset_spec == spec], load_dataset(spec, cache, progress=progress))
    _mkdir(runs_dir)
    settings = list({_key(_setting(c)): _setting(c) for c in configs}.values())
    claim = common.claim_run_folder(runs_dir, settings, out, check)
    try:
        return _run_claimed(configs, out, runs_dir, shared, jobs, ray_address, progress, plot, title, lines,
                            stack_seeds)
    finally:
        if claim is not None:
            claim.release()


def _check_widths(configs: Sequence[RunConfig], ds) -> None:
    """Refuse an equivariant model's width that is not a multiple of |G| before any run trains (the first mlp runs
    of a sweep used to finish before the emlp at --hidden 7 failed)."""
    order = len(ds.in_rep.group)
    bad = sorted({int(c.hidden) for c in configs if c.model in ("emlp", "rpp") and int(c.hidden) % order})
    if bad:
        raise ValueError(f"--hidden {bad[0]} is not a multiple of |G| = {order} for {ds.in_rep.group.name}: the "
                         f"emlp and rpp hidden layers are copies of the {order}-dimensional regular representation; "
                         f"give {bad[0] // order * order or order} or {(bad[0] // order + 1) * order}")


def _run_claimed(configs, out: Path, runs_dir: Path, shared: bool, jobs, ray_address, progress, plot, title,
                 lines, stack_seeds: bool = False) -> list[dict]:
    """:func:`run_sweep` once the folder is claimed: the runs not done yet, the summaries after each."""
    rows, others = _collect(runs_dir, configs, shared)
    todo: dict[str, RunConfig] = {run_id(c): c for c in configs if run_id(c) not in rows}
    # seed 0 of every cell first, then seed 1, ...: an interrupted sweep leaves whole cells (stable otherwise)
    todo = sorted(todo.values(), key=lambda c: int(c.seed))
    if others:
        print(f"{out}: {len(others)} earlier run(s) in {runs_dir} are kept and summarised with this sweep",
              flush=True)
    lines = (not progress) if lines is None else bool(lines)
    reporter = SweepProgress(todo, len(dict.fromkeys(run_id(c) for c in configs)), bar=progress,
                             log=(lambda line: print(line, flush=True)) if lines else (lambda line: None))
    t0 = time.perf_counter()

    def record(row: dict, cfg: RunConfig) -> None:
        rows[run_id(cfg)] = row
        reporter.finish(cfg, row)
        # keep results.csv current, so an interrupted sweep still leaves its finished runs in it
        _write_summary(out, runs_dir, configs, shared)

    try:
        if ray_address:
            _run_ray(todo, str(runs_dir), ray_address, record)
        elif int(jobs) == 1:
            datasets = {}
            for cell in (_stacks(todo) if stack_seeds else [[c] for c in todo]):
                c = cell[0]
                if c.dataset_spec not in datasets:
                    datasets = {c.dataset_spec: load_dataset(c.dataset_spec, c.cache_dir, progress=False)}
                for m in cell:
                    reporter.start(m)
                if len(cell) > 1:
                    for m, row in zip(cell, run_stacked(cell, datasets[c.dataset_spec], out_dir=runs_dir)):
                        record(row, m)
                else:
                    record(run_one(c, datasets[c.dataset_spec], out_dir=runs_dir,
                                   on_epoch=lambda r, c=c: reporter.epoch(c, r)), c)
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(max(1, min(int(jobs), len(todo))), initializer=_worker_init) as pool:
                pending = [(c, pool.apply_async(_run_in_worker, (_plain(c), str(runs_dir)))) for c in todo]
                for c, res in pending:
                    record(res.get(), c)
    finally:
        reporter.close()
    ordered = [rows[run_id(c)] for c in dict.fromkeys(configs) if run_id(c) in rows]
    summary = _write_summary(out, runs_dir, configs, shared, plot, title)
    if progress or lines:
        print(f"{len(todo)} runs in {time.perf_counter() - t0:.1f} s; {len(summary)} in {out / 'results.csv'}",
              flush=True)
    return ordered


def _stacks(todo: Sequence[RunConfig]) -> list[list[RunConfig]]:
    """``todo`` grouped into cells whose runs differ only in the seed (stackable models at a constant rate; any
    other run alone), in the order of each cell's first run."""
    cells: dict[str, list[RunConfig]] = {}
    for c in todo:
        stackable = c.model in STACKABLE_MODELS and c.lr_schedule == "constant"
        key = _key({**asdict(c), "seed": None}) if stackable else run_id(c)
        cells.setdefault(key, []).append(c)
    return list(cells.values())


def _selected(cfg: dict, configs: Sequence[RunConfig], shared: bool) -> bool:
    """Whether a stored run belongs to this sweep's summary (all runs of a private runs folder; in a shared
    one, those with the setting, robot, group and width of one of ``configs``)."""
    if not shared:
        return True
    mine = {_key({**_setting(c), "group": c.group, "hidden": int(c.hidden)}) for c in configs}
    return _key({**_setting(cfg), "group": cfg.get("group"), "hidden": int(cfg.get("hidden", -1))}) in mine


def _summary_rows(configs: Sequence[RunConfig], rows: dict[str, dict], others: dict[str, dict]) -> list[dict]:
    """This sweep's rows (grid order), then the other runs of the folder (file order); one row per distinct
    run (robot, group, model, width, fraction, seed)."""
    all_rows = [rows[run_id(c)] for c in dict.fromkeys(configs) if run_id(c) in rows]
    all_rows += [v["result"] for k, v in others.items() if k not in rows]
    seen, unique = set(), []
    for r in all_rows:
        ident = (r.get("robot"), r.get("group"), r.get("model"), r.get("aug") or "", r.get("hidden"),
                 r.get("fraction"), r.get("seed"))
        if ident not in seen:
            seen.add(ident)
            unique.append(r)
    return unique


def _collect(runs_dir: Path, configs: Sequence[RunConfig], shared: bool) -> tuple[dict[str, dict], dict[str, dict]]:
    """From the run files now in ``runs_dir``: ``({run_id: result} of the configs already run, {file stem: run}
    of the other runs this sweep summarises})``. A run is matched by its stored config (every field but
    :data:`IGNORED_FIELDS`), whatever its file is called (older morphsym named files without the setting)."""
    existing = _read_runs(runs_dir)
    by_identity = {_key(_identity(v["config"])): k for k, v in existing.items()}
    rows, mine = {}, set()
    for c in configs:
        stem = by_identity.get(_key(_identity(c)))
        if stem is not None:
            rows[run_id(c)] = existing[stem]["result"]
            mine.add(stem)
    others = {k: v for k, v in existing.items() if k not in mine and _selected(v["config"], configs, shared)}
    return rows, others


def _write_summary(out: Path, runs_dir: Path, configs, shared: bool, plot: bool = False,
                   title: str | None = None) -> list[dict]:
    """results.csv (and with ``plot`` the PNG) rebuilt from the run files in ``runs_dir`` at write time, under the
    folder's lock: another process's runs finished meanwhile are in it, and no older summary replaces it."""
    with folder_lock(runs_dir):
        rows, others = _collect(runs_dir, configs, shared)
        summary = _summary_rows(configs, rows, others)
        common.write_results_csv(out / "results.csv", summary, RESULT_COLUMNS)
        if plot and summary:
            _plot(summary, out / "sample_efficiency.png", title)
    return summary


def _plot(summary: list[dict], path: Path, title: str | None) -> None:
    from .plots import plot_sample_efficiency

    finite = [r for r in summary if math.isfinite(float(r.get("test_mse", math.nan)))]
    if len(finite) < len(summary):
        bad = len(summary) - len(finite)
        print(f"morphsym: warning: {bad} run(s) have a non-finite test_mse (diverged training?); they are "
              f"listed in results.csv and left out of {path.name}", file=sys.stderr)
    if finite:
        plot_sample_efficiency(finite, path, title=title)


def write_summary(configs: Sequence[RunConfig], out: str | Path, runs_dir: str | Path, plot: bool = True,
                  title: str | None = None) -> list[dict]:
    """results.csv (and the PNG) under ``out`` for the runs of ``runs_dir`` that :func:`run_sweep` with this
    shared ``runs_dir`` would summarise (no run is started)."""
    out, runs_dir = Path(out), Path(runs_dir)
    configs = _resolve_model_hashes(configs)
    _mkdir(out)
    _mkdir(runs_dir)
    with folder_lock(runs_dir):
        existing = _read_runs(runs_dir)
        others = {k: v for k, v in existing.items() if _selected(v["config"], configs, True)}
        summary = _summary_rows([], {}, others)
        common.write_results_csv(out / "results.csv", summary, RESULT_COLUMNS)
        if plot and summary:
            _plot(summary, out / "sample_efficiency.png", title)
    return summary


def _run_ray(todo: Sequence[RunConfig], runs_dir: str, address: str, record) -> None:
    """Each run a Ray task with one CPU; ``address`` as for ``ray.init`` ("auto", "ray://host:port", "local")."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs the 'ray' package (pip install ray)") from None
    started = False
    if not ray.is_initialized():
        from ..ray_address import check_ray_reachable, parse_ray_address

        address = parse_ray_address(address)
        check_ray_reachable(address)  # ray.init on a wrong address retries for minutes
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
