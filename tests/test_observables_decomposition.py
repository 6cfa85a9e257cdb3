"""Isotypic decomposition of signals, and the real Mini-Cheetah recording's energy per isotypic component."""

import math
from pathlib import Path

import numpy as np
import pytest

from morphsym import groups, reps
from morphsym.observables import ObservableError, decompose_signals, isotypic_projectors

REC = Path(__file__).resolve().parents[1] / "morphsym" / "data" / "mini_cheetah_real" / "asphalt_road_train.npz"


def _cases():
    C2, K4, C3, D4 = groups.cyclic(2), groups.klein4(), groups.cyclic(3), groups.dihedral(4)
    c, s = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    rot3 = reps.dense(C3, {"r": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])})
    return {
        "C2": reps.signed_perm(C2, {"r": ([1, 0, 2, 3], [1, 1, -1, 1])}) + reps.regular(C2),
        "K4": reps.regular(K4) * 2 + reps.signed_perm(K4, {"a": ([1, 0, 2], [1, 1, -1]),
                                                            "b": ([0, 1, 2], [-1, -1, 1])}),
        "C3": rot3 + reps.regular(C3),
        "D4": reps.regular(D4) + reps.dense(D4, {"r": np.array([[0, -1], [1, 0.0]]), "s": np.diag([1.0, -1.0])}),
    }


@pytest.mark.parametrize("name,rep", list(_cases().items()))
def test_components_sum_to_the_signal_are_orthogonal_and_split_the_energy(name, rep):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, rep.dim)) + rng.normal(size=rep.dim)
    dec = decompose_signals(x, rep)
    C = dec.components
    np.testing.assert_allclose(C.sum(0), x, atol=1e-12)
    for a in range(len(C)):
        for b in range(a + 1, len(C)):  # orthogonal sample by sample
            assert np.abs(np.einsum("nj,nj->n", C[a], C[b])).max() < 1e-10
    np.testing.assert_allclose(dec.energy.sum(), np.mean(np.sum(x**2, 1)), rtol=1e-12)
    np.testing.assert_allclose(dec.energy, np.mean(np.sum(C**2, 2), 1), rtol=1e-12)
    assert dec.irreps[0] == "trivial" and abs(dec.fraction.sum() - 1) < 1e-12
    M = rep.matrices()
    for g in range(len(rep.group)):
        # the trivial component is fixed by every rho(g); the decomposition commutes with rho
        np.testing.assert_allclose(C[0] @ M[g].T, C[0], atol=1e-12)
        np.testing.assert_allclose(decompose_signals(x @ M[g].T, rep).components, C @ M[g].T, atol=1e-10)
    # each component's dimension is its character multiplicity times the irrep's dimension
    dims = [round(np.trace(P)) for _, P in isotypic_projectors(rep)]
    assert sum(dims) == rep.dim


def test_c2_components_are_symmetric_and_antisymmetric_parts():
    """Independent formula: x = (x + g x)/2 + (x - g x)/2 for a reflection g."""
    G = groups.cyclic(2)
    rep = reps.signed_perm(G, {"r": ([1, 0, 2], [1, 1, -1])})
    x = np.random.default_rng(1).normal(size=(20, 3))
    gx = rep.apply(1, x)
    dec = decompose_signals(x, rep)
    np.testing.assert_allclose(dec.components[0], (x + gx) / 2, atol=1e-14)
    np.testing.assert_allclose(dec.components[1], (x - gx) / 2, atol=1e-14)
    cen = decompose_signals(x, rep, center=True, keep_components=False)
    assert cen.components is None
    np.testing.assert_allclose(cen.reference, x.mean(0))
    xc = x - x.mean(0)
    np.testing.assert_allclose(cen.energy[1], np.mean(np.sum(((xc - rep.apply(1, xc)) / 2) ** 2, 1)), rtol=1e-12)


def test_bad_signals_are_named():
    rep = reps.regular(groups.cyclic(2))
    with pytest.raises(ObservableError, match=r"shape \(N, 2\)"):
        decompose_signals(np.zeros((4, 3)), rep)
    x = np.zeros((4, 2))
    x[2, 1] = np.nan
    with pytest.raises(ObservableError, match="row 2, column 1"):
        decompose_signals(x, rep)
    with pytest.raises(ObservableError, match="empty"):
        decompose_signals(np.zeros((0, 2)), rep)
    with pytest.raises(ObservableError, match="real numbers"):
        decompose_signals(np.array([["a", "b"]]), rep)
    with pytest.raises(ObservableError, match="Rep or an ObservationSpec"):
        decompose_signals(np.zeros((1, 2)), "C2")
    from morphsym.observables import decomposition

    old = decomposition.MAX_COMPONENT_ENTRIES
    decomposition.MAX_COMPONENT_ENTRIES = 10
    try:
        with pytest.raises(ObservableError, match="keep_components=False"):
            decompose_signals(np.zeros((4, 2)), rep)
        assert decompose_signals(np.zeros((4, 2)), rep, keep_components=False).total_energy == 0
    finally:
        decomposition.MAX_COMPONENT_ENTRIES = old


def test_bool_signals_and_overflowing_energies_are_refused():
    """Bool flags were decomposed as 0/1 signals, and |x| ~ 1e200 gave energies of inf without a word."""
    rep = reps.regular(groups.cyclic(2))
    with pytest.raises(ObservableError, match="real numbers.*bool"):
        decompose_signals(np.array([[True, False], [False, True]]), rep)
    with pytest.raises(ObservableError, match="overflow float64"):
        decompose_signals(np.full((4, 2), 1e200), rep)
    assert np.isfinite(decompose_signals(np.full((4, 2), 1e150), rep).total_energy)


def test_spec_fields_split_their_energy_and_affine_offsets_are_the_reference():
    from morphsym.robots import load_robot

    robot = load_robot("mini_cheetah")
    spec = robot.observation(["q_js", "v_js", "base_ang_vel"])
    rng = np.random.default_rng(2)
    x = rng.normal(size=(30, spec.dim))
    dec = decompose_signals(x, spec)
    assert list(dec.fields) == ["q_js", "v_js", "base_ang_vel"]
    np.testing.assert_allclose(sum(dec.field_energy.values()), dec.energy, rtol=1e-12)
    for name, sl in spec.slices.items():  # per field: the same as decomposing that field with its own rep
        own = decompose_signals(x[:, sl] - spec.offset[sl], spec.field_reps[name])
        np.testing.assert_allclose(dec.field_energy[name], own.energy, rtol=1e-10)
    np.testing.assert_allclose(dec.reference, spec.offset)
    rows = dec.table()
    assert rows[0]["field"] == "q_js" and abs(rows[0]["trivial"] + rows[0]["A1"] - 1) < 1e-12


def test_real_recording_energy_per_component(tmp_path):
    from morphsym.experiments.mini_cheetah_real import decompose_recording, load_recording, plot_isotypic_energy

    data = load_recording()  # the packaged recording is the default
    assert data["q_js"].shape == (18329, 24) and data["dt"] > 0
    dec = decompose_recording(REC, center=True)
    assert dec.irreps == ["trivial", "A1"] and dec.n_samples == 18329
    # the projectors are orthogonal, so per component: raw energy = centred energy + energy of the mean
    raw = decompose_recording(REC, center=False)
    x_mean = np.concatenate([data[k] for k in ("q_js", "v_js", "torques", "imu_ori", "imu_ang_vel")], 1).mean(0)
    mean_energy = np.array([x_mean @ P @ x_mean for P in dec.projectors])
    np.testing.assert_allclose(raw.energy, dec.energy + mean_energy, rtol=1e-9)
    png = plot_isotypic_energy(dec, tmp_path / "energy.png")
    assert png.stat().st_size > 1000


def test_recording_loader_rejects_bad_files(tmp_path):
    from morphsym.experiments.mini_cheetah_real import RecordingError, load_recording

    good = {"q_js": np.tile([1.0, 0.0], (5, 12)), "v_js": np.zeros((5, 12)), "torques": np.zeros((5, 12)),
            "imu_ori": np.zeros((5, 3)), "imu_ang_vel": np.zeros((5, 3)), "dt": np.array(0.001)}
    np.savez(tmp_path / "ok.npz", **good)
    assert load_recording(tmp_path / "ok.npz")["v_js"].shape == (5, 12)
    for change, match in [({"torques": np.zeros((5, 11))}, "torques"), ({"v_js": np.full((5, 12), np.inf)},
                          "non-finite"), ({"q_js": np.ones((5, 24))}, "cos, sin"), ({"dt": np.array(-1.0)}, "dt"),
                          ({"imu_ori": np.zeros((4, 3))}, "rows")]:
        np.savez(tmp_path / "bad.npz", **{**good, **change})
        with pytest.raises(RecordingError, match=match):
            load_recording(tmp_path / "bad.npz")
    np.savez(tmp_path / "missing.npz", **{k: v for k, v in good.items() if k != "imu_ang_vel"})
    with pytest.raises(RecordingError, match="lacks"):
        load_recording(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(RecordingError, match="NPZ"):
        load_recording(tmp_path / "junk.npz")
    with pytest.raises(FileNotFoundError):
        load_recording(tmp_path / "nope.npz")
    with pytest.raises(IsADirectoryError):
        load_recording(tmp_path)


def test_packaged_recording_is_the_default_and_ships_with_its_license():
    from morphsym.experiments.mini_cheetah_real import PACKAGED_SHA256, default_recording_path

    assert default_recording_path() == REC.resolve()
    import hashlib

    assert hashlib.sha256(REC.read_bytes()).hexdigest() == PACKAGED_SHA256
    assert "MIT License" in (REC.parent / "LICENSE").read_text(encoding="utf-8")
    assert "MorphoSymm" in (REC.parent / "README.md").read_text(encoding="utf-8")


def test_truncated_or_missing_recording_is_one_error(tmp_path, monkeypatch, capsys):
    from morphsym.cli.main import main
    from morphsym.experiments import mini_cheetah_real as mcr

    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(REC.read_bytes()[: REC.stat().st_size // 2])
    with pytest.raises(mcr.RecordingError, match="truncated or damaged"):
        mcr.load_recording(trunc)
    corrupt = bytearray(REC.read_bytes())
    corrupt[5000:5100] = bytes(100)  # inside the first member: the archive opens, its CRC check fails
    (tmp_path / "crc.npz").write_bytes(bytes(corrupt))
    with pytest.raises(mcr.RecordingError, match="truncated or damaged"):
        mcr.load_recording(tmp_path / "crc.npz")
    assert main(["decompose", str(trunc)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error: recording") and err.count("\n") == 1
    # the packaged default: a damaged copy and a missing file
    monkeypatch.setattr(mcr, "default_recording_path", lambda: trunc)
    with pytest.raises(mcr.RecordingError, match="packaged recording .* is damaged"):
        mcr.load_recording()
    monkeypatch.setattr(mcr, "default_recording_path", lambda: tmp_path / "gone.npz")
    with pytest.raises(mcr.RecordingError, match="packaged recording .* is missing"):
        mcr.load_recording()
    assert main(["decompose"]) == 2
    err = capsys.readouterr().err
    assert "is missing" in err and err.count("\n") == 1
    assert main(["decompose", str(tmp_path / "nope.npz")]) == 2
    err = capsys.readouterr().err
    assert err == f"morphsym: error: recording not found: {tmp_path / 'nope.npz'}\n"
