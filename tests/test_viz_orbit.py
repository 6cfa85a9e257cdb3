"""Orbit render: the configurations drawn are g.q (eq. 6), the PNG is written, the Cayley diagram is a group's."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from image_checks import assert_png

from morphsym import robots
from morphsym.groups import cyclic, dihedral, klein4
from morphsym.robots.library import resolve
from morphsym.viz.cayley import cayley_edges, cayley_layout, draw_cayley
from morphsym.viz.geometry import decimate, load_geometry, visual_model_from_urdf
from morphsym.viz.orbit import OrbitError, orbit_configurations, sample_configuration, symmetry_elements_geometry
from morphsym.viz.render import render_orbit
from morphsym.viz.show import ConfigError, resolve_configuration


@pytest.fixture(scope="module")
def solo(hand_made_solo):
    return hand_made_solo


def _joint_positions(model, q):
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return np.array([data.oMi[j].translation for j in range(2, model.njoints)])


def test_orbit_configurations_are_g_dot_q(solo):
    model, sym = solo.model, solo.symmetry
    q, v = sample_configuration(model, 7, np.random.default_rng(3))
    configs = orbit_configurations(model, sym, q, v)
    assert [c.element.index for c in configs] == list(range(len(sym.group)))
    RB = pin.Quaternion(q[3:7]).toRotationMatrix()
    P0 = _joint_positions(model, configs[0].q)
    for c in configs:
        R = sym.rep_E3.matrix(c.element)
        np.testing.assert_allclose(c.q[7:], sym.act_q(c.element, q[7:]), atol=1e-12)
        np.testing.assert_allclose(c.v[6:], sym.act_v(c.element, v[6:]), atol=1e-12)
        np.testing.assert_allclose(c.q[:3], R @ q[:3], atol=1e-12)
        RB_g = pin.Quaternion(c.q[3:7]).toRotationMatrix()
        np.testing.assert_allclose(RB_g, R @ RB @ R.T, atol=1e-9)  # eq. 6: a proper base rotation
        assert np.linalg.det(RB_g) == pytest.approx(1.0)
        # geometry: copy g is the mirror/rotated image R x of copy e with symmetric limbs swapped
        perm = sym.rep_Q.perms[c.element.index]
        np.testing.assert_allclose(_joint_positions(model, c.q), (P0 @ R.T)[perm], atol=1e-9)


def test_render_draws_the_orbit_and_momenta(solo, tmp_path):
    model, sym = solo.model, solo.symmetry
    q, v = sample_configuration(model, 7, np.random.default_rng(0))
    geometry = load_geometry(model, visual_model_from_urdf(model, solo.urdf_path))
    assert geometry.has_meshes and len(geometry.parts) >= 13
    out = tmp_path / "orbit.png"
    pic = render_orbit(model, sym, q, v, geometry=geometry, path=out)
    expected = orbit_configurations(model, sym, q, v)
    assert len(pic.configurations) == 4
    for drawn, ref in zip(pic.configurations, expected):
        np.testing.assert_array_equal(drawn.q, ref.q)
    assert_png(out, min_width=800, min_height=250, min_colored=5000, min_hues=2)  # |G| = 4 tinted copies
    # the arrows g.h = (R l, det(R) R k) match Pinocchio's momentum of g.q, g.v (Solo's URDF is symmetric)
    data = model.createData()
    for c, lin, ang in zip(pic.configurations, pic.linear_momentum, pic.angular_momentum):
        pin.computeCentroidalMomentum(model, data, c.q, c.v)
        np.testing.assert_allclose(data.hg.linear, lin, atol=1e-3 * (1 + np.abs(lin).max()))
        np.testing.assert_allclose(data.hg.angular, ang, atol=1e-3 * (1 + np.abs(ang).max()))


def test_skeleton_render_without_meshes(solo, tmp_path):
    q, v = sample_configuration(solo.model, 7, np.random.default_rng(1))
    out = tmp_path / "skel.png"
    render_orbit(solo.model, solo.symmetry, q, v, geometry=None, path=out)
    assert_png(out, min_width=800, min_height=250, min_colored=1000, min_hues=2)


def test_bad_configurations_raise(solo, tmp_path):
    with pytest.raises(OrbitError, match="nq"):
        orbit_configurations(solo.model, solo.symmetry, np.zeros(5))
    q = pin.neutral(solo.model)
    q[3:7] = [0, 0, 0, 2.0]
    with pytest.raises(OrbitError, match="quaternion"):
        orbit_configurations(solo.model, solo.symmetry, q)
    with pytest.raises(ConfigError, match="random"):
        resolve_configuration(solo, str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"q": [0.0] * 4}))
    with pytest.raises(ConfigError, match="4 entries"):
        resolve_configuration(solo, str(bad))
    joints = tmp_path / "joints.json"
    joints.write_text(json.dumps({"q": list(np.linspace(-0.5, 0.5, 12))}))
    qf, vf = resolve_configuration(solo, str(joints))
    np.testing.assert_allclose(qf[7:], np.linspace(-0.5, 0.5, 12))
    assert qf.shape == (19,) and vf.shape == (18,)


def test_symmetry_elements_geometry():
    kind, n = symmetry_elements_geometry(np.diag([1.0, -1, 1]))
    assert kind == "plane" and abs(abs(n[1]) - 1) < 1e-9
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    kind, a = symmetry_elements_geometry(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]))
    assert kind == "axis" and abs(abs(a[2]) - 1) < 1e-9
    assert symmetry_elements_geometry(np.eye(3))[0] == "identity"
    assert symmetry_elements_geometry(-np.eye(3))[0] == "point"


@pytest.mark.parametrize("G", [klein4(), cyclic(3), dihedral(4)], ids=lambda G: G.name)
def test_cayley_edges_follow_the_table(G, tmp_path):
    edges = cayley_edges(G)
    for a, b, k in edges:
        assert b == G.table[a, G.generator_indices[k]]
    # every element has one outgoing edge per generator (involution edges count for both ends)
    for k, s in enumerate(G.generator_indices):
        ends = [x for a, b, kk in edges if kk == k for x in ((a, b) if G.element_order(s) == 2 else (a,))]
        assert sorted(ends) == list(range(len(G)))
    pos = cayley_layout(G)
    assert pos.shape == (len(G), 2) and len(np.unique(np.round(pos, 6), axis=0)) == len(G)
    out = tmp_path / "cayley.png"
    draw_cayley(G, out)
    assert_png(out, min_width=200, min_height=200, min_colored=200, min_hues=len(G.generator_indices))  # 1 hue/gen


def test_decimate_bounds_faces():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=4)
    v, f = decimate(mesh.vertices, mesh.faces, max_faces=500)
    assert 50 < len(f) <= 500 and f.max() < len(v)
    assert np.ptp(v, axis=0).min() > 1.8  # still a unit sphere's extent


def test_show_cli_bundled_robot(tmp_path):
    from morphsym.cli.main import main

    out, cay = tmp_path / "solo.png", tmp_path / "cayley.png"
    assert main(["show", "solo", "--out", str(out), "--cayley", str(cay), "--seed", "4"]) == 0
    assert_png(out, min_width=800, min_height=250, min_colored=5000, min_hues=2)
    assert_png(cay, min_width=200, min_height=200, min_colored=200, min_hues=2)  # K4: two generators
    # the identified symmetry's orbit: Pinocchio's momentum of g.q equals the drawn arrows g.h
    from morphsym.viz.show import resolve_configuration

    robot = robots.load_robot("solo")
    q, v = resolve_configuration(robot, "random", seed=4)
    pic = render_orbit(robot.model, robot.symmetry, q, v)
    data = robot.model.createData()
    for c, lin, ang in zip(pic.configurations, pic.linear_momentum, pic.angular_momentum):
        pin.computeCentroidalMomentum(robot.model, data, c.q, c.v)
        np.testing.assert_allclose(data.hg.linear, lin, atol=1e-3 * (1 + np.abs(lin).max()))
        np.testing.assert_allclose(data.hg.angular, ang, atol=1e-3 * (1 + np.abs(ang).max()))


def test_show_cli_urdf_path_and_bad_input(tmp_path):
    from morphsym.cli.main import main

    urdf = resolve("bolt")[1]  # a URDF path (example-robot-data's Bolt), found by the library's own lookup
    out = tmp_path / "bolt.png"
    assert main(["show", str(urdf), "--out", str(out), "--config", "neutral"]) == 0
    assert_png(out, min_width=400, min_height=250, min_colored=1000, min_hues=1)  # C2: 2 copies
    assert main(["show", str(tmp_path / "nope.urdf"), "--out", str(out)]) == 2
    assert main(["show", str(urdf), "--out", str(out), "--config", "not-a-file"]) == 2


def test_dae_meshes_load_through_pinocchio_without_pycollada():
    from morphsym.viz.show import robot_geometry

    robot = robots.load_robot("ur5")  # its visual meshes are COLLADA (.dae) files
    geometry = robot_geometry(robot, max_faces=300)
    assert len(geometry.parts) >= 6
    assert all(0 < len(p.faces) <= 300 and p.faces.max() < len(p.vertices) for p in geometry.parts)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, pin.neutral(robot.model))
    pts = np.concatenate([v for v, _ in geometry.world_meshes(data)])
    assert 0.5 < np.ptp(pts, axis=0).max() < 2.0  # a UR5 is about a metre long at rest


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "100"])
def test_robot_geometry_refuses_a_max_faces_that_is_not_a_positive_integer(bad):
    """max_faces=0 was silently replaced by the default (``max_faces or MAX_FACES_PER_PART``)."""
    from morphsym.robots import load_robot
    from morphsym.viz.show import robot_geometry

    with pytest.raises(ValueError, match="max_faces must be an integer >= 1"):
        robot_geometry(load_robot("solo"), bad)
