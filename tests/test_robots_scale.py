"""Identification at scale: radial robots of any n, closure without dense tensors, linear-cost dynamics.

Expected values are independent of the code under test: the radial robot's group is D_n by construction
(synthetic.radial copies one mirror-symmetric leg by rotations of 360/n), dynamics are compared with Pinocchio's
``crba`` / ``computeCentroidalMomentum``, and closures with direct compositions of the signed permutations.
"""

import numpy as np
import pinocchio as pin
import pytest

from morphsym.groups import closure, from_generators
from morphsym.robots import identify, load_robot, verify
from morphsym.robots import synthetic as syn
from morphsym.robots.identification import MAX_VERIFIED_ELEMENTS, SAMPLED_ELEMENTS, element_name


def _radial(tmp_path, n, **kw):
    return load_robot(syn.write(syn.radial(n, **kw), tmp_path / f"radial{n}.urdf"))


@pytest.fixture(scope="module")
def radial50(tmp_path_factory):
    robot = load_robot(syn.write(syn.radial(50), tmp_path_factory.mktemp("r") / "radial50.urdf"))
    return robot, identify(robot)


@pytest.mark.parametrize("n", [5, 7, 8, 12])
def test_radial_robot_is_dihedral_of_its_leg_count(tmp_path, n):
    sym = identify(_radial(tmp_path, n))
    assert sym.group.name == f"D{n}" and len(sym.group) == 2 * n
    R = sym.base_matrix(element_name(np.array([[np.cos(2 * np.pi / n), -np.sin(2 * np.pi / n), 0],
                                                [np.sin(2 * np.pi / n), np.cos(2 * np.pi / n), 0], [0, 0, 1]])))
    np.testing.assert_allclose(np.linalg.matrix_power(R, n), np.eye(3), atol=1e-9)
    assert max(max(v) for v in sym.residuals.values()) < 1e-9
    assert sym.verified_elements is None  # small group: every element verified


def test_fifty_legs_give_d50_not_a_subgroup(radial50):
    """The old fixed list of rotation orders (2..8) found only D10 here, silently."""
    robot, sym = radial50
    assert sym.group.name == "D50" and len(sym.group) == 100
    assert "g_r7.2" in sym.group.names  # the 360/50 rotation, named by its angle
    assert len(sym.verified_elements) == SAMPLED_ELEMENTS and len(sym.group) > MAX_VERIFIED_ELEMENTS
    res = np.array(sym.residuals["mass_matrix"])
    checked = [sym.group.index(g) for g in sym.verified_elements]
    assert np.all(res[checked] < 1e-9) and np.isnan(np.delete(res, checked)).all()
    gen_names = {g.name for g in sym.group.generators}
    assert gen_names <= set(sym.verified_elements)
    v = verify(robot, sym, n=4)  # bounded too, and passes
    assert v.ok and v.verified_elements is not None and v.max_residuals["mass_matrix"] < 1e-9
    assert "data" not in robot.__dict__  # no pin.Data (four nv^3 tensors) was created


def test_spec_round_trip_of_a_large_group(radial50, tmp_path):
    from morphsym.robots.spec import load_spec, save_spec

    robot, sym = radial50
    path = save_spec(sym, tmp_path / "r50.json")
    text = path.read_text()
    assert "NaN" not in text  # unverified elements are null, the file is valid JSON
    back = load_spec(path, robot, n=2)
    assert back.group.name == "D50" and np.array_equal(back.rep_TqQ.perms, sym.rep_TqQ.perms)


def test_one_different_leg_gives_the_mirror_through_it(tmp_path):
    # leg 1 sits at 60 deg: its mirror plane is none of the base planes, so it must come from the geometry
    sym = identify(_radial(tmp_path, 6, odd_leg=1))
    assert sym.group.name == "C2"
    R = sym.base_matrix(sym.group.names[1])
    leg1 = np.array([np.cos(np.pi / 3), np.sin(np.pi / 3), 0.0])
    np.testing.assert_allclose(R @ leg1, leg1, atol=1e-9)
    assert np.linalg.det(R) < 0


def test_phase_offset_legs_still_give_dn(tmp_path):
    sym = identify(_radial(tmp_path, 7, phase_deg=10.0))
    assert sym.group.name == "D7" and len(sym.group) == 14


def test_closure_of_large_signed_permutations_is_compact():
    n, k = 200, 3  # D200 on 600 coordinates: the dense realization would be 400 x 600 x 600
    rot = np.roll(np.arange(n * k).reshape(n, k), 1, axis=0).ravel()
    refl = (-np.arange(n)[:, None] % n * k + np.arange(k)[None]).ravel()
    gens = [(rot, np.ones(n * k, int)), (refl, -np.ones(n * k, int))]
    C = closure(gens, ["r", "s"])
    assert len(C.group) == 2 * n and C.group.name == "D200"
    assert from_generators(gens, ["r", "s"]).realization is None
    rng = np.random.default_rng(0)
    for a, b in rng.integers(0, 2 * n, size=(20, 2)):
        ab = C.group.table[a, b]  # (a b): perm_b[perm_a], signs_a * signs_b[perm_a]
        assert np.array_equal(C.perms[ab], C.perms[b][C.perms[a]])
        assert np.array_equal(C.signs[ab], C.signs[a] * C.signs[b][C.perms[a]])
    assert C.index_of(np.zeros((0, 0)), rot, np.ones(n * k)) == C.group.generator_indices[0]


def _pin_dynamics(robot, q, v):
    d = robot.model.createData()
    M = pin.crba(robot.model, d, q)
    h = pin.computeCentroidalMomentum(robot.model, d, q, v)
    return np.triu(M) + np.triu(M, 1).T, np.concatenate([h.linear, h.angular])


@pytest.mark.parametrize("which", ["solo", "trifinger", "biped_cont", "radial5"])
def test_numpy_dynamics_match_pinocchio(tmp_path, which):
    if which == "biped_cont":
        robot = load_robot(syn.write(syn.biped(continuous=True), tmp_path / "b.urdf"))
    elif which == "radial5":
        robot = _radial(tmp_path, 5)
    else:
        robot = load_robot(which)
    rng = np.random.default_rng(1)
    q_js = robot.random_q_js(3, rng)
    if robot.floating_base:
        quat = rng.normal(size=(3, 4))
        q = robot.full_q(q_js, np.concatenate([rng.normal(size=(3, 3)), quat / np.linalg.norm(quat, axis=1,
                                                                                             keepdims=True)], 1))
    else:
        q = q_js
    v = rng.normal(size=(3, robot.model.nv))
    M, h = robot.kinematics.dynamics(q, v)
    for t in range(3):
        Mp, hp = _pin_dynamics(robot, q[t], v[t])
        np.testing.assert_allclose(M.dense()[t], Mp, atol=1e-10 * np.abs(Mp).max())
        np.testing.assert_allclose(h[t], hp, atol=1e-10 * np.abs(hp).max())


def test_sparse_residuals_match_the_dense_formula():
    """M(g.q) vs T M(q) T^T on the sparsity pattern equals the dense Frobenius residual, also for permutations
    that move entries out of the pattern (a wrong action)."""
    from morphsym.robots.verification import _act_states, dynamics_residuals, expand_joint_action, sample_states

    robot = load_robot("solo")
    S = sample_states(robot, 3, 0)
    q0 = robot.neutral_q()
    rng = np.random.default_rng(2)
    R = np.diag([1.0, -1, 1])
    for perm, signs in [(np.arange(12), np.ones(12, int)), (rng.permutation(12), rng.choice([-1, 1], 12))]:
        T = np.zeros((18, 18))
        T[:3, :3], T[3:6, 3:6] = R, -R
        T[6 + np.arange(12), 6 + perm] = signs
        pq, sq = expand_joint_action(robot, perm, signs)
        gq, gv = _act_states(robot, R, pq, sq, perm, signs, q0, S.q, S.v)
        err = ref = 0.0
        for t in range(3):
            M, _ = _pin_dynamics(robot, S.q[t], S.v[t])
            gM, _ = _pin_dynamics(robot, gq[t], gv[t])
            err += np.sum((gM - T @ M @ T.T) ** 2)
            ref += np.sum(M ** 2)
        r = dynamics_residuals(robot, R, perm, signs, q0, samples=S)
        np.testing.assert_allclose(r["mass_matrix"], np.sqrt(err / ref), rtol=1e-9, atol=1e-14)
