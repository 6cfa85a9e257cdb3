"""Joint matching over coincident joints: the assignment commutes with the parent map by construction.

* :func:`tree_matching` against a brute force over every permutation of small random trees;
* a synthetic URDF with two hinge stacks (z, x, y axes) leaving one point on the sagittal plane, one per side,
  identical down to their masses and limits, with a mirrored leg below each: only the subtrees tell the stacks
  apart (the matcher used to pair each stack with itself and fail "parent map does not commute");
* identical coincident leaf joints (a hand's motor joints) pair order-preserving, so the mirror is involutive,
  unless their joint limits say otherwise;
* dm_control's dog (73 joints, the same pattern at the scapulae): C2 with g_s, each left joint on its right
  partner with the sign its MuJoCo axes imply, and the dynamics residual.
"""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import numpy as np
import pytest

from morphsym.robots import identify, load_robot
from morphsym.robots.identification import match_joints, reference_geometry
from morphsym.robots.tree_match import tree_depths, tree_matching
from morphsym.robots.verification import dynamics_residuals, symmetrize

MIRROR_Y = np.diag([1.0, -1.0, 1.0])


# ------------------------------------------------------------------ tree_matching against a brute force
def _commutes(parent, perm) -> bool:
    inv = np.argsort(perm)
    return all((parent[perm[i]] < 0 and parent[i] < 0) or
               (parent[perm[i]] >= 0 and parent[i] >= 0 and inv[parent[perm[i]]] == parent[i])
               for i in range(len(perm)))


def _random_tree(rng) -> np.ndarray:
    """At most 7 joints: a random tree, or (every other draw) 2 or 3 copies of a random subtree hung from the base
    or from one joint, so that several assignments are structurally possible and the costs decide."""
    if rng.random() < 0.5:
        n = int(rng.integers(2, 8))
        parent = np.full(n, -1)
        for j in range(1, n):
            parent[j] = rng.integers(-1, j)  # -1: another child of the base
        return parent
    m, c = [(1, 2), (1, 3), (2, 2), (2, 3), (3, 2)][int(rng.integers(5))]
    hub = m * c < 7 and rng.random() < 0.5  # one joint above the copies
    sub = [-1] + [int(rng.integers(0, j)) for j in range(1, m)]
    parent = [-1] if hub else []
    for _ in range(c):
        off = len(parent)
        parent += [(0 if hub else -1) if p < 0 else p + off for p in sub]
    return np.array(parent)


@pytest.mark.parametrize("seed", range(60))
def test_tree_matching_agrees_with_a_brute_force(seed):
    rng = np.random.default_rng(seed)
    parent = _random_tree(rng)
    n = len(parent)
    pairs = [(i, k) for i in range(n) for k in range(n) if i == k or rng.random() < 0.7]
    rows, cols = np.array(pairs).T
    cost = 1.0 + rng.random(len(pairs))
    allowed = set(pairs)
    valid = [p for p in itertools.permutations(range(n))
             if all((i, p[i]) in allowed for i in range(n)) and _commutes(parent, np.array(p))]
    perm = tree_matching(parent, rows, cols, cost)
    assert valid  # the identity is always admissible here
    assert perm is not None and tuple(perm) in valid
    # without the identity pairs, a commuting assignment may not exist: None exactly when the brute force finds none
    keep = rows != cols
    valid = [p for p in valid if all(p[i] != i for i in range(n))]
    perm = tree_matching(parent, rows[keep], cols[keep], cost[keep])
    assert (perm is None) == (not valid)
    if perm is not None:
        assert tuple(perm) in valid


def test_tree_depths_refuses_a_cycle():
    assert tree_depths(np.array([-1, 0, 1, 0])).tolist() == [0, 1, 2, 1]
    with pytest.raises(ValueError, match="cycle"):
        tree_depths(np.array([1, 0]))


# ------------------------------------------------------------------ synthetic URDF: coincident stacks
def _stacks_urdf(motors: int = 0, stacks_apart: bool = False, motor_limits=None) -> tuple[str, dict]:
    """Two mirrored chains, each three hinges (axes z, x, y) at one point P of the plane y = 0 then a thigh and a
    knee offset to its side (and ``motors`` identical coincident leaf joints under the shank); all link frames
    aligned with the world. ``stacks_apart`` moves each stack 5 cm to its side (nothing coincides then);
    ``motor_limits``: {side: [(lower, upper) per motor]} (default (-1, 1)).
    Returns the URDF and {joint: world axis}."""
    P = np.array([0.1, 0.0, 0.05])
    links = ['  <link name="trunk"><inertial><origin xyz="0 0 0"/><mass value="4"/>'
             '<inertia ixx="0.03" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.06"/></inertial></link>']
    joints, axes = [], {}

    def link(name, mass, com, diag):
        links.append(f'  <link name="{name}"><inertial><origin xyz="{com[0]:g} {com[1]:g} {com[2]:g}"/>'
                     f'<mass value="{mass:g}"/><inertia ixx="{diag[0]:g}" ixy="0" ixz="0" iyy="{diag[1]:g}" iyz="0" '
                     f'izz="{diag[2]:g}"/></inertial></link>')

    def joint(name, parent, child, xyz, axis, lim):
        axes[name] = np.array(axis, float)
        joints.append(f'  <joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                      f'<origin xyz="{xyz[0]:g} {xyz[1]:g} {xyz[2]:g}"/><axis xyz="{axis[0]:g} {axis[1]:g} '
                      f'{axis[2]:g}"/><limit lower="{lim[0]:g}" upper="{lim[1]:g}" effort="10" velocity="10"/>'
                      '</joint>')

    for side, s in (("l", 1.0), ("r", -1.0)):
        # the right side's axes are the mirror images (pseudo-vectors: det(A) A a for A = diag(1, -1, 1))
        az, ax, ay = (0, 0, s), (s, 0, 0), (0, 1, 0)
        origin = P + ([0, 0.05 * s, 0] if stacks_apart else 0.0)
        small = (1e-5, 1e-5, 1e-5)  # isotropic: the stack links are identical on both sides, inertia included
        joint(f"{side}_z", "trunk", f"{side}_a", origin, az, (-1, 1))
        link(f"{side}_a", 0.05, (0, 0, 0), small)
        joint(f"{side}_x", f"{side}_a", f"{side}_b", (0, 0, 0), ax, (-1, 1))
        link(f"{side}_b", 0.05, (0, 0, 0), small)
        joint(f"{side}_y", f"{side}_b", f"{side}_thigh", (0, 0, 0), ay, (-1, 1))
        link(f"{side}_thigh", 1.0, (0.01, 0.08 * s, -0.1), (4e-3, 4e-3, 1e-3))
        joint(f"{side}_knee", f"{side}_thigh", f"{side}_shank", (0, 0.1 * s, -0.2), (0, 1, 0), (-2, 0.2))
        link(f"{side}_shank", 0.4, (0.02, 0, -0.1), (2e-3, 2e-3, 2e-4))
        for m in range(motors):
            lim = motor_limits[side][m] if motor_limits else (-1, 1)
            joint(f"{side}_m{m}", f"{side}_shank", f"{side}_rotor{m}", (0, 0, -0.15), (0, 0, 1), lim)
            link(f"{side}_rotor{m}", 0.02, (0, 0, 0), small)
    text = '<?xml version="1.0"?>\n<robot name="stacks">\n' + "\n".join(links + joints) + "\n</robot>\n"
    return text, axes


def _partner(name: str) -> str:
    return {"l": "r", "r": "l"}[name[0]] + name[1:]


def _expected_mirror(names, axes, R=MIRROR_Y):
    """(perm, signs) of the mirror from the URDF's own axes: joint i takes its partner k, with the revolute sign
    det(R) (R a_k) . a_i."""
    perm = np.array([names.index(_partner(n)) for n in names])
    signs = np.array([np.linalg.det(R) * np.sign((R @ axes[names[k]]) @ axes[n]) for n, k in zip(names, perm)])
    return perm, signs.astype(int)


@pytest.mark.parametrize("check_limits", [True, False])
def test_coincident_stacks_on_the_mirror_plane_are_told_apart_by_their_subtrees(tmp_path, check_limits):
    text, axes = _stacks_urdf()
    path = tmp_path / "stacks.urdf"
    path.write_text(text)
    robot = load_robot(path)
    names = list(robot.joint_names)
    geo = reference_geometry(robot)
    # the premise: l_z and r_z (and l_x / r_x, l_y / r_y) are at the same point, on the plane y = 0
    for a in ("z", "x", "y"):
        i, k = names.index(f"l_{a}"), names.index(f"r_{a}")
        assert np.allclose(geo.pos[i], geo.pos[k]) and abs(geo.pos[i][1]) < 1e-12
    sym = identify(robot, n_samples=4, check_limits=check_limits)
    assert sym.group.name == "C2" and "g_s" in sym.group.names
    g = sym.group.index("g_s")
    perm, signs = _expected_mirror(names, axes)
    np.testing.assert_array_equal(sym.rep_Q.perms[g], perm)
    np.testing.assert_array_equal(sym.rep_Q.signs[g], signs)
    assert max(sym.residuals["centroidal_momentum"] + sym.residuals["mass_matrix"]) < 1e-9  # exactly mirrored
    # a wrong partner choice is a real error, not a tolerance: pairing each stack with itself breaks the dynamics
    wrong = perm.copy()
    for a in ("z", "x", "y"):
        for side in ("l", "r"):
            wrong[names.index(f"{side}_{a}")] = names.index(f"{side}_{a}")
    assert not _commutes(geo.parent, wrong)


def test_identical_coincident_leaf_joints_pair_order_preserving(tmp_path):
    """Three identical motor joints at one point under each shank: any pairing matches the geometry, but only the
    order-preserving one (m0 <-> m0, ...) makes the mirror an involution (the closure refuses the others)."""
    text, axes = _stacks_urdf(motors=3, stacks_apart=True)
    path = tmp_path / "motors.urdf"
    path.write_text(text)
    robot = load_robot(path)
    names = list(robot.joint_names)
    perm, signs, reason = match_joints(reference_geometry(robot), MIRROR_Y, np.zeros(robot.nv_j))
    assert reason == ""
    exp_perm, exp_signs = _expected_mirror(names, axes)
    np.testing.assert_array_equal(perm, exp_perm)
    np.testing.assert_array_equal(signs, exp_signs)
    assert identify(robot, n_samples=4).group.name == "C2"


def test_joint_limits_tell_identical_coincident_joints_apart(tmp_path):
    """Two motor joints per side, identical but for their limits, listed in the other order on the right: the
    mirror (sign -1 on a z axis) takes l_m0 (-1, 0.5) onto (-0.5, 1), which is r_m1's range, not r_m0's."""
    limits = {"l": [(-1, 0.5), (-0.5, 1)], "r": [(-1, 0.5), (-0.5, 1)]}
    text, axes = _stacks_urdf(motors=2, stacks_apart=True, motor_limits=limits)
    path = tmp_path / "limits.urdf"
    path.write_text(text)
    robot = load_robot(path)
    names = list(robot.joint_names)
    perm, signs, reason = match_joints(reference_geometry(robot), MIRROR_Y, np.zeros(robot.nv_j))
    assert reason == ""
    got = {names[i]: names[k] for i, k in enumerate(perm)}
    assert got["r_m0"] == "l_m1" and got["r_m1"] == "l_m0" and got["l_m0"] == "r_m1" and got["l_m1"] == "r_m0"
    assert signs[names.index("r_m0")] == -1  # det(R) (R z) . z
    sym = identify(robot, n_samples=4)
    assert sym.group.name == "C2" and max(sym.residuals["mass_matrix"]) < 1e-9


# ------------------------------------------------------------------ dm_control's dog
def _dog_path() -> Path:
    dm_control = pytest.importorskip("dm_control")
    return Path(dm_control.__file__).resolve().parent / "suite" / "dog.xml"


def _dog_partner(name: str) -> str | None:
    """The right partner of a left joint (``scapula_L_abduct``, ``knee_L``); None on the midline (the lumbar
    ``L_1_extend`` is a spine joint, not a left one)."""
    parts = name.split("_")
    if "L" in parts[1:]:
        return "_".join("R" if p == "L" and k > 0 else p for k, p in enumerate(parts))
    if "R" in parts[1:]:
        return "_".join("L" if p == "R" and k > 0 else p for k, p in enumerate(parts))
    return None


def _dog_expected(names):
    """(perm, signs) of g_s from MuJoCo's own compile of dog.xml (world joint anchors and axes at qpos0, not
    morphsym's geometry): each joint takes its name partner (itself on the midline), which the mirror must map
    onto it in position and axis line; the hinge sign is det(R) (R a_k) . a_i."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(_dog_path()))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    hinge = {m.joint(j).name: j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE}
    assert sorted(hinge) == sorted(names)
    R = MIRROR_Y
    perm, signs = [], []
    for n in names:
        k = _dog_partner(n) or n
        pk, pi = d.xanchor[hinge[k]], d.xanchor[hinge[n]]
        ak, ai = d.xaxis[hinge[k]], d.xaxis[hinge[n]]
        assert np.linalg.norm(R @ pk - pi) < 1e-3, (n, k)  # the mirror maps the partner onto the joint
        dot = float((R @ ak) @ ai)
        assert abs(abs(dot) - 1) < 1e-3, (n, k, dot)
        perm.append(names.index(k))
        signs.append(int(np.linalg.det(R) * np.sign(dot)))
    return np.array(perm), np.array(signs)


def test_dm_control_dog_is_sagittally_symmetric():
    pytest.importorskip("mujoco")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the separate fetch ball is left out with a warning
        robot = load_robot(_dog_path())
    names = list(robot.joint_names)
    assert robot.nv_j == 73
    sym = identify(robot, n_samples=8)
    assert sym.group.name == "C2" and sym.group.names == ["e", "g_s"]
    assert sym.reference == "zero" and np.allclose(sym.q0, 0)
    g = sym.group.index("g_s")
    np.testing.assert_allclose(sym.base_matrix("g_s"), MIRROR_Y)
    perm, signs = _dog_expected(names)
    # 14 joints per side: 6 in the hind leg (hip x3, knee, ankle, toe), 8 in the front leg (scapula x3, shoulder x2,
    # elbow, wrist, finger)
    assert sum(_dog_partner(n) is not None for n in names) == 28
    np.testing.assert_array_equal(sym.rep_Q.perms[g], perm)
    np.testing.assert_array_equal(sym.rep_Q.signs[g], signs)
    # the raw model is symmetric up to the tail's 0.1 mm lateral offsets: residuals about 8e-6
    res = max(sym.residuals["centroidal_momentum"][g], sym.residuals["mass_matrix"][g])
    assert 0 < res < 1e-4
    # symmetrized, it is exact
    sym_robot = symmetrize(robot, sym)
    r = dynamics_residuals(sym_robot, MIRROR_Y, sym.rep_TqQ.perms[g], sym.rep_TqQ.signs[g], sym.q0, n=4)
    assert max(r["centroidal_momentum"], r["mass_matrix"]) < 1e-12
