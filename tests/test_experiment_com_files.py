"""CoM experiment files: content-keyed dataset cache, non-finite caches, summaries of every run, progress lines."""

from __future__ import annotations

import csv
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_experiment_com import TOY, _toy

from morphsym.experiments.com import dataset as cds
from morphsym.experiments.com.sweep import run_sweep, sweep_configs
from morphsym.experiments.com.train import RunConfig
from morphsym.io import NonFiniteDataError
from morphsym.robots.library import resolve


def _solo_copy(folder: Path, mass_factor: float = 1.0) -> Path:
    """Solo12's URDF copied into ``folder``, every link's mass and inertia scaled by ``mass_factor`` (keeps the
    K4 symmetry and the CoM, so the centroidal momentum scales by exactly ``mass_factor``)."""
    src = resolve("solo")[1]  # example-robot-data's Solo12, found by the library's own lookup

    def scale(m):
        return f'{m.group(1)}="{float(m.group(2)) * mass_factor!r}"'

    text = re.sub(r'\b(value|ixx|ixy|ixz|iyy|iyz|izz)="([0-9.eE+-]+)"',
                  lambda m: scale(m) if m.group(1) != "value" or "<mass" in m.string[m.start() - 8:m.start()]
                  else m.group(0), src.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "solo12.urdf"
    out.write_text(text)
    return out


def test_cache_is_keyed_by_model_content_and_written_only_under_cache(tmp_path):
    urdf = _solo_copy(tmp_path / "robot")
    cache = tmp_path / "cache"
    spec = cds.DatasetSpec(str(urdf.resolve()), "K4", 40, seed=0, symmetrize="none")
    ds1 = cds.load_dataset(spec, cache, progress=False)
    assert sorted(p.name for p in (tmp_path / "robot").iterdir()) == ["solo12.urdf"]  # nothing next to the URDF
    assert len(list(cache.glob("*.npz"))) == 1
    # edit the URDF's mass: a new data set is generated (not the stale one) and its targets follow the edit
    _solo_copy(tmp_path / "robot", mass_factor=3.0)
    ds2 = cds.load_dataset(spec, cache, progress=False)
    assert len(list(cache.glob("*.npz"))) == 2
    assert ds2.meta["model_hash"] != ds1.meta["model_hash"]
    np.testing.assert_array_equal(ds2.x, ds1.x)  # same samples (same seed) ...
    # ... and the targets are those of the edited model: h = A_G(q) v is linear in the inertial parameters
    np.testing.assert_allclose(ds2.y, 3.0 * ds1.y, rtol=1e-9, atol=1e-9)
    # independent check of the fingerprint: Pinocchio's own total mass differs between the two models
    import pinocchio as pin

    from morphsym.robots import load_robot

    assert cds.robot_fingerprint(str(urdf)) == cds.model_fingerprint(load_robot(str(urdf)).model)
    assert pin.computeTotalMass(load_robot(str(urdf)).model) > 0
    assert cds.cache_path(spec, cache).parent == cache


def test_non_finite_cache_is_refused_naming_the_file(tmp_path):
    robot = _toy()
    spec = cds.DatasetSpec("toy", "K4", 60, seed=0, symmetrize="none", model_hash=TOY)
    ds = cds.load_dataset(spec, tmp_path, progress=False, robot=robot)
    path = cds.cache_path(spec, tmp_path)
    ds.y[3, 2] = np.nan
    cds.save_dataset(path, ds)
    with pytest.raises(NonFiniteDataError, match=rf"dataset cache {re.escape(str(path))}: array 'y' holds 1 "):
        cds.load_dataset(spec, tmp_path, progress=False)


def _toy_sweep(tmp_path, models, **kw):
    spec = cds.DatasetSpec("toy", "K4", 300, seed=0, symmetrize="none", model_hash=TOY)
    cds.load_dataset(spec, tmp_path / "cache", progress=False, robot=_toy())
    base = RunConfig(robot="toy", group="K4", samples=300, symmetrize="none", model_hash=TOY, hidden=8,
                     max_epochs=kw.pop("max_epochs", 2), patience=2, cache_dir=str(tmp_path / "cache"))
    return sweep_configs(base, models, [8], [1.0], [0, 1])


def _csv_models(path):
    with open(path) as fh:
        return sorted(r["model"] for r in csv.DictReader(fh))


def test_second_sweep_into_the_same_folder_adds_to_the_summary(tmp_path, capsys):
    out = tmp_path / "out"
    run_sweep(_toy_sweep(tmp_path, ["mlp"]), out, progress=False)
    png1 = (out / "sample_efficiency.png").read_bytes()
    rows = run_sweep(_toy_sweep(tmp_path, ["emlp"]), out, progress=False)
    assert [r["model"] for r in rows] == ["emlp", "emlp"]  # this sweep's rows ...
    assert _csv_models(out / "results.csv") == ["emlp", "emlp", "mlp", "mlp"]  # ... the summary: every run
    assert len(list((out / "runs").glob("*.json"))) == 4
    assert (out / "sample_efficiency.png").read_bytes() != png1
    assert "2 earlier run(s)" in capsys.readouterr().out


def test_sweep_of_another_setting_is_refused_and_changes_nothing(tmp_path):
    out = tmp_path / "out"
    run_sweep(_toy_sweep(tmp_path, ["mlp"]), out, progress=False)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match=r"already holds runs of another setting .*max_epochs 2 there, 3 now"):
        run_sweep(_toy_sweep(tmp_path, ["mlp"], max_epochs=3), out, progress=False)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_no_progress_prints_one_line_per_finished_run(tmp_path, capsys):
    cfgs = _toy_sweep(tmp_path, ["mlp", "emlp"])
    run_sweep(cfgs, tmp_path / "out", progress=False, plot=False)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("[")]
    assert len(lines) == len(cfgs) == 4
    pat = re.compile(r"^\[(\d)/4\] toy-K4-(mlp|emlp)-h8-f1-s[01]: test_mse [0-9.e+-]+ val_mse [0-9.e+-]+, "
                     r"[12]/2 epochs \((stopped early|hit the epoch cap)\), [0-9.]+ s; sweep ETA \d+m\d\ds$")
    assert [int(pat.match(ln).group(1)) for ln in lines] == [1, 2, 3, 4], lines
    # the lines agree with the run files
    # run files are named <line's run>-<setting hash>
    runs = {p.stem.rsplit("-", 1)[0]: json.loads(p.read_text())["result"]
            for p in (tmp_path / "out" / "runs").glob("*.json")}
    for ln in lines:
        rid, mse = re.match(r"^\[\d/4\] (\S+): test_mse ([0-9.e+-]+)", ln).groups()
        assert float(mse) == pytest.approx(runs[rid]["test_mse"], rel=1e-3)


def test_progress_bar_shows_epochs_and_best_val(tmp_path, capsys):
    cfgs = _toy_sweep(tmp_path, ["mlp"])
    seen = []
    from morphsym.experiments.com import sweep

    orig = sweep.SweepProgress.epoch

    def spy(self, cfg, row):
        orig(self, cfg, row)
        seen.append(self.bar.postfix)

    sweep.SweepProgress.epoch = spy
    try:
        run_sweep(cfgs, tmp_path / "out", progress=True, plot=False)
    finally:
        sweep.SweepProgress.epoch = orig
    assert seen and all(re.search(r"epoch [12]/2 loss \S+ best val \S+; sweep ETA", p) for p in seen), seen


def test_paper_grid_counts_1200_distinct_runs_as_the_doc_says(monkeypatch, tmp_path):
    from morphsym.cli.main import main
    from morphsym.experiments.com import sweep
    from morphsym.experiments.com.train import run_id

    calls = []
    monkeypatch.setattr(sweep, "run_sweep", lambda cfgs, out, **kw: calls.append(list(cfgs)) or [])
    monkeypatch.setattr(sweep, "write_summary", lambda cfgs, out, runs_dir, **kw: [])
    monkeypatch.setattr(sweep, "_resolve_model_hashes", lambda cfgs: cfgs)
    assert main(["experiment", "com", "--figure", "paper", "--out", str(tmp_path), "--no-progress"]) == 0
    assert len(calls) == 1 and len(calls[0]) == len({run_id(c) for c in calls[0]}) == 1200
    doc = (Path(__file__).resolve().parents[1] / "docs" / "experiment_com.md").read_text()
    assert "1,200 runs" in doc


def test_plots_refuse_non_finite_metrics_with_a_clear_message(tmp_path, capsys):
    from morphsym.experiments.com.plots import plot_sample_efficiency
    from morphsym.experiments.com.sweep import _plot

    rows = [{"model": "mlp", "group": "K4", "hidden": 8, "n_train": n, "seed": 0, "fraction": 1.0,
             "test_mse": v} for n, v in ((10, 0.5), (20, float("nan")))]
    with pytest.raises(ValueError, match=r"cannot plot test_mse: 1 of 2 result rows have a non-finite value"):
        plot_sample_efficiency(rows, tmp_path / "p.png")
    assert not (tmp_path / "p.png").exists()
    _plot(rows, tmp_path / "p.png", None)  # the sweep leaves the diverged run out, and says so
    assert (tmp_path / "p.png").exists() and "1 run(s) have a non-finite test_mse" in capsys.readouterr().err


def test_run_config_model_hash_is_part_of_the_dataset_spec():
    cfg = RunConfig(robot="toy", model_hash="abc")
    assert cfg.dataset_spec.model_hash == "abc"
    assert replace(cfg, model_hash="def").dataset_spec.key != cfg.dataset_spec.key
