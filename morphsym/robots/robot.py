"""`Robot`: a Pinocchio model of a URDF (free-flyer root for floating-base robots), with sampling helpers.

Joint coordinates exclude the base: ``q_js`` has ``nq_j = model.nq - 7`` entries (cos/sin pairs for
continuous joints), ``v_js`` has ``nv_j = model.nv - 6`` (for a fixed base, ``nq_j = nq``, ``nv_j = nv``).
"""

from __future__ import annotations

import sys
from functools import cached_property
from pathlib import Path

import numpy as np

from .library import BUNDLED, resolve

#: ``morphsym.observables.observation``, set by morphsym.observables on import (the layer above registers itself)
observation_hook = None

__all__ = ["Robot", "load_robot", "URDFError", "DEFAULT_VELOCITY_LIMIT", "DEFAULT_POSITION_RANGE"]

#: rad/s (or m/s) used where a URDF gives no (or a zero / infinite) velocity limit
DEFAULT_VELOCITY_LIMIT = 10.0
#: sampling interval for joints whose URDF limits are missing or wider than this: [-pi, pi]
DEFAULT_POSITION_RANGE = np.pi
_FREE_FLYER_NQ, _FREE_FLYER_NV = 7, 6


class URDFError(ValueError):
    """A URDF that cannot be parsed into a model."""


class Robot:
    """A robot model: ``name``, ``model`` (pin.Model), ``data``, ``urdf_path``, ``floating_base``, ``joint_names``."""

    def __init__(self, name: str, model, urdf_path: Path | None, floating_base: bool, source: str | None = None):
        self.name = name
        #: how to load this robot again: its bundled name, or the absolute path of its URDF
        self.source = source if source is not None else (str(urdf_path) if urdf_path is not None else None)
        self.model = model
        self.urdf_path = Path(urdf_path) if urdf_path is not None else None
        self.floating_base = bool(floating_base)
        first = 2 if self.floating_base else 1
        #: Pinocchio joint ids of the movable (non-base) joints, in model order
        self.joint_ids = [j for j in range(first, model.njoints)]
        self.joint_names = [model.names[j] for j in self.joint_ids]
        if self.floating_base and (model.njoints < 2 or model.joints[1].nq != _FREE_FLYER_NQ):
            raise URDFError(f"{name}: expected a free-flyer root joint")
        self.base_nq = _FREE_FLYER_NQ if self.floating_base else 0
        self.base_nv = _FREE_FLYER_NV if self.floating_base else 0
        self.nq_j = model.nq - self.base_nq
        self.nv_j = model.nv - self.base_nv

    def __repr__(self) -> str:
        kind = "floating" if self.floating_base else "fixed"
        return f"Robot({self.name!r}, {kind} base, {len(self.joint_names)} joints, nq_j={self.nq_j}, nv_j={self.nv_j})"

    @cached_property
    def data(self):
        """A ``pin.Data`` of the model, created on first use: Pinocchio allocates four nv^3 derivative tensors in it
        (7 GB and 35 s at nv = 606), so loading and identification never create one (see :mod:`.dynamics`)."""
        return self.model.createData()

    @cached_property
    def kinematics(self):
        """The batched NumPy kinematics and dynamics of the model (:class:`~.dynamics.Kinematics`)."""
        from .dynamics import Kinematics

        return Kinematics(self)

    # ---------------------------------------------------------------- symmetry
    @cached_property
    def symmetry(self):
        """The identified :class:`RobotSymmetry` (``identify(self)`` with default settings, cached). Raises
        :class:`~.identify.NoSymmetryError` for a robot without symmetry (``identify(robot, allow_trivial=True)``
        gives C1 and the rejected candidates; the CLI reports that)."""
        from .identification import identify

        sym = identify(self)
        sym.robot_source = self.source
        return sym

    def observation(self, fields):
        """``morphsym.observables.observation(self, fields)``, installed by morphsym.observables when it is imported
        (robots never imports the layer above it; docs/ARCHITECTURE.md)."""
        if observation_hook is None:
            raise ImportError("robot.observation(...) is provided by morphsym.observables: import it first")
        return observation_hook(self, fields)

    # ---------------------------------------------------------------- joints
    @cached_property
    def joint_nq(self) -> np.ndarray:
        return np.array([self.model.joints[j].nq for j in self.joint_ids], dtype=np.int64)

    @cached_property
    def joint_nv(self) -> np.ndarray:
        return np.array([self.model.joints[j].nv for j in self.joint_ids], dtype=np.int64)

    @cached_property
    def is_continuous(self) -> np.ndarray:
        """Per movable joint: True for an unbounded revolute joint stored as (cos, sin)."""
        return (self.joint_nq == 2) & (self.joint_nv == 1)

    def _check_joint_model(self):
        bad = [self.joint_names[k] for k in range(len(self.joint_ids))
               if not (self.joint_nv[k] == 1 and self.joint_nq[k] in (1, 2))]
        if bad:
            raise URDFError(f"{self.name}: only 1-DoF revolute/prismatic/continuous joints are supported, got {bad}")

    @cached_property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) per joint velocity coordinate (angle); +-inf for continuous or unlimited joints."""
        lo, hi = np.full(self.nv_j, -np.inf), np.full(self.nv_j, np.inf)
        m = self.model
        for k, j in enumerate(self.joint_ids):
            if self.joint_nq[k] == 1:
                iq = m.joints[j].idx_q
                lo[k], hi[k] = m.lowerPositionLimit[iq], m.upperPositionLimit[iq]
        lo[lo < -1e300], hi[hi > 1e300] = -np.inf, np.inf
        return lo, hi

    @cached_property
    def velocity_limits(self) -> np.ndarray:
        """Per joint velocity limit; :data:`DEFAULT_VELOCITY_LIMIT` where the URDF has none (0 or inf)."""
        v = np.array([self.model.velocityLimit[self.model.joints[j].idx_v] for j in self.joint_ids], dtype=float)
        v[~np.isfinite(v) | (v <= 0) | (v > 1e300)] = DEFAULT_VELOCITY_LIMIT
        return v

    def angles_to_q_js(self, angles: np.ndarray) -> np.ndarray:
        """Joint angles/positions (..., nv_j) to configuration coordinates (..., nq_j) (cos, sin for continuous)."""
        angles = np.asarray(angles, dtype=np.float64)
        if angles.shape[-1] != self.nv_j:
            raise ValueError(f"{self.name}: expected {self.nv_j} joint angles, got {angles.shape[-1]}")
        if not self.is_continuous.any():
            return angles.copy()
        cols = []
        for k in range(self.nv_j):
            a = angles[..., k]
            cols.extend([np.cos(a), np.sin(a)] if self.is_continuous[k] else [a])
        return np.stack(cols, axis=-1)

    def neutral_q(self) -> np.ndarray:
        """Joint configuration at zero angles (nq_j,)."""
        return self.angles_to_q_js(np.zeros(self.nv_j))

    def random_angles(self, n: int, rng=None) -> np.ndarray:
        """(n, nv_j) joint angles uniform within the position limits (or [-pi, pi] where missing/wider)."""
        rng = np.random.default_rng(rng)
        lo, hi = self.position_limits
        lo = np.maximum(lo, -DEFAULT_POSITION_RANGE)
        hi = np.minimum(hi, DEFAULT_POSITION_RANGE)
        bad = lo >= hi
        lo, hi = np.where(bad, -DEFAULT_POSITION_RANGE, lo), np.where(bad, DEFAULT_POSITION_RANGE, hi)
        return rng.uniform(lo, hi, size=(int(n), self.nv_j))

    def random_q_js(self, n: int, rng=None) -> np.ndarray:
        """(n, nq_j) random joint configurations within limits (see :meth:`random_angles`)."""
        return self.angles_to_q_js(self.random_angles(n, rng))

    def random_v_js(self, n: int, rng=None) -> np.ndarray:
        """(n, nv_j) joint velocities uniform in [-vmax, vmax] (URDF limit, else DEFAULT_VELOCITY_LIMIT)."""
        rng = np.random.default_rng(rng)
        vmax = self.velocity_limits
        return rng.uniform(-vmax, vmax, size=(int(n), self.nv_j))

    # ---------------------------------------------------------------- full state
    def full_q(self, q_js: np.ndarray, base_q: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio configuration: base pose [x, y, z, qx, qy, qz, qw] (identity by default) then q_js."""
        q_js = np.asarray(q_js, dtype=np.float64)
        if q_js.shape[-1] != self.nq_j:
            raise ValueError(f"{self.name}: q_js has {q_js.shape[-1]} entries, expected nq_j={self.nq_j}")
        if not self.floating_base:
            return q_js
        if base_q is None:
            base_q = np.zeros(q_js.shape[:-1] + (7,))
            base_q[..., 6] = 1.0
        return np.concatenate([np.broadcast_to(base_q, q_js.shape[:-1] + (7,)), q_js], axis=-1)

    def full_v(self, v_js: np.ndarray, base_v: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio velocity: base twist [v, w] in the base frame (zero by default) then v_js."""
        v_js = np.asarray(v_js, dtype=np.float64)
        if v_js.shape[-1] != self.nv_j:
            raise ValueError(f"{self.name}: v_js has {v_js.shape[-1]} entries, expected nv_j={self.nv_j}")
        if not self.floating_base:
            return v_js
        if base_v is None:
            base_v = np.zeros(v_js.shape[:-1] + (6,))
        return np.concatenate([np.broadcast_to(base_v, v_js.shape[:-1] + (6,)), v_js], axis=-1)

    def centroidal_momentum(self, q_js, v_js, base=None) -> np.ndarray:
        """h = A_G(q) v = [l, k] (linear, angular momentum about the CoM, world frame), batched: (..., 6).

        ``base``: optional ``(base_q (..., 7), base_v (..., 6))``; identity pose and zero velocity by default.
        """
        import pinocchio as pin

        q_js, v_js = np.asarray(q_js, dtype=np.float64), np.asarray(v_js, dtype=np.float64)
        bq, bv = base if base is not None else (None, None)
        Q = self.full_q(q_js, bq)
        V = self.full_v(v_js, bv)
        lead = np.broadcast_shapes(Q.shape[:-1], V.shape[:-1])
        Q = np.broadcast_to(Q, lead + Q.shape[-1:]).reshape(-1, self.model.nq)
        V = np.broadcast_to(V, lead + V.shape[-1:]).reshape(-1, self.model.nv)
        out = np.empty((Q.shape[0], 6))
        for t in range(Q.shape[0]):
            h = pin.computeCentroidalMomentum(self.model, self.data, Q[t], V[t])
            out[t, :3], out[t, 3:] = h.linear, h.angular
        return out.reshape(lead + (6,))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The full generalized mass matrix M(q) (nv, nv) at a Pinocchio configuration (symmetrized)."""
        import pinocchio as pin

        M = pin.crba(self.model, self.data, np.asarray(q, dtype=np.float64))
        return np.triu(M) + np.triu(M, 1).T

    # ---------------------------------------------------------------- limbs
    @cached_property
    def limb_names(self) -> list[str]:
        """End-effector frame names: per leaf joint, its attached body frame farthest from the joint origin."""
        import pinocchio as pin

        m = self.model
        has_child = np.zeros(m.njoints, bool)
        for j in range(1, m.njoints):
            has_child[m.parents[j]] = True
        frames_of: dict[int, list] = {}
        for f in m.frames:  # one pass over the frames (not one per leaf joint)
            if f.type in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT):
                frames_of.setdefault(int(f.parentJoint), []).append(f)
        names = []
        for j in self.joint_ids:
            if has_child[j]:
                continue
            best, best_d = None, -1.0
            for f in frames_of.get(j, ()):
                d = float(np.linalg.norm(f.placement.translation))
                if d > best_d + 1e-9 or (abs(d - best_d) <= 1e-9 and f.type == pin.FrameType.BODY):
                    best, best_d = f.name, d
            names.append(best if best is not None else m.names[j])
        return names

    @cached_property
    def limb_joint_ids(self) -> list[int]:
        """Pinocchio joint id of each limb frame's parent joint (aligned with :attr:`limb_names`)."""
        return [self.model.frames[self.model.getFrameId(n)].parentJoint if self.model.existFrame(n)
                else self.model.getJointId(n) for n in self.limb_names]


def _build_model(text: str, source: str, floating_base: bool):
    """pin.buildModelFromXML on the already-read URDF text (Pinocchio never reopens the file), with urdfdom's
    C-level error output folded into the raised URDFError."""
    import pinocchio as pin

    def build():
        if floating_base:
            return pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
        return pin.buildModelFromXML(text)

    model, exc, c_err = _capture_c_stderr(build)
    if exc is None:
        if c_err.strip():
            sys.stderr.write(c_err)
        return model
    if not isinstance(exc, (RuntimeError, ValueError)):
        raise exc
    detail = " ".join(line.strip() for line in c_err.splitlines() if line.strip().startswith("Error"))
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    raise URDFError(f"cannot parse URDF {source}: {first}" + (f" ({detail.removeprefix('Error:').strip()})"
                                                               if detail else "")) from None


def _check_urdf(text: str, path: Path):
    """The checked structure (:mod:`.urdf_check`) of the URDF text read from ``path``."""
    from .urdf_check import check_urdf_text

    if "<robot" not in text:
        raise URDFError(f"{path} is not a URDF (no <robot> element)")
    try:
        return check_urdf_text(text, str(path))
    except ValueError as exc:
        raise URDFError(str(exc)) from None


def _check_model_complete(model, info, source: str) -> None:
    """Every link and joint of the file is a frame of the built model (else the file is refused naming them)."""
    missing = [f"link {n!r}" for n in info.links if not model.existFrame(n)]
    missing += [f"joint {n!r}" for n in info.joints if not model.existFrame(n)]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise URDFError(f"{source}: the model Pinocchio built lacks {shown} of the file")


def _check_masses(model, robot_name: str, source: str) -> None:
    """The moving bodies must have mass: the dynamics that verify a symmetry are zero otherwise."""
    moving = [float(model.inertias[j].mass) for j in range(1, model.njoints)]
    if not moving or not np.isfinite(moving).all() or sum(moving) <= 0.0:
        raise URDFError(f"{robot_name} ({source}): every moving link has zero mass, so the centroidal momentum and "
                        "mass matrix that verify a symmetry are zero; give the links their <mass> and <inertia>")


def _capture_c_stderr(fn):
    """Run fn() with file descriptor 2 redirected to a temporary file; returns (result, exception, text)."""
    import os
    import tempfile

    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no real stderr: nothing to capture
        try:
            return fn(), None, ""
        except Exception as exc:  # noqa: BLE001 - re-raised by the caller
            return None, exc, ""
    result, error = None, None
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - re-raised by the caller
            error = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace")
    return result, error, text


def load_robot(name_or_path, *, floating_base: bool | None = None, name: str | None = None) -> Robot:
    """A bundled robot by name (``morphsym.robots.bundled_names()``) or any URDF or MJCF file by path.

    Floating-base robots get a free-flyer root joint. For a URDF path, ``floating_base`` defaults to True
    unless the URDF's root link is named ``world``. Meshes are never loaded.

    The file is read once (a regular file of bounded size, :func:`morphsym.io.read_regular_text`) and checked
    before Pinocchio builds the model from that text (:mod:`.urdf_check`: finite numbers, physical inertial
    parameters, one tree holding every link and joint); every link and joint must then be in the model, and the
    moving links must have mass. Violations raise :class:`URDFError` naming the file and the link or joint.
    """
    if isinstance(name_or_path, Robot):
        return name_or_path
    s = str(name_or_path)
    p = Path(s).expanduser()
    looks_like_path = p.suffix.lower() in (".urdf", ".xml") or "/" in s or "\\" in s
    if looks_like_path or (p.is_file() and not is_bundled(s)):
        from ..io import read_regular_text
        from .mjcf import load_mjcf, root_element  # an MJCF file by content (root element <mujoco>)

        text = read_regular_text(p, what="URDF file" if p.suffix.lower() == ".urdf" else "robot model file")
        if root_element(text) == "mujoco":
            return load_mjcf(p, floating_base=floating_base, name=name, text=text)
        info = _check_urdf(text, p)
        if floating_base is None:
            floating_base = info.root != "world"
        model = _build_model(text, str(p), floating_base)
        robot_name = name or info.name or p.stem
        robot = Robot(robot_name, model, p.resolve(), floating_base)
    else:
        entry, path = resolve(s)
        fb = entry.floating_base if floating_base is None else floating_base
        from ..io import read_regular_text

        text = read_regular_text(path, what="URDF file")
        info = _check_urdf(text, path)
        model = _build_model(text, str(path), fb)
        robot = Robot(name or entry.name, model, path, fb, source=entry.name)
    _check_model_complete(robot.model, info, str(robot.urdf_path))
    robot._check_joint_model()
    if not robot.joint_ids:
        raise URDFError(f"{robot.name}: the URDF has no movable joints")
    _check_masses(robot.model, robot.name, str(robot.urdf_path))
    return robot


def is_bundled(name: str) -> bool:
    from .library import ALIASES

    return name.lower() in BUNDLED or name.lower() in ALIASES
