"""A bundled mini-cheetah-like quadruped with primitive collision shapes, written as MJCF (MuJoCo) and URDF.

Both files come from one :class:`QuadrupedSpec`, so the simulated model and the one whose symmetry the
robots API identifies (through Pinocchio) are the same tree: a box trunk, four legs RF, LF, RH, LH
(URDF prefixes FR, FL, RR, RL), each with an abduction joint about x (``<P>_hip_joint``), a hip pitch about
y (``<P>_thigh_joint``) and a knee about y (``<P>_calf_joint``), capsule links and a sphere foot
(``<P>_foot``). Left legs are the mirror images of right legs in the sagittal plane (y -> -y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["QuadrupedSpec", "DEFAULT_SPEC", "LEG_PREFIX", "quadruped_mjcf", "quadruped_urdf", "leg_ik", "leg_fk",
           "cartesian_gains"]

#: data leg name -> URDF prefix, in the contact data's leg order
LEG_PREFIX = {"RF": "FR", "LF": "FL", "RH": "RR", "LH": "RL"}


@dataclass(frozen=True)
class QuadrupedSpec:
    trunk_half: tuple[float, float, float] = (0.19, 0.07, 0.05)
    trunk_mass: float = 6.0
    #: fore-aft offset of the trunk's own CoM (the legs, knees behind the hips, put the robot's CoM 2 cm behind
    #: the hips' centre; 0.037 centres it, but that does not even out the front/hind touch-down times of the
    #: open-loop gaits, and makes the pace's worse, so the default keeps the trunk's CoM at its centre)
    trunk_com_x: float = 0.0
    hip_x: float = 0.19  # abduction joint position (+-hip_x, +-hip_y, 0) in the trunk frame
    hip_y: float = 0.05
    abd_len: float = 0.06  # lateral offset from abduction to hip-pitch joint
    thigh_len: float = 0.21
    calf_len: float = 0.21
    hip_mass: float = 0.5
    thigh_mass: float = 0.6
    calf_mass: float = 0.15
    foot_radius: float = 0.02
    torque_limit: float = 18.0

    def leg_origin(self, leg: str) -> np.ndarray:
        """Abduction-joint position of a leg (RF, LF, RH, LH) in the trunk frame."""
        sx = 1.0 if leg[1] == "F" else -1.0
        sy = 1.0 if leg[0] == "L" else -1.0
        return np.array([sx * self.hip_x, sy * self.hip_y, 0.0])

    def side(self, leg: str) -> float:
        return 1.0 if leg[0] == "L" else -1.0


DEFAULT_SPEC = QuadrupedSpec()


def _box_inertia(m, hx, hy, hz):
    return m / 3.0 * np.array([hy * hy + hz * hz, hx * hx + hz * hz, hx * hx + hy * hy])


def _rod_inertia(m, length, r):
    """Inertia of a rod along z about its centre."""
    t = m * (3 * r * r + length * length) / 12.0
    return np.array([t, t, 0.5 * m * r * r])


def _f(v) -> str:
    return " ".join(f"{float(a):.6g}" for a in np.atleast_1d(v))


def quadruped_mjcf(spec: QuadrupedSpec = DEFAULT_SPEC, friction: float = 0.8, timestep: float = 0.002, *,
                   soft_timeconst: float = 0.02, stones=(), fixed_base: bool = False) -> str:
    """MJCF of the quadruped on a floor of the given sliding friction, with IMU sensors.

    ``soft_timeconst``: the floor contact's ``solref`` time constant (0.02 s, MuJoCo's default, is stiff ground;
    larger is softer). ``stones``: rows ``(x, y, half_x, half_y, height)`` of flat boxes lying on the floor (an
    uneven ground made of primitives, so that its mirror image is exact). ``fixed_base``: the trunk is welded
    in the air at 0.6 m (legs swing without touching the ground).
    """
    hx, hy, hz = spec.trunk_half
    legs = []
    for leg, p in LEG_PREFIX.items():
        o, s = spec.leg_origin(leg), spec.side(leg)
        L1, L2 = spec.thigh_len, spec.calf_len
        legs.append(f"""
      <body name="{p}_hip" pos="{_f(o)}">
        <joint name="{p}_hip_joint" axis="1 0 0" range="-0.8 0.8"/>
        <inertial pos="0 {s * spec.abd_len / 2:.6g} 0" mass="{spec.hip_mass}" diaginertia="{_f([4e-4] * 3)}"/>
        <geom type="cylinder" fromto="0 0 0 0 {s * spec.abd_len:.6g} 0" size="0.035" contype="0" conaffinity="0"/>
        <body name="{p}_thigh" pos="0 {s * spec.abd_len:.6g} 0">
          <joint name="{p}_thigh_joint" axis="0 1 0" range="-2.5 2.5"/>
          <inertial pos="0 0 {-L1 / 2:.6g}" mass="{spec.thigh_mass}"
                    diaginertia="{_f(_rod_inertia(spec.thigh_mass, L1, 0.02))}"/>
          <geom type="capsule" fromto="0 0 0 0 0 {-L1:.6g}" size="0.02"/>
          <body name="{p}_calf" pos="0 0 {-L1:.6g}">
            <joint name="{p}_calf_joint" axis="0 1 0" range="-2.7 2.7"/>
            <inertial pos="0 0 {-L2 / 2:.6g}" mass="{spec.calf_mass}"
                      diaginertia="{_f(_rod_inertia(spec.calf_mass, L2, 0.012))}"/>
            <geom type="capsule" fromto="0 0 0 0 0 {-(L2 - spec.foot_radius):.6g}" size="0.012"/>
            <geom name="{p}_foot" type="sphere" pos="0 0 {-L2:.6g}" size="{spec.foot_radius}"/>
            <site name="{p}_foot" pos="0 0 {-L2:.6g}"/>
          </body>
        </body>
      </body>""")
    motors = "\n".join(
        f'    <motor name="{p}_{j}" joint="{p}_{j}_joint" ctrlrange="{-spec.torque_limit} {spec.torque_limit}"/>'
        for p in LEG_PREFIX.values() for j in ("hip", "thigh", "calf"))
    inertia = _box_inertia(spec.trunk_mass, hx, hy, hz)
    contact = f'friction="{friction:.6g} 0.005 0.0001" solref="{float(soft_timeconst):.6g} 1"'
    floor = [f'<geom name="floor" type="plane" size="0 0 0.1" contype="0" conaffinity="1" {contact}/>']
    for i, (x, y, sx, sy, h) in enumerate(stones):
        floor.append(f'<geom name="stone{i}" type="box" pos="{x:.6g} {y:.6g} {h / 2:.6g}" '
                     f'size="{sx:.6g} {sy:.6g} {h / 2:.6g}" contype="0" conaffinity="1" {contact}/>')
    floor = "\n    ".join(floor)
    return f"""<mujoco model="morphsym_quadruped">
  <compiler angle="radian"/>
  <option timestep="{timestep}" integrator="implicitfast"/>
  <default>
    <joint damping="0.05" armature="0.01"/>
    <geom contype="1" conaffinity="0" condim="3" friction="{friction:.6g} 0.005 0.0001"/>
  </default>
  <worldbody>
    {floor}
    <body name="trunk" pos="0 0 {0.6 if fixed_base else 0.34}">
      {'' if fixed_base else '<freejoint name="root"/>'}
      <inertial pos="{spec.trunk_com_x:.6g} 0 0" mass="{spec.trunk_mass}" diaginertia="{_f(inertia)}"/>
      <geom name="trunk" type="box" size="{_f(spec.trunk_half)}"/>
      <site name="imu" pos="0 0 0"/>{''.join(legs)}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
  <sensor>
    <accelerometer name="imu_acc" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
  </sensor>
</mujoco>
"""


def quadruped_urdf(spec: QuadrupedSpec = DEFAULT_SPEC) -> str:
    """URDF of the same tree (links, inertias, joint axes, primitive collision shapes) for Pinocchio."""

    def inertial(m, com, diag):
        return (f'<inertial><origin xyz="{_f(com)}" rpy="0 0 0"/><mass value="{m:.6g}"/>'
                f'<inertia ixx="{diag[0]:.6g}" ixy="0" ixz="0" iyy="{diag[1]:.6g}" iyz="0" izz="{diag[2]:.6g}"/>'
                f'</inertial>')

    def joint(name, parent, child, xyz, axis, lim):
        return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{_f(xyz)}" rpy="0 0 0"/><axis xyz="{axis}"/>'
                f'<limit lower="{-lim}" upper="{lim}" effort="{spec.torque_limit}" velocity="30"/></joint>')

    hx, hy, hz = spec.trunk_half
    parts = [f'<link name="trunk">'
             f'{inertial(spec.trunk_mass, [spec.trunk_com_x, 0, 0], _box_inertia(spec.trunk_mass, hx, hy, hz))}'
             f'<collision><geometry><box size="{_f(2 * np.array(spec.trunk_half))}"/></geometry></collision></link>']
    L1, L2 = spec.thigh_len, spec.calf_len
    for leg, p in LEG_PREFIX.items():
        o, s = spec.leg_origin(leg), spec.side(leg)
        parts += [
            f'<link name="{p}_hip">{inertial(spec.hip_mass, [0, s * spec.abd_len / 2, 0], [4e-4] * 3)}</link>',
            joint(f"{p}_hip_joint", "trunk", f"{p}_hip", o, "1 0 0", 0.8),
            f'<link name="{p}_thigh">'
            f'{inertial(spec.thigh_mass, [0, 0, -L1 / 2], _rod_inertia(spec.thigh_mass, L1, .02))}'
            f'<collision><origin xyz="0 0 {-L1 / 2:.6g}"/><geometry><cylinder radius="0.02" length="{L1:.6g}"/>'
            f'</geometry></collision></link>',
            joint(f"{p}_thigh_joint", f"{p}_hip", f"{p}_thigh", [0, s * spec.abd_len, 0], "0 1 0", 2.5),
            f'<link name="{p}_calf">{inertial(spec.calf_mass, [0, 0, -L2 / 2], _rod_inertia(spec.calf_mass, L2, .012))}'
            f'<collision><origin xyz="0 0 {-L2 / 2:.6g}"/><geometry><cylinder radius="0.012" length="{L2:.6g}"/>'
            f'</geometry></collision></link>',
            joint(f"{p}_calf_joint", f"{p}_thigh", f"{p}_calf", [0, 0, -L1], "0 1 0", 2.7),
            f'<link name="{p}_foot"><collision><geometry><sphere radius="{spec.foot_radius}"/></geometry>'
            f'</collision></link>',
            f'<joint name="{p}_foot_fixed" type="fixed"><parent link="{p}_calf"/><child link="{p}_foot"/>'
            f'<origin xyz="0 0 {-L2:.6g}" rpy="0 0 0"/></joint>',
        ]
    body = "\n  ".join(parts)
    return f'<?xml version="1.0"?>\n<robot name="morphsym_quadruped">\n  {body}\n</robot>\n'


def leg_ik(spec: QuadrupedSpec, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip-pitch and knee angles placing the foot at (x, z) relative to the hip-pitch joint (z < 0).

    Foot = L1 (-sin t1, -cos t1) + L2 (-sin(t1 + t2), -cos(t1 + t2)) in (x, z), knee bent backwards (t2 < 0).
    """
    L1, L2 = spec.thigh_len, spec.calf_len
    d2 = np.clip(x * x + z * z, (L1 - L2) ** 2 + 1e-6, (0.999 * (L1 + L2)) ** 2)
    c2 = np.clip((d2 - L1 * L1 - L2 * L2) / (2 * L1 * L2), -1.0, 1.0)
    t2 = -np.arccos(c2)
    t1 = np.arctan2(-x, -z) - np.arctan2(L2 * np.sin(t2), L1 + L2 * np.cos(t2))
    return t1, t2


def leg_fk(spec: QuadrupedSpec, t1: np.ndarray, t2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot (x, z) relative to the hip-pitch joint and the (..., 2, 2) Jacobian d(x, z) / d(t1, t2).

    The forward map of :func:`leg_ik`: x = -L1 sin t1 - L2 sin(t1 + t2), z = -L1 cos t1 - L2 cos(t1 + t2).
    """
    L1, L2 = spec.thigh_len, spec.calf_len
    a, b = np.asarray(t1, dtype=np.float64), np.asarray(t1, dtype=np.float64) + np.asarray(t2, dtype=np.float64)
    x = -L1 * np.sin(a) - L2 * np.sin(b)
    z = -L1 * np.cos(a) - L2 * np.cos(b)
    jac = np.empty(a.shape + (2, 2))
    jac[..., 0, 0] = -L1 * np.cos(a) - L2 * np.cos(b)
    jac[..., 0, 1] = -L2 * np.cos(b)
    jac[..., 1, 0] = L1 * np.sin(a) + L2 * np.sin(b)
    jac[..., 1, 1] = L2 * np.sin(b)
    return x, z, jac


def cartesian_gains(spec: QuadrupedSpec, kp: float, kd: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal foot stiffness and damping (x, z) of the same size as a joint PD (kp, kd) at the stance pose.

    A joint PD is the foot impedance ``J^-T K J^-1``; for a knee bent backwards it couples the two axes (a
    vertical load pushes the foot fore-aft; with four such legs that is a net pitching moment). The diagonal
    of that matrix at the foot straight below the hip, ``height`` down, keeps the stiffness and drops the
    coupling.
    """
    t1, t2 = leg_ik(spec, np.zeros(()), np.full((), -float(height)))
    jinv = np.linalg.inv(leg_fk(spec, t1, t2)[2])
    return kp * np.diag(jinv.T @ jinv), kd * np.diag(jinv.T @ jinv)
