"""Bad input to ``experiment com``: results folders and caches, sweep settings, ``--ray`` addresses, learning-rate
tables, kept runs, plots and Ctrl-C."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from bad_input_checks import MATH, cli, cli_or_usage, snapshot

from morphsym.cli.main import main
from morphsym.io import NonFiniteDataError, load_npz, save_npz


def test_experiment_com_out_under_a_regular_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    before = snapshot(tmp_path)
    rc, line = cli(capsys, "experiment", "com", "--robot", "solo", "--dataset-size", "40", "--hidden", "8",
                   "--fractions", "1", "--seeds", "1", "--max-epochs", "1", "--models", "mlp", "--cache",
                   tmp_path / "cache", "--out", tmp_path / "afile" / "out", "--no-progress", "--device", "cpu")
    assert rc == 2 and line.startswith(f"morphsym: error: cannot write {tmp_path / 'afile' / 'out'}")
    after = snapshot(tmp_path)
    assert {p: v for p, v in after.items() if tmp_path / "cache" not in p.parents and p != tmp_path / "cache"} \
        == before  # only the requested data cache was written


# ------------------------------------------------------------------ caches and summaries
COM = ["experiment", "com", "--robot", "solo", "--dataset-size", "40", "--hidden", "8", "--fractions", "1",
       "--seeds", "1", "--max-epochs", "1", "--patience", "1", "--no-progress", "--device", "cpu"]


def test_com_non_finite_cache_is_refused_naming_the_file(tmp_path, capsys):
    from morphsym.experiments.com import dataset as cds

    cache = tmp_path / "cache"
    assert cli(capsys, *COM, "--models", "mlp", "--cache", cache, "--out", tmp_path / "o1")[0] == 0
    [path] = cache.glob("*.npz")
    z = load_npz(path)
    z["y"][0, 0] = np.inf
    save_npz(path, **z)
    before = snapshot(tmp_path)
    rc, line = cli(capsys, *COM, "--models", "mlp", "--cache", cache, "--out", tmp_path / "o2")
    assert rc == 2
    assert line == (f"morphsym: error: dataset cache {path}: array 'y' holds 1 non-finite value(s) (NaN or inf) of "
                    f"{z['y'].size}; delete it to regenerate")
    assert snapshot(tmp_path) == before  # in particular no o2 folder
    with pytest.raises(NonFiniteDataError):
        load_npz(path, finite=True)
    assert cds.FORMAT_VERSION >= 2


def test_com_second_sweep_keeps_the_first_and_another_setting_is_refused(tmp_path, capsys):
    import csv

    cache, out = tmp_path / "cache", tmp_path / "out"
    assert cli(capsys, *COM, "--models", "mlp", "--cache", cache, "--out", out)[0] == 0
    assert cli(capsys, *COM, "--models", "emlp", "--cache", cache, "--out", out)[0] == 0
    with open(out / "results.csv") as fh:
        assert sorted(r["model"] for r in csv.DictReader(fh)) == ["emlp", "mlp"]
    before = snapshot(tmp_path)
    argv = [a if a != "1" or i != COM.index("--max-epochs") + 1 else "2" for i, a in enumerate(COM)]
    rc, line = cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", out)
    assert rc == 2 and line.startswith(f"morphsym: error: {out} already holds runs of another setting (")
    assert "max_epochs 1 there, 2 now" in line
    assert snapshot(tmp_path) == before


def test_com_edited_urdf_gets_a_new_dataset_and_its_runs_are_not_mixed(tmp_path, capsys):
    from test_experiment_com_files import _solo_copy

    urdf = _solo_copy(tmp_path / "robot")
    cache, out = tmp_path / "cache", tmp_path / "out"
    argv = [a if a != "solo" else str(urdf) for a in COM]
    assert cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", out)[0] == 0
    assert sorted(p.name for p in (tmp_path / "robot").iterdir()) == ["solo12.urdf"]  # cache not next to it
    _solo_copy(tmp_path / "robot", mass_factor=2.0)
    before = snapshot(tmp_path)
    rc, line = cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", out)
    assert rc == 2 and line.startswith(f"morphsym: error: {out} already holds runs of another setting (")
    assert "model_hash" in line
    assert snapshot(tmp_path) == before  # refused before any work
    # into another folder: a new data set is generated for the edited model, in --cache only
    assert cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", tmp_path / "out2")[0] == 0
    new = set(snapshot(tmp_path)) - set(before)
    assert [p for p in new if p.suffix == ".npz"] and all(p.parent == cache for p in new if p.suffix == ".npz")
    assert len(list(cache.glob("*.npz"))) == 2
    assert all(tmp_path / "out2" in p.parents or p == tmp_path / "out2" or p.parent == cache for p in new)


def test_com_sweep_refuses_the_width_before_any_run(tmp_path):
    from dataclasses import replace

    from test_experiment_com_files import _toy_sweep

    from morphsym.experiments.com.sweep import run_sweep

    cfgs = [replace(c, hidden=7) for c in _toy_sweep(tmp_path, ["mlp", "emlp"])]
    with pytest.raises(ValueError, match=r"--hidden 7 is not a multiple of \|G\| = 4"):
        run_sweep(cfgs, tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "runs").exists()  # the mlp runs of the grid did not train first


# --- `--ray ADDRESS`: a malformed or unreachable address is one line, never minutes of ray.init retries ------
@pytest.mark.parametrize("address", ["bogus", "http://x:1", "x:0", "x:99999", "", "host:port", "a b:1", "ray://x"])
def test_malformed_ray_address_fails_at_parse_time(address, capsys, tmp_path, monkeypatch):
    import subprocess

    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("Ray was probed"))
    rc, line = cli_or_usage(["experiment", "com", "--quick", "--ray", address, "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "argument --ray: not a Ray address" in line and "HOST:PORT" in line, line
    assert list(tmp_path.iterdir()) == []


def test_unreachable_ray_address_is_one_line_before_any_work(capsys, tmp_path, monkeypatch):
    import socket
    import subprocess

    with socket.socket() as s:  # a port nothing listens on (bound, then closed)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("Ray was started for a closed port"))
    for address in (f"127.0.0.1:{port}", f"ray://localhost:{port}"):
        rc, line = cli_or_usage(["experiment", "com", "--quick", "--ray", address, "--out", tmp_path / "out"], capsys)
        assert rc == 2 and line == f"morphsym: error: cannot connect to Ray at {address}: Connection refused", line
    assert list(tmp_path.iterdir()) == []


def test_ray_probe_failure_and_timeout_are_one_line(monkeypatch):
    import subprocess

    from morphsym.experiments import ray_address as ra

    def fails(*a, **k):
        return subprocess.CompletedProcess(a, 1, "", "Traceback (most recent call last):\n  File x\n"
                                                     "ConnectionError: Failed to connect to Ray cluster at auto\n")

    monkeypatch.setattr(subprocess, "run", fails)
    with pytest.raises(ra.RayConnectError, match=r"^cannot connect to Ray at auto: Failed to connect to Ray cluster"):
        ra.check_ray_reachable("auto")

    def hangs(*a, **k):
        raise subprocess.TimeoutExpired(a, k["timeout"])

    monkeypatch.setattr(subprocess, "run", hangs)
    with pytest.raises(ra.RayConnectError, match=r"^cannot connect to Ray at auto: no Ray cluster answered within 3 s"):
        ra.check_ray_reachable("auto", probe_timeout=3)
    assert ra.ray_address(" LOCAL ") == "local" and ra.ray_address("ray://[::1]:10001") == "ray://[::1]:10001"


def test_run_sweep_from_python_probes_the_ray_address_instead_of_hanging(tmp_path):
    """run_sweep(ray_address=...) probes the address as the CLI does, never hanging in ray.init's retries."""
    import socket

    from morphsym.experiments.com.sweep import run_sweep, sweep_configs
    from morphsym.experiments.com.train import RunConfig
    from morphsym.experiments.ray_address import RayConnectError

    with socket.socket() as s:  # a port nobody listens on: bind, read it, close
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfgs = sweep_configs(RunConfig(robot="solo", samples=40, hidden=8, max_epochs=1, patience=1,
                                   cache_dir=str(tmp_path / "cache")), ["mlp"], [8], [1.0], [0])
    with pytest.raises(RayConnectError, match=f"cannot connect to Ray at 127.0.0.1:{port}: "):
        run_sweep(cfgs, tmp_path / "out", ray_address=f"127.0.0.1:{port}", progress=False, plot=False)
    with pytest.raises(ValueError, match="not a Ray address: 'bogus'"):
        run_sweep(cfgs, tmp_path / "out2", ray_address="bogus", progress=False, plot=False)


def test_com_table_keys_of_another_form_are_no_rate_not_an_index_error(tmp_path):
    from morphsym.experiments.com.lr import apply_lrs, lr_key
    from morphsym.experiments.com.train import RunConfig
    from morphsym.experiments.lr_search import LrTableError

    cfg = RunConfig(robot="solo", group="K4", model="mlp", hidden=8)
    for table in ({"solo": 1e-3}, {"cnn": 1e-3, "solo/K4": 2e-3}):
        with pytest.raises(LrTableError, match=f"no rate for {lr_key(cfg)}"):
            apply_lrs([cfg], table)
    (done,) = apply_lrs([cfg], {"solo": 1e-3, "solo/C2/mlp/h64": 2e-3})  # the one rate of solo's mlp
    assert done.lr == 2e-3


@pytest.mark.parametrize("make", ["fifo", "dir"])
def test_com_summary_target_that_is_no_file_fails_before_the_dataset(make, tmp_path, capsys, monkeypatch):
    import os

    import morphsym.experiments.com.sweep as sweep

    monkeypatch.setattr(sweep, "load_dataset", lambda *a, **k: pytest.fail("the dataset was built"))
    (tmp_path / "out").mkdir()
    if make == "fifo":
        os.mkfifo(tmp_path / "out" / "results.csv")
    else:
        (tmp_path / "out" / "results.csv").mkdir()
    rc, line = cli_or_usage(["experiment", "com", "--quick", "--no-progress", "--dataset-size", "300", "--models",
                             "mlp", "--out", tmp_path / "out", "--cache", tmp_path / "cache"], capsys)
    assert rc == 2 and f"refusing to write {tmp_path / 'out' / 'results.csv'}: it is a" in line, line
    with pytest.raises(ValueError, match="it is a"):  # the API refuses as early
        sweep.run_sweep([sweep.RunConfig(samples=300, max_epochs=1)], tmp_path / "out", progress=False)


# --- a kept CoM run whose test_mse is null, a list, text, `true` or missing is refused naming its file; NaN / inf
# stay results.
@pytest.mark.parametrize("value,match", [(None, "its test_mse is None, not a number"), ([1.0], r"is \[1.0\]"),
                                         ("abc", "is 'abc'"), (True, "is True"), ("MISSING", "has no 'test_mse'")])
def test_a_kept_com_run_with_a_test_mse_that_is_no_number_names_its_file(value, match, tmp_path):
    from morphsym.experiments.com.sweep import write_summary

    result = {"model": "mlp", "group": "K4", "hidden": 8, "n_train": 10, "fraction": 1.0, "seed": 0,
              "test_mse": value}
    if value == "MISSING":
        del result["test_mse"]
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "solo-K4-mlp-h8-f1-s0.json").write_text(json.dumps({"config": {}, "result": result}))
    with pytest.raises(ValueError, match=rf"malformed run file .*solo-K4-mlp-h8-f1-s0\.json .*{match}"):
        write_summary([], tmp_path / "out", tmp_path / "runs", plot=False)
    for ok in (math.nan, math.inf, 0.5):  # a diverged run is a result
        result["test_mse"] = ok
        (tmp_path / "runs" / "solo-K4-mlp-h8-f1-s0.json").write_text(json.dumps({"config": {}, "result": result}))
        write_summary([], tmp_path / "out", tmp_path / "runs", plot=False)


def test_sample_efficiency_plot_titled_with_broken_mathtext_keeps_its_log_ticks(tmp_path):
    import matplotlib.image as mpimg

    from morphsym.experiments.com.plots import plot_sample_efficiency

    rows = [{"model": m, "group": MATH, "hidden": 8, "fraction": f, "n_train": int(100 * f), "seed": s,
             "test_mse": 0.1 / f + 0.01 * s, "epochs": 3, "max_epochs": 3, "stopped": "patience"}
            for m in ("mlp", "emlp") for f in (0.1, 1.0) for s in (0, 1)]
    path = plot_sample_efficiency(rows, tmp_path / "se.png", title=f"{MATH} (K4)")
    assert mpimg.imread(path).shape[0] > 100


# ------------------------------------------------------------------ Ctrl-C: what was kept, how to resume
def test_ctrl_c_says_what_was_kept_and_how_to_resume(tmp_path, capsys, monkeypatch):
    from morphsym.experiments.com import sweep

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "run_sweep", interrupted)
    out = tmp_path / "out"
    rc = main(["experiment", "com", "--quick", "--out", str(out), "--cache", str(tmp_path / "cache"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"morphsym: interrupted; the runs that finished are kept in {out}/runs; "
                                            "run the same command again to resume (finished runs are not repeated)")
    from morphsym.robots import identification

    monkeypatch.setattr(identification, "_identify", interrupted)
    assert main(["identify", "bolt"]) == 130
    assert "morphsym: interrupted; every file is written atomically" in capsys.readouterr().err
