"""Shared training utilities for the experiments.

Public API
----------
- :func:`seed_everything` (Python, NumPy, torch; returns a seeded ``torch.Generator``), :func:`choose_device`.
- Re-exported from the library (their home; imported here for compatibility):
  :class:`~morphsym.observables.EquivariantStandardizer`, :func:`~morphsym.observables.coordinate_blocks`
  (``morphsym.observables.standardize``) and :func:`act`, :func:`orbit`,
  :class:`~morphsym.observables.RandomGroupAugment`, :func:`~morphsym.observables.equivariance_error`
  (``morphsym.observables.equivariance``).
- :class:`TrainConfig`, :func:`train` (Adam, mini-batches, early stopping on the validation loss, per-epoch
  history, best weights restored), :func:`evaluate`, :func:`predict`, :func:`parameter_count`.
- :func:`write_run_json`, :func:`read_run_jsons`, :func:`write_results_csv`.
- Result folders shared by processes: :func:`read_run_file` (cached by the file's stat), :func:`setting_hash`,
  :func:`claim_run_folder` (the folder lock held while the setting is checked against the run files and the
  live claims of other processes, then this process's claim), :func:`check_foreign_summary`. Every run file is
  renamed in under :func:`morphsym.io.folder_lock` of its folder (:func:`write_run_json`), and summaries are
  rebuilt from the run files under the same lock, so two processes on one folder lose no run.
- :class:`EpochThreads`: the torch thread count of each epoch, re-read from the spare cores
  (:func:`morphsym.workers.adaptive_threads`) unless the user pinned it.
- :func:`check_int`, :func:`check_number`: the field checks of every run config (one line naming the field).
- :data:`LR_SCHEDULES`, :func:`check_lr_schedule`, :func:`plateau_patience`, :class:`LrSchedule`: the learning-rate
  schedule of a run (``constant``, or ``plateau``: ReduceLROnPlateau on the validation loss), shared by every
  experiment's training loop.

Features always sit on axis 1 of a batch (``(N, d)`` or ``(N, d, T, ...)``); statistics reduce over all
other axes.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..io import claim_folder, folder_lock, live_claims, read_json, write_csv, write_json
from ..observables.equivariance import RandomGroupAugment, act, equivariance_error, orbit
from ..observables.standardize import EquivariantStandardizer, coordinate_blocks
from ..workers import adaptive_enabled, adaptive_threads

__all__ = [
    "seed_everything",
    "choose_device",
    "coordinate_blocks",
    "EquivariantStandardizer",
    "act",
    "orbit",
    "RandomGroupAugment",
    "equivariance_error",
    "TrainConfig",
    "TrainResult",
    "EpochThreads",
    "train",
    "evaluate",
    "predict",
    "parameter_count",
    "write_run_json",
    "read_run_jsons",
    "write_results_csv",
    "read_run_file",
    "setting_hash",
    "claim_run_folder",
    "check_foreign_summary",
    "check_int",
    "check_number",
    "LR_SCHEDULES",
    "PLATEAU_FACTOR",
    "PLATEAU_THRESHOLD",
    "check_lr_schedule",
    "plateau_patience",
    "LrSchedule",
]


# --------------------------------------------------------------------------- config fields
def check_int(name: str, value, minimum: int = 1, allow_none: bool = False) -> int | None:
    """``value`` as an int when it is an integer >= ``minimum`` (not a bool, not 2.5), else a ValueError naming it."""
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}{' or None' if allow_none else ''}, got {value!r}")
    return int(value)


def check_number(name: str, value, low: float = 0.0, high: float = math.inf, low_open: bool = True,
                 high_open: bool = False) -> float:
    """``value`` as a float when it is a finite real number in the interval, else a ValueError naming it.

    The interval is ``(low, high]`` by default; ``low_open`` / ``high_open`` choose the ends.
    """
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    v = float(value) if ok else math.nan
    inside = math.isfinite(v) and (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not inside:
        span = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open or math.isinf(high) else ']'}"
        raise ValueError(f"{name} must be a finite number in {span}, got {value!r}")
    return v


# --------------------------------------------------------------------------- learning-rate schedules
#: ``constant``: Adam at the given rate throughout (the paper's protocol); ``plateau``: the rate times
#: :data:`PLATEAU_FACTOR` whenever the validation loss has not improved for :func:`plateau_patience` epochs
LR_SCHEDULES = ("constant", "plateau")
#: plateau: lr <- lr * factor at each reduction
PLATEAU_FACTOR = 0.5
#: plateau: an epoch improves on the best validation loss L* when val < L* (1 - threshold) (torch's default
#: relative threshold), for the lr reductions and for early stopping alike; without it a run whose rate has
#: decayed creeps down by ever smaller steps and never stops early
PLATEAU_THRESHOLD = 1e-4


def check_lr_schedule(value, name: str = "lr_schedule") -> str:
    """``value`` when it is one of :data:`LR_SCHEDULES`, else a ValueError naming the field."""
    if not isinstance(value, str) or value not in LR_SCHEDULES:
        raise ValueError(f"{name} must be one of {', '.join(LR_SCHEDULES)}, got {value!r}")
    return value


def plateau_patience(patience: int) -> int:
    """Epochs without improvement before a plateau reduction: max(1, patience // 10). Shorter than the gaps between
    the noise-driven new minima of a constant-rate run late in training (Solo K4 hc 128 under the paper's budget:
    up to about patience // 4, which never triggered a reduction there), and a stall of ``patience`` epochs sees
    about nine reductions (lr / 512) before early stopping ends the run."""
    return max(1, int(patience) // 10)


class LrSchedule:
    """The learning rate of one training run: ``constant`` (nothing ever changes the optimizer) or ``plateau``
    (:class:`torch.optim.lr_scheduler.ReduceLROnPlateau`, mode min, relative threshold ``threshold``: lr <- lr *
    ``factor`` after more than ``patience`` epochs without improvement).

    :meth:`improved` is the one definition of an improvement for early stopping: val < best (1 - delta), with
    delta = ``min_delta`` (constant) or max(``min_delta``, ``threshold``) (plateau, the scheduler's own test).
    """

    def __init__(self, optimizer: torch.optim.Optimizer, schedule: str = "constant", patience: int = 1,
                 factor: float = PLATEAU_FACTOR, threshold: float = PLATEAU_THRESHOLD, min_delta: float = 0.0):
        self.optimizer, self.schedule = optimizer, check_lr_schedule(schedule)
        self.scheduler = None
        self.delta = float(min_delta)
        if self.schedule == "plateau":
            self.delta = max(self.delta, float(threshold))
            self.scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
                optimizer, mode="min", factor=float(factor), patience=int(patience), threshold=self.delta,
                threshold_mode="rel")

    @property
    def lr(self) -> float:
        """The rate of the optimizer's first parameter group now."""
        return float(self.optimizer.param_groups[0]["lr"])

    def improved(self, val: float, best: float) -> bool:
        """Whether ``val`` counts as an improvement on ``best`` (a non-finite ``best``: always)."""
        return val < best * (1.0 - self.delta) or not math.isfinite(best)

    def step(self, val: float) -> None:
        """After an epoch's validation loss ``val`` (finite): maybe lower the rate."""
        if self.scheduler is not None:
            self.scheduler.step(val)


# --------------------------------------------------------------------------- seeding and devices
def seed_everything(seed: int, deterministic: bool = False) -> torch.Generator:
    """Seed ``random``, NumPy's legacy global RNG and torch; return a CPU ``torch.Generator`` seeded with it.

    With ``deterministic=True`` also ask torch for deterministic algorithms (CPU ops already are).
    """
    seed = int(seed)
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    gen = torch.Generator()
    gen.manual_seed(seed)
    return gen


def choose_device(name: str | torch.device | None = "auto") -> torch.device:
    """``"auto"`` picks CUDA, then MPS, then CPU; any other name is passed to ``torch.device`` and checked."""
    if isinstance(name, torch.device):
        name = str(name)
    if name in (None, "", "auto"):
        if torch.cuda.is_available():
            return torch.device("cuda")
        mps = getattr(torch.backends, "mps", None)
        if mps is not None and mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"unknown device {name!r}: {exc}") from None
    if dev.type == "meta":
        raise ValueError(f"device {name!r} holds no data (every figure would be of nothing): use cpu, cuda or mps")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested but CUDA is not available")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"device {name!r} requested but only {torch.cuda.device_count()} CUDA device(s) exist")
    mps = getattr(torch.backends, "mps", None)
    if dev.type == "mps" and not (mps is not None and mps.is_available()):
        raise ValueError(f"device {name!r} requested but MPS is not available")
    if dev.type not in ("cpu", "cuda", "mps"):  # those three are checked above
        try:  # xla, vulkan, privateuseone, ...: torch names them, but only a built-in backend can hold a tensor
            torch.zeros(1, device=dev)
        except Exception as exc:  # noqa: BLE001 - RuntimeError, ModuleNotFoundError, NotImplementedError, ...
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0].split(". ")[0]
            first = first if len(first) <= 120 else first[:117] + "..."
            raise ValueError(f"device {name!r} cannot hold a tensor here ({first}); use cpu, cuda or mps") from None
    return dev


# --------------------------------------------------------------------------- training
@dataclass
class TrainConfig:
    """Optimizer and stopping settings: Adam(lr), mini-batches, stop after ``patience`` epochs without a
    validation improvement larger than ``min_delta`` (relative), at most ``max_epochs``.

    ``lr_schedule``: ``constant`` (default) or ``plateau`` (:class:`LrSchedule`: lr * ``lr_factor`` after more than
    ``lr_patience`` epochs without improvement, default :func:`plateau_patience` of ``patience``)."""

    lr: float = 1e-3
    batch_size: int = 256
    max_epochs: int = 600
    patience: int = 50
    min_delta: float = 0.0
    weight_decay: float = 0.0
    eval_batch_size: int = 8192
    progress: bool = False
    #: torch CPU threads: None adapts them per epoch (:class:`EpochThreads`), an int pins them
    threads: int | None = None
    lr_schedule: str = "constant"
    lr_factor: float = PLATEAU_FACTOR
    #: plateau: epochs without improvement before a reduction; None: plateau_patience(patience) = patience // 10
    lr_patience: int | None = None

    def __post_init__(self):
        self.threads = check_int("threads", self.threads, allow_none=True)
        self.lr_schedule = check_lr_schedule(self.lr_schedule)
        self.lr_factor = check_number("lr_factor", self.lr_factor, 0.0, 1.0, high_open=True)
        self.lr_patience = check_int("lr_patience", self.lr_patience, allow_none=True)
        for name in ("batch_size", "max_epochs", "eval_batch_size", "patience"):
            setattr(self, name, check_int(name, getattr(self, name)))
        from .lr_search import MAX_LR

        self.lr = check_number("lr (learning rate)", self.lr, high=MAX_LR)
        self.min_delta = check_number("min_delta", self.min_delta, low_open=False)
        self.weight_decay = check_number("weight_decay", self.weight_decay, low_open=False)


@dataclass
class TrainResult:
    """Outcome of :func:`train`: per-epoch ``history`` rows (epoch, train_loss, val_loss, seconds, threads, lr: the
    rate the epoch trained with)."""

    history: list[dict] = field(default_factory=list)
    best_epoch: int = 0
    best_val_loss: float = math.inf
    epochs: int = 0
    seconds: float = 0.0
    stopped_early: bool = False
    #: why training ended: "patience" (early stopping), "cap" (``max_epochs`` reached) or "diverged"
    stopped: str = "cap"


#: torch's thread count when this module was imported: a different count later was set by someone else
_IMPORT_THREADS = torch.get_num_threads()
_LAST_SET: list = [None]  # the count EpochThreads last set in this process


class EpochThreads:
    """The torch CPU thread count of each training epoch.

    Adaptive (threads = :func:`morphsym.workers.adaptive_threads`, the cores other processes leave free, read
    afresh per epoch from ``/proc``) only where :func:`morphsym.workers.set_adaptive` turned it on (the ``morphsym``
    command does, for its own processes; a library caller's torch thread count is left alone) and the user did not
    pin it: ``threads`` given (a flag), ``OMP_NUM_THREADS``
    set, or ``torch.set_num_threads`` called with a count other than the one torch had at import (or that this
    class last set). A pinned count is applied (``threads``) or left alone. :meth:`next_epoch` returns the count.
    """

    def __init__(self, threads: int | None = None, environ=None):
        env = os.environ if environ is None else environ
        if threads is not None:
            self.pinned, self.threads = "flag", int(threads)
            torch.set_num_threads(self.threads)
        elif env.get("OMP_NUM_THREADS"):
            self.pinned, self.threads = "OMP_NUM_THREADS", torch.get_num_threads()
        elif torch.get_num_threads() != (_IMPORT_THREADS if _LAST_SET[0] is None else _LAST_SET[0]):
            self.pinned, self.threads = "torch.set_num_threads", torch.get_num_threads()
        else:
            self.pinned, self.threads = None, torch.get_num_threads()
        self.start = torch.get_num_threads()

    def next_epoch(self) -> int:
        """Set (when adaptive) and return this epoch's thread count."""
        if self.pinned is None and adaptive_enabled():
            n = adaptive_threads()
            if n != torch.get_num_threads():
                torch.set_num_threads(n)
            _LAST_SET[0] = self.threads = n
        return self.threads


@torch.no_grad()
def predict(model: torch.nn.Module, x: torch.Tensor, batch_size: int = 8192) -> torch.Tensor:
    """model(x) in chunks of ``batch_size``, without gradients."""
    return torch.cat([model(x[i:i + batch_size]) for i in range(0, x.shape[0], batch_size)])


@torch.no_grad()
def evaluate(model: torch.nn.Module, x: torch.Tensor, y: torch.Tensor, loss_fn: Callable,
             batch_size: int = 8192) -> float:
    """Mean of ``loss_fn`` over the data (chunk losses weighted by chunk size); model put in eval mode."""
    was_training = model.training
    model.eval()
    total = 0.0
    for i in range(0, x.shape[0], batch_size):
        xb, yb = x[i:i + batch_size], y[i:i + batch_size]
        total += float(loss_fn(model(xb), yb)) * xb.shape[0]
    model.train(was_training)
    return total / max(x.shape[0], 1)


def train(model: torch.nn.Module, train_data: tuple[torch.Tensor, torch.Tensor],
          val_data: tuple[torch.Tensor, torch.Tensor], loss_fn: Callable, config: TrainConfig, *,
          generator: torch.Generator | None = None, augment: Callable | None = None,
          on_epoch: Callable[[dict], None] | None = None) -> TrainResult:
    """Train with Adam and early stopping on the validation loss; restores the best weights in ``model``.

    ``augment(x, y, generator) -> (x, y)`` is applied to every mini-batch (e.g. :class:`RandomGroupAugment`).
    Shuffling uses ``generator`` (CPU), so a seeded run is reproducible; data stay on their own device.
    """
    xtr, ytr = train_data
    xva, yva = val_data
    if xtr.shape[0] != ytr.shape[0] or xva.shape[0] != yva.shape[0]:
        raise ValueError(f"inputs and targets differ in length: train {xtr.shape[0]} vs {ytr.shape[0]}, "
                         f"val {xva.shape[0]} vs {yva.shape[0]}")
    if xtr.shape[0] == 0 or xva.shape[0] == 0:
        raise ValueError("training and validation sets must be non-empty")
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    lr_patience = config.lr_patience if config.lr_patience is not None else plateau_patience(config.patience)
    schedule = LrSchedule(opt, config.lr_schedule, lr_patience, config.lr_factor, min_delta=config.min_delta)
    result = TrainResult()
    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    n, bs = xtr.shape[0], config.batch_size
    t0 = time.perf_counter()
    epochs: Iterable[int] = range(1, config.max_epochs + 1)
    bar = None
    if config.progress:
        from tqdm.auto import tqdm

        bar = tqdm(epochs, desc="epochs", leave=False)
        epochs = bar
    bad_epochs = 0
    threads = EpochThreads(config.threads)
    for epoch in epochs:
        n_threads = threads.next_epoch()
        epoch_lr = schedule.lr
        model.train()
        perm = torch.randperm(n, generator=generator).to(xtr.device)
        running = 0.0
        for i in range(0, n, bs):
            idx = perm[i:i + bs]
            xb, yb = xtr[idx], ytr[idx]
            if augment is not None:
                xb, yb = augment(xb, yb, generator)
            loss = loss_fn(model(xb), yb)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            running += float(loss.detach()) * idx.shape[0]
        val = evaluate(model, xva, yva, loss_fn, config.eval_batch_size)
        row = {"epoch": epoch, "train_loss": running / n, "val_loss": val,
               "seconds": time.perf_counter() - t0, "threads": n_threads, "lr": epoch_lr}
        result.history.append(row)
        if on_epoch is not None:
            on_epoch(row)
        if bar is not None:
            bar.set_postfix(train=f"{row['train_loss']:.3g}", val=f"{val:.3g}")
        if schedule.improved(val, result.best_val_loss):
            result.best_val_loss, result.best_epoch, bad_epochs = val, epoch, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            bad_epochs += 1
        result.epochs = epoch
        if bad_epochs >= config.patience:
            result.stopped_early, result.stopped = True, "patience"
            break
        if not math.isfinite(val):
            result.stopped = "diverged"
            break
        schedule.step(val)
    if bar is not None:
        bar.close()
    model.load_state_dict(best_state)
    result.seconds = time.perf_counter() - t0
    return result


def parameter_count(model: torch.nn.Module) -> int:
    """Number of trainable scalars (``requires_grad`` parameters)."""
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


# --------------------------------------------------------------------------- result files
def write_run_json(path: str | Path, row: Mapping, history: Sequence[Mapping] = (), config: Mapping | None = None,
                   **extra) -> Path:
    """One run's results file: ``{"result": row, "config": ..., "history": [...], **extra}`` (atomic, renamed in
    under the folder's lock, :func:`morphsym.io.folder_lock`)."""
    obj = {"result": dict(row), "config": dict(config or {}), "history": [dict(h) for h in history]}
    obj.update(extra)
    with folder_lock(Path(path).parent):
        return write_json(path, obj)


_RUN_CACHE: dict[str, tuple[tuple, object]] = {}


def read_run_file(path: str | Path, what: str = "run file"):
    """The JSON value of a run file, re-read only when its inode, size or mtime changed (summaries rebuilt after
    every run re-read the folder; a sweep of 1,200 runs would otherwise parse O(n^2) files)."""
    import os

    path = Path(path)
    try:
        st = os.stat(path)
        sig = (st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError:
        sig = None
    hit = _RUN_CACHE.get(str(path))
    if sig is not None and hit is not None and hit[0] == sig:
        return _copy(hit[1])
    obj = read_json(path, what=what)
    if sig is not None:
        _RUN_CACHE[str(path)] = (sig, obj)
    return _copy(obj)


def _copy(obj):
    """A deep copy of a parsed JSON value (iterative enough: run files nest a few levels)."""
    if isinstance(obj, dict):
        return {k: _copy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_copy(v) for v in obj]
    return obj


def setting_hash(setting: Mapping) -> str:
    """Eight hex digits of sha256 over a setting's canonical JSON: the part of a run file's name that keeps runs
    of different settings from sharing a name."""
    import hashlib

    text = json.dumps(setting, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:8]


def _setting_keys(settings: Iterable[Mapping]) -> set[str]:
    return {json.dumps(s, sort_keys=True, default=str) for s in settings}


def claim_run_folder(runs_dir: str | Path, settings: Sequence[Mapping], out: str | Path,
                     check: Callable[[], None] | None = None):
    """Under the lock of ``runs_dir``: run ``check()`` (the caller's test of the run files already there), refuse
    a folder that another live process is filling with another set of settings (its summaries would mix
    incomparable runs, and ours), then claim the folder for ``settings``. Returns the claim (release it when the
    sweep ends; it also vanishes with the process)."""
    import os

    runs_dir = Path(runs_dir)
    mine = _setting_keys(settings)
    with folder_lock(runs_dir):
        if check is not None:
            check()
        for other in live_claims(runs_dir):
            theirs = _setting_keys(other.get("settings") or [])
            if theirs != mine:
                diff = _first_difference(other.get("settings") or [{}], settings)
                raise ValueError(f"{out} is being filled by another running process (pid {other.get('pid', '?')}) "
                                 f"with runs of another setting ({diff}); wait for it to finish or use another "
                                 "--out")
        return claim_folder(runs_dir, {"pid": os.getpid(), "settings": [dict(s) for s in settings]})


def _first_difference(theirs: Sequence[Mapping], mine: Sequence[Mapping]) -> str:
    """Up to three differing fields of the first settings of two lists, for messages."""
    a, b = dict(theirs[0]) if theirs else {}, dict(mine[0]) if mine else {}
    diff = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return ", ".join(f"{k} {a.get(k)!r} there, {b.get(k)!r} here" for k in diff[:3]) or "another grid"


def check_foreign_summary(out: str | Path, runs: Mapping, name: str = "results.csv") -> None:
    """Refuse a summary file ``out/name`` that no run file backs (``runs`` empty): another tool's table, or one an
    older morphsym wrote without run files; the sweep would replace it."""
    path = Path(out) / name
    if not runs and (path.exists() or path.is_symlink()):
        raise ValueError(f"{path} exists but no run file in {Path(out) / 'runs'} backs it (another tool's table, "
                         "or one an older morphsym wrote?); this command would replace it: move it away or use "
                         "another --out")


def read_run_jsons(folder: str | Path, pattern: str = "*.json") -> list[dict]:
    """The ``result`` rows of every run JSON under ``folder`` (sorted by file name)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"no such results folder: {folder}")
    rows = []
    for p in sorted(folder.glob(pattern)):
        try:
            obj = read_json(p, what="run file")  # a FIFO named x.json blocked here
        except json.JSONDecodeError as exc:
            raise ValueError(f"malformed run file {p}: {exc}") from None
        if isinstance(obj, dict) and "result" in obj:
            rows.append(obj["result"])
    return rows


def write_results_csv(path: str | Path, rows: Sequence[Mapping], columns: Sequence[str]) -> Path:
    """CSV with ``columns`` first, in that order, then any extra keys of the rows (first-seen order)."""
    extra = [k for k in dict.fromkeys(k for r in rows for k in r) if k not in columns]
    return write_csv(path, rows, fieldnames=list(columns) + extra)
