"""The stance-force balance controller of the contact stand-in: the wrench split, the turn's stance sweep, a turning
recording that tracks its yaw rate without falling, mirror equivariance, and the simulator's cache key."""

from dataclasses import replace

import numpy as np
import pytest

import morphsym.experiments.contact.sim as sim
from morphsym.experiments.contact import balance
from morphsym.experiments.contact.quadruped import QuadrupedSpec
from morphsym.experiments.contact.symmetry import LEG_NAMES

SPEC = QuadrupedSpec()
#: a hand-built stance: feet below the hips (RF, LF, RH, LH), 0.30 m below the centre of mass
FEET = np.array([[0.19, -0.11, -0.30], [0.19, 0.11, -0.30], [-0.19, -0.11, -0.30], [-0.19, 0.11, -0.30]])
MIRROR = np.array([1, 0, 3, 2])  # RF<->LF, RH<->LH


def body_wrench(r, f):
    """Total force and moment about the centre of mass of ground reactions ``f`` at feet ``r`` (dense cross
    products, independent of the solver's rows)."""
    return f.sum(0), np.cross(r, f).sum(0)


def test_four_feet_reproduce_the_commanded_wrench_within_friction():
    rng = np.random.default_rng(0)
    r = FEET + rng.normal(0, 0.01, FEET.shape)
    wrench = np.array([110.0, 2.0, -3.0])  # F_z, M_x, M_y
    f_x = np.array([4.0, -3.0, 6.0, 2.0])
    f = balance.stance_forces(r, np.ones(4, bool), wrench, f_x, f_lat=8.0, mu=0.6)
    force, moment = body_wrench(r, f)
    assert np.all(f[:, 2] > 0)
    np.testing.assert_allclose(f[:, 0], f_x)  # inside the friction box: the fore-aft reactions as asked
    np.testing.assert_allclose(force, [f_x.sum(), 8.0, 110.0], rtol=1e-3)
    np.testing.assert_allclose(moment[:2], wrench[1:], atol=2e-3 * 110 * 0.2)
    np.testing.assert_allclose(f[:, 1] / f[:, 2], 8.0 / 110.0)  # the lateral force shared by load


def test_saturated_tangential_forces_stay_in_the_friction_box_and_their_moments_are_compensated():
    """The front feet ask for more fore-aft force than friction allows: they get ``mu g`` and the vertical forces
    still realise the wrench, the clipped forces' pitching moment (0.3 m below the CoM) included."""
    r = FEET.copy()
    wrench = np.array([100.0, 1.0, -2.0])
    f_x = np.array([30.0, 30.0, 0.0, 0.0])
    f = balance.stance_forces(r, np.ones(4, bool), wrench, f_x, f_lat=6.0, mu=0.6)
    assert np.all(np.abs(f[:, :2]) <= 0.6 * f[:, 2:] + 1e-9)
    np.testing.assert_allclose(f[:2, 0], 0.6 * f[:2, 2])  # saturated
    force, moment = body_wrench(r, f)
    assert 0.3 * force[0] > 5.0  # the fore-aft forces' moment is large against M_y
    np.testing.assert_allclose(force[1:], [6.0, 100.0], rtol=2e-3)
    np.testing.assert_allclose(moment[:2], wrench[1:], atol=0.05)
    # even the stress case (every foot past the friction limit) keeps the friction box
    f = balance.stance_forces(r, np.ones(4, bool), wrench, np.full(4, 50.0), f_lat=-80.0, mu=0.5)
    assert np.all(np.abs(f[:, :2]) <= 0.5 * f[:, 2:] + 1e-9) and np.all(f[:, 2] >= 0)


def test_a_diagonal_pair_realises_a_wrench_it_can_produce():
    """A trot's stance pair (RF, LH): a wrench made by non-negative forces of the two feet is found again."""
    r = FEET.copy()
    stance = np.array([True, False, False, True])
    g_true = np.array([60.0, 0.0, 0.0, 45.0])
    wrench = np.array([g_true.sum(), (r[:, 1] * g_true).sum(), -(r[:, 0] * g_true).sum()])
    f = balance.stance_forces(r, stance, wrench, np.zeros(4), f_lat=0.0)
    np.testing.assert_allclose(f[:, 2], g_true, rtol=2e-3, atol=1e-9)
    assert np.all(f[~stance] == 0)


@pytest.mark.parametrize("wrench", [[100.0, 5.0, -3.0], [100.0, 8.0, 4.0], [100.0, -2.0, 10.0]])
def test_vertical_forces_are_the_non_negative_least_squares_solution(wrench):
    """Three stance feet (a walk's RF, RH, LH) and moments that the unconstrained solve meets with a pulling
    foot: the split equals scipy's NNLS of the same weighted, ridged system (the force balance is kept instead of
    clipping the pulling foot afterwards)."""
    from scipy.optimize import nnls

    wrench = np.array(wrench)
    stance = np.array([True, False, True, True])
    g = balance.distribute_vertical_forces(FEET, stance, wrench, reg=1e-3, moment_weight=5.0)
    idx = np.flatnonzero(stance)
    w = np.array([1.0, 5.0, 5.0])
    A = np.stack([np.ones(3), FEET[idx, 1], -FEET[idx, 0]]) * w[:, None]
    system = np.vstack([A, np.sqrt(1e-3) * np.eye(3)])
    ref = nnls(system, np.concatenate([w * wrench, np.sqrt(1e-3) * np.full(3, wrench[0] / 3)]))[0]
    np.testing.assert_allclose(g[idx], ref, atol=0.05)
    assert g[1] == 0 and g.sum() == pytest.approx(wrench[0], rel=1e-3)


def test_vertical_forces_stay_within_zero_and_the_maximum():
    r = FEET.copy()
    g = balance.distribute_vertical_forces(r, np.ones(4, bool), np.array([100.0, 60.0, 0.0]))  # a huge roll moment
    assert np.all(g >= 0) and np.all(g <= balance.G_MAX) and np.any(g == 0)
    assert np.all(balance.distribute_vertical_forces(r, np.zeros(4, bool), np.array([100.0, 0, 0])) == 0)


def test_the_wrench_split_is_mirror_equivariant():
    """Mirroring the stance (legs RF<->LF, RH<->LH, y -> -y), M_x and the lateral force mirrors the forces."""
    rng = np.random.default_rng(1)
    r = FEET + rng.normal(0, 0.02, FEET.shape)
    stance = np.array([True, False, True, True])
    wrench, f_x, f_lat = np.array([105.0, 3.0, -2.0]), rng.normal(0, 5, 4), 7.0
    f = balance.stance_forces(r, stance, wrench, f_x, f_lat)
    r_m = r[MIRROR] * [1, -1, 1]
    f_m = balance.stance_forces(r_m, stance[MIRROR], wrench * [1, -1, 1], f_x[MIRROR], -f_lat)
    np.testing.assert_allclose(f_m, f[MIRROR] * [1, -1, 1], rtol=1e-9, atol=1e-9)


def test_turning_stance_feet_stay_fixed_on_the_ground():
    """With the turn's yaw rate, a stance foot's trunk-frame velocity is that of a ground-fixed point,
    ``-(v + omega x r_k)``: fore-aft from the shortened strides, lateral from the sweep."""
    cfg = sim.SimRecordingConfig("c", "trot", stride=0.1, frequency=2.2, turn=0.4)
    duty = sim.GAITS["trot"][1]
    v = cfg.stride * cfg.frequency / duty
    omega = balance.turn_rate(SPEC, v, cfg.turn)
    sides = np.array([SPEC.side(leg) for leg in LEG_NAMES])
    x_hips = np.array([SPEC.leg_origin(leg)[0] for leg in LEG_NAMES])
    y_feet = sides * (SPEC.hip_y + SPEC.abd_len)
    offsets = np.zeros(4)
    dt = 1e-6
    for t in (0.02, 0.1, 0.2):  # inside the stance (duty / frequency = 0.25 s)
        x0, _, stance = sim._foot_targets(cfg, t, offsets, duty, sides)
        x1, _, _ = sim._foot_targets(cfg, t + dt, offsets, duty, sides)
        phase = (cfg.frequency * np.array([t, t + dt]))[:, None] + offsets
        y0, y1 = (balance.lateral_sweep(p, duty, cfg.frequency, omega, x_hips) for p in phase)
        assert stance.all()
        np.testing.assert_allclose((x1 - x0) / dt, -(v - omega * y_feet), rtol=1e-4)
        np.testing.assert_allclose((y1 - y0) / dt, -omega * x_hips, rtol=1e-4)
    # the swing returns the foot to where the next stance starts (continuous at both ends)
    edges = np.array([0.0, duty - 1e-9, duty, 1.0 - 1e-9])
    y = balance.lateral_sweep(edges[:, None] + np.zeros(4), duty, cfg.frequency, omega, x_hips)
    np.testing.assert_allclose(y[1], y[2], atol=1e-6)
    np.testing.assert_allclose(y[3], y[0], atol=1e-6)
    assert np.all(balance.lateral_sweep(np.linspace(0, 0.99, 7), duty, 2.0, 0.0, 0.19) == 0)


def test_a_turning_trot_tracks_its_yaw_rate_without_falling():
    """A short left circle of the default set: no fall, and the measured mean yaw rate is the strides' one (both
    averaged over the recording, its stand at the start included)."""
    cfg = {c.name: c for c in sim.DEFAULT_SIM_RECORDINGS}["concrete_left_circle"]
    meta = sim.simulate_recording(replace(cfg, duration=5.0), controller="balance").meta
    assert balance.turn_rate(SPEC, cfg.stride * cfg.frequency / sim.GAITS["trot"][1], cfg.turn) > 1.0  # radius ~0.3 m
    assert 0.2 < meta["standing"] < 0.3 and meta["turn_rate"] > 0.6  # seed 5: 1.26 s standing
    assert meta["falls"] == 0
    assert meta["yaw_rate"] == pytest.approx(meta["turn_rate"], rel=0.2)
    touch = np.array(meta["gait_touch_rate"])  # while walking: the stand's four feet down would pull it to 1
    assert 0.85 < touch[:2].mean() / touch[2:].mean() < 1.15  # front/hind balanced


@pytest.mark.parametrize("kw", [
    # uneven, soft, turning; 8 s: the stand, a start, speed changes, a stop (seed 5: the gait from 1.3 s to 7.0 s)
    {"gait": "trot", "roughness": 0.03, "softness": 0.05, "turn": 0.3, "friction": 0.4, "duration": 8.0},
    {"gait": "gallop", "frequency": 2.4},  # a chiral gait that changes lead halfway
    {"gait": "walk", "roughness": 0.03, "softness": 0.05, "friction": 0.6},  # 3-foot stances, footholds on stones
], ids=["trot-uneven-soft-turn", "gallop-lead-change", "walk-uneven-soft"])
def test_the_balance_controller_simulates_the_mirrored_recording(kw):
    """The controller's state (footholds, stance history) and its turn terms are mirror-equivariant: the mirror
    world gives rho_x(g) of the original's features and the mirrored labels."""
    from morphsym.experiments.contact.symmetry import contact_symmetry

    cfg = sim.SimRecordingConfig("a", **{"friction": 0.8, "stride": 0.08, "duration": 3.0, "seed": 5, **kw})
    a = sim.simulate_recording(cfg, controller="balance")
    b = sim.simulate_recording(replace(cfg, mirrored=True), controller="balance")
    sym = contact_symmetry("mini_cheetah")
    scale = np.abs(a.features).max(0) + 1e-6
    assert np.max(np.abs(sym.rep_x.apply(1, a.features) - b.features) / scale) < 1e-4
    assert np.array_equal(sym.label_map()[1][a.labels], b.labels)
    assert np.max(np.abs(a.features - b.features) / scale) > 0.1


def test_unknown_controller_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown leg controller"):
        sim.simulate_recording(sim.SimRecordingConfig("x", "trot", duration=1.0), controller="mpc")
    with pytest.raises(ValueError, match="unknown leg controller"):
        sim.generate_sim_dataset(tmp_path, configs=(sim.SimRecordingConfig("x", "trot", duration=1.0),),
                                 progress=False, controller="mpc")


def test_the_cache_key_follows_the_simulator_source(tmp_path, monkeypatch):
    cfgs = (sim.SimRecordingConfig("w", "walk"),)
    files = []
    for name in ("a.py", "b.py"):
        (tmp_path / name).write_text("x = 1\n")
        files.append(tmp_path / name)
    monkeypatch.setattr(sim, "SIMULATOR_SOURCES", tuple(files))
    key = sim._config_hash(cfgs, SPEC)
    assert sim._config_hash(cfgs, SPEC) == key
    files[1].write_text("x = 2\n")
    assert sim._config_hash(cfgs, SPEC) != key
    assert sim._config_hash(cfgs, SPEC, "balance") != sim._config_hash(cfgs, SPEC, "joint_pd")
