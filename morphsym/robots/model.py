"""The `Robot` class: a Pinocchio model of a URDF or MJCF file (free-flyer root for floating-base robots), with
sampling helpers. Loading (:func:`.robot.load_robot`, :mod:`.mjcf`) builds on this module, so it imports neither.

Joint coordinates exclude the base: ``q_js`` has ``nq_j = model.nq - 7`` entries (cos/sin pairs for
continuous joints), ``v_js`` has ``nv_j = model.nv - 6`` (for a fixed base, ``nq_j = nq``, ``nv_j = nv``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

#: ``morphsym.observables.observation``, set by morphsym.observables on import (the layer above registers itself)
observation_hook: Callable[..., Any] | None = None
#: ``identify(robot)`` with default settings, behind :attr:`Robot.symmetry`: set by :mod:`.identification` on
#: import (it builds on this module; ``morphsym.robots`` imports it, so it is set whenever a Robot exists)
identify_hook: Callable[..., Any] | None = None

__all__ = ["Robot", "URDFError", "DEFAULT_VELOCITY_LIMIT", "DEFAULT_POSITION_RANGE"]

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
        #: what loading changed or detected (a dropped world floating joint, meshes left out, the up axis)
        self.load_notes: list[str] = []
        #: URDF ``<mimic>`` joints: (joint, mimicked joint, multiplier, offset), q_joint = multiplier q_other + offset
        self.mimics: list[tuple[str, str, float, float]] = []
        #: the file's axis that points up, and the rotation R of the world applied at load (R up = z)
        self.up_axis = "z"
        self.world_rotation = np.eye(3)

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
        if identify_hook is None:
            raise ImportError("robot.symmetry is computed by morphsym.robots.identification: import it first")
        sym = identify_hook(self)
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
        return self._with_base(q_js, base_q, "q_js", "nq_j", self.nq_j, np.array([0, 0, 0, 0, 0, 0, 1.0]))

    def full_v(self, v_js: np.ndarray, base_v: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio velocity: base twist [v, w] in the base frame (zero by default) then v_js."""
        return self._with_base(v_js, base_v, "v_js", "nv_j", self.nv_j, np.zeros(6))

    def _with_base(self, x, base, name: str, size_name: str, size: int, default: np.ndarray) -> np.ndarray:
        """``[base, x]`` on the last axis for a floating base (``base`` broadcast, ``default`` when None), else x."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1] != size:
            raise ValueError(f"{self.name}: {name} has {x.shape[-1]} entries, expected {size_name}={size}")
        if not self.floating_base:
            return x
        base = default if base is None else base
        return np.concatenate([np.broadcast_to(base, x.shape[:-1] + default.shape), x], axis=-1)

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
        ids = []
        for n in self.limb_names:
            fid = self.limb_frame_id(n)
            ids.append(self.model.frames[fid].parentJoint if fid is not None else self.model.getJointId(n))
        return ids

    def limb_frame_id(self, name: str) -> int | None:
        """The id of the body (else fixed-joint, else operational) frame named ``name``, or None. Frames are looked
        up by type: a URDF may give a link and a joint the same name (Pinocchio refuses an untyped lookup then)."""
        import pinocchio as pin

        for t in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT, pin.FrameType.OP_FRAME):
            if self.model.existFrame(name, t):
                return self.model.getFrameId(name, t)
        return None
