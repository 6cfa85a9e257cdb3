"""CoM experiment on the real robot models (Solo K4 / C2, Atlas C2) and through the CLI."""

import csv

import numpy as np
import pytest
from image_checks import assert_png

from morphsym.cli.main import main
from morphsym.experiments.com import dataset as cds
from morphsym.experiments.com.robot import UnknownGroupError, load_momentum_robot
from morphsym.experiments.com.train import RESULT_COLUMNS


def _max_rel_equivariance_residual(robot, ds):
    nq = robot.symmetry.nq
    worst = 0.0
    for g in range(len(robot.symmetry.group)):
        gx = ds.in_rep.apply(g, ds.x)
        h = robot.centroidal_momentum(gx[:, :nq] + robot.symmetry.q0, gx[:, nq:])
        worst = max(worst, np.abs(h - ds.out_rep.apply(g, ds.y)).max() / np.abs(ds.y).max())
    return worst


@pytest.mark.parametrize("name, group, order", [("solo", "K4", 4), ("solo", "C2", 2), ("atlas", "C2", 2)])
def test_symmetrized_dataset_is_exactly_equivariant(name, group, order):
    robot = load_momentum_robot(name, group, symmetrized=True)
    assert len(robot.symmetry.group) == order
    ds = cds.generate_dataset(cds.DatasetSpec(name, group, 200, seed=3, symmetrize="model"), robot, False)
    assert ds.x.shape == (200, robot.symmetry.nq + robot.symmetry.nv) and ds.y.shape == (200, 6)
    assert np.abs(ds.y).max() > 1e-3
    assert _max_rel_equivariance_residual(robot, ds) < 1e-9


def test_orbit_averaging_repairs_the_raw_urdf():
    raw = load_momentum_robot("solo", "K4", symmetrized=False)
    ds_raw = cds.generate_dataset(cds.DatasetSpec("solo", "K4", 200, seed=1, symmetrize="none"), raw, False)
    assert _max_rel_equivariance_residual(raw, ds_raw) > 1e-6  # the URDF is only approximately symmetric
    ds_orb = cds.generate_dataset(cds.DatasetSpec("solo", "K4", 200, seed=1, symmetrize="orbit"), raw, False)
    # orbit-averaged targets satisfy y(g x) = rho_y(g) y(x) exactly; check against a recomputed average
    for g in range(4):
        gx = ds_orb.in_rep.apply(g, ds_orb.x)
        y_g = np.mean([ds_orb.out_rep.apply(int(ds_orb.in_rep.group.inverse_index[a]),
                                            raw.centroidal_momentum(*np.split(ds_orb.in_rep.apply(a, gx), 2, axis=1)))
                       for a in range(4)], axis=0)
        np.testing.assert_allclose(y_g, ds_orb.out_rep.apply(g, ds_orb.y), atol=1e-10 * np.abs(ds_orb.y).max())
    # the sagittal C2 of Solo is {e, g_s}: R = diag(1, -1, 1)
    c2 = load_momentum_robot("solo", "C2", symmetrized=False).symmetry
    assert np.allclose(c2.rep_E3.matrix(1), np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(UnknownGroupError):
        load_momentum_robot("solo", "C3", symmetrized=False)


def test_cli_quick_sweep_writes_csv_and_png(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["experiment", "com", "--quick", "--dataset-size", "800", "--hidden", "16", "--fractions", "0.25,1.0",
               "--seeds", "1", "--max-epochs", "2", "--out", str(out), "--cache", str(tmp_path / "cache"),
               "--no-progress"])
    assert rc == 0
    with open(out / "results.csv") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames[:len(RESULT_COLUMNS)] == RESULT_COLUMNS
        rows = list(reader)
    assert len(rows) == 6 and {r["model"] for r in rows} == {"mlp", "mlp-aug", "emlp"}
    assert {int(r["n_train"]) for r in rows} == {140, 560}
    emlp = [float(r["equivariance_error"]) for r in rows if r["model"] == "emlp"]
    assert max(emlp) < 1e-5
    assert_png(out / "sample_efficiency.png", min_colored=300, min_hues=2)  # one curve per model
    assert "test MSE" in capsys.readouterr().out
    assert len(list((tmp_path / "cache").glob("solo-full-n800-*.npz"))) == 1


@pytest.mark.parametrize("argv, message", [
    (["--models", "mlp,transformer"], "unknown model"),
    (["--fractions", "0.5,abc"], "--fractions"),
    (["--fractions", "1.5"], "training fraction"),
    (["--groups", "C3"], "no subgroup named"),
])
def test_cli_bad_input_is_a_one_line_error(tmp_path, capsys, argv, message):
    try:  # a malformed list item is an argparse error (exit 2 at parse time), the others errors of the run
        rc = main(["experiment", "com", "--quick", "--dataset-size", "100", "--seeds", "1", "--max-epochs", "1",
                   "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "--no-progress", *argv])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    assert message in capsys.readouterr().err


def test_cli_figure_paper_writes_one_png_per_panel(tmp_path, monkeypatch):
    from morphsym.cli import experiment_com

    monkeypatch.setattr(experiment_com, "PAPER_HIDDEN", {"solo": [8], "atlas": [8]})
    out = tmp_path / "paper"
    rc = main(["experiment", "com", "--figure", "paper", "--models", "emlp", "--dataset-size", "200", "--seeds", "1",
               "--fractions", "1.0", "--max-epochs", "1", "--out", str(out), "--cache", str(tmp_path / "c"),
               "--no-progress"])
    assert rc == 0
    for panel in ("fig2_left_solo", "fig2_middle_atlas", "fig2_right_solo_k4_vs_c2"):
        assert_png(out / f"{panel}.png", min_colored=100)  # one model at one fraction: one marker per curve
    with open(out / "fig2_right_solo_k4_vs_c2" / "results.csv") as fh:
        assert sorted(r["group"] for r in csv.DictReader(fh)) == ["C2", "K4"]


def test_reps_agree_with_the_observables_layer():
    from morphsym.observables import observation
    from morphsym.observables.fields import momentum_rep

    sym = load_momentum_robot("solo", "K4", symmetrized=False).symmetry
    spec = observation(sym, ["q_js", "v_js"])
    np.testing.assert_array_equal(spec.rep.matrices(), cds.input_rep(sym).matrices())
    np.testing.assert_array_equal(momentum_rep(sym.rep_E3).matrices(), cds.output_rep(sym).matrices())
