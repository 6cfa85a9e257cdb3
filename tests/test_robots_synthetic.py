"""Identification on generated URDFs whose symmetry group is known exactly."""

import numpy as np
import pytest

from morphsym.robots import NoSymmetryError, identify, load_robot, symmetrize, verify
from morphsym.robots import synthetic as syn


@pytest.fixture(scope="module")
def urdfs(tmp_path_factory):
    d = tmp_path_factory.mktemp("urdf")
    texts = {"biped": syn.biped(), "biped_cont": syn.biped(continuous=True), "biped_offset": syn.biped(0.3),
             "quad": syn.quadruped(), "quad_c2": syn.quadruped(front_back=False), "hand": syn.hand(),
             "hand_d3": syn.hand(mirror=True), "hexapod": syn.hexapod()}
    return {k: syn.write(v, d / f"{k}.urdf") for k, v in texts.items()}


def _pairs(sym, g):
    names = sym.joint_names
    perm, signs = sym.rep_TqQ.perms[sym.group.index(g)], sym.rep_TqQ.signs[sym.group.index(g)]
    return {names[i]: (names[perm[i]], int(signs[i])) for i in range(len(names))}


def test_biped_is_c2_with_left_right_swap(urdfs):
    sym = identify(load_robot(urdfs["biped"]))
    assert sym.group.name == "C2" and sym.group.names == ["e", "g_s"]
    pairs = _pairs(sym, "g_s")
    for side, other in (("l_", "r_"), ("r_", "l_")):
        for j in ("haa", "hfe", "kfe"):
            assert pairs[side + j][0] == other + j
    # roll axes are pseudo-vectors mirrored: x -> -x under det=-1 gives sign +1 for the mirrored (flipped) axis
    assert {s for _, s in pairs.values()} <= {1, -1}
    np.testing.assert_allclose(sym.base_matrix("g_s"), np.diag([1.0, -1.0, 1.0]))
    assert max(max(v) for v in sym.residuals.values()) < 1e-12


def test_signs_follow_world_axes(urdfs):
    """s_i = det(R) (R a_pi(i)) . a_i: the generator leaves the mass matrix exactly equivariant."""
    robot = load_robot(urdfs["biped"])
    sym = identify(robot)
    v = verify(robot, sym, n=6, seed=1)
    assert v.ok and v.max_residuals["mass_matrix"] < 1e-12
    bad = sym.rep_TqQ.signs.copy()
    bad[1, 2] *= -1
    bad[1, 5] *= -1  # a consistent but wrong C2 action: both knees flipped
    from morphsym.reps import Rep
    from morphsym.robots.symmetry import RobotSymmetry
    wrong = RobotSymmetry(sym.robot_name, sym.group, sym.joint_names, sym.rep_Q,
                          Rep(sym.group, perms=sym.rep_TqQ.perms, signs=bad), sym.rep_E3, sym.q0)
    v = verify(robot, wrong, n=6)
    assert v.failed == ["g_s"] and set(v.failing_joints["g_s"]) == {"l_kfe", "r_kfe"}


def test_quadruped_front_back_k4_and_c2(urdfs):
    k4 = identify(urdfs["quad"])
    assert k4.group.name == "K4" and set(k4.group.names) == {"e", "g_s", "g_t", "g_r"}
    pairs = _pairs(k4, "g_t")
    assert pairs["lf_kfe"] == ("lh_kfe", 1) and pairs["rh_hfe"][0] == "rf_hfe"
    assert _pairs(k4, "g_r")["lf_haa"][0] == "rh_haa"
    assert k4.rep_limbs is not None and len(k4.limb_names) == 4
    c2 = identify(urdfs["quad_c2"])
    assert c2.group.name == "C2"
    rejected = {c["name"]: c["reason"] for c in c2.candidates if not c["matched"]}
    assert "g_t" in rejected and rejected["g_t"]


def test_hand_c3_and_d3(urdfs):
    c3 = identify(load_robot(urdfs["hand"], floating_base=False))
    assert c3.group.name == "C3" and not c3.floating_base
    pairs = _pairs(c3, "g_r120")
    assert pairs["f1_j0"] == ("f0_j0", 1) and pairs["f0_j2"] == ("f2_j2", 1)
    R = c3.base_matrix("g_r120")
    np.testing.assert_allclose(R @ R @ R, np.eye(3), atol=1e-12)
    d3 = identify(load_robot(urdfs["hand_d3"], floating_base=False))
    assert d3.group.name == "D3" and len(d3.group) == 6 and not d3.group.is_abelian


def test_hexapod_d6_and_kinetic_only(urdfs):
    sym = identify(urdfs["hexapod"])
    assert sym.group.name == "D6" and len(sym.group) == 12
    kin = {c["name"] for c in sym.kinetic_only}
    assert "g_h" in kin  # vertical flip: kinetic-energy symmetry, broken by gravity
    assert all(np.allclose(sym.base_matrix(g)[:, 2], [0, 0, 1]) for g in sym.group)


def test_affine_action_needs_q0(urdfs):
    robot = load_robot(urdfs["biped_offset"])
    with pytest.raises(NoSymmetryError, match="no morphological symmetry") as exc:
        identify(robot, search_q0=False)
    # the hint names the configuration where the mirror matches, as a --q0 that works
    msg = str(exc.value)
    assert "g_s matches the kinematic tree at the mid-range configuration: try `--q0 " in msg
    hinted = np.array([float(x) for x in msg.split("--q0 ")[1].split("`")[0].split(",")])
    assert identify(robot, q0=hinted, search_q0=False).group.name == "C2"
    found = identify(robot)  # the reference-configuration search finds it by itself
    assert found.group.name == "C2" and found.reference == "mid-range"
    np.testing.assert_allclose(found.q0, hinted)
    q0 = np.zeros(robot.nq_j)
    q0[robot.joint_names.index("r_kfe")] = 0.3
    sym = identify(robot, q0=q0)
    assert sym.group.name == "C2"
    np.testing.assert_allclose(sym.act_q("g_s", q0), q0)
    q = robot.random_q_js(3, 0)
    np.testing.assert_allclose(sym.act_q("g_s", sym.act_q("g_s", q)), q, atol=1e-12)
    assert max(sym.residuals["mass_matrix"]) < 1e-12


def test_continuous_joints_separate_q_and_tq_reps(urdfs):
    robot = load_robot(urdfs["biped_cont"])
    assert robot.nq_j == robot.nv_j + 2
    sym = identify(robot)
    assert sym.rep_Q.dim == robot.nq_j and sym.rep_TqQ.dim == robot.nv_j
    q = robot.random_q_js(4, 2)
    gq = sym.act_q("g_s", q)
    c = robot.is_continuous.nonzero()[0]
    start = np.concatenate([[0], np.cumsum(robot.joint_nq)[:-1]])
    # a (cos, sin) pair stays on the unit circle
    for k in c:
        np.testing.assert_allclose(gq[:, start[k]] ** 2 + gq[:, start[k] + 1] ** 2, 1.0)
    assert max(max(v) for v in sym.residuals.values()) < 1e-12


def test_symmetrize_makes_an_approximate_symmetry_exact(urdfs, tmp_path):
    text = syn.quadruped().replace('<mass value="0.3"/>', '<mass value="0.31"/>', 1)  # one shank heavier
    robot = load_robot(syn.write(text, tmp_path / "quad_noisy.urdf"))
    sym = identify(robot)
    assert sym.group.name == "K4" and max(sym.residuals["mass_matrix"]) > 1e-6
    exact = symmetrize(robot, sym)
    v = verify(exact, sym, n=8, seed=3)
    assert v.max_residuals["mass_matrix"] < 1e-9 and v.max_residuals["centroidal_momentum"] < 1e-9
    assert exact.symmetry.group is sym.group


def test_symmetrized_feet_positions_are_equivariant(tmp_path):
    import pickle

    import pinocchio as pin

    text = syn.quadruped().replace('origin xyz="0.01 0.03 0"', 'origin xyz="0.013 0.03 0"', 1)
    robot = load_robot(syn.write(text, tmp_path / "quad_feet.urdf"))
    sym = identify(robot)
    exact = pickle.loads(pickle.dumps(symmetrize(robot, sym)))
    fids = [exact.model.getFrameId(n) for n in sym.limb_names]

    def feet(q):
        d = exact.model.createData()
        pin.framesForwardKinematics(exact.model, d, exact.full_q(q))
        return np.array([d.oMf[f].translation for f in fids])

    q = exact.random_q_js(1, 5)[0]
    for g in sym.group:
        expected = feet(q)[sym.rep_limbs.perms[g.index]] @ sym.base_matrix(g).T
        np.testing.assert_allclose(feet(sym.act_q(g, q)), expected, atol=1e-12)
