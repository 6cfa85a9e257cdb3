"""`morphsym experiment contact` end to end on a tiny simulated configuration."""

import csv
import json

import pytest

from morphsym.cli.main import main

COLUMNS = ["model", "seed", "fraction", "acc", "f1_lf", "f1_rf", "f1_lh", "f1_rh", "mean_f1", "balanced_acc"]


@pytest.mark.slow  # simulates three recordings and trains three paper-size models: about 20 s
def test_cli_sim_tiny(tmp_path, capsys):
    out, data = tmp_path / "run", tmp_path / "sim"
    rc = main(["experiment", "contact", "--sim", "--data-dir", str(data), "--sim-duration", "10",
               "--sim-recordings", "asphalt_road,sidewalk,small_pebble", "--models", "cnn,cnn-aug,ecnn",
               "--seeds", "1", "--max-epochs", "1", "--max-train-windows", "30", "--max-eval-windows", "40",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    with open(out / "results.csv") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert reader.fieldnames[:len(COLUMNS)] == COLUMNS
    assert [r["model"] for r in rows] == ["cnn", "cnn-aug", "ecnn"]
    for r in rows:
        assert 0.0 <= float(r["acc"]) <= 1.0 and 0.0 <= float(r["mean_f1"]) <= 1.0
        assert int(r["train_windows"]) == 30 and int(r["test_windows"]) == 40
    for name in ("metrics_bars.png", "confusion_ecnn.png", "confusion_cnn.png", "config.json", "confusion.npz"):
        assert (out / name).is_file(), name
    assert (data / "manifest.json").is_file() and (data / "quadruped.urdf").is_file()
    assert "ecnn" in capsys.readouterr().out
    for run in sorted((out / "runs").glob("*.json")):  # the torch thread count of every epoch is recorded
        history = json.loads(run.read_text())["history"]
        assert [h["epoch"] for h in history] == [1] and all(int(h["threads"]) >= 1 for h in history), run.name


def test_cli_errors(tmp_path, capsys):
    assert main(["experiment", "contact", "--data", str(tmp_path / "missing")]) == 2
    assert "no such data folder" in capsys.readouterr().err
    assert main(["experiment", "contact", "--sim", "--sim-recordings", "moonwalk", "--data-dir",
                 str(tmp_path)]) == 2
    assert "unknown simulated recordings" in capsys.readouterr().err


def _sim_args(tmp_path):
    return ["experiment", "contact", "--sim", "--data-dir", str(tmp_path / "sim"), "--sim-duration", "10",
            "--sim-recordings", "asphalt_road,sidewalk,small_pebble", "--seeds", "1", "--max-epochs", "2",
            "--max-train-windows", "30", "--max-eval-windows", "40", "--no-progress", "--no-plots"]


def test_cli_lr_search_and_lr_from(tmp_path, capsys):
    out = tmp_path / "search"
    rc = main(_sim_args(tmp_path) + ["--models", "ecnn", "--lr-search", "--lr-search-models", "ecnn", "--lr-grid", "2",
                                     "--lr-range", "1e-4,1e-2", "--out", str(out)])
    assert rc == 0
    with open(out / "lr_search.csv") as fh:
        trials = list(csv.DictReader(fh))
    assert [t["key"] for t in trials] == ["ecnn", "ecnn"]
    assert sorted(float(t["lr"]) for t in trials) == [1e-4, 1e-2]
    best = min(trials, key=lambda t: float(t["val_loss"]))
    assert best["chosen"] == "1" and sum(t["chosen"] == "1" for t in trials) == 1
    assert {int(t["train_windows"]) for t in trials} == {30}
    with open(out / "results.csv") as fh:
        row = next(csv.DictReader(fh))
    assert float(row["lr"]) == float(best["lr"])  # the experiment ran at the chosen rate
    assert row["stopped"] in ("cap", "patience") and row["max_epochs"] == "2"
    text = capsys.readouterr().out
    assert "majority" in text and "capped" in text
    # --lr-from: the chosen rate again, without searching
    rc = main(_sim_args(tmp_path) + ["--models", "ecnn", "--lr-from", str(out / "lr_search.csv"),
                                     "--out", str(tmp_path / "again")])
    assert rc == 0
    with open(tmp_path / "again" / "results.csv") as fh:
        assert float(next(csv.DictReader(fh))["lr"]) == float(best["lr"])


def test_cli_lr_flag_errors(tmp_path, capsys):
    args = _sim_args(tmp_path) + ["--out", str(tmp_path / "x")]
    assert main(args + ["--lr-search", "--lr-from", "f.csv"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    for flag, value in (("--lr-grid", "0"), ("--lr-cnn", "-1")):  # refused while parsing: argparse's exit 2
        with pytest.raises(SystemExit) as exc:
            main(args + (["--lr-search"] if flag == "--lr-grid" else []) + [flag, value])
        assert exc.value.code == 2 and flag in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("key,lr,chosen\nsolo/K4/mlp/h128,1e-3,1\n")
    assert main(args + ["--lr-from", str(bad)]) == 2
    assert "no contact model" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["joint_pd", "balance"])
def test_quick_run_learns(tmp_path, capsys, controller):
    """--quick must show learning, on the data of either leg controller: every model's test accuracy at least twice
    the majority-class rate (CPU time on an idle 2-core machine: about 2 minutes each, see
    docs/experiment_contact.md)."""
    out = tmp_path / "quick"
    assert main(["experiment", "contact", "--sim", "--quick", "--no-progress", "--no-plots", "--out", str(out),
                 "--data-dir", str(tmp_path / "sim"), "--sim-controller", controller]) == 0
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["model"] for r in rows) == ["cnn", "cnn-aug", "ecnn"]
    for r in rows:
        assert float(r["acc"]) >= 2 * float(r["majority_rate"]), r
    assert "majority" in capsys.readouterr().out


def test_cli_sim_controller_flag(tmp_path, capsys, monkeypatch):
    from morphsym.cli.experiment_contact import DEFAULT_SIM_CONTROLLER, SIM_CONTROLLERS
    from morphsym.experiments.contact import sim

    assert SIM_CONTROLLERS == sim.CONTROLLERS  # the CLI's copy (kept for a fast --help) matches the simulator's
    assert DEFAULT_SIM_CONTROLLER == sim.DEFAULT_CONTROLLER == "balance"  # one default, library and CLI
    seen = []

    def fake_generate(out_dir, **kw):  # stop before simulating: only the controller that reaches it matters
        seen.append(kw["controller"])
        raise sim.ContactDataError("stop here")

    monkeypatch.setattr(sim, "generate_sim_dataset", fake_generate)
    base = ["experiment", "contact", "--sim", "--data-dir", str(tmp_path / "sim"), "--no-progress"]
    assert main(base + ["--sim-controller", "Balance"]) == 2 and "stop here" in capsys.readouterr().err
    assert main(base) == 2
    assert main(base + ["--sim-controller", "joint_pd"]) == 2
    assert seen == ["balance", "balance", "joint_pd"]  # balance is the default
    assert main(["experiment", "contact", "--data", str(tmp_path), "--sim-controller", "balance"]) == 2
    assert "--sim-controller applies to the simulated recordings" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(base + ["--sim-controller", "mpc"])
    assert "invalid choice" in capsys.readouterr().err
