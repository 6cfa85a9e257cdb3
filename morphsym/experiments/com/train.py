"""One CoM regression run: split, standardize (equivariantly), train with early stopping, evaluate on the orbit.

Models: ``mlp``; ``mlp-aug`` (the same MLP trained on transformed samples, inputs and targets alike; ``aug``:
``random`` a fresh random g per sample and mini-batch, ``batch`` one random g per mini-batch as the paper's
code does, ``orbit`` the training set extended by its whole orbit, |G| times the samples per epoch); ``emlp``
(hidden layers of hc // |G| regular-rep copies, so the same hc neurons); ``rpp`` (the EMLP layout with a
prior-penalized free path per layer, :mod:`morphsym.nn.rpp`; its rows add ``symmetry_gap`` and
``free_to_equivariant``).
Metrics on the full group orbit of the test set: ``test_mse`` (standardized targets, mean over the 6
coordinates), ``lin_cos`` / ``ang_cos`` (mean cosine similarity of predicted vs true l and k),
``lin_norm_err`` / ``ang_norm_err`` (mean | |pred| - |true| | / mean |true|), ``equivariance_error``
(relative, :func:`~morphsym.experiments.common.equivariance_error`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from .. import common
from .dataset import DEFAULT_CACHE, ComDataset, DatasetSpec, load_dataset, split_indices

__all__ = ["RunConfig", "MODELS", "AUG_MODES", "RESULT_COLUMNS", "DEFAULT_LR", "run_one", "build_com_model",
           "run_id", "legacy_run_id", "run_setting", "GRID_FIELDS", "IGNORED_FIELDS", "PerBatchGroupAugment",
           "BUDGETS", "PreparedRun", "prepare_run", "finish_run", "run_stacked", "STACKABLE_MODELS"]

MODELS = ("mlp", "mlp-aug", "emlp", "rpp")
RESULT_COLUMNS = ["model", "group", "hidden", "fraction", "n_train", "seed", "test_mse", "lin_cos", "ang_cos",
                  "equivariance_error", "epochs", "seconds"]
DEFAULT_LR = {"solo": 2.4e-3, "atlas": 1.5e-3}  # paper supp. table 2
RPP_PRIOR_TIMES_N = 30.0  # rpp default: L2 strength on the free path = this / n_train (MAP of the summed loss)
#: how ``mlp-aug`` augments: per-sample random g, per-batch random g (the paper's code), or the whole orbit
AUG_MODES = ("random", "batch", "orbit")
#: ``epochs``: max_epochs and patience are epochs at every fraction; ``steps``: they count full-data epochs, so a
#: run at fraction f gets ceil(max_epochs / f) epochs and ceil(patience / f) patience (equal optimizer steps)
BUDGETS = ("epochs", "steps")
#: models :func:`run_stacked` trains as one stacked model (plain MSE; rpp's prior is per run)
STACKABLE_MODELS = ("mlp", "mlp-aug", "emlp")


@dataclass(frozen=True)
class RunConfig:
    """Everything one run depends on. ``seed`` seeds the training subset, init and shuffling; ``data_seed``
    the dataset and its 70/15/15 split (shared by all runs of a sweep)."""

    robot: str = "solo"
    group: str = "K4"
    model: str = "emlp"
    hidden: int = 128
    fraction: float = 1.0
    seed: int = 0
    samples: int = 100_000
    data_seed: int = 0
    symmetrize: str = "model"
    lr: float | None = None
    batch_size: int = 256
    max_epochs: int = 600
    patience: int = 50
    num_layers: int = 2
    activation: str = "elu"
    device: str = "auto"
    cache_dir: str | None = str(DEFAULT_CACHE)
    model_hash: str | None = None  # the robot model's fingerprint (dataset.model_fingerprint); None: computed
    floating_base: bool | None = None  # None: as load_robot decides (bundled entry / URDF root link)
    aug: str = "random"  # mlp-aug only: one of AUG_MODES
    budget: str = "epochs"  # one of BUDGETS: how max_epochs / patience scale with the training fraction
    rpp_prior: float = RPP_PRIOR_TIMES_N  # rpp only: c in the free path's L2 strength c / n_train
    #: one of common.LR_SCHEDULES: constant (the paper's protocol) or plateau (lr * 0.5 after patience_epochs // 10
    #: epochs without a validation improvement; common.LrSchedule)
    lr_schedule: str = "constant"

    def __post_init__(self):
        common.check_lr_schedule(self.lr_schedule)
        c = self.rpp_prior
        if isinstance(c, bool) or not isinstance(c, (int, float, np.integer, np.floating)) or not (
                math.isfinite(float(c)) and float(c) > 0):
            raise ValueError(f"rpp_prior must be a finite number > 0, got {c!r}")
        object.__setattr__(self, "rpp_prior", float(c))  # 30 and 30.0: one setting
        if self.budget not in BUDGETS:
            raise ValueError(f"unknown budget {self.budget!r}; choose from {', '.join(BUDGETS)}")
        for name in ("max_epochs", "patience"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if self.aug not in AUG_MODES:
            raise ValueError(f"unknown augmentation {self.aug!r}; choose from {', '.join(AUG_MODES)}")
        if self.model != "mlp-aug" and self.aug != "random":
            object.__setattr__(self, "aug", "random")  # only mlp-aug augments: one identity for the others
        from ..lr_search import MAX_LR

        if self.lr is not None and not (math.isfinite(float(self.lr)) and 0 < float(self.lr) <= MAX_LR):
            raise ValueError(f"learning rate must be a finite number > 0 (at most {MAX_LR:g}), got {self.lr}")
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}; choose from {', '.join(MODELS)}")
        if not 0.0 < float(self.fraction) <= 1.0:
            raise ValueError(f"training fraction must be in (0, 1], got {self.fraction}")
        if int(self.hidden) < 1:
            raise ValueError(f"hidden width must be >= 1, got {self.hidden}")

    @property
    def epoch_cap(self) -> int:
        """Epochs this run may train: ``max_epochs``, or under ``budget="steps"`` ceil(max_epochs / fraction),
        the same number of optimizer steps at every fraction (the paper's code: 600 full-data epochs' worth)."""
        return _scaled(self.max_epochs, self)

    @property
    def patience_epochs(self) -> int:
        """Early-stopping patience in epochs: ``patience``, or ceil(patience / fraction) under ``budget="steps"``."""
        return _scaled(self.patience, self)

    @property
    def learning_rate(self) -> float:
        return float(self.lr) if self.lr is not None else DEFAULT_LR.get(self.robot, 1e-3)

    @property
    def dataset_spec(self) -> DatasetSpec:
        return DatasetSpec(self.robot, self.group, int(self.samples), int(self.data_seed), self.symmetrize,
                           self.model_hash, floating_base=self.floating_base)


def _scaled(epochs: int, cfg: RunConfig) -> int:
    if cfg.budget == "epochs":
        return int(epochs)
    return int(math.ceil(int(epochs) / float(cfg.fraction) - 1e-9))


#: Config fields a sweep varies; runs differing only in these share a folder and a summary.
GRID_FIELDS = ("group", "model", "hidden", "fraction", "seed", "aug")
#: Config fields that do not change a run's result (where it ran, where the data cache lives).
IGNORED_FIELDS = ("device", "cache_dir")


def run_setting(cfg: RunConfig) -> dict:
    """The run's *setting*: every config field but the grid axes and the fields that do not change a result."""
    return {k: v for k, v in asdict(cfg).items() if k not in GRID_FIELDS and k not in IGNORED_FIELDS}


def legacy_run_id(cfg: RunConfig) -> str:
    """The run file name morphsym used before run ids carried the setting (such files are still read)."""
    from .dataset import _display_name, _safe

    robot = _safe(_display_name(cfg.robot))
    base = "" if cfg.floating_base is None else ("-floating" if cfg.floating_base else "-fixed")
    aug = f"-{cfg.aug}" if cfg.model == "mlp-aug" and cfg.aug != "random" else ""
    return f"{robot}{base}-{_safe(cfg.group)}-{cfg.model}{aug}-h{cfg.hidden}-f{cfg.fraction:g}-s{cfg.seed}"


def run_id(cfg: RunConfig) -> str:
    """File-name-safe identifier of a run (a URDF path robot by its file stem): robot, group, model, width,
    fraction, seed, then eight hex digits of the setting (:func:`run_setting`), so that two sweeps of different
    settings never write the same file."""
    return f"{legacy_run_id(cfg)}-{common.setting_hash(run_setting(cfg))}"


class PerBatchGroupAugment:
    """One uniformly random g (identity included) for the whole mini-batch, inputs and targets alike: how the
    paper's code (MorphoSymm's ``COMMomentum.collate_fn``) augments."""

    def __init__(self, in_rep, out_rep):
        self.in_rep, self.out_rep = in_rep, out_rep

    def __call__(self, x: torch.Tensor, y: torch.Tensor, generator: torch.Generator | None = None):
        g = int(torch.randint(len(self.in_rep.group), (1,), generator=generator))
        return common.act(self.in_rep, g, x), common.act(self.out_rep, g, y)


def build_com_model(name: str, in_rep, out_rep, hidden: int, num_layers: int = 2, activation: str = "elu"):
    """``mlp`` / ``mlp-aug`` -> :class:`morphsym.nn.MLP` (hidden neurons), ``emlp`` -> :class:`morphsym.nn.EMLP`
    (hidden // |G| regular copies), through :func:`morphsym.nn.build_model`."""
    from ...nn import rpp  # noqa: F401  (registers "rpp")
    from ...nn.models import build_model

    base = "mlp" if name in ("mlp", "mlp-aug") else name
    return build_model(base, in_rep, out_rep, int(hidden), int(num_layers), activation)


def _cos_and_norm_error(pred: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    num = np.sum(pred * true, axis=1)
    den = np.linalg.norm(pred, axis=1) * np.linalg.norm(true, axis=1)
    cos = float(np.mean(num / np.maximum(den, 1e-300)))
    norm_err = float(np.mean(np.abs(np.linalg.norm(pred, axis=1) - np.linalg.norm(true, axis=1)))
                     / max(np.mean(np.linalg.norm(true, axis=1)), 1e-300))
    return cos, norm_err


@dataclass
class PreparedRun:
    """One run's data, model and loss before training: what :func:`run_one` and the stacked trainer share."""

    cfg: RunConfig
    ds: ComDataset
    t0: float
    gen: torch.Generator
    n_train: int
    sx: common.EquivariantStandardizer
    sy: common.EquivariantStandardizer
    train: tuple[torch.Tensor, torch.Tensor]
    val: tuple[torch.Tensor, torch.Tensor]
    test: tuple[torch.Tensor, torch.Tensor]
    model: torch.nn.Module
    augment: object
    loss_fn: object

    @property
    def train_config(self) -> common.TrainConfig:
        c = self.cfg
        return common.TrainConfig(lr=c.learning_rate, batch_size=c.batch_size, max_epochs=c.epoch_cap,
                                  patience=c.patience_epochs, lr_schedule=c.lr_schedule)


def prepare_run(cfg: RunConfig, ds: ComDataset, device: torch.device) -> PreparedRun:
    """Seed, split, standardize and build the model of one run: ``seed`` picks the training subset (NumPy rng
    ``[seed, 11]``) and, through :func:`common.seed_everything`, the initialization and the shuffling stream."""
    t0 = time.perf_counter()
    gen = common.seed_everything(cfg.seed)
    tr, va, te = split_indices(len(ds), cfg.data_seed)
    n_train = max(1, int(round(cfg.fraction * len(tr))))
    tr = tr[np.random.default_rng([int(cfg.seed), 11]).permutation(len(tr))[:n_train]]
    in_rep, out_rep = ds.in_rep, ds.out_rep
    sx = common.EquivariantStandardizer(in_rep).fit(ds.x[tr])
    sy = common.EquivariantStandardizer(out_rep).fit(ds.y[tr])

    def tensors(idx):
        return (torch.as_tensor(sx.transform(ds.x[idx]), dtype=torch.float32, device=device),
                torch.as_tensor(sy.transform(ds.y[idx]), dtype=torch.float32, device=device))

    xtr, ytr = tensors(tr)
    model = build_com_model(cfg.model, in_rep, out_rep, cfg.hidden, cfg.num_layers, cfg.activation).to(device)
    augment = None
    if cfg.model == "mlp-aug" and cfg.aug == "orbit":
        xtr = common.orbit(in_rep, xtr).reshape(-1, xtr.shape[1])
        ytr = common.orbit(out_rep, ytr).reshape(-1, ytr.shape[1])
    elif cfg.model == "mlp-aug":
        augment = (PerBatchGroupAugment(in_rep, out_rep) if cfg.aug == "batch"
                   else common.RandomGroupAugment(in_rep, out_rep))
    loss_fn = torch.nn.functional.mse_loss
    if cfg.model == "rpp":
        from ...nn.rpp import with_prior

        model.set_prior(cfg.rpp_prior / n_train)
        loss_fn = with_prior(loss_fn, model)
    return PreparedRun(cfg, ds, t0, gen, n_train, sx, sy, (xtr, ytr), tensors(va), tensors(te), model, augment,
                       loss_fn)


def run_one(cfg: RunConfig, dataset: ComDataset | None = None, out_dir: str | Path | None = None,
            progress: bool = False, on_epoch=None) -> dict:
    """Train and evaluate one configuration; returns the results row (and writes ``out_dir/<run_id>.json``).

    ``on_epoch(history_row)`` is called after every epoch (``epoch``, ``train_loss``, ``val_loss``, ``seconds``).
    """
    t0 = time.perf_counter()
    ds = dataset if dataset is not None else load_dataset(cfg.dataset_spec, cfg.cache_dir, progress=progress)
    run = prepare_run(cfg, ds, common.choose_device(cfg.device))
    run.t0 = t0
    tcfg = run.train_config
    tcfg.progress = progress
    result = common.train(run.model, run.train, run.val, run.loss_fn, tcfg, generator=run.gen,
                          augment=run.augment, on_epoch=on_epoch)
    return finish_run(run, result, out_dir)


def finish_run(run: PreparedRun, result: common.TrainResult, out_dir: str | Path | None = None,
               **extra) -> dict:
    """Score the trained ``run.model`` on the test set's orbit; the results row (plus ``extra`` columns), also
    written to ``out_dir/<run_id>.json``."""
    cfg, ds, model, sy = run.cfg, run.ds, run.model, run.sy
    in_rep, out_rep = ds.in_rep, ds.out_rep
    xte, yte = run.test
    n_train = run.n_train
    # evaluation on the full group orbit of the test set
    x_orb = common.orbit(in_rep, xte).reshape(-1, xte.shape[1])
    y_orb = common.orbit(out_rep, yte).reshape(-1, yte.shape[1])
    model.eval()
    pred = common.predict(model, x_orb)
    test_mse = float(torch.mean((pred - y_orb) ** 2))
    # on the test split itself: the honest error when the targets are not equivariant (--symmetrize none), since
    # the orbit's targets rho_y(g) y are then not h(rho_x(g) x)
    test_mse_raw = float(torch.mean((common.predict(model, xte) - yte) ** 2))
    pred_h = sy.inverse_transform(pred.double().cpu().numpy())
    true_h = sy.inverse_transform(y_orb.double().cpu().numpy())
    lin_cos, lin_norm_err = _cos_and_norm_error(pred_h[:, :3], true_h[:, :3])
    ang_cos, ang_norm_err = _cos_and_norm_error(pred_h[:, 3:], true_h[:, 3:])
    eq_err = common.equivariance_error(model, xte, in_rep, out_rep)
    row = {"model": cfg.model, "group": in_rep.group.name, "hidden": int(cfg.hidden), "fraction": float(cfg.fraction),
           "n_train": int(n_train), "seed": int(cfg.seed), "test_mse": test_mse, "lin_cos": lin_cos,
           "ang_cos": ang_cos, "equivariance_error": eq_err, "epochs": int(result.epochs),
           "seconds": time.perf_counter() - run.t0, "robot": cfg.robot, "lin_norm_err": lin_norm_err,
           "ang_norm_err": ang_norm_err, "val_mse": float(result.best_val_loss), "best_epoch": int(result.best_epoch),
           "params": common.parameter_count(model), "max_epochs": int(cfg.epoch_cap),
           "stopped_early": bool(result.stopped_early), "train_seconds": float(result.seconds),
           "symmetrize": cfg.symmetrize, "samples": int(cfg.samples),
           "test_mse_raw": test_mse_raw, "stopped": result.stopped,
           "converged": result.stopped == "patience", "lr": float(cfg.learning_rate),
           "patience": int(cfg.patience_epochs), "aug": cfg.aug if cfg.model == "mlp-aug" else "",
           "budget": cfg.budget, "rpp_prior": float(cfg.rpp_prior), "lr_schedule": cfg.lr_schedule,
           "lr_final": float(result.history[-1]["lr"]) if result.history else float(cfg.learning_rate)}
    if cfg.model == "rpp":
        gap = model.symmetry_gap()
        row.update(symmetry_gap=gap["gap"], free_to_equivariant=gap["free_to_equivariant"])
    row.update(extra)
    if out_dir is not None:
        common.write_run_json(Path(out_dir) / f"{run_id(cfg)}.json", row, result.history, asdict(cfg),
                              standardizer={"x": run.sx.to_dict(), "y": sy.to_dict()}, dataset=ds.meta)
    return row


def run_stacked(cfgs: list[RunConfig], dataset: ComDataset | None = None, out_dir: str | Path | None = None,
                progress: bool = False) -> list[dict]:
    """Train runs that differ only in ``seed`` as one stacked model (:func:`morphsym.experiments.stacked.
    train_stacked`); each is prepared (subset, standardization, initialization, generator) and scored exactly as
    :func:`run_one` does, and its row adds ``stacked_runs`` (how many shared the stack). ``seconds`` and
    ``train_seconds`` are the stack's wall time divided by that count."""
    from ..stacked import StackError, train_stacked

    if not cfgs:
        raise StackError("no runs to stack")
    ref = {**asdict(cfgs[0]), "seed": None}
    if any({**asdict(c), "seed": None} != ref for c in cfgs[1:]):
        raise StackError("stacked runs must share every setting but the seed")
    if len({c.seed for c in cfgs}) != len(cfgs):
        raise StackError(f"stacked runs need distinct seeds, got {[c.seed for c in cfgs]}")
    if cfgs[0].model not in STACKABLE_MODELS:
        raise StackError(f"model {cfgs[0].model!r} cannot be stacked; stackable: {', '.join(STACKABLE_MODELS)}")
    t0 = time.perf_counter()
    ds = dataset if dataset is not None else load_dataset(cfgs[0].dataset_spec, cfgs[0].cache_dir,
                                                          progress=progress)
    device = common.choose_device(cfgs[0].device)
    runs = [prepare_run(c, ds, device) for c in cfgs]
    results = train_stacked([r.model for r in runs], [r.train for r in runs], [r.val for r in runs],
                            runs[0].train_config, [r.gen for r in runs], [r.augment for r in runs])
    rows = []
    for r, res in zip(runs, results):
        res.seconds /= len(runs)
        row = finish_run(r, res, None, stacked_runs=len(runs))
        row["seconds"] = (time.perf_counter() - t0) / len(runs)
        if out_dir is not None:
            common.write_run_json(Path(out_dir) / f"{run_id(r.cfg)}.json", row, res.history, asdict(r.cfg),
                                  standardizer={"x": r.sx.to_dict(), "y": r.sy.to_dict()}, dataset=ds.meta)
        rows.append(row)
    return rows
