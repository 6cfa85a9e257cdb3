"""Synthetic URDFs whose symmetry group is known exactly (for tests, docs and examples).

Every robot is built from chain templates copied by orthogonal maps A (mirrors, rotations): positions
``A p``, CoMs ``A c``, inertias ``A I A^T`` and joint axes ``det(A) A a`` (pseudo-vectors), with all joint
frames aligned with the world at the zero configuration.

=============  ============  ======================================================
function       true group     notes
=============  ============  ======================================================
``biped``      C2 (g_s)       ``knee_offset`` makes the action affine (needs q0);
                              ``continuous=True`` gives continuous hip-yaw joints;
                              ``head_offset`` adds a head whose pitch joint's
                              origin sits that far off the mid-plane on its axis
``wheeled_``   C2 (g_s)       two planar legs on wheels; the base CoM off the hip
``biped``      + approx. g_t  line makes the front/back mirror approximate
``quadruped``  K4 / C2        ``front_back=False`` breaks the front/back mirror
``hand``       C3 / D3        three fingers at 120 deg; ``mirror=True`` gives D3
``hexapod``    D6             six horizontal legs at 60 deg; the vertical flip is
                              a kinetic-energy-only symmetry (gravity breaks it)
``radial``     D_n            n identical legs at 360/n deg (any n >= 1), each
                              symmetric about its own vertical plane; ``odd_leg``
                              makes one leg heavier (the group shrinks to C2)
=============  ============  ======================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["biped", "wheeled_biped", "quadruped", "hand", "hexapod", "radial", "write"]


@dataclass
class _Body:
    name: str
    parent: str | None  # parent body name (None for the root)
    joint: str | None
    jtype: str = "revolute"
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))  # world joint origin at q = 0
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    mass: float = 1.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))  # world CoM
    inertia: np.ndarray = field(default_factory=lambda: np.eye(3) * 1e-3)  # world, about the CoM
    limits: tuple[float, float] = (-1.5, 1.5)

    def mapped(self, A: np.ndarray, prefix: str, flip_limits: bool = False) -> _Body:
        lo, hi = self.limits
        return _Body(prefix + self.name, None if self.parent is None else self.parent, prefix + self.joint,
                     self.jtype, A @ self.pos, np.linalg.det(A) * (A @ self.axis) if self.jtype != "prismatic"
                     else A @ self.axis, self.mass, A @ self.com, A @ self.inertia @ A.T,
                     (-hi, -lo) if flip_limits else (lo, hi))


def _inertia(ixx, iyy, izz, ixy=0.0, ixz=0.0, iyz=0.0) -> np.ndarray:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)


def _rz(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]])


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _copy_chain(chain: list[_Body], A: np.ndarray, prefix: str, root: str, flip: set[str] = frozenset()):
    out = []
    for b in chain:
        nb = b.mapped(A, prefix, flip_limits=b.name in flip)
        nb.parent = root if b.parent == "ROOT" else prefix + b.parent
        out.append(nb)
    return out


def _to_urdf(name: str, root: _Body, bodies: list[_Body]) -> str:
    world = {b.name: b for b in [root] + bodies}

    def fmt(v):
        return " ".join(f"{x:.15g}" for x in v)

    def link(b):
        I = b.inertia
        return (f'  <link name="{b.name}">\n    <inertial>\n      <origin xyz="{fmt(b.com - b.pos)}" rpy="0 0 0"/>\n'
                f'      <mass value="{b.mass:.15g}"/>\n      <inertia ixx="{I[0, 0]:.15g}" ixy="{I[0, 1]:.15g}" '
                f'ixz="{I[0, 2]:.15g}" iyy="{I[1, 1]:.15g}" iyz="{I[1, 2]:.15g}" izz="{I[2, 2]:.15g}"/>\n'
                "    </inertial>\n  </link>\n")

    parts = [f'<?xml version="1.0"?>\n<robot name="{name}">\n', link(root)]
    for b in bodies:
        parts.append(link(b))
        p = world[b.parent]
        lim = "" if b.jtype == "continuous" else \
            f'\n    <limit lower="{b.limits[0]:.15g}" upper="{b.limits[1]:.15g}" effort="10" velocity="20"/>'
        parts.append(f'  <joint name="{b.joint}" type="{b.jtype}">\n    <parent link="{p.name}"/>\n'
                     f'    <child link="{b.name}"/>\n    <origin xyz="{fmt(b.pos - p.pos)}" rpy="0 0 0"/>\n'
                     f'    <axis xyz="{fmt(b.axis)}"/>{lim}\n  </joint>\n')
    parts.append("</robot>\n")
    return "".join(parts)


def _leg(hip: np.ndarray, foot_dx: float = 0.0, knee_limits=(-2.5, 0.0), continuous_yaw: bool = False):
    """A 3-joint leg (hip roll about x, hip pitch about y, knee about y) in the +x/+y quadrant."""
    yaw = "continuous" if continuous_yaw else "revolute"
    return [
        _Body("hip", "ROOT", "haa", yaw if continuous_yaw else "revolute", hip.copy(), np.array([1.0, 0, 0]),
              0.6, hip + [0.01, 0.03, 0], _inertia(2e-3, 1.5e-3, 1e-3, 2e-4, 0, 1e-4), (-1.2, 1.2)),
        _Body("thigh", "hip", "hfe", "revolute", hip + [0, 0.05, 0], np.array([0, 1.0, 0]), 0.9,
              hip + [0.005, 0.06, -0.1], _inertia(6e-3, 6e-3, 1e-3, 0, 3e-4, 2e-4), (-2.0, 2.0)),
        _Body("shank", "thigh", "kfe", "revolute", hip + [0, 0.05, -0.2], np.array([0, 1.0, 0]), 0.3,
              hip + [0.01 + foot_dx, 0.05, -0.3], _inertia(3e-3, 3e-3, 2e-4, 0, 1e-4, 0), knee_limits),
    ]


def biped(knee_offset: float = 0.0, continuous: bool = False, head_offset: float | None = None) -> str:
    """A biped (C2 = {e, g_s}): legs mirrored through the sagittal plane y = 0, feet pointing forward.

    ``knee_offset`` rotates the right shank's zero by that angle, so the mirror action is affine:
    ``q0`` with the right knee at ``knee_offset`` is the symmetric reference configuration.
    ``continuous`` makes the hip-roll joints continuous (nq_j = nv_j + 2).
    ``head_offset`` (m): add a neck yaw (axis z), a head pitch joint ``head_pitch_joint`` (axis y) whose origin sits
    ``head_offset`` off the mid-plane along its axis, and a head roll (axis x) back on the plane, the head's CoM
    on the plane, as humanoid URDFs often place them: the same physics for any offset (a hinge is its axis line).
    """
    root = _Body("pelvis", None, None, mass=4.0, com=np.array([0.02, 0, 0.05]),
                 inertia=_inertia(0.05, 0.03, 0.04, 0, 0.002, 0))
    leg = _leg(np.array([0.0, 0.1, -0.05]), foot_dx=0.06, knee_limits=(0.0, 2.4), continuous_yaw=continuous)
    left = _copy_chain(leg, np.eye(3), "l_", "pelvis")
    right = _copy_chain(leg, np.diag([1.0, -1.0, 1.0]), "r_", "pelvis")
    if knee_offset:
        shank = right[-1]
        rot = _rot_about(shank.axis, -knee_offset)
        shank.com = shank.pos + rot @ (shank.com - shank.pos)
        shank.inertia = rot @ shank.inertia @ rot.T
        shank.limits = (shank.limits[0] + knee_offset, shank.limits[1] + knee_offset)
    head = [] if head_offset is None else _head(float(head_offset))
    return _to_urdf("synthetic_biped", root, left + right + head)


def _head(offset: float) -> list[_Body]:
    """Neck yaw, head pitch (origin ``offset`` along its y axis) and head roll over the pelvis; CoMs on y = 0."""
    return [
        _Body("neck", "pelvis", "neck_yaw_joint", "revolute", np.array([0.0, 0, 0.2]), np.array([0, 0, 1.0]), 0.5,
              np.array([0.01, 0, 0.25]), _inertia(4e-4, 5e-4, 3e-4, 0, 5e-5, 0), (-1.0, 1.0)),
        _Body("head", "neck", "head_pitch_joint", "revolute", np.array([0.02, offset, 0.3]), np.array([0, 1.0, 0]),
              1.2, np.array([0.05, 0, 0.38]), _inertia(5e-3, 4e-3, 3e-3, 0, 4e-4, 0), (-0.6, 0.8)),
        _Body("camera", "head", "head_roll_joint", "revolute", np.array([0.09, 0, 0.4]), np.array([1.0, 0, 0]), 0.2,
              np.array([0.1, 0, 0.42]), _inertia(1e-4, 2e-4, 2e-4), (-0.5, 0.5)),
    ]


def wheeled_biped(base_com_x: float = -0.0115, asymmetry: float = 0.0) -> str:
    """A two-wheeled biped: per side a hip, a knee (both about y, legs straight down in the plane x = 0) and a
    continuous wheel joint; every link is symmetric about x = 0, so g_s (left/right) and g_t (front/back) both
    map the tree onto itself, but the base CoM sits ``base_com_x`` (m) in front of the hip line (behind for < 0):
    g_s is exact, g_t (and g_r = g_s g_t) only approximate (residual about 1e-2 at the default 11.5 mm).
    ``asymmetry``: the right leg's masses scaled by ``1 + asymmetry`` (a CAD-rounding-sized break of g_s)."""
    root = _Body("base", None, None, mass=3.0, com=np.array([base_com_x, 0, 0.08]),
                 inertia=_inertia(0.03, 0.02, 0.025))
    leg = [
        _Body("thigh", "ROOT", "hip_joint", "revolute", np.array([0, 0.12, 0]), np.array([0, 1.0, 0]), 0.5,
              np.array([0, 0.13, -0.08]), _inertia(1.5e-3, 1.5e-3, 2e-4), (-1.5, 1.5)),
        _Body("shank", "thigh", "knee_joint", "revolute", np.array([0, 0.13, -0.16]), np.array([0, 1.0, 0]), 0.4,
              np.array([0, 0.13, -0.24]), _inertia(1e-3, 1e-3, 1e-4), (-2.0, 2.0)),
        _Body("wheel", "shank", "wheel_joint", "continuous", np.array([0, 0.15, -0.32]), np.array([0, 1.0, 0]), 0.3,
              np.array([0, 0.16, -0.32]), _inertia(3e-4, 5e-4, 3e-4)),
    ]
    left = _copy_chain(leg, np.eye(3), "left_", "base")
    right = _copy_chain(leg, np.diag([1.0, -1.0, 1.0]), "right_", "base")
    for b in right:
        b.mass *= 1 + asymmetry
        b.inertia = b.inertia * (1 + asymmetry)
    return _to_urdf("synthetic_wheeled_biped", root, left + right)


def quadruped(front_back: bool = True) -> str:
    """A quadruped with legs at (+-0.2, +-0.1): K4 = {e, g_s, g_t, g_r} with front/back mirrored legs ("X" knees),
    C2 = {e, g_s} when ``front_back=False`` (all legs copied by translation, knees all bending the same way)."""
    root = _Body("trunk", None, None, mass=6.0, com=np.zeros(3), inertia=_inertia(0.03, 0.08, 0.09))
    leg = _leg(np.array([0.2, 0.1, 0.0]), foot_dx=0.02, knee_limits=(-2.5, 0.1))
    bodies = []
    maps = {"lf_": np.eye(3), "rf_": np.diag([1.0, -1, 1])}
    for pre, A in maps.items():
        bodies += _copy_chain(leg, A, pre, "trunk")
    if front_back:
        for pre, A in {"lh_": np.diag([-1.0, 1, 1]), "rh_": np.diag([-1.0, -1, 1])}.items():
            bodies += _copy_chain(leg, A, pre, "trunk")
    else:
        shift = np.array([-0.4, 0, 0])
        for pre, A in {"lh_": np.eye(3), "rh_": np.diag([1.0, -1, 1])}.items():
            chain = _copy_chain(leg, A, pre, "trunk")
            for b in chain:
                b.pos, b.com = b.pos + shift, b.com + shift
            bodies += chain
    return _to_urdf("synthetic_quadruped", root, bodies)


def hand(mirror: bool = False) -> str:
    """A fixed-base three-fingered hand, fingers at 90/210/330 deg about z: C3 (chiral fingers) or, with
    ``mirror=True``, D3 (each finger symmetric about its own vertical plane)."""
    root = _Body("palm", None, None, mass=1.0, com=np.array([0, 0, 0.3]), inertia=_inertia(0.01, 0.01, 0.02))
    dx = 0.0 if mirror else 0.03
    ixy = 0.0 if mirror else 1e-4
    finger = [
        _Body("proximal", "ROOT", "j0", "revolute", np.array([0, 0.08, 0.3]), np.array([0, 1.0, 0]), 0.15,
              np.array([dx, 0.1, 0.3]), _inertia(1e-4, 4e-4, 4e-4, ixy, 0, 0), (-1.57, 1.57)),
        _Body("middle", "proximal", "j1", "revolute", np.array([0, 0.12, 0.3]), np.array([1.0, 0, 0]), 0.12,
              np.array([dx, 0.12, 0.22]), _inertia(4e-4, 4e-4, 1e-4, 0, ixy, 0), (-1.57, 1.57)),
        _Body("distal", "middle", "j2", "revolute", np.array([0, 0.12, 0.14]), np.array([1.0, 0, 0]), 0.05,
              np.array([dx, 0.11, 0.06]), _inertia(1e-4, 1e-4, 2e-5), (-3.0, 3.0)),
    ]
    bodies = []
    for k, deg in enumerate((0, 120, 240)):
        bodies += _copy_chain(finger, _rz(deg), f"f{k}_", "palm")
    return _to_urdf("synthetic_hand", root, bodies)


def hexapod() -> str:
    """A radial hexapod (D6, order 12): six identical legs at 60 deg, each symmetric about its vertical plane and
    horizontal at q = 0, so the vertical flip is a kinetic-energy-only symmetry."""
    root = _Body("body", None, None, mass=3.0, com=np.zeros(3), inertia=_inertia(0.02, 0.02, 0.04))
    leg = [
        _Body("coxa", "ROOT", "yaw", "revolute", np.array([0.15, 0, 0]), np.array([0, 0, 1.0]), 0.2,
              np.array([0.18, 0, 0]), _inertia(1e-4, 3e-4, 3e-4), (-0.8, 0.8)),
        _Body("femur", "coxa", "pitch", "revolute", np.array([0.2, 0, 0]), np.array([0, 1.0, 0]), 0.3,
              np.array([0.27, 0, 0]), _inertia(1e-4, 6e-4, 6e-4), (-1.2, 1.2)),
        _Body("tibia", "femur", "knee", "revolute", np.array([0.35, 0, 0]), np.array([0, 1.0, 0]), 0.1,
              np.array([0.45, 0, 0]), _inertia(5e-5, 4e-4, 4e-4), (-2.0, 2.0)),
    ]
    bodies = []
    for k in range(6):
        bodies += _copy_chain(leg, _rz(60 * k), f"leg{k}_", "body")
    return _to_urdf("synthetic_hexapod", root, bodies)


def radial(n_legs: int, joints_per_leg: int = 3, *, phase_deg: float = 0.0, odd_leg: int | None = None) -> str:
    """A radial "spider" with ``n_legs`` identical legs at ``phase_deg + 360 k / n_legs`` deg about z: D_n, order 2n
    (the rotations by 360/n and, since each leg is symmetric about its own vertical plane, the n mirrors).

    Leg k: a yaw joint (axis z) at radius 0.3 on the base disk, then ``joints_per_leg - 1`` pitch joints (axis
    tangential) going out and down, so the vertical flip is no symmetry even of the kinetic energy's tree.
    ``odd_leg``: the index of a leg whose links are 50 % heavier (the group becomes the mirror through that leg,
    C2, when the others are still placed symmetrically about it).
    """
    n, nj = int(n_legs), int(joints_per_leg)
    if n < 1 or nj < 1:
        raise ValueError(f"radial needs n_legs >= 1 and joints_per_leg >= 1, got {n_legs}, {joints_per_leg}")
    if odd_leg is not None and not 0 <= int(odd_leg) < n:
        raise ValueError(f"odd_leg must be a leg index 0..{n - 1}, got {odd_leg}")
    root = _Body("body", None, None, mass=2.0 + 0.2 * n, com=np.zeros(3),
                 inertia=_inertia(0.02 * n, 0.02 * n, 0.04 * n))
    leg = [_Body("l0", "ROOT", "j0", "revolute", np.array([0.3, 0, 0]), np.array([0, 0, 1.0]), 0.2,
                 np.array([0.33, 0, 0]), _inertia(1e-4, 3e-4, 3e-4), (-0.5, 0.5))]
    for k in range(1, nj):
        p = np.array([0.3 + 0.08 * k, 0, -0.05 * (k - 1)])
        leg.append(_Body(f"l{k}", f"l{k - 1}", f"j{k}", "revolute", p, np.array([0, 1.0, 0]), 0.3 / k,
                         p + [0.03, 0, -0.02], _inertia(1e-4, 6e-4 / k, 6e-4 / k, 0, 5e-5, 0), (-1.2, 1.0)))
    bodies = []
    for k in range(n):
        chain = _copy_chain(leg, _rz(phase_deg + 360.0 * k / n), f"leg{k}_", "body")
        if odd_leg is not None and k == int(odd_leg):
            for b in chain:
                b.mass *= 1.5
                b.inertia = b.inertia * 1.5
        bodies += chain
    return _to_urdf(f"synthetic_radial{n}", root, bodies)


def write(text: str, path) -> Path:
    """Write a generated URDF atomically and return its path."""
    from ..io import atomic_write_text

    return atomic_write_text(path, text)
