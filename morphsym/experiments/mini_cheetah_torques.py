"""Approximate equivariance on real data: Mini-Cheetah joint torques from the proprioceptive state under its C2.

Regression y = tau (12) from x = [q_js (cos, sin) (24), v_js (12), IMU roll and pitch (2), IMU angular velocity
(3)] (yaw, the heading, is left out: torques do not depend on it). The sagittal reflection acts on x and y by
the reps of :func:`morphsym.experiments.mini_cheetah_real.recording_spec`. Split in time: the first 70 % of
the frames train, the next 15 % validate, the last 15 % test. How far the data are from equivariant:

* ``ls_gap``: the least-squares linear map (with bias) W, gap = ||W - Pi_G W|| / ||W||;
* ``ls`` vs ``ls-aug``: test MSE of that map and of the least-squares map on the orbit of the training set
  (the best equivariant linear map for it);
* per model (MLP, MLP-aug, EMLP, RPP): test MSE on the test frames and on their mirror images
  (``test_mse_mirrored``, targets rho_y(g) y: what the model would predict if the mirrored robot behaved
  like the mirror image), the equivariance error of the learned function, and RPP's learned gap.

Run: ``python -m morphsym.experiments.mini_cheetah_torques --out runs/mc-torques [--fractions 0.1,1.0]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ..io import write_csv, write_json
from ..reps import Rep, direct_sum
from . import common
from .mini_cheetah_real import load_recording, recording_spec

__all__ = ["torque_regression_data", "least_squares_study", "run_model", "run_study", "MODELS"]

MODELS = ("mlp", "mlp-aug", "emlp", "rpp")
RPP_PRIOR_TIMES_N = 30.0  # as in the CoM experiment: L2 strength on the free path = this / n_train


def _coords(rep: Rep, idx) -> Rep:
    """The sub-rep on coordinates ``idx`` of a signed-permutation rep that maps them among themselves."""
    idx = np.asarray(idx)
    pos = -np.ones(rep.dim, np.int64)
    pos[idx] = np.arange(len(idx))
    perms = pos[rep.perms[:, idx]]
    if (perms < 0).any():
        raise ValueError("coordinates are not an invariant block of the rep")
    return Rep(rep.group, perms=perms, signs=rep.signs[:, idx])


def torque_regression_data(path=None, robot=None):
    """(x (N, 41), y (N, 12), in_rep, out_rep, dt) from the recording; see the module docstring."""
    data = load_recording(path)
    spec = recording_spec(robot)
    fr = spec.field_reps
    in_rep = direct_sum(fr["q_js"], fr["v_js"], _coords(fr["imu_ori"], [0, 1]), fr["imu_ang_vel"])
    x = np.concatenate([data["q_js"], data["v_js"], data["imu_ori"][:, :2], data["imu_ang_vel"]], axis=1)
    return x, data["torques"], in_rep, fr["torques"], float(data["dt"])


def time_split(n: int, train: float = 0.7, val: float = 0.15):
    a, b = int(round(train * n)), int(round((train + val) * n))
    return np.arange(a), np.arange(a, b), np.arange(b, n)


def _lstsq(x, y):
    xa = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    return np.linalg.lstsq(xa, y, rcond=None)[0].T  # (out, in + 1)


def least_squares_study(xs, ys, tr, te, in_rep, out_rep) -> dict:
    """Linear maps on standardized data: the free least-squares W, its gap, and the orbit-fitted (equivariant) map."""
    W = _lstsq(xs[tr], ys[tr])
    Wx = W[:, :-1]
    Mi, Mo = in_rep.matrices(), out_rep.matrices()
    PW = sum(Mo[g] @ Wx @ Mi[g].T for g in range(len(Mi))) / len(Mi)
    gx = np.concatenate([xs[tr] @ Mi[g].T for g in range(len(Mi))])
    gy = np.concatenate([ys[tr] @ Mo[g].T for g in range(len(Mo))])
    W_aug = _lstsq(gx, gy)

    def mse(Wm, idx):
        return float(np.mean((xs[idx] @ Wm[:, :-1].T + Wm[:, -1] - ys[idx]) ** 2))

    return {"ls_gap": float(np.linalg.norm(Wx - PW) / np.linalg.norm(Wx)), "ls_test_mse": mse(W, te),
            "ls_aug_test_mse": mse(W_aug, te), "ls_train_mse": mse(W, tr), "ls_aug_train_mse": mse(W_aug, tr)}


def run_model(model_name: str, tensors, in_rep, out_rep, seed: int, fraction: float, hidden: int = 128,
              max_epochs: int = 40, patience: int = 10, lr: float = 1e-3) -> dict:
    """Train one model on the first ``fraction`` of the training frames; metrics on the test frames."""
    from ..nn import build_model, rpp, with_prior  # noqa: F401  (rpp registers "rpp")

    if model_name not in MODELS:
        raise ValueError(f"unknown model {model_name!r}; choose from {', '.join(MODELS)}")
    fraction = common.check_number("fraction", fraction, 0.0, 1.0)
    seed = common.check_int("seed", seed, 0)
    hidden = common.check_int("hidden", hidden)
    (xtr, ytr), (xva, yva), (xte, yte) = tensors
    n = max(1, int(round(fraction * xtr.shape[0])))
    xtr, ytr = xtr[:n], ytr[:n]  # a contiguous stretch of the recording, not a random subset
    gen = common.seed_everything(seed)
    model = build_model("mlp" if model_name == "mlp-aug" else model_name, in_rep, out_rep, hidden, 2, "elu")
    loss = torch.nn.functional.mse_loss
    if model_name == "rpp":
        model.set_prior(RPP_PRIOR_TIMES_N / n)
        loss = with_prior(loss, model)
    augment = common.RandomGroupAugment(in_rep, out_rep) if model_name == "mlp-aug" else None
    t0 = time.perf_counter()
    res = common.train(model, (xtr, ytr), (xva, yva), loss, common.TrainConfig(lr=lr, max_epochs=max_epochs,
                                                                               patience=patience),
                       generator=gen, augment=augment)
    model.eval()
    pred = common.predict(model, xte)
    mirrored = common.predict(model, common.act(in_rep, 1, xte))
    row = {"model": model_name, "fraction": fraction, "n_train": n, "seed": seed,
           "test_mse": float(torch.mean((pred - yte) ** 2)),
           "test_mse_mirrored": float(torch.mean((mirrored - common.act(out_rep, 1, yte)) ** 2)),
           "equivariance_error": common.equivariance_error(model, xte, in_rep, out_rep),
           "val_mse": float(res.best_val_loss), "epochs": res.epochs, "best_epoch": res.best_epoch,
           "stopped_early": res.stopped_early, "seconds": time.perf_counter() - t0,
           "params": common.parameter_count(model)}
    if model_name == "rpp":
        gap = model.symmetry_gap()
        row.update(symmetry_gap=gap["gap"], free_to_equivariant=gap["free_to_equivariant"])
    return row


def _nonempty(name: str, values) -> list:
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple, range, np.ndarray)) or \
            len(values) == 0:
        raise ValueError(f"{name} must be a non-empty list, got {values!r}")
    return list(dict.fromkeys(values))


def run_study(out: str | Path, fractions=(0.1, 1.0), seeds=(0, 1), models=MODELS, hidden: int = 128,
              max_epochs: int = 40, patience: int = 10, path=None, progress: bool = True) -> dict:
    out = Path(out)
    # every setting checked before the recording is read or a model trained
    fractions = [common.check_number("fractions", f, 0.0, 1.0) for f in _nonempty("fractions", fractions)]
    seeds = [common.check_int("seeds", s, 0) for s in _nonempty("seeds", seeds)]
    models = _nonempty("models", models)
    bad = [m for m in models if m not in MODELS]
    if bad:
        raise ValueError(f"unknown model(s) {bad}; choose from {', '.join(MODELS)}")
    common.TrainConfig(max_epochs=max_epochs, patience=patience)  # their checks
    hidden = common.check_int("hidden", hidden)
    x, y, in_rep, out_rep, dt = torque_regression_data(path)
    tr, va, te = time_split(len(x))
    sx = common.EquivariantStandardizer(in_rep).fit(x[tr])
    sy = common.EquivariantStandardizer(out_rep).fit(y[tr])
    xs, ys = sx.transform(x), sy.transform(y)
    summary = {"frames": len(x), "dt": dt, "split": [len(tr), len(va), len(te)],
               **least_squares_study(xs, ys, tr, te, in_rep, out_rep)}
    tensors = [(torch.as_tensor(xs[i], dtype=torch.float32), torch.as_tensor(ys[i], dtype=torch.float32))
               for i in (tr, va, te)]
    rows = []
    for frac in fractions:
        for model in models:
            for seed in seeds:
                rows.append(run_model(model, tensors, in_rep, out_rep, seed, frac, hidden, max_epochs, patience))
                if progress:
                    r = rows[-1]
                    print(f"{model:8s} f={frac:g} s={seed}: test {r['test_mse']:.4f} mirrored "
                          f"{r['test_mse_mirrored']:.4f} eq.err {r['equivariance_error']:.3g} epochs {r['epochs']}",
                          flush=True)
                write_csv(out / "results.csv", rows)
    write_json(out / "summary.json", {**summary, "rows": rows})
    return {**summary, "rows": rows}


def _positive_int(text: str) -> int:
    """An argparse ``type``: an integer >= 1 (this layer may not import morphsym.cli.args)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m morphsym.experiments.mini_cheetah_torques",
                                description="Mini-Cheetah torques from state: MLP, MLP-aug, EMLP, RPP under C2")
    p.add_argument("--out", default="runs/mc-torques", help="output folder (default runs/mc-torques)")
    p.add_argument("--data", default=None, help="recording NPZ (default: the packaged asphalt_road_train.npz)")
    p.add_argument("--fractions", default="0.1,1.0", help="training fractions, comma list (default 0.1,1.0)")
    p.add_argument("--seeds", type=_positive_int, default=2, help="number of seeds 0..N-1 (default 2)")
    p.add_argument("--models", default=",".join(MODELS), help=f"comma list of {', '.join(MODELS)}")
    p.add_argument("--hidden", type=_positive_int, default=128, help="hidden width (default 128)")
    p.add_argument("--max-epochs", type=_positive_int, default=40, help="epoch cap (default 40)")
    p.add_argument("--patience", type=_positive_int, default=10, help="early-stopping patience (default 10)")
    args = p.parse_args(argv)
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    bad = [m for m in models if m not in MODELS]
    if bad:
        p.error(f"unknown model(s) {bad}; choose from {', '.join(MODELS)}")
    try:
        fractions = [float(f) for f in args.fractions.split(",") if f.strip()]
    except ValueError:
        p.error(f"--fractions must be a comma list of numbers, got {args.fractions!r}")
    if not fractions or any(not 0 < f <= 1 for f in fractions):  # also NaN
        p.error(f"--fractions must be in (0, 1], got {args.fractions!r}")
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    torch.set_num_threads(1)
    s = run_study(args.out, fractions, range(args.seeds), models, args.hidden, args.max_epochs, args.patience,
                  args.data)
    print(f"least squares: gap {s['ls_gap']:.3f}, test MSE free {s['ls_test_mse']:.4f}, "
          f"equivariant (orbit fit) {s['ls_aug_test_mse']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
