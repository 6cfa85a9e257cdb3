"""The world's up axis: identification assumes that gravity points along -z. A file whose world is y-up (or any
other axis up) is rotated at load, as a change of world frame, so that its up axis becomes z.

The rotation ``R`` (:func:`up_rotation`, the smallest rotation taking the given axis to +z) is applied to what hangs
on the root joint (the universe for a fixed base, the free-flyer for a floating one): the placements of its child
joints, its body inertia and its frames, ``X -> R X``. A fixed base's world placements all become ``R X``; a
floating base's free-flyer frame is unchanged and the base body sits at ``R`` in it, so at the identity base pose
the robot stands z-up. ``auto`` (:func:`detect_up_axis`) takes the axis opposite the mean direction from the centre
of mass to the feet of a floating-base robot at its zero configuration, when that direction is clearly along one
axis (the feet hang below the CoM); otherwise it keeps z and says why. An MJCF model states its own down
(``<option gravity>``): ``auto`` takes the axis opposite it, and an up axis that disagrees with it is warned about.
"""

from __future__ import annotations

import numpy as np

__all__ = ["UP_AXES", "up_rotation", "rotate_world", "detect_up_axis", "gravity_up_axis", "AUTO_DOMINANCE"]

UP_AXES = ("x", "y", "z", "-x", "-y", "-z")
#: ``auto`` accepts an axis when the feet's mean offset from the CoM along it is at least this many times its
#: largest component along the other two axes (and at least a tenth of the robot's size)
AUTO_DOMINANCE = 2.0


def _axis_vector(axis: str) -> np.ndarray:
    if axis not in UP_AXES:
        raise ValueError(f"up_axis must be one of {', '.join(UP_AXES)} or auto, got {axis!r}")
    v = np.zeros(3)
    v["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    return v


def up_rotation(axis: str) -> np.ndarray:
    """The rotation R with R a = e_z for the unit vector a of ``axis`` (smallest angle; 180 deg about x for -z)."""
    a = _axis_vector(axis)
    z = np.array([0.0, 0.0, 1.0])
    c = float(a @ z)
    if c > 0.5:
        return np.eye(3)
    if c < -0.5:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(a, z)  # unit: a is perpendicular to z
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + K + K @ K  # Rodrigues at 90 deg


def rotate_world(model, R: np.ndarray, floating_base: bool) -> None:
    """Change the world frame of ``model`` (a pin.Model) in place: everything on the root joint maps by ``R``."""
    import pinocchio as pin

    X = pin.SE3(np.asarray(R, dtype=np.float64), np.zeros(3))
    root = 1 if floating_base else 0
    for j in range(1, model.njoints):
        if model.parents[j] == root:
            model.jointPlacements[j] = X * model.jointPlacements[j]
    model.inertias[root] = X.act(model.inertias[root])
    for i in range(len(model.frames)):
        f = model.frames[i]
        if f.parentJoint != root or (i == 0 and root == 0) or f.type == pin.FrameType.JOINT:
            continue
        f.placement = X * f.placement
        model.frames[i] = f


def gravity_up_axis(robot) -> str | None:
    """The axis opposite an MJCF model's gravity (``<option gravity>``, default ``0 0 -9.81``) when it is along
    one axis; None for a URDF (no gravity in the file) or zero / oblique gravity."""
    mj = getattr(robot, "mjmodel", None)
    if mj is None:
        return None
    g = np.asarray(mj.opt.gravity, dtype=np.float64)
    n = float(np.linalg.norm(g))
    if not n > 0:
        return None
    k = int(np.argmax(np.abs(g)))
    if abs(g[k]) < (1 - 1e-9) * n:
        return None
    return ("" if g[k] < 0 else "-") + "xyz"[k]


def detect_up_axis(robot) -> tuple[str | None, str]:
    """(axis, how it was found) for ``auto``, or (None, why not): see the module docstring."""
    import pinocchio as pin

    if not robot.floating_base:
        return None, "a fixed-base robot has no feet to tell which way is down"
    m = robot.model
    d = m.createData()
    q = robot.full_q(robot.neutral_q())
    pin.forwardKinematics(m, d, q)
    pin.updateFramePlacements(m, d)
    com = pin.centerOfMass(m, d, q)
    feet = []
    for name, j in zip(robot.limb_names, robot.limb_joint_ids):
        fid = _frame_id(m, name)
        feet.append(d.oMf[fid].translation if fid is not None else d.oMi[j].translation)
    if not feet:
        return None, "the robot has no limbs"
    off = np.mean(np.asarray(feet) - com, axis=0)
    size = max(float(np.max(np.linalg.norm(np.asarray(feet) - com, axis=1))), 1e-12)
    k = int(np.argmax(np.abs(off)))
    rest = np.max(np.abs(np.delete(off, k)))
    if abs(off[k]) < 0.1 * size or abs(off[k]) < AUTO_DOMINANCE * rest:
        return None, (f"the feet's mean offset from the CoM {np.round(off, 3).tolist()} m is along no single axis")
    axis = ("-" if off[k] > 0 else "") + "xyz"[k]
    return axis, (f"the feet hang {abs(off[k]):.3g} m along {'-' if off[k] < 0 else '+'}{'xyz'[k]} from the CoM "
                  f"at the zero configuration")


def _frame_id(model, name: str):
    """The id of the body (else any non-joint) frame named ``name``, or None."""
    import pinocchio as pin

    for t in (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT):
        if model.existFrame(name, t):
            return model.getFrameId(name, t)
    return None
