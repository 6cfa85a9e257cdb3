"""--lr-schedule {constant,plateau}: constant is plain Adam at one rate (as before), plateau halves the rate after
stalls of the validation loss (torch's ReduceLROnPlateau), the option is validated, stored, and part of a
results folder's setting (com and contact alike)."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_experiment_com import TOY, _toy

from morphsym.cli.main import build_parser
from morphsym.experiments import common
from morphsym.experiments.com import dataset as cds
from morphsym.experiments.com.sweep import run_sweep, sweep_configs
from morphsym.experiments.com.train import RunConfig
from morphsym.experiments.contact.train import ContactRunConfig


def _regression(seed: int = 0, noise_only: bool = False):
    """A tiny regression problem: y = tanh(x W) + noise, or pure noise (nothing to learn: the loss stalls)."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(240, 5, generator=gen)
    y = torch.randn(240, 3, generator=gen)
    if not noise_only:
        y = torch.tanh(x @ torch.randn(5, 3, generator=gen)) + 0.05 * y
    return (x[:160], y[:160]), (x[160:], y[160:])


def _net():
    return torch.nn.Sequential(torch.nn.Linear(5, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3))


def _train(cfg: common.TrainConfig, noise_only: bool = False):
    tr, va = _regression(noise_only=noise_only)
    gen = common.seed_everything(5)
    model = _net()
    return common.train(model, tr, va, torch.nn.functional.mse_loss, cfg, generator=gen), model


def test_constant_schedule_is_plain_adam_at_one_rate():
    """The default reproduces an independent Adam loop with early stopping bit for bit (today's behaviour)."""
    cfg = common.TrainConfig(lr=1e-2, batch_size=32, max_epochs=25, patience=4, threads=1)
    res, model = _train(cfg)
    assert cfg.lr_schedule == "constant"
    # the reference: the same seeds, shuffles and Adam steps, written out without any scheduler
    (xtr, ytr), (xva, yva) = _regression()
    gen = common.seed_everything(5)
    ref = _net()
    opt = torch.optim.Adam(ref.parameters(), lr=1e-2)
    rows, best, bad = [], math.inf, 0
    for _ in range(25):
        ref.train()
        perm = torch.randperm(160, generator=gen)
        running = 0.0
        for i in range(0, 160, 32):
            idx = perm[i:i + 32]
            loss = torch.nn.functional.mse_loss(ref(xtr[idx]), ytr[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            running += float(loss.detach()) * idx.shape[0]
        with torch.no_grad():
            ref.eval()
            val = float(torch.nn.functional.mse_loss(ref(xva), yva))
        rows.append((running / 160, val))
        best, bad = (val, 0) if val < best else (best, bad + 1)
        if bad >= 4:
            break
    assert [(h["train_loss"], h["val_loss"]) for h in res.history] == rows
    assert {h["lr"] for h in res.history} == {1e-2}
    assert opt.param_groups[0]["lr"] == 1e-2


def _expected_lrs(vals, lr0, factor, patience, threshold):
    """The rate of each epoch under reduce-on-plateau, from the validation losses alone: after an epoch whose
    count of epochs without a relative improvement > threshold exceeds ``patience``, lr *= factor (count reset)."""
    lrs, lr, best, bad = [], lr0, math.inf, 0
    for v in vals:
        lrs.append(lr)
        if v < best * (1 - threshold):
            best, bad = v, 0
        else:
            bad += 1
        if bad > patience:
            lr, bad = lr * factor, 0
    return lrs


def test_plateau_halves_the_rate_after_stalls_and_stops_early():
    """On pure-noise targets the validation loss stalls at once: the rate halves after every patience // 10 + 1
    stalled epochs, and the run ends by early stopping, not at the cap."""
    cfg = common.TrainConfig(lr=3e-2, batch_size=32, max_epochs=400, patience=8, lr_schedule="plateau")
    res, _ = _train(cfg, noise_only=True)
    lrs = [h["lr"] for h in res.history]
    assert lrs == _expected_lrs([h["val_loss"] for h in res.history], 3e-2, 0.5, 8 // 10 or 1, 1e-4)
    assert min(lrs) <= 3e-2 / 4 and all(b <= a for a, b in zip(lrs, lrs[1:]))
    assert res.stopped == "patience" and res.epochs < 400
    # the constant run of the same problem never changes its rate
    flat, _ = _train(replace(cfg, lr_schedule="constant"), noise_only=True)
    assert {h["lr"] for h in flat.history} == {3e-2}


def test_plateau_factor_and_patience_are_settable():
    cfg = common.TrainConfig(lr=3e-2, batch_size=32, max_epochs=60, patience=12, lr_schedule="plateau",
                             lr_factor=0.25, lr_patience=1)
    res, _ = _train(cfg, noise_only=True)
    lrs = [h["lr"] for h in res.history]
    assert lrs == _expected_lrs([h["val_loss"] for h in res.history], 3e-2, 0.25, 1, 1e-4)
    assert min(lrs) < 3e-2 / 4


@pytest.mark.parametrize("kw, field", [
    ({"lr_schedule": "cosine"}, "lr_schedule"), ({"lr_schedule": None}, "lr_schedule"),
    ({"lr_schedule": "Plateau"}, "lr_schedule"), ({"lr_factor": 1.0}, "lr_factor"), ({"lr_factor": 0}, "lr_factor"),
    ({"lr_factor": float("nan")}, "lr_factor"), ({"lr_factor": "0.5"}, "lr_factor"),
    ({"lr_patience": 0}, "lr_patience"), ({"lr_patience": 2.5}, "lr_patience"), ({"lr_patience": True}, "lr_patience"),
])
def test_train_config_refuses_bad_schedule_fields(kw, field):
    with pytest.raises(ValueError, match=field):
        common.TrainConfig(**kw)


@pytest.mark.parametrize("make", [lambda v: RunConfig(lr_schedule=v), lambda v: ContactRunConfig(lr_schedule=v)])
@pytest.mark.parametrize("value", ["linear", "", 1, None])
def test_run_configs_refuse_an_unknown_schedule(make, value):
    with pytest.raises(ValueError, match="lr_schedule must be one of constant, plateau"):
        make(value)


def _toy_sweep(tmp_path, schedule="constant"):
    spec = cds.DatasetSpec("toy", "K4", 300, seed=0, symmetrize="none", model_hash=TOY)
    cds.load_dataset(spec, tmp_path / "cache", progress=False, robot=_toy())
    base = RunConfig(robot="toy", group="K4", samples=300, symmetrize="none", model_hash=TOY, hidden=8, max_epochs=6,
                     patience=2, cache_dir=str(tmp_path / "cache"), lr_schedule=schedule)
    return sweep_configs(base, ["mlp"], [8], [1.0], [0])


def stored_lrs(out):
    (path,) = (out / "runs").glob("*.json")
    return [h["lr"] for h in json.loads(path.read_text())["history"]]


def test_com_rows_and_history_carry_the_schedule_and_a_resume_must_match_it(tmp_path):
    out = tmp_path / "out"
    (row,) = run_sweep(_toy_sweep(tmp_path, "plateau"), out, progress=False, plot=False)
    assert row["lr_schedule"] == "plateau" and row["lr_final"] == stored_lrs(out)[-1]
    (path,) = (out / "runs").glob("*.json")
    stored = json.loads(path.read_text())
    assert stored["config"]["lr_schedule"] == "plateau"
    assert all(h["lr"] <= row["lr"] for h in stored["history"]) and stored["history"][0]["lr"] == row["lr"]
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match="lr_schedule 'plateau' there, 'constant' now"):
        run_sweep(_toy_sweep(tmp_path, "constant"), out, progress=False, plot=False)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_com_run_files_without_the_key_read_as_constant(tmp_path):
    """A run written before the option existed is a constant-rate run: reused by a constant sweep, refused by
    a plateau one."""
    out = tmp_path / "out"
    run_sweep(_toy_sweep(tmp_path), out, progress=False, plot=False)
    (path,) = (out / "runs").glob("*.json")
    obj = json.loads(path.read_text())
    del obj["config"]["lr_schedule"]
    del obj["result"]["lr_schedule"]
    path.write_text(json.dumps(obj))
    (row,) = run_sweep(_toy_sweep(tmp_path), out, progress=False, plot=False)
    assert row == {**obj["result"], "lr_schedule": "constant"}  # reused, not trained again
    with open(out / "results.csv") as fh:
        assert [r["lr_schedule"] for r in csv.DictReader(fh)] == ["constant"]
    with pytest.raises(ValueError, match="lr_schedule 'constant' there, 'plateau' now"):
        run_sweep(_toy_sweep(tmp_path, "plateau"), out, progress=False, plot=False)


def _contact_splits():
    from morphsym.experiments.contact.loader import Recording, make_splits

    rng = np.random.default_rng(0)
    recs = {n: Recording(n, rng.normal(size=(260, 54)).astype(np.float32),
                         rng.integers(0, 2, size=(260, 4)).astype(np.uint8)) for n in ("a", "b")}
    return make_splits(recs, ["a"], ["b"], window=20)


def test_contact_plateau_lowers_the_rate_and_the_folder_keeps_one_schedule(tmp_path):
    """Contact trains in its own loop: the same schedule there (random labels: the loss stalls), stored in rows,
    history and the folder's setting; a run file without the key reads as constant."""
    from morphsym.experiments.contact.symmetry import contact_symmetry
    from morphsym.experiments.contact.train import run_experiment

    splits, sym = _contact_splits(), contact_symmetry()
    cfg = ContactRunConfig(models=["cnn"], epochs=30, patience=8, lr={"cnn": 3e-2}, progress=False,
                           lr_schedule="plateau", threads=1, batch_size=16)
    out = tmp_path / "plateau"
    (row,) = run_experiment(splits, sym, cfg, out, plots=False, log=lambda s: None)
    history = json.loads(next((out / "runs").glob("*.json")).read_text())["history"]
    lrs = [h["lr"] for h in history]
    assert lrs == _expected_lrs([h["val_loss"] for h in history], 3e-2, 0.5, 1, 1e-4) and min(lrs) < 3e-2
    assert row["lr_schedule"] == "plateau" and row["lr_final"] == lrs[-1]
    with pytest.raises(ValueError, match="lr_schedule 'plateau' there, 'constant' now"):
        run_experiment(splits, sym, replace(cfg, lr_schedule="constant"), out, plots=False, log=lambda s: None)
    # constant: one rate throughout; a file without the key is a constant run of the same setting
    const = replace(cfg, lr_schedule="constant", epochs=3)
    out2 = tmp_path / "constant"
    run_experiment(splits, sym, const, out2, plots=False, log=lambda s: None)
    (path,) = (out2 / "runs").glob("*.json")
    obj = json.loads(path.read_text())
    assert {h["lr"] for h in obj["history"]} == {3e-2}
    del obj["setting"]["lr_schedule"]
    path.write_text(json.dumps(obj))
    logged = []
    (again,) = run_experiment(splits, sym, const, out2, plots=False, log=logged.append)
    assert any("1 of this call's 1 already done" in line for line in logged)
    assert again["lr_schedule"] == "constant"
    with open(out2 / "results.csv") as fh:
        assert [r["lr_schedule"] for r in csv.DictReader(fh)] == ["constant"]


@pytest.mark.parametrize("command", [["experiment", "com"], ["experiment", "contact", "--sim"]])
def test_cli_flag_one_grammar(command, capsys):
    parser = build_parser()
    assert parser.parse_args(command).lr_schedule == "constant"
    assert parser.parse_args(command + ["--lr-schedule", "PLATEAU"]).lr_schedule == "plateau"
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(command + ["--lr-schedule", "cosine"])
    assert exc.value.code == 2 and "invalid choice: 'cosine'" in capsys.readouterr().err


def test_cli_help_is_the_same_for_com_and_contact(capsys):
    helps = []
    for command in (["experiment", "com"], ["experiment", "contact"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(command + ["--help"])
        text = " ".join(capsys.readouterr().out.split())
        start = text.index("--lr-schedule {constant,plateau} ")
        helps.append(text[start:text.index("epoch cap)", start)])
    assert helps[0] == helps[1] and "ReduceLROnPlateau" in helps[0] and "patience // 10" in helps[0]
