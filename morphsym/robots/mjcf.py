"""MJCF (MuJoCo) models as :class:`~.model.Robot`: the Pinocchio model is built from MuJoCo's *compiled* model.

MuJoCo compiles the file (``<default>`` classes, ``childclass``, ``<include>``, geom-derived inertia,
``settotalmass``, ``armature``, joint ``ref``); the Pinocchio tree is then built from the compiled arrays, so the
dynamics are those MuJoCo simulates. Per body b (frame B relative to its parent P, ``body_pos/body_quat``) with
joints j_1..j_k (anchor p_j, axis a_j in B): ``B(q) = P T_b [T(p_1) X_1(q_1) T(-p_1)] ... [T(p_k) X_k(q_k) T(-p_k)]``
(X a rotation about / translation along a_j), one Pinocchio joint per MuJoCo joint; the body's inertia is
MuJoCo's diagonal ``body_inertia`` in the inertial frame ``body_ipos/body_iquat``.

Coordinates: a hinge/slide joint's Pinocchio coordinate is ``qpos - qpos0`` (MuJoCo rotates by the angle from
the joint's ``ref``); a root free joint becomes the free-flyer (q = [pos, quat xyzw], MuJoCo: [pos, quat wxyz];
MuJoCo's free-joint linear velocity is in the world frame, Pinocchio's in the body frame). Every load checks
the mass matrix against MuJoCo's ``mj_fullM`` at random configurations (:func:`mass_matrix_residual`).
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..io import read_regular_file, read_regular_text
from .model import Robot, URDFError

__all__ = ["MJCFError", "root_element", "maybe_load_mjcf", "load_mjcf", "robot_from_mjmodel",
           "mass_matrix_residual", "to_mujoco_qpos", "MASS_MATRIX_TOL"]

#: relative Frobenius residual between Pinocchio's and MuJoCo's mass matrices above which a load is refused
MASS_MATRIX_TOL = 1e-8
_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3
_ASSET_TAGS = ("mesh", "hfield", "texture", "skin")


class MJCFError(URDFError):
    """An MJCF file that MuJoCo cannot compile or whose model morphsym cannot represent (the message names why)."""


def root_element(text: str) -> str | None:
    """The name of the document's root element (after the XML declaration, comments and DOCTYPE), or None."""
    s = re.sub(r"<\?.*?\?>|<!--.*?-->|<!DOCTYPE[^>]*>", "", text[:1 << 20], flags=re.S)
    m = re.search(r"<\s*([A-Za-z_][\w.-]*)", s)
    return m.group(1) if m else None


def maybe_load_mjcf(path, *, floating_base: bool | None = None, name: str | None = None) -> Robot | None:
    """:func:`load_mjcf` when the file's root element is ``<mujoco>`` (by content, any extension), else None."""
    text = read_regular_text(path, what="robot model file")
    if root_element(text) != "mujoco":
        return None
    return load_mjcf(path, floating_base=floating_base, name=name, text=text)


def load_mjcf(path, *, floating_base: bool | None = None, name: str | None = None, text: str | None = None) -> Robot:
    """A :class:`Robot` from an MJCF file, compiled by MuJoCo (see the module docstring for the conventions).

    ``floating_base``: default True exactly when the robot's root body has a free joint. True on another root
    adds a free-flyer above the root body and its joints (as dm_control's composer does when it attaches a
    walker to an arena); False on a free root welds the body at its initial pose. Bodies outside the robot's
    tree (free props such as dm_control's fetch ball) are left out with a warning that names them.
    """
    import mujoco

    path = Path(path).expanduser()
    if text is None:
        text = read_regular_text(path, what="MJCF file")
    if root_element(text) != "mujoco":
        raise MJCFError(f"{path} is not an MJCF file (root element {root_element(text)!r}, expected <mujoco>)")
    assets = {path.name: text.encode()}
    assets.update(_included_files(path.parent, text, source=path))
    load_notes = []
    stripped = _without_missing_assets(path, assets)
    if stripped is not None:
        assets, note = stripped
        load_notes.append(note)
        warnings.warn(f"{path.name}: {note}", stacklevel=2)
    notes: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(notes.append)  # MuJoCo's default writes MUJOCO_LOG.TXT into the working folder
    try:
        mj = mujoco.MjModel.from_xml_path(str(path), assets)
    except (ValueError, RuntimeError) as exc:
        msg = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        raise MJCFError(f"MuJoCo cannot compile {path}: {msg}") from None
    finally:
        mujoco.set_mju_user_warning(previous)
    for note in notes:
        warnings.warn(f"MuJoCo, compiling {path.name}: {note.strip()}", stacklevel=2)
    model_name = _model_name(text, path)
    robot = robot_from_mjmodel(mj, floating_base=floating_base, name=name or model_name or path.stem)
    robot.urdf_path = path.resolve()  # the model's source file (spec files refer to the robot by it)
    robot.load_notes = load_notes + robot.load_notes
    return robot


def _without_missing_assets(path: Path, assets: dict[str, bytes]):
    """(assets rewritten without missing asset files, note) or None (:mod:`.mjcf_assets`)."""
    from .mjcf_assets import strip_missing_assets

    try:
        return strip_missing_assets(path.parent, assets, path)
    except ValueError as exc:
        raise MJCFError(str(exc)) from None


def _model_name(text: str, source) -> str | None:
    """The ``model`` attribute of the parsed root element (entities decoded, comments ignored), or None."""
    try:
        name = (ET.fromstring(text).get("model") or "").strip()
    except ET.ParseError as exc:
        raise MJCFError(f"{source}: not well-formed XML ({exc})") from None
    return name or None


def _included_files(model_dir: Path, text: str, _depth: int = 0, source: Path | None = None) -> dict[str, bytes]:
    """Every ``<include file>`` (recursively, relative to the main file's folder as in MuJoCo) read through
    :func:`read_regular_file` and keyed for MuJoCo's virtual file system, so MuJoCo compiles only bytes read
    here; referenced asset files (meshes, height fields, textures, skins) that exist must be regular files."""
    if _depth > 16:
        raise MJCFError(f"{source or model_dir}: <include> nested more than 16 levels (a cycle?)")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise MJCFError(f"{source or model_dir}: not well-formed XML ({exc})") from None
    out: dict[str, bytes] = {}
    for el in root.iter():
        f = el.get("file")
        if not f:
            continue
        if el.tag == "include":
            data = read_regular_file(model_dir / f, what="MJCF include file")
            out[f] = data
            out.update(_included_files(model_dir, data.decode("utf-8", errors="replace"), _depth + 1,
                                       source=model_dir / f))
        elif el.tag in _ASSET_TAGS:
            for cand in {model_dir / f, *(model_dir / d / f for d in _asset_dirs(root))}:
                if cand.exists() and not cand.is_file():
                    raise MJCFError(f"MJCF {el.tag} file {cand} is not a regular file; only regular files are read")
    return out


def _asset_dirs(root) -> list[str]:
    return [c.get(k) for c in root.iter("compiler") for k in ("meshdir", "texturedir", "assetdir") if c.get(k)]


# ------------------------------------------------------------------ compiled MjModel -> Pinocchio
def _se3(quat_wxyz, pos):
    import mujoco
    import pinocchio as pin

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=np.float64))
    return pin.SE3(R.reshape(3, 3), np.asarray(pos, dtype=np.float64).copy())


def _names(mj, objtype, ids) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(mj, objtype, int(i)) or f"{'joint' if objtype == mujoco.mjtObj.mjOBJ_JOINT else 'body'}"
            f"_{int(i)}" for i in ids]


def _robot_root(mj) -> int:
    """The world child whose subtree holds the most degrees of freedom; other trees with DoFs are left out."""
    import mujoco

    roots = [b for b in range(1, mj.nbody) if mj.body_parentid[b] == 0]
    dofs = {r: int(sum(mj.body_dofnum[b] for b in range(mj.nbody) if mj.body_rootid[b] == r)) for r in roots}
    moving = sorted((r for r in roots if dofs[r] > 0), key=lambda r: -dofs[r])
    if not roots:
        raise MJCFError("the MJCF model has no bodies")
    if not moving:
        return max(roots, key=lambda r: sum(1 for b in range(mj.nbody) if mj.body_rootid[b] == r))
    if len(moving) > 1 and dofs[moving[0]] == dofs[moving[1]]:
        tied = _names(mj, mujoco.mjtObj.mjOBJ_BODY, [r for r in moving if dofs[r] == dofs[moving[0]]])
        raise MJCFError(f"ambiguous robot: the world bodies {tied} each carry {dofs[moving[0]]} degrees of freedom")
    if len(moving) > 1:
        left = _names(mj, mujoco.mjtObj.mjOBJ_BODY, moving[1:])
        warnings.warn(f"MJCF: the robot is the tree of body {_names(mj, mujoco.mjtObj.mjOBJ_BODY, [moving[0]])[0]!r}"
                      f"; the separate bodies {left} (not connected to it) are left out", stacklevel=3)
    return moving[0]


def robot_from_mjmodel(mj, *, floating_base: bool | None = None, name: str = "mjcf_robot",
                       check_samples: int = 3) -> Robot:
    """The :class:`Robot` of a compiled ``mujoco.MjModel`` (see :func:`load_mjcf`), its mass matrix checked
    against MuJoCo's at ``check_samples`` random configurations (``robot.mjcf_residual``)."""
    import mujoco
    import pinocchio as pin

    root = _robot_root(mj)
    bodies = [b for b in range(1, mj.nbody) if mj.body_rootid[b] == root]
    jnames = _names(mj, mujoco.mjtObj.mjOBJ_JOINT, range(mj.njnt))
    tree_joints = [j for b in bodies for j in range(mj.body_jntadr[b], mj.body_jntadr[b] + mj.body_jntnum[b])]
    bnames = _names(mj, mujoco.mjtObj.mjOBJ_BODY, range(mj.nbody))

    def where(js):
        return ", ".join(f"{jnames[j]!r} of body {bnames[mj.jnt_bodyid[j]]!r}" for j in js[:6]) + \
            (f" and {len(js) - 6} more" if len(js) > 6 else "")

    ball = [j for j in tree_joints if mj.jnt_type[j] == _BALL]
    if ball:
        raise MJCFError(f"{name}: ball joints are not supported (only hinge, slide and a root free joint): "
                        f"<joint type=\"ball\"> {where(ball)}")
    free = [j for j in tree_joints if mj.jnt_type[j] == _FREE]
    if any(mj.jnt_bodyid[j] != root for j in free):
        raise MJCFError(f"{name}: free joints below the root body are not supported: <joint type=\"free\"> "
                        f"{where([j for j in free if mj.jnt_bodyid[j] != root])}")
    root_free = bool(free)
    if floating_base is None:
        floating_base = root_free
    for arr, what in ((mj.body_mass, "body masses"), (mj.body_inertia, "body inertias"),
                      (mj.body_pos, "body positions"), (mj.jnt_axis, "joint axes"), (mj.dof_armature, "armatures")):
        if not np.all(np.isfinite(arr)):
            raise MJCFError(f"{name}: non-finite compiled {what}")
    if np.any(mj.body_mass < 0) or np.any(mj.body_inertia < 0):
        raise MJCFError(f"{name}: negative compiled body mass or inertia")

    model = pin.Model()
    model.name = name
    frame_of = {0: (0, pin.SE3.Identity(), 0)}  # body -> (Pinocchio joint, body frame in its frame, frame id)
    qpos_adr, dof_adr = [], []  # MuJoCo addresses of the movable joints, in Pinocchio order
    for b in bodies:
        pj, M, pf = frame_of[int(mj.body_parentid[b])]
        M = M * _se3(mj.body_quat[b], mj.body_pos[b])
        if b == root and floating_base:  # q = the root body's world pose; a root's hinges/slides follow it
            fname = jnames[mj.body_jntadr[b]] if root_free else f"{bnames[b]}_freeflyer"
            pj = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), fname)
            M = pin.SE3.Identity()
            if root_free:  # the free joint's armature, damping, friction loss (one value per dof, often a default
                # class's): equal on the three linear dofs, so the world/body frame change of T leaves them alone
                d0 = int(mj.jnt_dofadr[mj.body_jntadr[b]])
                model.armature[:6] = mj.dof_armature[d0:d0 + 6]
                model.damping[:6] = mj.dof_damping[d0:d0 + 6]
                model.friction[:6] = mj.dof_frictionloss[d0:d0 + 6]
        for j in range(mj.body_jntadr[b], mj.body_jntadr[b] + mj.body_jntnum[b]):
            if mj.jnt_type[j] == _FREE:  # the free-flyer above, or welded (floating_base=False)
                continue
            axis = np.asarray(mj.jnt_axis[j], dtype=np.float64)
            p = pin.SE3(np.eye(3), np.asarray(mj.jnt_pos[j], dtype=np.float64).copy())
            jm = (pin.JointModelRevoluteUnaligned(axis) if mj.jnt_type[j] == _HINGE
                  else pin.JointModelPrismaticUnaligned(axis))
            pj = model.addJoint(pj, jm, M * p, jnames[j])
            iq, iv = model.joints[pj].idx_q, model.joints[pj].idx_v
            q0 = float(mj.qpos0[mj.jnt_qposadr[j]])
            if mj.jnt_limited[j]:
                model.lowerPositionLimit[iq] = mj.jnt_range[j][0] - q0
                model.upperPositionLimit[iq] = mj.jnt_range[j][1] - q0
            d = mj.jnt_dofadr[j]
            model.armature[iv] = mj.dof_armature[d]
            model.damping[iv] = mj.dof_damping[d]
            model.friction[iv] = mj.dof_frictionloss[d]
            qpos_adr.append(int(mj.jnt_qposadr[j]))
            dof_adr.append(int(d))
            M = p.inverse()
        if mj.body_mass[b] > 0:
            Ri = _se3(mj.body_iquat[b], mj.body_ipos[b])
            Y = pin.Inertia(float(mj.body_mass[b]), Ri.translation, Ri.rotation @ np.diag(mj.body_inertia[b])
                            @ Ri.rotation.T)
            model.appendBodyToJoint(pj, Y, M)
        frame_of[b] = (pj, M, model.addBodyFrame(bnames[b], pj, M, pf))
    for s in range(mj.nsite):
        b = int(mj.site_bodyid[s])
        if b in frame_of and b != 0:
            pj, M, pf = frame_of[b]
            sname = _names(mj, mujoco.mjtObj.mjOBJ_SITE, [s])[0]
            if not model.existFrame(sname):  # any frame type: a site named like a body or joint is left out
                model.addFrame(pin.Frame(sname, pj, pf, M * _se3(mj.site_quat[s], mj.site_pos[s]),
                                         pin.FrameType.OP_FRAME))
    robot = Robot(name, model, None, floating_base)
    robot.mjmodel = mj
    robot.mjcf_root_free = root_free and floating_base
    robot.mjcf_qpos_adr = np.array(qpos_adr, dtype=np.int64)
    robot.mjcf_dof_adr = np.array(dof_adr, dtype=np.int64)
    robot.mjcf_root_body = int(root)
    robot.mjcf_qpos0 = np.array([mj.qpos0[a] for a in qpos_adr])
    robot._check_joint_model()
    if not robot.joint_ids:
        raise MJCFError(f"{name}: the MJCF model has no movable joints")
    if check_samples:
        res = mass_matrix_residual(robot, n=check_samples)
        robot.mjcf_residual = res
        if not res <= MASS_MATRIX_TOL:
            raise MJCFError(f"{name}: the Pinocchio mass matrix differs from MuJoCo's (relative residual {res:.2e}) "
                            f"{_mismatch_source(robot)}")
    return robot


def _mismatch_source(robot) -> str:
    """Where and why the mass matrices differ: the MJCF feature (from the compiled model) and the body of the
    degree of freedom whose row differs most."""
    import mujoco

    mj = robot.mjmodel
    dof = _worst_dof(robot)
    body = _names(mj, mujoco.mjtObj.mjOBJ_BODY, [int(mj.dof_bodyid[dof])])[0] if dof is not None else "?"
    joint = _names(mj, mujoco.mjtObj.mjOBJ_JOINT, [int(mj.dof_jntid[dof])])[0] if dof is not None else "?"
    jtype = {_FREE: "free", _BALL: "ball", _SLIDE: "slide", _HINGE: "hinge"}.get(
        int(mj.jnt_type[mj.dof_jntid[dof]]) if dof is not None else -1, "?")
    features = []
    if getattr(mj, "ntendon", 0) and np.any(np.asarray(getattr(mj, "tendon_armature", np.zeros(0))) != 0):
        features.append("<tendon armature=...> (tendon inertia adds to the mass matrix)")
    if dof is not None and mj.dof_armature[dof] != 0:
        features.append(f"<joint type={jtype!r} armature={mj.dof_armature[dof]:g}> (possibly from a <default> class)")
    if not features:
        features.append(f"an MJCF feature of <joint name={joint!r} type={jtype!r}> that morphsym does not convert")
    return (f"most in the row of joint {joint!r} of body {body!r}: the model uses {'; '.join(features)}, which "
            "morphsym does not convert")


def _worst_dof(robot) -> int | None:
    """The MuJoCo dof whose mass-matrix row differs most between Pinocchio and MuJoCo at one random state."""
    import mujoco

    mj = robot.mjmodel
    data = mujoco.MjData(mj)
    rng = np.random.default_rng(0)
    q = robot.full_q(robot.random_q_js(1, rng)[0])
    data.qpos[:] = to_mujoco_qpos(robot, q)
    mujoco.mj_forward(mj, data)
    full = np.zeros((mj.nv, mj.nv))
    mujoco.mj_fullM(mj, data, full)
    dofs = list(robot.mjcf_dof_adr)
    M_pin = robot.mass_matrix(q)[robot.base_nv:, robot.base_nv:]
    if robot.mjcf_root_free:
        d0 = int(mj.jnt_dofadr[mj.body_jntadr[robot.mjcf_root_body]])
        dofs = list(range(d0, d0 + 6)) + dofs
        M_pin = robot.mass_matrix(q)  # identity base pose: Pinocchio's and MuJoCo's base velocities coincide
    if not dofs:
        return None
    err = np.abs(M_pin - full[np.ix_(dofs, dofs)]).sum(axis=1)
    return int(dofs[int(np.argmax(err))])


def to_mujoco_qpos(robot, q: np.ndarray) -> np.ndarray:
    """MuJoCo ``qpos`` (model's qpos0 elsewhere) of a Pinocchio configuration ``q`` (model.nq,) of an MJCF robot."""
    mj = robot.mjmodel
    qpos = np.array(mj.qpos0, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if robot.mjcf_root_free:
        adr = int(mj.jnt_qposadr[mj.body_jntadr[robot.mjcf_root_body]])
        R = np.asarray(robot.world_rotation, dtype=np.float64)
        if np.allclose(R, np.eye(3)):
            qpos[adr:adr + 3] = q[:3]
            qpos[adr + 3:adr + 7] = [q[6], q[3], q[4], q[5]]
        else:  # a rotated world (--up-axis): the body sits at F R in the new world, R^T F R in MuJoCo's
            import pinocchio as pin

            Q = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
            qm = pin.Quaternion(R.T @ Q @ R)
            qpos[adr:adr + 3] = R.T @ q[:3]
            qpos[adr + 3:adr + 7] = [qm.w, qm.x, qm.y, qm.z]
    qpos[robot.mjcf_qpos_adr] = q[robot.base_nq:] + robot.mjcf_qpos0
    return qpos


def mass_matrix_residual(robot, n: int = 3, rng=0) -> float:
    """max over ``n`` random configurations of ||M_pin - T^T M_mj T||_F / ||M_mj||_F on the robot's DoFs.

    T maps Pinocchio velocities to MuJoCo's (the free-flyer's linear velocity is rotated to the world frame);
    for a free-flyer that MuJoCo's model lacks (a welded root made floating) only the joint block is compared.
    """
    import mujoco
    import pinocchio as pin

    mj = robot.mjmodel
    data = mujoco.MjData(mj)
    rng = np.random.default_rng(rng)
    worst = 0.0
    nj = robot.nv_j
    for _ in range(int(n)):
        q_js = robot.random_q_js(1, rng)[0]
        base = None
        if robot.floating_base:
            quat = rng.normal(size=4)
            base = np.concatenate([rng.uniform(-1, 1, 3), quat / np.linalg.norm(quat)])
        q = robot.full_q(q_js, base)
        data.qpos[:] = to_mujoco_qpos(robot, q)
        mujoco.mj_forward(mj, data)
        full = np.zeros((mj.nv, mj.nv))
        mujoco.mj_fullM(mj, data, full)
        M_pin = robot.mass_matrix(q)
        dofs = robot.mjcf_dof_adr
        if robot.mjcf_root_free:
            d0 = int(mj.jnt_dofadr[mj.body_jntadr[robot.mjcf_root_body]])
            idx = np.concatenate([np.arange(d0, d0 + 6), dofs])
            T = np.eye(6 + nj)
            T[:3, :3] = pin.Quaternion(base[6], *base[3:6]).matrix()
            M_mj = T.T @ full[np.ix_(idx, idx)] @ T
        else:
            M_mj = full[np.ix_(dofs, dofs)]
            M_pin = M_pin[robot.base_nv:, robot.base_nv:]
        worst = max(worst, float(np.linalg.norm(M_pin - M_mj) / max(np.linalg.norm(M_mj), 1e-300)))
    return worst
