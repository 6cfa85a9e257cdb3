"""The paper's learning-rate protocol (--lr-search / --lr-from) and the convergence flags of CoM runs, on the real
Solo robot with small budgets."""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest
import torch

from morphsym.experiments import common
from morphsym.experiments.com.lr import apply_lrs, lr_key, run_lr_search
from morphsym.experiments.com.plots import aggregate
from morphsym.experiments.com.sweep import run_sweep, sweep_configs
from morphsym.experiments.com.train import PerBatchGroupAugment, RunConfig, run_id, run_one
from morphsym.experiments.convergence import capped_note, is_capped
from morphsym.experiments.lr_search import LrTableError, choose, lr_grid, parse_lr_range, read_lr_table


def _base(tmp_path, **kw):
    kw = {"robot": "solo", "group": "K4", "samples": 400, "hidden": 16, "max_epochs": 3, "patience": 2,
          "cache_dir": str(tmp_path / "cache"), "device": "cpu", **kw}
    return RunConfig(**kw)


def _csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------------------------- the grid
def test_grid_is_log_spaced_with_the_paper_size_by_default():
    g = lr_grid()
    assert len(g) == 20
    assert g[0] == pytest.approx(1e-5) and g[-1] == pytest.approx(1e-1)
    ratios = np.array(g[1:]) / np.array(g[:-1])
    np.testing.assert_allclose(ratios, 10 ** (4 / 19), rtol=1e-12)  # equal steps in log scale
    assert lr_grid(1, 3e-4, 1e-2) == [3e-4]
    assert parse_lr_range("1e-4, 1e-2") == (1e-4, 1e-2)


@pytest.mark.parametrize("size, low, high", [(0, 1e-4, 1e-2), (5, 0.0, 1e-2), (5, 1e-2, 1e-4), (5, 1e-4, math.inf),
                                             (5, math.nan, 1e-2), (10**6, 1e-4, 1e-2)])
def test_bad_grids_are_refused(size, low, high):
    with pytest.raises(ValueError, match="--lr-"):
        lr_grid(size, low, high)


@pytest.mark.parametrize("text", ["1e-4", "a,b", "1e-4,1e-3,1e-2", "-1,1", ""])
def test_bad_lr_range_text_is_refused(text):
    with pytest.raises(ValueError, match="--lr-range"):
        parse_lr_range(text)


def test_choose_takes_the_lowest_finite_validation_loss_per_key():
    trials = [{"key": "a", "lr": 1e-3, "val_loss": 0.5}, {"key": "a", "lr": 1e-2, "val_loss": 0.2},
              {"key": "a", "lr": 1e-1, "val_loss": math.nan}, {"key": "b", "lr": 1e-3, "val_loss": 0.1},
              {"key": "b", "lr": 1e-2, "val_loss": 0.1}]
    assert choose(trials) == {"a": 1e-2, "b": 1e-3}  # a tie goes to the smaller rate
    with pytest.raises(LrTableError, match="every learning rate diverged for c"):
        choose(trials + [{"key": "c", "lr": 1e-3, "val_loss": math.inf}])


# ----------------------------------------------------------------------------------------------- CoM search
def test_com_search_chooses_the_lowest_validation_mse_and_a_sweep_reuses_it(tmp_path):
    out = tmp_path / "out"
    cfgs = sweep_configs(_base(tmp_path), ["mlp", "emlp"], [16], [0.5, 1.0], [0])
    grid = lr_grid(3, 1e-4, 1e-1)
    chosen = run_lr_search(cfgs, grid, out, log=lambda line: None)
    rows = _csv(out / "lr_search.csv")
    assert len(rows) == 2 * 3 and {r["key"] for r in rows} == {lr_key(c) for c in cfgs}
    for key in {r["key"] for r in rows}:
        mine = [r for r in rows if r["key"] == key]
        best = min(mine, key=lambda r: float(r["val_loss"]))
        assert [r["chosen"] for r in mine].count("1") == 1 and best["chosen"] == "1"
        assert chosen[key] == pytest.approx(float(best["lr"]))
        assert {int(r["n_train"]) for r in mine} == {280}  # the full training split (70 % of 400)
    # every trial is a stored run at its rate; the stored validation MSE is the table's
    for r in rows:
        files = list((out / "lr_search").glob(f"lr{float(r['lr']):.4e}/*.json"))
        vals = {json.loads(p.read_text())["result"]["val_mse"] for p in files}
        assert any(float(r["val_loss"]) == pytest.approx(v) for v in vals)
    # a restarted search trains nothing (the trial files are reused as they are)
    stamps = {p: p.stat().st_mtime_ns for p in (out / "lr_search").rglob("*.json")}
    assert run_lr_search(cfgs, grid, out, log=lambda line: None) == chosen
    assert {p: p.stat().st_mtime_ns for p in (out / "lr_search").rglob("*.json")} == stamps
    # --lr-from: the table's chosen rate per model goes into the sweep's runs
    table = read_lr_table(out / "lr_search.csv")
    assert table == pytest.approx(chosen)
    swept = run_sweep(apply_lrs(cfgs, table), tmp_path / "sweep", progress=False, plot=False)
    for r in swept:
        key = next(k for k in table if f"/{r['model']}/" in k)
        assert r["lr"] == pytest.approx(table[key])


def test_apply_lrs_falls_back_to_the_model_and_refuses_what_it_cannot_map(tmp_path):
    c = _base(tmp_path, model="emlp", hidden=64, group="C2")
    assert apply_lrs([c], {"solo/K4/emlp/h16": 3e-3})[0].lr == 3e-3  # one rate for the model: used
    with pytest.raises(LrTableError, match="no rate for solo/C2/emlp/h64"):
        apply_lrs([c], {"solo/K4/mlp/h16": 3e-3})
    with pytest.raises(LrTableError, match="2 different rates"):
        apply_lrs([c], {"solo/K4/emlp/h16": 3e-3, "solo/K4/emlp/h128": 1e-3})


@pytest.mark.parametrize("text, match", [
    ("lr,chosen\n1e-3,1\n", "needs columns"),
    ("key,lr,chosen\nm,abc,1\n", "is not a number"),
    ("key,lr,chosen\nm,-1e-3,1\n", "finite number > 0"),
    ("key,lr,chosen\nm,nan,1\n", "finite number > 0"),
    ("key,lr,chosen\nm,1e-3,0\n", "no chosen learning rate"),
    ("key,lr,chosen\nm,1e-3,1\nm,1e-2,1\n", "two chosen rates"),
])
def test_malformed_lr_tables_are_refused(tmp_path, text, match):
    p = tmp_path / "lr_search.csv"
    p.write_text(text)
    with pytest.raises(LrTableError, match=match):
        read_lr_table(p)


def test_lr_table_must_be_a_regular_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_lr_table(tmp_path / "missing.csv")
    with pytest.raises(IsADirectoryError):
        read_lr_table(tmp_path)


def test_cli_lr_flags(tmp_path, capsys):
    from morphsym.cli.main import main

    common_args = ["experiment", "com", "--robot", "solo", "--dataset-size", "400", "--hidden", "16", "--fractions",
                   "1.0", "--seeds", "1", "--max-epochs", "2", "--patience", "1", "--no-progress", "--device", "cpu",
                   "--cache", str(tmp_path / "cache"), "--models", "mlp"]
    assert main(common_args + ["--lr-search", "--lr-from", "x.csv", "--out", str(tmp_path / "a")]) == 2
    assert "exclude each other" in capsys.readouterr().err
    assert main(common_args + ["--lr", "1e-3", "--lr-search", "--out", str(tmp_path / "a")]) == 2
    assert main(common_args + ["--lr-search", "--lr-range", "1,0.1", "--out", str(tmp_path / "a")]) == 2
    assert "--lr-range" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # an argparse error, as for every list flag
        main(common_args + ["--aug", "sideways", "--out", str(tmp_path / "a")])
    assert info.value.code == 2 and "--aug" in capsys.readouterr().err
    assert main(common_args + ["--lr-search", "--lr-grid", "2", "--lr-range", "1e-3,1e-2",
                               "--out", str(tmp_path / "b")]) == 0
    table = read_lr_table(tmp_path / "b" / "lr_search.csv")
    assert main(common_args + ["--lr-from", str(tmp_path / "b" / "lr_search.csv"), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "capped" in out  # 2 epochs: the summary says the runs hit their cap
    row = _csv(tmp_path / "c" / "results.csv")[0]
    assert float(row["lr"]) == pytest.approx(next(iter(table.values())))


# ----------------------------------------------------------------------------------------------- convergence
def test_runs_record_whether_they_stopped_early_or_hit_the_cap(tmp_path):
    capped = run_one(_base(tmp_path, model="mlp", max_epochs=2, patience=50))
    assert capped["stopped"] == "cap" and capped["converged"] is False and capped["epochs"] == 2
    # lr 0.5 on a 16-wide MLP: the validation loss stops improving at once, patience 1 stops the run
    early = run_one(_base(tmp_path, model="mlp", max_epochs=200, patience=1, lr=0.5))
    assert early["stopped"] == "patience" and early["converged"] is True and early["epochs"] < 200
    assert early["epochs"] == early["best_epoch"] + 1
    assert is_capped(capped) and not is_capped(early)
    assert capped_note([capped, early]) == "[capped: 1 of 2 runs hit the epoch cap]"
    assert capped_note([early]) == ""
    agg = aggregate([capped, {**early, "n_train": capped["n_train"]}], with_capped=True)
    assert list(agg.values())[0][2:] == (2, 1)  # 2 runs, 1 capped
    # rows written before the column existed: judged by stopped_early
    assert is_capped({"stopped_early": "False"}) and not is_capped({"stopped_early": "True"})


def test_figure_of_capped_runs_says_so_in_its_title(tmp_path, monkeypatch):
    import matplotlib.axes

    titles = []
    orig = matplotlib.axes.Axes.set_title
    monkeypatch.setattr(matplotlib.axes.Axes, "set_title",
                        lambda self, label, *a, **k: (titles.append(label), orig(self, label, *a, **k))[1])
    cfgs = sweep_configs(_base(tmp_path, max_epochs=1), ["mlp"], [16], [1.0], [0])
    run_sweep(cfgs, tmp_path / "out", progress=False, title="solo")
    assert titles and titles[-1] == "solo\n[capped: 1 of 1 runs hit the epoch cap]"
    rows = _csv(tmp_path / "out" / "results.csv")
    assert rows[0]["stopped"] == "cap" and rows[0]["converged"] == "False"


# ----------------------------------------------------------------------------------------------- augmentation modes
def test_per_batch_augmentation_uses_one_element_for_the_whole_batch(tmp_path):
    from morphsym.experiments.com.dataset import load_dataset

    ds = load_dataset(_base(tmp_path).dataset_spec, tmp_path / "cache", progress=False)
    x = torch.as_tensor(ds.x[:64], dtype=torch.float32)
    y = torch.as_tensor(ds.y[:64], dtype=torch.float32)
    aug = PerBatchGroupAugment(ds.in_rep, ds.out_rep)
    seen = set()
    for s in range(12):
        xa, ya = aug(x, y, torch.Generator().manual_seed(s))
        matches = [g for g in range(4) if torch.allclose(xa, common.act(ds.in_rep, g, x))
                   and torch.allclose(ya, common.act(ds.out_rep, g, y))]
        assert len(matches) == 1  # one g for every sample of the batch
        seen.add(matches[0])
    assert len(seen) > 1
    per_sample = common.RandomGroupAugment(ds.in_rep, ds.out_rep)(x, y, torch.Generator().manual_seed(0))[0]
    assert not any(torch.allclose(per_sample, common.act(ds.in_rep, g, x)) for g in range(4))


def test_orbit_augmentation_trains_on_the_whole_orbit(tmp_path, monkeypatch):
    sizes = []
    orig = common.train
    monkeypatch.setattr(common, "train", lambda model, tr, *a, **k: (sizes.append(tr[0].shape[0]),
                                                                     orig(model, tr, *a, **k))[1])
    c = _base(tmp_path, model="mlp-aug", aug="orbit", max_epochs=1)
    row = run_one(c)
    assert sizes == [4 * row["n_train"]] and row["aug"] == "orbit"
    assert re.search(r"mlp-aug-orbit-h16-f1-s0-[0-9a-f]{8}$", run_id(c))
    assert RunConfig(model="emlp", aug="orbit").aug == "random"  # only mlp-aug augments
    with pytest.raises(ValueError, match="unknown augmentation"):
        RunConfig(model="mlp-aug", aug="sideways")


def test_runs_stored_before_a_config_field_existed_are_resumed(tmp_path):
    """A run file written before ``aug`` / ``floating_base`` existed holds their defaults' behaviour: a sweep of
    the same setting reuses it instead of refusing the folder (regression: 'another setting' with no diff)."""
    cfgs = sweep_configs(_base(tmp_path, max_epochs=1), ["mlp"], [16], [1.0], [0])
    out = tmp_path / "out"
    run_sweep(cfgs, out, progress=False, plot=False)
    path = next((out / "runs").glob("*.json"))
    obj = json.loads(path.read_text())
    for key in ("aug", "floating_base"):
        obj["config"].pop(key, None)
    path.write_text(json.dumps(obj))
    stamp = path.stat().st_mtime_ns
    rows = run_sweep(cfgs, out, progress=False, plot=False)
    assert path.stat().st_mtime_ns == stamp and rows[0]["test_mse"] == obj["result"]["test_mse"]
