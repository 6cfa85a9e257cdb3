"""Train and evaluate CNN / CNN-aug / E-CNN contact classifiers; one row of metrics per (model, seed, fraction).

Training: Adam, cross-entropy on the 16 states, batch 30, lr 1e-4 (CNN, CNN-aug) and 1e-5 (E-CNN), up to 60
epochs; the weights of the epoch with the lowest validation loss are kept (model selection on validation) and
scored on the test recordings. CNN-aug draws a uniformly random g per sample and trains on
(rho_x(g) x, g.y). Windows are normalised batch by batch from strided views (see :mod:`.loader`).

Every run is stored as ``out/runs/<model>-s<seed>-f<fraction>.json`` (row, setting, test confusion matrix,
per-epoch history with the torch thread count of each epoch);
results.csv, confusion.npz and the plots are rebuilt from **every** run in that folder, so a second call
with other models or seeds adds to them. A folder holds one setting (data, epochs, learning rates, window
caps, ...): another setting is refused before training; finished runs of the same setting are reused.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ...io import parse_json, read_json
from ..common import (
    EpochThreads,
    LrSchedule,
    RandomGroupAugment,
    check_int,
    check_lr_schedule,
    check_number,
    choose_device,
    plateau_patience,
    seed_everything,
)
from ..lr_search import MAX_LR
from .loader import ContactSplits, WindowDataset
from .metrics import METRIC_COLUMNS, NUM_STATES, confusion_matrix, contact_metrics
from .models import MODEL_NAMES, build_model
from .symmetry import ContactSymmetry

__all__ = ["ContactRunConfig", "RESULT_COLUMNS", "train_one", "run_experiment", "evaluate_windows", "majority_rate",
           "run_lr_search"]

RESULT_COLUMNS = ("model", "seed", "fraction") + METRIC_COLUMNS + (
    "val_acc", "val_loss", "best_epoch", "epochs_run", "epoch_s", "train_windows", "test_windows", "params",
    "stopped", "converged", "max_epochs", "lr", "majority_rate", "lr_schedule", "lr_final")
PAPER_LR = {"cnn": 1e-4, "cnn-aug": 1e-4, "ecnn": 1e-5}


@dataclass
class ContactRunConfig:
    models: Sequence[str] = MODEL_NAMES
    seeds: Sequence[int] = (0,)
    fractions: Sequence[float] = (1.0,)
    epochs: int = 60
    batch_size: int = 30
    lr: dict = field(default_factory=lambda: dict(PAPER_LR))
    patience: int = 10  # epochs without validation improvement before stopping
    max_train_windows: int | None = None  # strided subsample of the training windows (quick runs)
    max_eval_windows: int | None = None  # strided subsample of validation / test windows (quick runs)
    eval_batch_size: int = 256
    device: str = "auto"
    progress: bool = True
    threads: int | None = None  # torch CPU threads; None: adapted per epoch to the spare cores (EpochThreads)
    #: constant (the paper's protocol) or plateau (lr * 0.5 after patience // 10 epochs without improvement)
    lr_schedule: str = "constant"

    def __post_init__(self):
        """Every field checked before any simulation or training: one line naming the field and the value."""
        self.threads = check_int("threads", self.threads, allow_none=True)
        self.lr_schedule = check_lr_schedule(self.lr_schedule)
        if isinstance(self.models, str) or not self.models:
            raise ValueError(f"models must be a non-empty list of {', '.join(MODEL_NAMES)}, got {self.models!r}")
        bad = [m for m in self.models if m not in MODEL_NAMES]
        if bad:
            raise ValueError(f"unknown models {bad}; choose from {', '.join(MODEL_NAMES)}")
        self.seeds = _distinct("seeds", [check_int("seeds", s, 0) for s in _listed("seeds", self.seeds)])
        self.fractions = _distinct("fractions", [check_number("fractions", f, 0.0, 1.0)
                                                 for f in _listed("fractions", self.fractions)])
        for name in ("epochs", "batch_size", "patience", "eval_batch_size"):
            setattr(self, name, check_int(name, getattr(self, name)))
        for name in ("max_train_windows", "max_eval_windows"):
            setattr(self, name, check_int(name, getattr(self, name), allow_none=True))
        if not isinstance(self.lr, dict):
            raise ValueError(f"lr must be a dict model -> learning rate, got {type(self.lr).__name__}")
        missing = [m for m in self.models if m not in self.lr]
        if missing:
            raise ValueError(f"lr has no learning rate for {missing}")
        self.lr = {k: check_number(f"lr[{k!r}]", v, high=MAX_LR) for k, v in self.lr.items()}


def _listed(name: str, values) -> list:
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple, np.ndarray, range)) or \
            len(values) == 0:
        raise ValueError(f"{name} must be a non-empty list, got {values!r}")
    return list(values)


def _distinct(name: str, values: list) -> list:
    """Refuse a repeated entry (it would run, and count, the same run twice)."""
    seen = [v for i, v in enumerate(values) if v in values[:i]]
    if seen:
        raise ValueError(f"{name} lists {seen[0]!r} more than once: {values}")
    return values


def _strided(idx: np.ndarray, cap: int | None) -> np.ndarray:
    if cap is None or len(idx) <= cap:
        return idx
    return idx[np.linspace(0, len(idx) - 1, int(cap)).round().astype(np.int64)]


@torch.no_grad()
def evaluate_windows(model: nn.Module, data: WindowDataset, idx: np.ndarray, device: torch.device,
                     batch_size: int = 256) -> tuple[float, np.ndarray]:
    """(mean cross-entropy, predicted states) of ``model`` on windows ``idx``."""
    model.eval()
    loss, preds = 0.0, []
    for i in range(0, len(idx), batch_size):
        xb, yb = data.batch(idx[i:i + batch_size])
        logits = model(torch.from_numpy(xb).to(device))
        yt = torch.from_numpy(yb).to(device)
        loss += float(nn.functional.cross_entropy(logits, yt, reduction="sum"))
        preds.append(logits.argmax(1).cpu().numpy())
    return loss / max(1, len(idx)), np.concatenate(preds) if preds else np.zeros(0, np.int64)


def train_one(model_name: str, seed: int, fraction: float, splits: ContactSplits, sym: ContactSymmetry,
              cfg: ContactRunConfig, on_epoch: Callable[[dict], None] | None = None) -> tuple[dict, np.ndarray]:
    """Train one model; returns (result row, test confusion matrix)."""
    device = choose_device(cfg.device)
    gen = seed_everything(seed)
    rng = np.random.default_rng(seed)
    model = build_model(model_name, sym.rep_x, sym.rep_y, window=splits.train.window).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=float(cfg.lr[model_name]))
    schedule = LrSchedule(opt, cfg.lr_schedule, plateau_patience(cfg.patience))
    augment = RandomGroupAugment(sym.rep_x, sym.label_map()) if model_name == "cnn-aug" else None
    tr_idx = _strided(splits.train.subset_indices(fraction), cfg.max_train_windows)
    va_idx = _strided(np.arange(len(splits.val)), cfg.max_eval_windows)
    te_idx = _strided(np.arange(len(splits.test)), cfg.max_eval_windows)
    best = (np.inf, None, 0, 0.0)  # (val loss, state, epoch, val acc)
    epoch_times, bad, epochs_run = [], 0, 0
    stopped = "cap"  # or "patience" (early stopping) or "diverged"
    epoch_lr = schedule.lr  # the rate of the last epoch trained
    from tqdm.auto import tqdm

    bar = tqdm(range(1, cfg.epochs + 1), desc=f"{model_name} seed={seed} frac={fraction:g}", leave=False,
               disable=not cfg.progress, dynamic_ncols=True)
    threads = EpochThreads(cfg.threads)
    for epoch in bar:
        n_threads = threads.next_epoch()
        epoch_lr = schedule.lr
        model.train()
        t0 = time.perf_counter()
        order = rng.permutation(tr_idx)
        running = 0.0
        for i in range(0, len(order), cfg.batch_size):
            xb, yb = splits.train.batch(order[i:i + cfg.batch_size])
            x, y = torch.from_numpy(xb).to(device), torch.from_numpy(yb).to(device)
            if augment is not None:
                x, y = augment(x, y, gen)
            loss = nn.functional.cross_entropy(model(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            running += loss.item() * len(yb)
        epoch_times.append(time.perf_counter() - t0)
        val_loss, val_pred = evaluate_windows(model, splits.val, va_idx, device, cfg.eval_batch_size)
        val_acc = float(np.mean(val_pred == splits.val.y[va_idx]))
        epochs_run = epoch
        info = {"epoch": epoch, "train_loss": running / len(order), "val_loss": val_loss, "val_acc": val_acc,
                "epoch_s": epoch_times[-1], "threads": n_threads, "lr": epoch_lr}
        bar.set_postfix(loss=f"{info['train_loss']:.3f}", val_loss=f"{val_loss:.3f}", val_acc=f"{val_acc:.3f}",
                        best_val=f"{min(best[0], val_loss):.3f}")
        if on_epoch is not None:
            on_epoch(info)
        if not np.isfinite(val_loss):
            stopped = "diverged"
            break
        if schedule.improved(val_loss, best[0]):
            best = (val_loss, {k: v.detach().clone() for k, v in model.state_dict().items()}, epoch, val_acc)
            bad = 0
        else:
            bad += 1
            if bad >= cfg.patience:
                stopped = "patience"
                break
        schedule.step(val_loss)
    if best[1] is not None:
        model.load_state_dict(best[1])
    _, test_pred = evaluate_windows(model, splits.test, te_idx, device, cfg.eval_batch_size)
    y_test = splits.test.y[te_idx]
    row = {"model": model_name, "seed": int(seed), "fraction": float(fraction), **contact_metrics(y_test, test_pred),
           "val_acc": best[3], "val_loss": best[0], "best_epoch": best[2], "epochs_run": epochs_run,
           "epoch_s": float(np.mean(epoch_times)), "train_windows": len(tr_idx), "test_windows": len(te_idx),
           "params": sum(p.numel() for p in model.parameters() if p.requires_grad), "stopped": stopped,
           "converged": stopped == "patience", "max_epochs": int(cfg.epochs), "lr": float(cfg.lr[model_name]),
           "majority_rate": majority_rate(y_test), "lr_schedule": cfg.lr_schedule, "lr_final": float(epoch_lr)}
    return row, confusion_matrix(y_test, test_pred)


def majority_rate(labels: np.ndarray) -> float:
    """Accuracy of always predicting the most frequent state of ``labels``."""
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    return float(np.bincount(labels, minlength=16).max() / max(1, labels.size))


def run_name(model: str, seed: int, fraction: float) -> str:
    """The name of one run of a folder: model, seed, training fraction."""
    return f"{model}-s{int(seed)}-f{float(fraction):g}"


def run_file_stem(model: str, seed: int, fraction: float, setting: dict) -> str:
    """File stem of one run under ``out/runs``: :func:`run_name` and eight hex digits of the setting, so that runs
    of two settings never share a file (files named by :func:`run_name` alone, as older morphsym wrote, are read)."""
    from ..common import setting_hash

    return f"{run_name(model, seed, fraction)}-{setting_hash(setting)}"


def run_setting(cfg: ContactRunConfig, sym: ContactSymmetry, splits: ContactSplits,
                data_source: str | None = None) -> dict:
    """What every run of a results folder must share: data, symmetry, optimiser and window settings."""
    return {"data_source": None if data_source is None else str(data_source), "symmetry_source": sym.source,
            "group": sym.group.name, "train_windows": len(splits.train), "val_windows": len(splits.val),
            "test_windows": len(splits.test), "epochs": int(cfg.epochs), "batch_size": int(cfg.batch_size),
            "lr": {k: float(v) for k, v in sorted(cfg.lr.items())}, "patience": int(cfg.patience),
            "max_train_windows": cfg.max_train_windows, "max_eval_windows": cfg.max_eval_windows,
            "lr_schedule": cfg.lr_schedule}


def _stored_setting(setting: dict) -> dict:
    """A run file's setting with the keys an older morphsym did not write at their defaults (its behaviour)."""
    return {"lr_schedule": "constant", **setting}


def check_summary_targets(out_dir: str | Path, models: Sequence[str]) -> None:
    """Refuse now the summary files of :func:`run_experiment` / :func:`run_lr_search` under ``out_dir`` that exist
    and are not regular files (a FIFO at results.csv was refused only once the first run had trained)."""
    from ...io import check_write_targets

    out = Path(out_dir)
    check_write_targets(*(out / n for n in ("results.csv", "confusion.npz", "config.json", "lr_search.csv",
                                           "metrics_bars.png", "sample_efficiency.png")),
                        *(out / f"confusion_{m}.png" for m in models))


def _check_kept_run(stem: str, result: dict, confusion: np.ndarray) -> None:
    """A kept run counts as the run its file names: a copied file (cnn-s1 holding seed 0's result) made one seed
    count twice, and a confusion matrix of another shape was broadcast into the summed one."""
    name = run_name(result["model"], result["seed"], result["fraction"])
    if name != stem and not re.fullmatch(re.escape(name) + "-[0-9a-f]{8}", stem):
        raise ValueError(f"its result is run {name}, not {stem} (a copied or renamed file?)")
    if confusion.shape != (NUM_STATES, NUM_STATES) or (confusion < 0).any():
        raise ValueError(f"its confusion matrix is not {NUM_STATES} x {NUM_STATES} counts >= 0 (shape "
                         f"{confusion.shape})")
    bad = [k for k in METRIC_COLUMNS if isinstance(result.get(k), bool) or not isinstance(result.get(k), (int, float))
           or not math.isfinite(result[k])]
    if bad:
        raise ValueError(f"its {bad[0]} is {result.get(bad[0])!r}, not a finite number")


def _read_contact_runs(runs_dir: Path) -> dict[str, dict]:
    """``{file stem: {"setting", "result", "confusion", "path"}}`` of every run file; malformed ones refused."""
    from ..common import read_run_file

    runs = {}
    for p in sorted(runs_dir.glob("*.json")) if runs_dir.is_dir() else []:
        try:
            obj = read_run_file(p)  # a FIFO named x.json blocked here
            runs[p.stem] = {"setting": _stored_setting(dict(obj["setting"])),
                            "result": {"lr_schedule": "constant", **dict(obj["result"])},
                            "confusion": np.asarray(obj["confusion"], dtype=np.int64), "path": p}
            _check_kept_run(p.stem, runs[p.stem]["result"], runs[p.stem]["confusion"])
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed run file {p} ({type(exc).__name__}: {exc}); move it away or delete "
                             "it") from None
    return runs


def run_experiment(splits: ContactSplits, sym: ContactSymmetry, cfg: ContactRunConfig, out_dir: str | Path,
                   plots: bool = True, log: Callable[[str], None] = print,
                   data_source: str | None = None) -> list[dict]:
    """All (model, seed, fraction) runs; writes runs/*.json, then results.csv (after every run), confusion.npz
    and plots over every run of the folder. Returns the rows of this call's runs."""
    from ...io import FileWriteError
    from ..common import check_foreign_summary, claim_run_folder

    out = Path(out_dir)
    runs_dir = out / "runs"
    check_summary_targets(out, cfg.models)
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileWriteError(runs_dir, exc) from None
    setting = parse_json(json.dumps(run_setting(cfg, sym, splits, data_source)))

    def check() -> None:
        existing = _read_contact_runs(runs_dir)
        _check_contact_setting(existing, setting, out, runs_dir)
        check_foreign_summary(out, existing)

    claim = claim_run_folder(runs_dir, [setting], out, check)
    try:
        return _run_contact_claimed(splits, sym, cfg, out, runs_dir, setting, plots, log)
    finally:
        if claim is not None:
            claim.release()


def _check_contact_setting(existing: dict[str, dict], setting: dict, out: Path, runs_dir: Path) -> None:
    """Refuse a runs folder holding a run of another setting (naming the file and up to three fields)."""
    for run in existing.values():
        if run["setting"] != setting:
            diff = [k for k in sorted(set(setting) | set(run["setting"])) if run["setting"].get(k) != setting.get(k)]
            what = ", ".join(f"{k} {run['setting'].get(k)!r} there, {setting.get(k)!r} now" for k in diff[:3])
            raise ValueError(f"{out} already holds runs of another setting ({run['path'].name}: {what}); use "
                             f"another --out, or move {runs_dir} away to start over")


def _row_order(row: dict) -> tuple:
    """Sort key of a results row: the model's place in MODEL_NAMES (unknown names after), fraction, seed."""
    m = row["model"]
    return (MODEL_NAMES.index(m) if m in MODEL_NAMES else len(MODEL_NAMES), m, float(row["fraction"]),
            int(row["seed"]))


def _by_run(existing: dict[str, dict]) -> dict[str, dict]:
    """The runs of a folder by :func:`run_name` (an older file and a newer one of the same run: the newer)."""
    out: dict[str, dict] = {}
    for stem, run in existing.items():
        r = run["result"]
        name = run_name(r["model"], r["seed"], r["fraction"])
        if name not in out or stem != name:
            out[name] = run
    return out


def _run_contact_claimed(splits, sym, cfg: ContactRunConfig, out: Path, runs_dir: Path, setting: dict, plots: bool,
                         log) -> list[dict]:
    """:func:`run_experiment` once the folder is claimed: the runs not done yet, the summaries after each."""
    from ...io import folder_lock, write_json

    existing = _by_run(_read_contact_runs(runs_dir))
    plan = [(name, seed, fraction) for fraction in cfg.fractions for seed in cfg.seeds for name in cfg.models]
    todo = [p for p in plan if run_name(*p) not in existing]
    if existing:
        log(f"{out}: {len(existing)} earlier run(s) kept ({len(plan) - len(todo)} of this call's {len(plan)} "
            "already done)")
    columns = list(RESULT_COLUMNS) + ["wall_s"]
    mine: dict[str, dict] = {run_name(*p): existing[run_name(*p)]["result"] for p in plan if run_name(*p) in existing}
    t_start = time.perf_counter()
    for k, (name, seed, fraction) in enumerate(todo, start=1):
        t0 = time.perf_counter()
        history: list[dict] = []
        row, cm = train_one(name, seed, fraction, splits, sym, cfg, on_epoch=history.append)
        row["wall_s"] = time.perf_counter() - t0
        key = run_name(name, seed, fraction)
        with folder_lock(runs_dir):  # renamed in, and the table rebuilt from every run file, under the lock
            write_json(runs_dir / f"{run_file_stem(name, seed, fraction, setting)}.json",
                       {"result": row, "setting": setting, "confusion": cm, "history": history})
            _write_contact_summary(out, runs_dir, setting, columns, final=False)
        mine[key] = row
        elapsed = time.perf_counter() - t_start
        eta = elapsed / k * (len(todo) - k)
        cap = {"patience": "stopped early", "cap": "hit the epoch cap"}.get(row["stopped"], row["stopped"])
        log(f"[{k}/{len(todo)}] {name} seed={seed} fraction={fraction:g}: acc={row['acc']:.3f} (majority "
            f"{row['majority_rate']:.3f}) mean_f1={row['mean_f1']:.3f} balanced_acc={row['balanced_acc']:.3f} "
            f"best val_loss={row['val_loss']:.3f} epoch={row['epoch_s']:.1f}s best_epoch={row['best_epoch']}/"
            f"{row['epochs_run']} ({cap}); ETA {_duration(eta)}")
    with folder_lock(runs_dir):
        _write_contact_summary(out, runs_dir, setting, columns, final=True, plots=plots)
    return [mine[run_name(*p)] for p in plan]


def _write_contact_summary(out: Path, runs_dir: Path, setting: dict, columns: list[str], final: bool,
                           plots: bool = False) -> None:
    """results.csv, and when ``final`` confusion.npz, config.json (and with ``plots`` the plots), from the run
    files in ``runs_dir`` now (call it under the folder's lock, so that a run another process renamed in is
    counted and no older table wins)."""
    from ...io import save_npz, write_csv, write_json

    runs = _by_run(_read_contact_runs(runs_dir))
    # the table in a fixed order (model as listed in MODEL_NAMES, fraction, seed), not the files' name order
    rows = sorted((r["result"] for r in runs.values()), key=_row_order)
    confusions: dict[str, np.ndarray] = {}
    for r in runs.values():
        key = f"{r['result']['model']}|{float(r['result']['fraction']):g}"
        confusions[key] = confusions.get(key, 0) + r["confusion"]
    write_csv(out / "results.csv", rows, columns)
    if not final:
        return
    save_npz(out / "confusion.npz", **{k.replace("|", "__frac"): v for k, v in confusions.items()})
    write_json(out / "config.json", {**setting, "models": sorted({r["model"] for r in rows}),
                                     "seeds": sorted({int(r["seed"]) for r in rows}),
                                     "fractions": sorted({float(r["fraction"]) for r in rows}), "runs": len(rows)})
    if plots and rows:
        from .plots import plot_all

        plot_all(rows, confusions, out)


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def run_lr_search(splits: ContactSplits, sym: ContactSymmetry, cfg: ContactRunConfig, out_dir: str | Path,
                  grid: Sequence[float], models: Sequence[str] | None = None, data_source: str | None = None,
                  log: Callable[[str], None] = print) -> dict[str, float]:
    """The paper's learning-rate search (supp. E.2) for ``models`` (default ``cfg.models``): seed 0, the full
    training set, every rate of ``grid`` with ``cfg``'s epochs and patience; the lowest validation loss wins.
    Trials are kept as ``out/lr_search/<model>-lr<rate>.json`` (a restarted search reuses those of the same
    setting); the table is ``out/lr_search.csv``. Returns ``{model: chosen lr}``."""
    from dataclasses import replace

    from ...io import FileWriteError, folder_lock, write_json
    from ..lr_search import write_lr_table

    models = list(models if models is not None else cfg.models)
    bad = [m for m in models if m not in MODEL_NAMES]
    if bad or not models:
        raise ValueError(f"--lr-search-models: unknown model(s) {bad or models}; choose from {', '.join(MODEL_NAMES)}")
    folder = Path(out_dir) / "lr_search"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileWriteError(folder, exc) from None
    trials = []
    plan = [(m, float(lr)) for lr in grid for m in models]
    log(f"learning-rate search: {len(models)} model(s) x {len(grid)} rates on {len(splits.train)} training windows")
    for k, (m, lr) in enumerate(plan, start=1):
        tcfg = replace(cfg, lr={**cfg.lr, m: lr}, progress=cfg.progress)
        setting = parse_json(json.dumps(run_setting(tcfg, sym, splits, data_source)))
        from ..common import setting_hash

        path = folder / f"{m}-lr{lr:.4e}-{setting_hash(setting)}.json"  # a trial of another setting: another file
        row = None
        for stored in (path, folder / f"{m}-lr{lr:.4e}.json"):  # and the name an older morphsym used
            if row is None and stored.is_file():
                try:
                    obj = read_json(stored, what="run file")
                    row = dict(obj["result"]) if _stored_setting(dict(obj["setting"])) == setting else None
                except (ValueError, KeyError, TypeError) as exc:
                    raise ValueError(f"malformed run file {stored} ({type(exc).__name__}: {exc}); move it away or "
                                     "delete it") from None
        if row is None:
            row, cm = train_one(m, 0, 1.0, splits, sym, tcfg)
            with folder_lock(folder):
                write_json(path, {"result": row, "setting": setting, "confusion": cm})
        log(f"[lr {k}/{len(plan)}] {m} lr {lr:.3g}: val_loss {row['val_loss']:.4f} val_acc {row['val_acc']:.3f}, "
            f"{row['epochs_run']}/{cfg.epochs} epochs ({row.get('stopped', '?')})")
        trials.append({"key": m, "lr": lr, "val_loss": float(row["val_loss"]), "epochs": int(row["epochs_run"]),
                       "stopped": row.get("stopped", ""), "val_acc": float(row["val_acc"]), "acc": float(row["acc"]),
                       "max_epochs": int(cfg.epochs), "patience": int(cfg.patience),
                       "train_windows": int(row["train_windows"])})
    chosen = write_lr_table(Path(out_dir) / "lr_search.csv", trials)
    log("learning-rate search: chosen " + ", ".join(f"{m} {v:.3g}" for m, v in chosen.items()) +
        f" ({Path(out_dir) / 'lr_search.csv'})")
    return chosen
