"""`experiment com --rpp-prior C`: the strength c of RPP's free-path prior c / n_train is a hyper-parameter of the
sweep's setting (it reaches the model, is recorded in each row, bad values are refused, a folder of another prior
is refused, and run files written before the field existed count as the default)."""

from __future__ import annotations

import json

import pytest
from bad_input_checks import cli, cli_or_usage, snapshot
from test_experiment_com_bad_input import COM
from test_experiment_com_files import _toy_sweep

from morphsym.experiments.com.sweep import run_sweep, sweep_configs
from morphsym.experiments.com.train import RPP_PRIOR_TIMES_N, RunConfig
from morphsym.nn.rpp import RPPMLP


def test_rpp_prior_flag_reaches_the_models_prior_and_the_row(tmp_path, capsys, monkeypatch):
    seen = []
    original = RPPMLP.set_prior

    def spy(self, prior, eq_prior=None):
        original(self, prior, eq_prior)
        seen.append(self.linears[-1].prior)  # the strength the layers hold after the experiment set it

    monkeypatch.setattr(RPPMLP, "set_prior", spy)
    out = tmp_path / "out"
    rc, _ = cli(capsys, *COM, "--models", "rpp", "--rpp-prior", "7.5", "--cache", tmp_path / "cache", "--out", out)
    assert rc == 0
    row = json.loads(next((out / "runs").glob("*.json")).read_text())["result"]
    n_train = round(0.70 * 40)  # 100 % of the 70 % train split of 40 samples
    assert row["n_train"] == n_train and row["rpp_prior"] == 7.5
    assert seen == [pytest.approx(7.5 / n_train, rel=1e-12)]


@pytest.mark.parametrize("bad", ["0", "-3", "nan", "inf", "abc"])
def test_rpp_prior_flag_refuses_non_positive_and_non_finite_values(tmp_path, capsys, bad):
    rc, line = cli_or_usage([*COM, "--models", "rpp", "--rpp-prior", bad, "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "--rpp-prior" in line and repr(bad) in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "30"])
def test_run_config_refuses_a_bad_rpp_prior(bad):
    with pytest.raises(ValueError, match="rpp_prior must be a finite number > 0"):
        RunConfig(rpp_prior=bad)
    assert RunConfig(rpp_prior=30).rpp_prior == 30.0 == RunConfig().rpp_prior == RPP_PRIOR_TIMES_N


def test_a_folder_of_another_rpp_prior_is_refused_and_old_files_count_as_the_default(tmp_path):
    out = tmp_path / "out"
    cfgs = _toy_sweep(tmp_path, ["rpp"])
    run_sweep(cfgs, out, progress=False, plot=False)
    before = snapshot(out)
    other = sweep_configs(RunConfig(**{**cfgs[0].__dict__, "rpp_prior": 5.0}), ["rpp"], [8], [1.0], [0, 1])
    with pytest.raises(ValueError, match=r"already holds runs of another setting .*rpp_prior 30\.0 there, 5\.0 now"):
        run_sweep(other, out, progress=False, plot=False)
    assert snapshot(out) == before
    # a run file from before the field existed was trained with the default: it is resumed, not refused
    for path in (out / "runs").glob("*.json"):
        obj = json.loads(path.read_text())
        obj["config"].pop("rpp_prior")
        path.write_text(json.dumps(obj))
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    rows = run_sweep(cfgs, out, progress=False, plot=False)
    assert len(rows) == 2 and {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")} == stamps
    with pytest.raises(ValueError, match=r"rpp_prior 30\.0 there, 5\.0 now"):
        run_sweep(other, out, progress=False, plot=False)
