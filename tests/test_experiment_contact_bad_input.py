"""Bad input to ``experiment contact``: run configs, learning-rate tables, kept runs, summary targets, data
folders and ``.mat`` recordings."""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest
from bad_input_checks import cli, cli_or_usage, snapshot


def test_contact_second_call_adds_runs_and_another_setting_is_refused(tmp_path, capsys):
    import csv

    base = ["experiment", "contact", "--sim", "--data-dir", tmp_path / "sim", "--sim-duration", "10",
            "--sim-recordings", "asphalt_road,sidewalk,small_pebble", "--seeds", "1", "--max-train-windows",
            "20", "--max-eval-windows", "20", "--out", tmp_path / "run", "--no-progress", "--no-plots",
            "--device", "cpu"]
    assert cli(capsys, *base, "--models", "cnn", "--max-epochs", "1")[0] == 0
    assert cli(capsys, *base, "--models", "ecnn", "--max-epochs", "1")[0] == 0
    with open(tmp_path / "run" / "results.csv") as fh:
        assert sorted(r["model"] for r in csv.DictReader(fh)) == ["cnn", "ecnn"]
    assert sorted(np.load(tmp_path / "run" / "confusion.npz").files) == ["cnn__frac1", "ecnn__frac1"]
    before = snapshot(tmp_path)
    rc, line = cli(capsys, *base, "--models", "cnn", "--max-epochs", "2")
    assert rc == 2 and line.startswith(f"morphsym: error: {tmp_path / 'run'} already holds runs of another setting")
    assert "epochs 1 there, 2 now" in line
    assert snapshot(tmp_path) == before


def test_contact_data_folder_that_is_a_file(tmp_path):
    from morphsym.experiments.contact.loader import load_mat_folder

    (tmp_path / "x.yaml").write_text("a: 1\n")
    with pytest.raises(NotADirectoryError, match=r"the data folder .*x\.yaml is a file, not a folder"):
        load_mat_folder(tmp_path / "x.yaml")


def test_unknown_contact_model_fails_before_the_simulation(capsys, tmp_path):
    rc, line = cli_or_usage(["experiment", "contact", "--sim", "--data-dir", tmp_path / "sim", "--models", "cnn,cnnx",
                             "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "unknown ['cnnx']" in line
    assert not (tmp_path / "sim").exists() and not (tmp_path / "out").exists()


# --- run configs: every numeric field checked on construction, before any simulation or training ------------------
@pytest.mark.parametrize("field,value", [
    ("patience", 0), ("patience", 2.5), ("patience", True), ("epochs", 0), ("epochs", -1), ("batch_size", 0),
    ("eval_batch_size", 0), ("max_train_windows", 0), ("max_train_windows", 2.5), ("max_eval_windows", -1),
    ("lr", {"cnn": math.inf, "cnn-aug": 1e-4, "ecnn": 1e-5}), ("lr", {"cnn": math.nan, "cnn-aug": 1, "ecnn": 1}),
    ("lr", {"cnn": 0.0, "cnn-aug": 1e-4, "ecnn": 1e-5}), ("lr", {"cnn": "fast", "cnn-aug": 1e-4, "ecnn": 1e-5}),
    ("lr", {"cnn-aug": 1e-4, "ecnn": 1e-5}), ("lr", 1e-3),
    ("seeds", []), ("seeds", [-1]), ("seeds", [0, 0]), ("seeds", "0"), ("seeds", [1.5]),
    ("fractions", []), ("fractions", [math.nan]), ("fractions", [0.0]), ("fractions", [1.5]), ("fractions", [1, 1]),
    ("models", []), ("models", "cnn"),
])
def test_contact_run_config_refuses_each_bad_field(field, value):
    from morphsym.experiments.contact.train import ContactRunConfig

    name = field.replace("models", "model")
    with pytest.raises(ValueError, match=rf"^(lr\['cnn'\]|lr has no|{name})") as info:
        ContactRunConfig(**{field: value})
    assert "\n" not in str(info.value)


def test_contact_run_config_keeps_good_values():
    from morphsym.experiments.contact.train import ContactRunConfig

    cfg = ContactRunConfig(models=["ecnn"], seeds=range(2), fractions=(0.5, 1), lr={"ecnn": np.float32(1e-3)},
                           max_train_windows=np.int64(100), max_eval_windows=None)
    assert cfg.seeds == [0, 1] and cfg.fractions == [0.5, 1.0] and cfg.max_train_windows == 100
    assert cfg.lr == {"ecnn": pytest.approx(1e-3)} and isinstance(cfg.lr["ecnn"], float)


def test_contact_lr_table_with_a_bad_rate_fails_before_the_simulation(capsys, tmp_path):
    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,val_loss,chosen\necnn,inf,0.5,1\n")
    rc, line = cli_or_usage(["experiment", "contact", "--sim", "--quick", "--lr-from", table, "--data-dir",
                             tmp_path / "sim", "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "morphsym: error:" in line and ("inf" in line or "finite" in line), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lr_search.csv"]  # nothing simulated


@pytest.mark.parametrize("extra,match", [
    (["--lr-cnn", "0.01", "--lr-from", "TABLE"], "--lr-cnn and --lr-from .* both set the rate of cnn"),
    (["--lr-ecnn", "0.01", "--lr-from", "TABLE"], "--lr-ecnn and --lr-from .* both set the rate of ecnn"),
    (["--lr-cnn", "0.01", "--lr-search"], "--lr-cnn fixes the rate of cnn-aug, which --lr-search searches"),
])
def test_an_explicit_contact_rate_is_never_silently_replaced(extra, match, tmp_path, capsys, monkeypatch):
    import morphsym.experiments.contact.sim as sim

    monkeypatch.setattr(sim, "generate_sim_dataset", lambda *a, **k: pytest.fail("the simulation started"))
    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,val_loss,chosen\ncnn,0.001,0.5,1\necnn,0.002,0.4,1\n")
    argv = ["experiment", "contact", "--sim", "--quick", "--no-progress", "--out", tmp_path / "out"]
    rc, line = cli_or_usage(argv + [table if a == "TABLE" else a for a in extra], capsys)
    assert rc == 2 and line.startswith("morphsym: error:") and re.search(match, line), line


# --- results folders: a kept contact run must be the run its file names, with a 16 x 16 confusion of counts >= 0
# and finite metrics.
def _contact_run(model="cnn", seed=0, fraction=1.0, **edit):
    from morphsym.experiments.contact.metrics import METRIC_COLUMNS, NUM_STATES

    result = {"model": model, "seed": seed, "fraction": fraction, **{k: 0.5 for k in METRIC_COLUMNS}}
    obj = {"result": result, "setting": {"epochs": 1}, "confusion": np.eye(NUM_STATES, dtype=int).tolist()}
    for k, v in edit.items():
        (obj if k == "confusion" else result)[k] = v
    return obj


@pytest.mark.parametrize("name,edit,match", [
    ("cnn-s1-f1", {}, "its result is run cnn-s0-f1, not cnn-s1-f1"),
    ("cnn-s0-f1", {"confusion": [5]}, r"not 16 x 16 counts >= 0 \(shape \(1,\)\)"),
    ("cnn-s0-f1", {"confusion": (-np.eye(16, dtype=int)).tolist()}, "counts >= 0"),
    ("cnn-s0-f1", {"acc": "abc"}, "its acc is 'abc', not a finite number"),
    ("cnn-s0-f1", {"mean_f1": math.nan}, "its mean_f1 is nan"),
    ("cnn-s0-f1", {"gap_front": True}, "its gap_front is True"),
])
def test_a_kept_contact_run_must_be_the_run_its_file_names(name, edit, match, tmp_path):
    from morphsym.experiments.contact.train import _read_contact_runs

    (tmp_path / "cnn-s0-f1.json").write_text(json.dumps(_contact_run()))
    assert list(_read_contact_runs(tmp_path)) == ["cnn-s0-f1"]
    (tmp_path / f"{name}.json").write_text(json.dumps(_contact_run(**edit)))
    with pytest.raises(ValueError, match=rf"malformed run file .*{name}\.json .*{match}"):
        _read_contact_runs(tmp_path)


# --- a FIFO (or a folder) where a summary file goes is refused before the simulation.
@pytest.mark.parametrize("name", ["results.csv", "lr_search.csv", "confusion_cnn.png"])
def test_contact_summary_target_that_is_no_file_fails_before_the_simulation(name, tmp_path, capsys, monkeypatch):
    import os

    import morphsym.experiments.contact.sim as sim

    monkeypatch.setattr(sim, "generate_sim_dataset", lambda *a, **k: pytest.fail("the simulation started"))
    (tmp_path / "out").mkdir()
    os.mkfifo(tmp_path / "out" / name)
    rc, line = cli_or_usage(["experiment", "contact", "--sim", "--quick", "--no-progress", "--models", "cnn", "--out",
                             tmp_path / "out"], capsys)
    assert rc == 2 and line == (f"morphsym: error: refusing to write {tmp_path / 'out' / name}: it is a FIFO; only a "
                                "regular file is replaced (or a new one created)")


# ------------------------------------------------------------------ .mat recordings: bounded decompression
def _zeros_mat(path, n: int) -> None:
    from scipy.io import savemat

    from morphsym.experiments.contact.loader import FEATURE_KEYS
    from morphsym.experiments.contact.symmetry import FEATURE_BLOCKS

    d = {k: np.zeros((n, c)) for k, c in FEATURE_BLOCKS}
    d["contacts"] = np.zeros((n, 4))
    assert set(FEATURE_KEYS) <= set(d)
    savemat(path, d, do_compression=True)


def test_mat_recording_that_inflates_past_the_bound_is_refused(tmp_path, monkeypatch):
    from morphsym.experiments.contact.loader import ContactDataError, load_mat_recording

    path = tmp_path / "bomb.mat"
    _zeros_mat(path, 20_000)  # 9 MB of arrays in a file of a few kB
    assert path.stat().st_size < 200_000
    with pytest.raises(ContactDataError, match=r"bomb\.mat: its arrays take 9280000 bytes uncompressed, over the "
                                               r"1000000-byte limit"):
        load_mat_recording(path, max_bytes=1_000_000)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1MB")
    with pytest.raises(ContactDataError, match=r"recording bomb\.mat needs about .* available"):
        load_mat_recording(path)
    monkeypatch.delenv("MORPHSYM_AVAILABLE_MEMORY")
    assert load_mat_recording(path).features.shape == (20_000, 54)


def test_mat_recording_that_is_not_a_regular_file_is_refused(tmp_path):
    from morphsym.experiments.contact.loader import ContactDataError, load_mat_recording

    os.mkfifo(tmp_path / "fifo.mat")
    with pytest.raises(ContactDataError, match=r"fifo\.mat is a FIFO; only regular files are read"):
        load_mat_recording(tmp_path / "fifo.mat")
    (tmp_path / "zero.mat").symlink_to("/dev/zero")
    with pytest.raises(ContactDataError, match=r"zero\.mat is a device"):
        load_mat_recording(tmp_path / "zero.mat")
