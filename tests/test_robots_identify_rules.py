"""Identification's rules, each checked against an independent computation or a robot built to break it.

* the sign rule s_i = det(R) (R a_pi(i)) . a_i (revolute) and (R a_pi(i)) . a_i (prismatic), with world axes
  taken from Pinocchio's joint Jacobians (not from identification's own geometry code);
* a tree whose joints coincide geometrically but whose parent map does not commute is refused *for that
  reason*;
* a candidate over the threshold is never reported, not even as a kinetic-energy-only symmetry.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from morphsym.robots import NoSymmetryError, identify, load_robot, verify
from morphsym.robots import synthetic as syn
from morphsym.robots.identification import evaluate_candidates


def _world_axes(robot) -> tuple[np.ndarray, np.ndarray]:
    """(axes (nv, 3), prismatic (nv,)) at the neutral configuration, from Pinocchio's world-aligned Jacobians."""
    model, data = robot.model, robot.model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    axes, prismatic = [], []
    for j in robot.joint_ids:
        col = pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED)[:, model.joints[j].idx_v]
        is_p = np.linalg.norm(col[3:]) < 1e-9  # a prismatic joint's column has no angular part
        a = col[:3] if is_p else col[3:]
        axes.append(a / np.linalg.norm(a))
        prismatic.append(is_p)
    return np.array(axes), np.array(prismatic)


def _expected_signs(robot, sym, g) -> np.ndarray:
    a, prismatic = _world_axes(robot)
    R = sym.base_matrix(g)
    perm = sym.rep_TqQ.perms[sym.group.index(g)]
    dots = np.einsum("ij,ij->i", a[perm] @ R.T, a)
    assert np.allclose(np.abs(dots), 1), "mapped axes must be parallel"
    return np.where(prismatic, 1.0, np.linalg.det(R)) * np.sign(dots)


def _prismatic_knees(text: str) -> str:
    """The synthetic biped with both knees made prismatic joints along their (world y) axis, limits +-5 cm."""
    root = ET.fromstring(text)
    for j in root.iter("joint"):
        if j.get("name") in ("l_kfe", "r_kfe"):
            j.set("type", "prismatic")
            lim = j.find("limit")
            lim.set("lower", "-0.05")
            lim.set("upper", "0.05")
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("variant", ["revolute", "prismatic"])
def test_signs_follow_the_world_axis_rule(tmp_path, variant):
    text = syn.biped() if variant == "revolute" else _prismatic_knees(syn.biped())
    robot = load_robot(syn.write(text, tmp_path / f"{variant}.urdf"))
    sym = identify(robot)
    assert sym.group.name == "C2"
    signs = sym.rep_TqQ.signs[sym.group.index("g_s")]
    np.testing.assert_array_equal(signs, _expected_signs(robot, sym, "g_s"))
    knees = [robot.joint_names.index(n) for n in ("l_kfe", "r_kfe")]
    # y-axis joints mirrored by y -> -y: a revolute knee keeps its sign (+1), a prismatic one flips (-1)
    assert signs[knees].tolist() == ([1, 1] if variant == "revolute" else [-1, -1])
    assert max(sym.residuals["mass_matrix"]) < 1e-12  # the dynamics agree: the action is exact
    if variant == "prismatic":  # the revolute rule applied to the prismatic knees breaks the dynamics
        from morphsym.reps import Rep
        from morphsym.robots.symmetry import RobotSymmetry

        bad = sym.rep_TqQ.signs.copy()
        bad[1, knees] *= -1
        wrong = RobotSymmetry(sym.robot_name, sym.group, sym.joint_names, Rep(sym.group, perms=sym.rep_Q.perms,
                              signs=bad), Rep(sym.group, perms=sym.rep_TqQ.perms, signs=bad), sym.rep_E3, sym.q0)
        v = verify(robot, wrong, n=6)
        assert v.failed == ["g_s"] and set(v.failing_joints["g_s"]) == {"l_kfe", "r_kfe"}


def _rewired_biped() -> str:
    """The synthetic biped with the right shank hung from the right hip link instead of the right thigh.

    The shank keeps its world placement (the thigh joint's origin is added to its own), so every joint
    position, axis, mass and CoM still mirrors the left leg's; only the parent map differs.
    """
    root = ET.fromstring(syn.biped())
    joints = {j.get("name"): j for j in root.iter("joint")}
    thigh_xyz = np.array(joints["r_hfe"].find("origin").get("xyz").split(), float)
    knee = joints["r_kfe"]
    knee.find("parent").set("link", joints["r_hfe"].find("parent").get("link"))
    o = knee.find("origin")
    o.set("xyz", " ".join(repr(float(v)) for v in np.array(o.get("xyz").split(), float) + thigh_xyz))
    return ET.tostring(root, encoding="unicode")


def test_a_tree_whose_parent_map_does_not_commute_is_refused_for_that_reason(tmp_path):
    robot = load_robot(syn.write(_rewired_biped(), tmp_path / "rewired.urdf"))
    reasons = {c.name: c.reason for c in evaluate_candidates(robot, n_samples=2)}
    assert re.search(r"parent map does not commute at joint [lr]_kfe", reasons["g_s"]), reasons["g_s"]
    with pytest.raises(NoSymmetryError, match="no morphological symmetry"):
        identify(robot, n_samples=4)


def _hexapod_with_a_raised_body_com(dz: float) -> str:
    """The synthetic hexapod with its body's CoM moved up by dz: the vertical flip still matches the tree but is
    no longer a kinetic-energy symmetry (the body's CoM is not mapped onto itself)."""
    root = ET.fromstring(syn.hexapod())
    body = next(link for link in root.iter("link") if link.get("name") == "body")
    body.find("inertial").find("origin").set("xyz", f"0 0 {dz!r}")
    return ET.tostring(root, encoding="unicode")


def test_kinetic_only_candidates_respect_the_threshold(tmp_path):
    robot = load_robot(syn.write(_hexapod_with_a_raised_body_com(0.01), tmp_path / "hexapod.urdf"))
    flip = next(c for c in evaluate_candidates(robot, n_samples=4) if c.name == "g_h")
    assert flip.matched and flip.residual > 1e-6
    loose = identify(robot, n_samples=4, threshold=2 * flip.residual)
    assert "g_h" in {c["name"] for c in loose.kinetic_only}
    strict = identify(robot, n_samples=4, threshold=flip.residual / 2)
    assert strict.group.name == "D6"  # the proper elements are exact: unaffected by the CoM height
    assert "g_h" not in {c["name"] for c in strict.kinetic_only}
    assert all(max(c["residuals"].values()) <= flip.residual / 2 for c in strict.kinetic_only)
