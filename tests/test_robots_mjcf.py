"""MJCF models: Pinocchio built from MuJoCo's compiled model matches MuJoCo's own kinematics and dynamics."""

from __future__ import annotations

import os

import mujoco  # core dependencies: a broken install fails here instead of skipping
import numpy as np
import pinocchio as pin
import pytest

from morphsym.cli.main import main
from morphsym.io import FileInputError
from morphsym.robots import identify, load_robot
from morphsym.robots.mjcf import MJCFError, mass_matrix_residual, root_element, to_mujoco_qpos

#: a floating robot exercising <default> classes, childclass, <include>, geom-derived inertia (no <inertial>),
#: armature, a joint ref, a slide joint and a body with two joints at an off-origin anchor
MAIN = """<?xml version="1.0"?>
<!-- a comment before the root -->
<mujoco model="featured">
  <compiler angle="degree"/>
  <default>
    <joint damping="0.1" armature="0.02"/>
    <default class="leg"><joint range="-40 40" armature="0.05"/><geom density="800"/></default>
  </default>
  <worldbody>
    <body name="torso" pos="0 0 0.5" euler="0 0 10">
      <freejoint name="root"/>
      <geom type="box" size="0.2 0.1 0.05"/>
      <include file="legs.xml"/>
      <body name="tail" pos="-0.25 0 0">
        <joint name="tail_slide" type="slide" axis="1 0 0" range="-0.05 0.05"/>
        <geom type="capsule" fromto="0 0 0 -0.1 0 0" size="0.01"/>
      </body>
    </body>
    <body name="prop" pos="2 0 0"><freejoint/><geom type="sphere" size="0.05"/></body>
  </worldbody>
</mujoco>
"""
LEGS = """<mujoco>
  <body name="leg_l" pos="0.1 0.1 0" childclass="leg">
    <joint name="hip_l_x" axis="1 0 0" pos="0 0.01 0"/>
    <joint name="hip_l_y" axis="0 1 0" pos="0 0.01 0" ref="15"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02"/>
    <body name="shin_l" pos="0 0 -0.2" euler="20 0 0">
      <joint name="knee_l" axis="0 1 1"/>
      <geom type="capsule" fromto="0 0 0 0.05 0 -0.2" size="0.015"/>
    </body>
  </body>
  <body name="leg_r" pos="0.1 -0.1 0" childclass="leg">
    <joint name="hip_r_x" axis="1 0 0"/>
    <geom type="box" size="0.02 0.03 0.1" pos="0 0 -0.1"/>
  </body>
</mujoco>
"""


@pytest.fixture()
def featured(tmp_path):
    (tmp_path / "legs.xml").write_text(LEGS)
    path = tmp_path / "featured.xml"
    path.write_text(MAIN)
    with pytest.warns(UserWarning, match="prop"):
        robot = load_robot(path)
    return robot, mujoco.MjModel.from_xml_path(str(path))


def test_featured_model_matches_mujoco_kinematics_and_dynamics(featured):
    robot, mj = featured
    assert robot.floating_base and robot.joint_names == ["hip_l_x", "hip_l_y", "knee_l", "hip_r_x", "tail_slide"]
    m = robot.model
    assert m.armature[6:].tolist() == pytest.approx([0.05, 0.05, 0.05, 0.05, 0.02])
    # the ref shifts the coordinate: Pinocchio q = qpos - ref, and the range with it
    lo, hi = robot.position_limits
    assert lo[1] == pytest.approx(np.radians(-40 - 15)) and hi[1] == pytest.approx(np.radians(40 - 15))
    assert lo[2] == pytest.approx(np.radians(-40))  # the childclass reaches the nested body's joint
    assert (lo[4], hi[4]) == pytest.approx((-0.05, 0.05))  # slide: metres, not converted by angle="degree"
    d = mujoco.MjData(mj)
    rng = np.random.default_rng(3)
    for _ in range(3):
        quat = rng.normal(size=4)
        base = np.concatenate([rng.normal(size=3), quat / np.linalg.norm(quat)])
        q = robot.full_q(robot.random_q_js(1, rng)[0], base)
        d.qpos[:] = to_mujoco_qpos(robot, q)
        mujoco.mj_forward(mj, d)
        pin.forwardKinematics(m, robot.data, q)
        pin.updateFramePlacements(m, robot.data)
        for body in ("torso", "leg_l", "shin_l", "leg_r", "tail"):
            i = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, body)
            M = robot.data.oMf[m.getFrameId(body)]
            assert np.allclose(M.translation, d.xpos[i], atol=1e-12)
            assert np.allclose(M.rotation, d.xmat[i].reshape(3, 3), atol=1e-12)
        # centre of mass of the robot's tree (MuJoCo: subtree of the torso; geom-derived masses)
        torso = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, "torso")
        assert np.allclose(pin.centerOfMass(m, robot.data, q), d.subtree_com[torso], atol=1e-12)
        # kinetic energy 1/2 v^T M v (MuJoCo's M includes the armature) at a random velocity
        v = rng.normal(size=m.nv)
        qvel = np.zeros(mj.nv)
        R = pin.Quaternion(base[6], *base[3:6]).matrix()
        qvel[:3], qvel[3:6] = R @ v[:3], v[3:6]  # MuJoCo: world-frame linear, body-frame angular velocity
        qvel[robot.mjcf_dof_adr] = v[6:]
        d.qvel[:] = qvel
        mujoco.mj_forward(mj, d)
        e_mj = 0.5 * qvel @ _full_m(mj, d) @ qvel
        e_pin = 0.5 * v @ robot.mass_matrix(q) @ v
        assert e_pin == pytest.approx(e_mj, rel=1e-10)
    assert mass_matrix_residual(robot, n=4) < 1e-10


def _full_m(mj, d):
    M = np.zeros((mj.nv, mj.nv))
    mujoco.mj_fullM(mj, d, M)
    return M


def test_geom_derived_inertia_is_muJoCos_compiled_value(featured):
    robot, mj = featured
    i = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, "leg_r")  # box 0.04 x 0.06 x 0.2 of density 800
    mass = 800 * 0.04 * 0.06 * 0.2
    assert mj.body_mass[i] == pytest.approx(mass)
    Y = robot.model.inertias[robot.model.getJointId("hip_r_x")]
    assert Y.mass == pytest.approx(mass)
    ixx = mass / 12 * (0.06**2 + 0.2**2)  # about the box centre, from the formula
    assert Y.inertia[0, 0] == pytest.approx(ixx)


def test_detection_is_by_content_not_extension(tmp_path):
    from morphsym.experiments.contact.quadruped import quadruped_mjcf, quadruped_urdf

    (tmp_path / "mjcf_named.urdf").write_text(quadruped_mjcf())
    (tmp_path / "urdf_named.xml").write_text(quadruped_urdf())
    a, b = load_robot(tmp_path / "mjcf_named.urdf"), load_robot(tmp_path / "urdf_named.xml")
    assert getattr(a, "mjmodel", None) is not None and getattr(b, "mjmodel", None) is None
    assert root_element('<?xml version="1.0"?><!-- <robot> --><mujoco/>') == "mujoco"


def test_mjcf_and_urdf_of_the_bundled_quadruped_identify_the_same_symmetry(tmp_path):
    from morphsym.experiments.contact.quadruped import quadruped_mjcf, quadruped_urdf

    (tmp_path / "q.xml").write_text(quadruped_mjcf())
    (tmp_path / "q.urdf").write_text(quadruped_urdf())
    ra, rb = load_robot(tmp_path / "q.xml"), load_robot(tmp_path / "q.urdf")
    sa, sb = identify(ra), identify(rb)
    assert sorted(ra.joint_names) == sorted(rb.joint_names)
    assert sa.group.name == sb.group.name == "K4" and sorted(sa.group.names) == sorted(sb.group.names)
    to_b = np.array([rb.joint_names.index(n) for n in ra.joint_names])  # index in b of a's joint k
    for g in sa.group.names:
        R_a, R_b = sa.base_matrix(g), sb.base_matrix(g)
        assert np.allclose(R_a, R_b)
        ia, ib = sa.group.index(g), sb.group.index(g)
        for k in range(len(ra.joint_names)):  # (g.q)[k] = s_k q[perm_k], joints compared by name
            src_a = ra.joint_names[sa.rep_TqQ.perms[ia][k]]
            src_b = rb.joint_names[sb.rep_TqQ.perms[ib][to_b[k]]]
            assert src_a == src_b and sa.rep_TqQ.signs[ia][k] == sb.rep_TqQ.signs[ib][to_b[k]]
    # the MJCF adds an armature of 0.01 per joint, the URDF has none: both are exactly symmetric
    assert max(max(v) for v in sa.residuals.values()) < 1e-9
    assert max(max(v) for v in sb.residuals.values()) < 1e-9


@pytest.mark.parametrize("body, message", [
    ('<body><joint type="ball"/><geom size=".1"/></body>', "ball joints are not supported"),
    ('<body><freejoint/><geom size=".1"/><body><freejoint/><geom size=".1"/></body></body>',
     "cannot compile.*free joint"),
    ('<body><geom size=".1"/></body>', "no movable joints"),
    ('<body><joint type="hinge" axis="0 0 1"/><geom size=".1"/></body>'
     '<body><joint type="hinge" axis="0 0 1"/><geom size=".1"/></body>', "ambiguous robot"),
    ('<body><joint type="hinge" axis="0 0 1"/><geom size=".1" type="unknown_shape"/></body>', "cannot compile"),
    ('<body><joint type="hinge"/><geom size=".1"></body>', "not well-formed"),
])
def test_bad_mjcf_fails_with_one_named_line(tmp_path, body, message):
    path = tmp_path / "bad.xml"
    path.write_text(f"<mujoco><worldbody>{body}</worldbody></mujoco>")
    with pytest.raises(MJCFError, match=message) as exc:
        load_robot(path)
    assert "\n" not in str(exc.value)


def test_include_must_be_a_regular_file(tmp_path):
    (tmp_path / "legs.xml").mkdir()
    (tmp_path / "m.xml").write_text(MAIN)
    with pytest.raises((IsADirectoryError, FileInputError), match="legs.xml"):
        load_robot(tmp_path / "m.xml")
    if hasattr(os, "mkfifo"):
        (tmp_path / "legs.xml").rmdir()
        os.mkfifo(tmp_path / "legs.xml")
        with pytest.raises(FileInputError, match="FIFO"):
            load_robot(tmp_path / "m.xml")


def test_mjcf_through_the_cli(tmp_path, capsys):
    from morphsym.experiments.contact.quadruped import quadruped_mjcf

    (tmp_path / "q.xml").write_text(quadruped_mjcf())
    assert main(["identify", str(tmp_path / "q.xml"), "--samples", "4"]) == 0
    assert "group K4" in capsys.readouterr().out
    (tmp_path / "bad.xml").write_text('<mujoco><worldbody><body><joint type="ball"/><geom size=".1"/></body>'
                                      '</worldbody></mujoco>')
    assert main(["identify", str(tmp_path / "bad.xml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error:") and "ball joints" in err and "Traceback" not in err
