"""Joint origins that are conventions, not physics: a hinge is its axis line, a prismatic joint its direction.

A revolute joint's origin may sit anywhere on its axis (the child's frame shifted back by as much: the same
model), a massive prismatic joint's anywhere (its child's CoM places it). Matching tries the same points first and
these free origins when that finds no assignment; true non-symmetries whose joints share an axis line must still be
rejected (by the CoM test, or by the dynamics).
"""

from __future__ import annotations

import numpy as np
import pytest

from morphsym.robots import identify, load_robot, verify
from morphsym.robots import synthetic as syn
from morphsym.robots.matching import match_joints, q0_angles, reference_geometry
from morphsym.robots.spec import load_spec, save_spec
from morphsym.robots.synthetic import _Body, _inertia, _to_urdf

S = np.diag([1.0, -1.0, 1.0])  # g_s


def _pairs(sym, g="g_s"):
    names = sym.joint_names
    a = sym.group.index(g)
    perm, signs = sym.rep_TqQ.perms[a], sym.rep_TqQ.signs[a]
    return {names[i]: (names[perm[i]], int(signs[i])) for i in range(len(names))}


def _write(tmp_path, name, bodies, root=None):
    root = root or _Body("base", None, None, mass=3.0, com=np.array([0.0, 0, 0.05]),
                         inertia=_inertia(0.03, 0.02, 0.025))
    return syn.write(_to_urdf(name, root, bodies), tmp_path / f"{name}.urdf")


@pytest.mark.parametrize("offset", [0.019, 0.04, -0.063])
def test_head_pitch_origin_off_the_mid_plane_matches_by_its_axis_line(tmp_path, offset):
    """The humanoid case: head pitch about y with its origin 19-63 mm off the plane, the next joint back on it
    (was C1: 'no joint matches joint head_pitch_joint (position differs)')."""
    robot = load_robot(syn.write(syn.biped(head_offset=offset), tmp_path / "b.urdf"))
    sym = identify(robot)
    assert sym.group.name == "C2"
    pairs = _pairs(sym)
    # onto itself: pitch about the plane's normal keeps its sign, yaw and roll (axes in the plane) reverse
    assert pairs["head_pitch_joint"] == ("head_pitch_joint", 1)
    assert pairs["head_roll_joint"] == ("head_roll_joint", -1) and pairs["neck_yaw_joint"] == ("neck_yaw_joint", -1)
    assert pairs["l_hfe"] == ("r_hfe", 1) and pairs["r_kfe"] == ("l_kfe", 1)  # the legs still swap
    assert max(max(v) for v in sym.residuals.values()) < 1e-9
    assert verify(robot, sym, n=8).ok


def test_sliding_a_hinge_origin_along_its_axis_leaves_the_dynamics_unchanged(tmp_path):
    """What makes the axis-line rule sound: the offset model has the same mass matrix and momentum at every state,
    so the dynamics check (which uses only the model, the permutation and the signs) judges it as the plane one."""
    plane = load_robot(syn.write(syn.biped(head_offset=0.0), tmp_path / "a.urdf"))
    slid = load_robot(syn.write(syn.biped(head_offset=0.05), tmp_path / "b.urdf"))
    assert plane.joint_names == slid.joint_names
    q, v = plane.random_q_js(6, rng=1), plane.random_v_js(6, rng=2)
    for qt in plane.full_q(q):
        np.testing.assert_allclose(slid.mass_matrix(qt), plane.mass_matrix(qt), atol=1e-12)
    np.testing.assert_allclose(slid.centroidal_momentum(q, v), plane.centroidal_momentum(q, v), atol=1e-12)
    a, b = identify(plane), identify(slid)
    np.testing.assert_array_equal(a.rep_TqQ.perms, b.rep_TqQ.perms)
    np.testing.assert_array_equal(a.rep_TqQ.signs, b.rep_TqQ.signs)


def test_a_spec_of_the_offset_head_saves_and_loads_back(tmp_path):
    """Spec loading checks each element against the kinematic tree: with the same axis-line rule."""
    path = syn.write(syn.biped(head_offset=0.04), tmp_path / "b.urdf")
    sym = identify(path)
    loaded = load_spec(save_spec(sym, tmp_path / "b.yaml"))
    np.testing.assert_array_equal(loaded.rep_TqQ.perms, sym.rep_TqQ.perms)
    np.testing.assert_array_equal(loaded.rep_TqQ.signs, sym.rep_TqQ.signs)


def _flaps(a_y, b_y, a_com_y, b_com_y, b_inertia=None):
    """Two sibling hinges about y on the base, both on the line x = 0, z = 0.1 (origins at y = a_y, b_y)."""
    inertia = _inertia(2e-3, 1e-3, 2e-3)
    return [
        _Body("flap_a", "base", "flap_a_joint", "revolute", np.array([0, a_y, 0.1]), np.array([0, 1.0, 0]), 0.8,
              np.array([0.06, a_com_y, 0.1]), inertia, (-1.0, 1.0)),
        _Body("flap_b", "base", "flap_b_joint", "revolute", np.array([0, b_y, 0.1]), np.array([0, 1.0, 0]), 0.8,
              np.array([0.06, b_com_y, 0.1]), inertia if b_inertia is None else b_inertia, (-1.0, 1.0)),
    ]


def test_siblings_on_one_axis_line_pair_by_their_bodies(tmp_path):
    """Both origins on the +y side of the plane, the bodies mirror images: g_s swaps the two hinges (the joint at
    the mirrored point would be the other one's own line point, and its body is on the wrong side)."""
    sym = identify(_write(tmp_path, "flaps", _flaps(0.05, 0.02, 0.1, -0.1)))
    assert sym.group.name == "C2"
    assert _pairs(sym) == {"flap_a_joint": ("flap_b_joint", 1), "flap_b_joint": ("flap_a_joint", 1)}


def test_joints_on_one_axis_line_with_unmirrored_bodies_are_rejected(tmp_path):
    """A true non-symmetry: both hinges on one line, both bodies on the +y side. The line test passes (every hinge
    is some hinge's image on the line), the CoM test rejects g_s."""
    robot = load_robot(_write(tmp_path, "flaps_one_side", _flaps(0.05, 0.15, 0.08, 0.2)))
    sym = identify(robot, allow_trivial=True)
    assert sym.group.name == "C1"
    reason = next(c["reason"] for c in sym.candidates if c["name"] == "g_s")
    assert "CoM differs" in reason, reason
    geo = reference_geometry(robot)
    assert match_joints(geo, S, q0_angles(robot, None))[0] is None


def test_joints_on_one_axis_line_with_unlike_inertias_fail_the_dynamics(tmp_path):
    """Lines, masses and CoMs all mirrored, the inertias not (which the tree match only ranks by): the tree
    matches with free origins, and the dynamics check rejects the action."""
    flat = _inertia(0.12, 0.1, 0.03)
    robot = load_robot(_write(tmp_path, "flaps_inertia", _flaps(0.05, 0.02, 0.1, -0.1, b_inertia=flat)))
    geo = reference_geometry(robot)
    assert match_joints(geo, S, q0_angles(robot, None))[0] is not None
    sym = identify(robot, allow_trivial=True)
    assert sym.group.name == "C1"
    g_s = next(c for c in sym.candidates if c["name"] == "g_s")
    assert g_s["matched"] and max(g_s["residuals"].values()) > 0.2


def _gripper(left_y, right_y):
    """Two prismatic fingers (axes +y and -y) with mirrored bodies at y = +-0.06; origins at left_y, right_y."""
    return [
        _Body("left_finger", "base", "left_finger_joint", "prismatic", np.array([0, left_y, 0.1]),
              np.array([0, 1.0, 0]), 0.1, np.array([0.01, 0.06, 0.12]), _inertia(1e-4, 5e-5, 1e-4, 1e-5, 0, 0),
              (0.0, 0.04)),
        _Body("right_finger", "base", "right_finger_joint", "prismatic", np.array([0, right_y, 0.1]),
              np.array([0, -1.0, 0]), 0.1, np.array([0.01, -0.06, 0.12]), _inertia(1e-4, 5e-5, 1e-4, -1e-5, 0, 0),
              (0.0, 0.04)),
    ]


def test_prismatic_origins_are_free_when_the_child_has_mass(tmp_path):
    """A gripper whose finger joints start at different points (left at the centre, right 50 mm out): the bodies
    are mirror images, so g_s swaps the fingers (sign +1: prismatic)."""
    sym = identify(_write(tmp_path, "gripper", _gripper(0.0, -0.05)))
    assert sym.group.name == "C2"
    assert _pairs(sym) == {"left_finger_joint": ("right_finger_joint", 1),
                           "right_finger_joint": ("left_finger_joint", 1)}


def test_prismatic_bodies_that_are_not_mirrored_are_rejected(tmp_path):
    bodies = _gripper(0.0, -0.05)
    bodies[1].com = np.array([0.01, -0.02, 0.12])  # the right finger's body 40 mm closer to the plane
    sym = identify(_write(tmp_path, "gripper_bad", bodies), allow_trivial=True)
    assert sym.group.name == "C1"
    assert "CoM differs" in next(c["reason"] for c in sym.candidates if c["name"] == "g_s")


def test_point_matches_come_first(tmp_path):
    """Where the points match, the assignment is the point one (the free-origin stage never runs): each leg
    joint of the biped maps to its mirror partner, not to the other joint of its axis line."""
    robot = load_robot(syn.write(syn.biped(), tmp_path / "b.urdf"))
    geo = reference_geometry(robot)
    perm, _, _ = match_joints(geo, S, q0_angles(robot, None))
    names = robot.joint_names
    assert all(names[perm[i]] == ("r_" if n.startswith("l_") else "l_") + n[2:] for i, n in enumerate(names))


def _spider(n: int, slide: float, phase_deg: float):
    """``n`` legs at ``phase_deg + 360 k / n`` deg (a yaw joint, then two pitch joints about the tangent), each leg
    symmetric about its own vertical plane, the pitch joints' origins slid ``slide`` along their axes."""
    from morphsym.robots.synthetic import _copy_chain, _rz

    leg = [_Body("l0", "ROOT", "j0", "revolute", np.array([0.3, 0, 0]), np.array([0, 0, 1.0]), 0.2,
                 np.array([0.33, 0, 0]), _inertia(1e-4, 3e-4, 3e-4), (-0.5, 0.5)),
           _Body("l1", "l0", "j1", "revolute", np.array([0.38, slide, 0]), np.array([0, 1.0, 0]), 0.3,
                 np.array([0.42, 0, -0.02]), _inertia(1e-4, 6e-4, 6e-4), (-1.0, 1.0)),
           _Body("l2", "l1", "j2", "revolute", np.array([0.46, -slide, -0.05]), np.array([0, 1.0, 0]), 0.15,
                 np.array([0.5, 0, -0.08]), _inertia(1e-4, 3e-4, 3e-4), (-1.0, 1.0))]
    bodies = []
    for k in range(n):
        bodies += _copy_chain(leg, _rz(phase_deg + 360.0 * k / n), f"leg{k}_", "base")
    root = _Body("base", None, None, mass=3.0, com=np.zeros(3), inertia=_inertia(0.05, 0.05, 0.09))
    return root, bodies


@pytest.mark.parametrize("n", [5, 7])
def test_radial_robot_with_slid_hinge_origins_keeps_its_mirror_planes(tmp_path, n):
    """Candidate mirror planes come from the joints' rings; with the pitch origins slid along their (tangential)
    axes the origins' rings are no longer mirror-symmetric, their feet on the axis lines are: D_n, not C_n."""
    root, bodies = _spider(n, 0.03, phase_deg=10.0)  # no leg on a base plane: the mirrors come from the rings
    sym = identify(_write(tmp_path, f"spider{n}", bodies, root=root))
    assert sym.group.name == f"D{n}" and len(sym.group) == 2 * n
    root, bodies = _spider(n, 0.0, phase_deg=10.0)
    assert identify(_write(tmp_path, f"spider{n}_plain", bodies, root=root)).group.name == f"D{n}"


def test_symmetrize_moves_a_slid_hinge_onto_its_orbit_average(tmp_path):
    """symmetrize averages the matched origins (points of one axis line average to a point on it): the head pitch
    lands on the mid-plane and the symmetrized model verifies exactly."""
    from morphsym.robots import symmetrize

    robot = load_robot(syn.write(syn.biped(head_offset=0.04), tmp_path / "b.urdf"))
    sym = identify(robot)
    exact = symmetrize(robot, sym)
    k = robot.joint_names.index("head_pitch_joint")
    assert abs(reference_geometry(exact, sym.q0).pos[k, 1]) < 1e-12
    assert max(max(v) for v in verify(exact, sym, n=8).residuals.values()) < 1e-12
