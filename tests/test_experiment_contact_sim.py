"""The simulated contact dataset: model files agree, signals have the real layout, mirrored gaits mirror the data."""

import json

import numpy as np
import pytest

import morphsym.experiments.contact.sim as sim
from morphsym.experiments.contact.quadruped import LEG_PREFIX, QuadrupedSpec, leg_ik, quadruped_mjcf, quadruped_urdf
from morphsym.experiments.contact.sim import SimRecordingConfig, simulate_recording
from morphsym.experiments.contact.symmetry import LEG_NAMES, contact_symmetry


def test_mjcf_and_urdf_describe_the_same_robot(tmp_path):
    import mujoco
    import pinocchio as pin

    spec = QuadrupedSpec()
    (tmp_path / "q.urdf").write_text(quadruped_urdf(spec))
    pm = pin.buildModelFromUrdf(str(tmp_path / "q.urdf"), pin.JointModelFreeFlyer())
    pd = pm.createData()
    mm = mujoco.MjModel.from_xml_string(quadruped_mjcf(spec))
    md = mujoco.MjData(mm)
    rng = np.random.default_rng(0)
    angles = {f"{p}_{j}_joint": rng.uniform(-0.6, 0.6) for p in LEG_PREFIX.values() for j in ("hip", "thigh", "calf")}
    q = pin.neutral(pm)
    for name, a in angles.items():
        q[pm.joints[pm.getJointId(name)].idx_q] = a
        md.qpos[mm.jnt_qposadr[mm.joint(name).id]] = a
    md.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    pin.framesForwardKinematics(pm, pd, q)
    mujoco.mj_forward(mm, md)
    for p in LEG_PREFIX.values():
        foot_pin = pd.oMf[pm.getFrameId(f"{p}_foot")].translation
        foot_mj = md.site_xpos[mm.site(f"{p}_foot").id]
        np.testing.assert_allclose(foot_pin, foot_mj, atol=1e-9)
    total_pin = sum(pm.inertias[i].mass for i in range(1, pm.njoints))
    assert total_pin == pytest.approx(mm.body_mass.sum(), rel=1e-9)


def test_leg_ik_round_trip():
    spec = QuadrupedSpec()
    x, z = np.array([0.05, -0.04, 0.0]), np.array([-0.28, -0.30, -0.25])
    t1, t2 = leg_ik(spec, x, z)
    fx = -spec.thigh_len * np.sin(t1) - spec.calf_len * np.sin(t1 + t2)
    fz = -spec.thigh_len * np.cos(t1) - spec.calf_len * np.cos(t1 + t2)
    np.testing.assert_allclose(fx, x, atol=1e-9)
    np.testing.assert_allclose(fz, z, atol=1e-9)


@pytest.fixture(scope="module")
def pace():
    return simulate_recording(SimRecordingConfig("pace", "pace", 0.8, 2.0, 0.08, 0.30, duration=3.0, seed=3))


def test_signals_have_the_real_layout(pace):
    f, c = pace.features, pace.contacts
    assert f.shape == (300, 54) and c.shape == (300, 4)
    assert 8.0 < f[:, 26].mean() < 11.5  # accelerometer z carries gravity, as in the real data
    p = f[:, 30:42].reshape(-1, 4, 3)
    assert np.all(p[:, :, 2] < -0.15)  # feet below their hips
    right = [LEG_NAMES.index("RF"), LEG_NAMES.index("RH")]
    assert np.all(p[:, right, 1].mean(0) < 0) and np.all(np.delete(p, right, axis=1)[:, :, 1].mean(0) > 0)
    # a pace moves lateral pairs together: RF with RH, LF with LH
    assert np.mean(c[:, 0] == c[:, 2]) > 0.8 and np.mean(c[:, 0] == c[:, 1]) < 0.6
    assert 0.2 < c.mean() < 0.9


def test_mirrored_gait_gives_mirrored_data(pace, monkeypatch):
    """Swapping the left/right phases gives exactly rho_x(g) of the data and the table-3 image of the labels."""
    monkeypatch.setitem(sim.GAITS, "pace_mirrored", ((0.5, 0.0, 0.5, 0.0), sim.GAITS["pace"][1]))
    b = simulate_recording(SimRecordingConfig("b", "pace_mirrored", 0.8, 2.0, 0.08, 0.30, duration=3.0, seed=3))
    sym = contact_symmetry("mini_cheetah")
    mirrored = sym.rep_x.apply(1, pace.features)
    scale = np.abs(pace.features).max(0) + 1e-6
    assert np.max(np.abs(mirrored - b.features) / scale) < 1e-3
    assert np.max(np.abs(pace.features - b.features) / scale) > 0.1  # the two recordings do differ
    assert np.array_equal(sym.label_map()[1][pace.labels], b.labels)


def test_generate_is_cached(tmp_path):
    cfgs = (SimRecordingConfig("w", "walk", 0.8, 1.2, 0.1, 0.3, duration=1.6, seed=1),
            SimRecordingConfig("t", "trot", 0.5, 2.0, 0.1, 0.3, duration=1.6, seed=2))
    out = sim.generate_sim_dataset(tmp_path, configs=cfgs, progress=False)
    meta = json.loads((out / "manifest.json").read_text())
    assert meta["train"] == ["w"] and meta["test"] == ["t"]
    stamp = (out / "w.npz").stat().st_mtime_ns
    sim.generate_sim_dataset(tmp_path, configs=cfgs, progress=False)
    assert (out / "w.npz").stat().st_mtime_ns == stamp  # reused, not re-simulated
    recs, train, test = sim.load_sim_dataset(out)
    assert recs["w"].features.shape == (160, 54) and train == ["w"] and test == ["t"]
    (out / "t.npz").unlink()
    with pytest.raises(ValueError, match="missing recording t"):
        sim.load_sim_dataset(out)
    with pytest.raises(FileNotFoundError):
        sim.load_sim_dataset(tmp_path / "none")
    with pytest.raises(ValueError, match="unknown gait"):
        SimRecordingConfig("x", "gallop")
