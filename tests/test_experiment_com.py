"""CoM experiment pipeline tests: run_one, sweeps, jobs and Ray on the real symmetrized Solo (it loads and
identifies in about a second). The hand-made K4 'robot' (an exactly equivariant analytic momentum, no Pinocchio
model) is kept only where it isolates the data-set layer on purpose: its targets are equivariant to 1e-12 by
construction, so the data-set code alone is under test."""

import csv

import numpy as np
import pytest
from image_checks import assert_png

from morphsym.experiments.com import dataset as cds
from morphsym.experiments.com.robot import MomentumRobot, UnknownGroupError, select_group
from morphsym.experiments.com.sweep import run_sweep, sweep_configs
from morphsym.experiments.com.train import RESULT_COLUMNS, RunConfig, run_one
from morphsym.groups import klein4
from morphsym.reps import signed_perm
from morphsym.robots.symmetry import RobotSymmetry

TOY = "toy-analytic-v1"  # the toy robot has no Pinocchio model: its fingerprint is given


class _ToyQuadruped:
    """4 one-DoF legs (FL, FR, HL, HR); h(x) = orbit average of a random smooth map, so exactly equivariant."""

    def __init__(self):
        G = klein4()
        # a: sagittal (swap left/right, flip sign), b: transversal (swap front/hind)
        a = ([1, 0, 3, 2], [-1, -1, -1, -1])
        b = ([2, 3, 0, 1], [1, 1, 1, 1])
        rq = signed_perm(G, {"a": a, "b": b})
        rv = signed_perm(G, {"a": a, "b": b})
        re3 = signed_perm(G, {"a": ([0, 1, 2], [1, -1, 1]), "b": ([0, 1, 2], [-1, 1, 1])})
        self.symmetry = RobotSymmetry("toy", G, ["FL", "FR", "HL", "HR"], rq, rv, re3, np.zeros(4))
        rng = np.random.default_rng(0)
        self.W1 = rng.normal(size=(8, 16))
        self.W2 = rng.normal(size=(16, 6))

    def random_q_js(self, n, rng):
        return rng.uniform(-1.5, 1.5, size=(n, 4))

    def random_v_js(self, n, rng):
        return rng.uniform(-3, 3, size=(n, 4))

    def _f(self, x):
        return np.tanh(x @ self.W1) @ self.W2 * np.linalg.norm(x[:, 4:], axis=1, keepdims=True)

    def centroidal_momentum(self, q, v):
        sym = self.symmetry
        out_rep = cds.output_rep(sym)
        x = np.concatenate([q, v], axis=1)
        xr = cds.input_rep(sym)
        return sum(out_rep.apply(int(sym.group.inverse_index[g]), self._f(xr.apply(g, x)))
                   for g in range(4)) / 4


def _toy(group="K4"):
    r = _ToyQuadruped()
    return MomentumRobot("toy", select_group(r.symmetry, group), r.symmetry, r, "analytic")


def test_dataset_targets_are_equivariant_and_cached(tmp_path):
    robot = _toy()
    spec = cds.DatasetSpec("toy", "K4", 300, seed=1, symmetrize="none", model_hash=TOY)
    ds = cds.load_dataset(spec, tmp_path, progress=False, robot=robot)
    assert (tmp_path / f"{spec.key}.npz").exists()
    for g in range(4):
        gx = ds.in_rep.apply(g, ds.x)
        h_gx = robot.centroidal_momentum(gx[:, :4], gx[:, 4:])
        np.testing.assert_allclose(h_gx, ds.out_rep.apply(g, ds.y), atol=1e-12)
    again = cds.load_dataset(spec, tmp_path, progress=False)  # from the cache, without the robot
    np.testing.assert_array_equal(again.x, ds.x)
    assert again.in_rep.group.name == "K4" and np.array_equal(again.out_rep.matrices(), ds.out_rep.matrices())
    # orbit averaging leaves an already equivariant target unchanged
    orb = cds.generate_dataset(cds.DatasetSpec("toy", "K4", 300, seed=1, symmetrize="orbit", model_hash=TOY), robot,
                               False)
    np.testing.assert_allclose(orb.y, ds.y, atol=1e-12)
    assert spec.key != cds.DatasetSpec("toy", "K4", 300, seed=2, symmetrize="none", model_hash=TOY).key
    with pytest.raises(ValueError):
        cds.DatasetSpec("toy", "K4", 300, symmetrize="sometimes", model_hash=TOY)


def test_generated_dataset_refuses_non_finite_targets(tmp_path):
    """A model whose momentum is NaN for one sample (a broken inertia, say) never yields a data set or a cache."""
    robot = _toy()
    exact = robot.robot.centroidal_momentum

    def broken(q, v):
        h = exact(q, v)
        h[min(3, len(h) - 1), 2] = np.nan
        return h

    robot.robot.centroidal_momentum = broken
    spec = cds.DatasetSpec("toy", "K4", 50, seed=0, symmetrize="none", model_hash=TOY)
    with pytest.raises(ValueError, match="NaN or inf"):
        cds.load_dataset(spec, tmp_path, progress=False, robot=robot)
    assert not list(tmp_path.glob("*.npz"))


def test_select_group_prefers_sagittal_subgroup():
    sym = _toy().full_symmetry
    c2 = select_group(sym, "C2")
    assert len(c2.group) == 2 and np.allclose(c2.rep_E3.matrix(1), np.diag([1.0, -1.0, 1.0]))
    assert select_group(sym, "K4") is sym
    with pytest.raises(UnknownGroupError):
        select_group(sym, "C3")


def _solo_config(tmp_path, samples: int, group: str = "K4", **kw) -> RunConfig:
    """A run on the symmetrized Solo (symmetrize="model": the URDF made exactly K4-symmetric), cached under tmp."""
    return RunConfig(robot="solo", group=group, samples=samples, symmetrize="model", cache_dir=str(tmp_path), **kw)


def test_run_one_emlp_is_equivariant_and_mlp_is_not(tmp_path):
    base = _solo_config(tmp_path / "cache", 600, hidden=16, max_epochs=4, patience=3, fraction=0.5)
    rows = {m: run_one(RunConfig(**{**base.__dict__, "model": m}), out_dir=tmp_path / "runs")
            for m in ("mlp", "mlp-aug", "emlp")}
    assert rows["emlp"]["equivariance_error"] < 1e-5
    assert rows["mlp"]["equivariance_error"] > 1e-3
    assert rows["emlp"]["params"] < rows["mlp"]["params"]
    for r in rows.values():
        assert set(RESULT_COLUMNS) <= set(r) and np.isfinite(r["test_mse"]) and -1 <= r["lin_cos"] <= 1
        assert r["n_train"] == round(0.5 * 420) and r["epochs"] <= 4 and r["robot"] == "solo"
    assert len(list((tmp_path / "runs").glob("*.json"))) == 3


def test_sweep_writes_csv_and_png_and_resumes(tmp_path):
    base = _solo_config(tmp_path / "cache", 400, group="C2", max_epochs=2, patience=2)
    cfgs = sweep_configs(base, ["mlp", "emlp"], [8], [0.25, 1.0], [0, 1])
    rows = run_sweep(cfgs, tmp_path / "out", jobs=1, progress=False)
    assert len(rows) == 8
    with open(tmp_path / "out" / "results.csv") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames[:len(RESULT_COLUMNS)] == RESULT_COLUMNS
        got = list(reader)
    assert len(got) == 8 and {r["group"] for r in got} == {"C2"}
    assert_png(tmp_path / "out" / "sample_efficiency.png", min_colored=300, min_hues=2)  # one curve per model
    again = run_sweep(cfgs, tmp_path / "out", jobs=1, progress=False, plot=False)  # all runs resumed
    assert [r["test_mse"] for r in again] == [r["test_mse"] for r in rows]


@pytest.mark.slow  # starting Ray: 34 s measured on the loaded shared 2-core machine
def test_sweep_on_a_local_ray_instance(tmp_path):
    import ray  # noqa: F401  (the dev extra the tests run with: a broken install fails, never skips)

    base = _solo_config(tmp_path / "cache", 300, hidden=8, max_epochs=1, patience=1)
    cfgs = sweep_configs(base, ["mlp", "emlp"], [8], [1.0], [0])
    rows = run_sweep(cfgs, tmp_path / "ray", ray_address="local", progress=False, plot=False)
    assert [r["model"] for r in rows] == ["mlp", "emlp"] and all(np.isfinite(r["test_mse"]) for r in rows)
    serial = [run_one(c) for c in cfgs]  # the same runs in this process: seeded, so identical
    assert [r["test_mse"] for r in rows] == pytest.approx([r["test_mse"] for r in serial], rel=1e-6)
    assert (tmp_path / "ray" / "results.csv").exists()


@pytest.mark.slow  # two spawned workers each import torch: 27 s measured on the loaded shared machine
def test_sweep_in_two_spawned_worker_processes(tmp_path):
    base = _solo_config(tmp_path / "cache", 300, hidden=8, max_epochs=2, patience=2)
    cfgs = sweep_configs(base, ["mlp", "emlp"], [8], [1.0], [0])
    rows = run_sweep(cfgs, tmp_path / "jobs", jobs=2, progress=False, plot=False)
    serial = [run_one(c) for c in cfgs]  # the same runs in this process: seeded, so identical
    assert [r["test_mse"] for r in rows] == pytest.approx([r["test_mse"] for r in serial], rel=1e-6)
    assert len(list((tmp_path / "jobs" / "runs").glob("*.json"))) == 2


def test_step_budget_scales_cap_and_patience_with_the_fraction(tmp_path):
    """--budget steps: max_epochs / patience count full-data epochs, so every fraction gets equal optimizer steps."""
    cfg = RunConfig(fraction=0.25, max_epochs=600, patience=120, budget="steps")
    assert (cfg.epoch_cap, cfg.patience_epochs) == (2400, 480)
    assert RunConfig(fraction=0.3, max_epochs=600, budget="steps").epoch_cap == 2000  # ceil(600 / 0.3), no round-up
    assert (RunConfig(fraction=0.25, max_epochs=600, patience=120).epoch_cap, RunConfig().patience_epochs) == (600, 50)
    with pytest.raises(ValueError, match="unknown budget 'step'"):
        RunConfig(budget="step")
    with pytest.raises(ValueError, match="max_epochs must be an integer >= 1"):
        RunConfig(max_epochs=0)
    base = _solo_config(tmp_path / "cache", 400, hidden=8, max_epochs=1, patience=1, fraction=0.5)
    row = run_one(RunConfig(**{**base.__dict__, "model": "mlp", "budget": "steps"}))
    assert (row["max_epochs"], row["patience"], row["budget"]) == (2, 2, "steps")
    assert row["epochs"] == 2  # 1 full-data epoch of steps = 2 epochs of the half set


def test_cli_quick_gets_its_own_folder_and_no_plots_writes_no_png(tmp_path, monkeypatch, capsys):
    """`--quick` used to share runs/com-solo with the documented full sweep (whose setting it then blocked)."""
    from morphsym.cli.main import main

    monkeypatch.chdir(tmp_path)
    small = ["--robot", "solo", "--dataset-size", "40", "--hidden", "8", "--fractions", "1", "--seeds", "1",
             "--max-epochs", "1", "--models", "mlp", "--no-progress", "--device", "cpu", "--cache", "cache"]
    assert main(["experiment", "com", "--quick", *small]) == 0
    assert (tmp_path / "runs" / "com-solo-quick" / "sample_efficiency.png").is_file()
    assert not (tmp_path / "runs" / "com-solo").exists()
    assert main(["experiment", "com", *small, "--no-plots", "--out", "np"]) == 0
    assert (tmp_path / "np" / "results.csv").is_file() and not list((tmp_path / "np").glob("*.png"))
    capsys.readouterr()


def test_run_sweep_refuses_more_jobs_than_four_per_cpu_before_spawning(tmp_path, monkeypatch):
    """From Python, run_sweep(jobs=100000) spawned a pool of 100000 processes (the CLI refused it already)."""
    from morphsym import workers

    monkeypatch.setattr(workers, "available_cpus", lambda: 2)
    base = _solo_config(tmp_path / "cache", 40, hidden=8, max_epochs=1, patience=1)
    with pytest.raises(ValueError, match="--jobs 9 is more than 4 worker processes per CPU"):
        run_sweep(sweep_configs(base, ["mlp"], [8], [1.0], [0]), tmp_path / "out", jobs=9, progress=False)
    assert not (tmp_path / "out").exists()
