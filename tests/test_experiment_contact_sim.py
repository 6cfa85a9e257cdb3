"""The simulated contact dataset: model files agree, signals have the real layout, mirrored gaits mirror the data."""

import json
from dataclasses import replace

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
    return simulate_recording(SimRecordingConfig("pace", "pace", 0.8, 2.0, 0.08, 0.30, duration=3.0, seed=3),
                              controller="joint_pd")


def test_signals_have_the_real_layout(pace):
    f, c = pace.features, pace.contacts
    assert f.shape == (300, 54) and c.shape == (300, 4)
    assert 8.0 < f[:, 26].mean() < 11.5  # accelerometer z carries gravity, as in the real data
    p = f[:, 30:42].reshape(-1, 4, 3)
    assert np.all(p[:, :, 2] < -0.15)  # feet below their hips
    right = [LEG_NAMES.index("RF"), LEG_NAMES.index("RH")]
    assert np.all(p[:, right, 1].mean(0) < 0) and np.all(np.delete(p, right, axis=1)[:, :, 1].mean(0) > 0)
    # a pace moves lateral pairs together: RF with RH, LF with LH
    # (0.7: static-friction labels drop the slipping parts of touch-down and lift-off)
    assert np.mean(c[:, 0] == c[:, 2]) > 0.7 and np.mean(c[:, 0] == c[:, 1]) < 0.6
    assert 0.2 < c.mean() < 0.9


def test_mirrored_gait_gives_mirrored_data(pace, monkeypatch):
    """Swapping the left/right phases (noise off) gives exactly rho_x(g) of the data and the table-3 image of
    the labels."""
    monkeypatch.setitem(sim.GAITS, "pace_mirrored", ((0.5, 0.0, 0.5, 0.0), sim.GAITS["pace"][1]))
    cfg = SimRecordingConfig("a", "pace", 0.8, 2.0, 0.08, 0.30, duration=3.0, seed=3, noise=False)
    a = simulate_recording(cfg, controller="joint_pd")
    b = simulate_recording(replace(cfg, gait="pace_mirrored"), controller="joint_pd")
    sym = contact_symmetry("mini_cheetah")
    mirrored = sym.rep_x.apply(1, a.features)
    scale = np.abs(a.features).max(0) + 1e-6
    assert np.max(np.abs(mirrored - b.features) / scale) < 1e-3
    assert np.max(np.abs(a.features - b.features) / scale) > 0.1  # the two recordings do differ
    assert np.array_equal(sym.label_map()[1][a.labels], b.labels)


def test_mirror_features_is_the_identified_mirror():
    """The simulator's hand-written mirror of the 54 features equals the rep identified from the robots."""
    f = np.random.default_rng(0).normal(size=(7, 54))
    for sym in (contact_symmetry("mini_cheetah"), sim.sim_symmetry(None)):
        np.testing.assert_array_equal(sim.mirror_features(f), sym.rep_x.apply(1, f))
    c = np.random.default_rng(1).integers(0, 2, size=(9, 4))
    from morphsym.experiments.contact.symmetry import state_index

    sym = contact_symmetry("mini_cheetah")
    assert np.array_equal(state_index(sim.mirror_contacts(c)), sym.label_map()[1][state_index(c)])


@pytest.mark.parametrize("kw", [
    {"gait": "pace"},  # flat floor, sensor noise and IMU bias on
    {"gait": "trot", "roughness": 0.03, "softness": 0.05, "turn": 0.3, "friction": 0.4},  # uneven, soft, turning
    {"gait": "gallop", "frequency": 2.4},  # a chiral gait that changes lead halfway
    {"gait": "walk", "air": True},
], ids=["pace-noise", "trot-uneven-soft-turn", "gallop-lead-change", "air"])
def test_the_mirror_world_simulates_the_mirrored_recording(kw):
    """Symmetric by construction: the mirror world (gait phases, turning, stones, noise and bias mirrored) gives
    rho_x(g) of the original's features and the mirrored labels."""
    cfg = SimRecordingConfig("a", **{"friction": 0.8, "stride": 0.08, "duration": 2.5, "seed": 5, **kw})
    a = simulate_recording(cfg, controller="joint_pd")
    b = simulate_recording(replace(cfg, mirrored=True), controller="joint_pd")
    sym = contact_symmetry("mini_cheetah")
    scale = np.abs(a.features).max(0) + 1e-6
    assert np.max(np.abs(sym.rep_x.apply(1, a.features) - b.features) / scale) < 1e-4
    assert np.array_equal(sym.label_map()[1][a.labels], b.labels)
    if not cfg.air:
        assert np.max(np.abs(a.features - b.features) / scale) > 0.1


def test_labels_are_static_friction_contacts():
    """A leg is in contact when its foot touches AND does not slip: on a slippery floor some touching feet
    slip (label 0); in the air nothing is in contact; the slip fraction is what separates touch from label."""
    slippery = simulate_recording(SimRecordingConfig("s", "trot", 0.3, 2.0, 0.10, 0.30, duration=4.0, seed=3),
                                  controller="joint_pd")
    touch, contact = np.array(slippery.meta["touch_rate"]), np.array(slippery.meta["contact_rate"])
    assert np.all(contact <= touch) and np.all(touch - contact > 0.01)
    np.testing.assert_allclose(touch - contact, slippery.meta["slip_rate"], atol=2e-3)
    air = simulate_recording(SimRecordingConfig("a", "trot", duration=2.0, seed=1, air=True), controller="joint_pd")
    assert air.contacts.sum() == 0 and np.all(np.abs(air.features[:, 24:27].mean(0) - [0, 0, 9.81]) < 0.5)  # + bias
    assert sum(air.meta["state_freq"]) == pytest.approx(1.0) and air.meta["state_freq"][0] == 1.0


def test_sensor_noise_has_the_stated_size_and_is_mirror_invariant():
    cfg = SimRecordingConfig("n", "trot", duration=3.0, seed=2)
    clean = simulate_recording(replace(cfg, noise=False), controller="joint_pd").features.astype(np.float64)
    noisy = simulate_recording(cfg, controller="joint_pd").features.astype(np.float64)
    d = noisy - clean
    o = 0
    for name, dim in sim._BLOCK_DIMS:
        block = d[:, o:o + dim]
        np.testing.assert_allclose(block.std(0), sim.NOISE_STD[name], rtol=0.15)  # white noise of that size
        bias = np.abs(block.mean(0))
        assert np.all(bias < 5 * sim.BIAS_STD.get(name, 0.0) + 4 * sim.NOISE_STD[name] / np.sqrt(len(d)))
        o += dim
    # one std per feature, equal on the two sides of every mirror pair: the noise distribution is mirrored
    std = np.concatenate([np.full(dim, sim.NOISE_STD[n]) for n, dim in sim._BLOCK_DIMS])
    np.testing.assert_array_equal(np.abs(sim.mirror_features(std)), std)


def test_default_set_follows_the_paper_split():
    names = [c.name for c in sim.DEFAULT_SIM_RECORDINGS]
    assert set(sim.SIM_TRAIN) | set(sim.SIM_TEST) == set(names) and not set(sim.SIM_TRAIN) & set(sim.SIM_TEST)
    assert len(sim.SIM_TRAIN) == 10 and len(sim.SIM_TEST) == 5
    cfg = {c.name: c for c in sim.DEFAULT_SIM_RECORDINGS}
    assert {c.gait for c in cfg.values()} >= {"walk", "trot", "bound", "pronk", "gallop"}
    assert any(c.friction < 0.45 for c in cfg.values())  # slippery
    assert any(c.softness > 0.02 for c in cfg.values()) and any(c.roughness > 0 for c in cfg.values())
    assert cfg["concrete_left_circle"].turn > 0 > cfg["concrete_right_circle"].turn


@pytest.mark.parametrize("kw, match", [({"friction": -1.0}, "friction"), ({"duration": float("nan")}, "duration"),
                                       ({"roughness": 0.5}, "roughness"), ({"turn": 2.0}, "turn")])
def test_bad_simulation_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        SimRecordingConfig("x", "trot", **kw)


def test_generate_is_cached(tmp_path):
    cfgs = (SimRecordingConfig("w", "walk", 0.8, 1.2, 0.1, 0.3, duration=1.6, seed=1),
            SimRecordingConfig("t", "trot", 0.5, 2.0, 0.1, 0.3, duration=1.6, seed=2))
    out = sim.generate_sim_dataset(tmp_path, configs=cfgs, progress=False, controller="joint_pd")
    meta = json.loads((out / "manifest.json").read_text())
    assert meta["train"] == ["w"] and meta["test"] == ["t"]
    stamp = (out / "w.npz").stat().st_mtime_ns
    sim.generate_sim_dataset(tmp_path, configs=cfgs, progress=False, controller="joint_pd")
    assert (out / "w.npz").stat().st_mtime_ns == stamp  # reused, not re-simulated
    recs, train, test = sim.load_sim_dataset(out)
    assert recs["w"].features.shape == (160, 54) and train == ["w"] and test == ["t"]
    (out / "t.npz").unlink()
    with pytest.raises(ValueError, match="missing recording t"):
        sim.load_sim_dataset(out)
    with pytest.raises(FileNotFoundError):
        sim.load_sim_dataset(tmp_path / "none")
    with pytest.raises(ValueError, match="unknown gait"):
        SimRecordingConfig("x", "moonwalk")
