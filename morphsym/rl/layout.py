"""Observation and action layouts for RL: named terms in the base frame, each with its rep of the robot's G.

A layout is an ordered list of terms concatenated into one vector ``x`` that transforms as
``x -> rho(g) (x - x0) + x0`` (``layout.rep`` = direct sum of the term reps, ``layout.offset`` = x0). Terms:

========================  ====  =====================================================================
term                      size  action of g (R = rho_E3(g), rho_Q / rho_TqQ the joint-space reps)
========================  ====  =====================================================================
``base_lin_vel``          3     vector: v -> R v (base frame B' = R B R^T, so R^T-frame values map by R)
``base_ang_vel``          3     pseudo-vector: w -> det(R) R w
``projected_gravity``     3     vector (gravity is fixed by R, so B'^T g = R B^T g)
``velocity_command``      3     (vx, vy) a planar vector (R's xy block), yaw rate a pseudo-scalar det(R) R_zz
``joint_pos``             nq    joint positions relative to the default pose: q - q_d -> rho_Q(q - q_d - x0) + x0,
                                x0 = scale (q0 - q_d) (linear when the default pose is fixed by G)
``joint_vel``             nv    rho_TqQ
``last_actions``          na    the action layout's rep and offset
``height_scan``           nx*ny heights on a grid centred at the base: a signed permutation of cells
``foot_contacts``         L     0/1 per foot: the limb permutation
``gait_phase``            2L    per-foot clock (sin phi_k, cos phi_k): permuted with the feet, values unchanged
                                (a mirrored gait swaps which foot has which phase; time is not reversed)
``clock``                 2     one global (sin phi, cos phi): invariant
========================  ====  =====================================================================

Actions: ``joint_targets`` (position targets relative to the default pose, times ``1/scale``: transform like
``joint_pos``) or ``joint_torques`` (rho_TqQ). Layouts are built from names (sizes from the robot) or from
``(term, size)`` pairs, whose sizes are checked.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..observables import Field, ObservableError, ObservationSpec, augment
from ..observables import fields as F
from ..reps import Rep, tensor, trivial

__all__ = ["LayoutError", "Layout", "OBS_TERMS", "ACTION_TERMS", "obs_layout", "action_layout",
           "value_layout", "concat_layouts", "command_rep", "symmetry_of"]

OBS_TERMS = ("base_lin_vel", "base_ang_vel", "projected_gravity", "velocity_command", "joint_pos", "joint_vel",
             "last_actions", "height_scan", "foot_contacts", "gait_phase", "clock")
ACTION_TERMS = ("joint_targets", "joint_torques")


class LayoutError(ObservableError):
    """An unknown term, a size that does not match the robot, or a term the robot's symmetry cannot act on."""


def symmetry_of(robot_or_symmetry):
    """The RobotSymmetry of a Robot (its identified symmetry) or a RobotSymmetry itself."""
    from ..robots import RobotSymmetry

    if isinstance(robot_or_symmetry, RobotSymmetry):
        return robot_or_symmetry
    sym = getattr(robot_or_symmetry, "symmetry", None)
    if isinstance(sym, RobotSymmetry):
        return sym
    raise LayoutError(f"expected a Robot or a RobotSymmetry, got {type(robot_or_symmetry).__name__}")


def command_rep(rep_E3: Rep) -> Rep:
    """(vx, vy, yaw rate): R's xy block on the planar velocity, det(R) R_zz on the yaw rate."""
    mats = rep_E3.matrices()
    if np.abs(mats[:, 2, :2]).max() > 1e-9 or np.abs(mats[:, :2, 2]).max() > 1e-9:
        raise LayoutError("velocity_command needs every R = rho_E3(g) to keep the ground plane (no mixing of z "
                          "with x, y)")
    out = np.zeros_like(mats)
    out[:, :2, :2] = mats[:, :2, :2]
    out[:, 2, 2] = np.round(np.linalg.det(mats)) * mats[:, 2, 2]
    return Rep(rep_E3.group, matrices=out, name="velocity_command")


def _default_pose(sym, default_pose) -> np.ndarray:
    if sym.rep_Q.dim != sym.rep_TqQ.dim:
        raise LayoutError(f"robot {sym.robot_name!r} has continuous joints stored as (cos, sin) pairs; joint_pos "
                          "relative to a default pose needs one angle per joint")
    if default_pose is None:
        return sym.q0.copy()
    q = np.asarray(default_pose, dtype=np.float64).reshape(-1)
    if q.shape != (sym.rep_Q.dim,):
        raise LayoutError(f"default_pose has {q.size} entries, robot {sym.robot_name!r} has {sym.rep_Q.dim} joints")
    if not np.all(np.isfinite(q)):
        raise LayoutError("default_pose has non-finite entries")
    return q


def _scale(value, what: str) -> float:
    s = float(value)
    if not np.isfinite(s) or s <= 0:
        raise LayoutError(f"{what} must be a positive finite number, got {value!r}")
    return s


def _limb_rep(sym, feet) -> Rep:
    if sym.rep_limbs is None:
        raise LayoutError(f"robot {sym.robot_name!r} has no limb representation; foot terms need one")
    if feet is None:
        return sym.rep_limbs
    if isinstance(feet, (str, bytes)):
        raise LayoutError(f"feet must be a list of limb names, got the string {feet!r}")
    names = list(feet)
    dupes = sorted({f for f in names if names.count(f) > 1}, key=str)
    if dupes:
        raise LayoutError(f"feet {names} name {dupes} more than once; each limb may appear once")
    unknown = [f for f in names if f not in sym.limb_names]
    if unknown or not names:
        raise LayoutError(f"unknown feet {unknown or names}; the robot's limbs are {sym.limb_names}")
    idx = [sym.limb_names.index(f) for f in names]
    perms = np.empty((len(sym.group), len(idx)), dtype=np.int64)
    for a in range(len(sym.group)):
        src = sym.rep_limbs.perms[a, idx]  # (rho(g) c)[k] = c[perm[k]]
        if not np.all(np.isin(src, idx)):
            raise LayoutError(f"feet {names} are not closed under {sym.group.names[a]!r} (it maps them onto other "
                              f"limbs of {sym.limb_names})")
        perms[a] = [idx.index(int(s)) for s in src]
    return Rep(sym.group, perms=perms, name="feet")


class Layout:
    """An ordered list of terms: ``terms``, ``sizes``, ``slices``, ``dim``, ``rep``, ``offset``, ``spec``.

    ``spec`` is the :class:`~morphsym.observables.ObservationSpec` of the terms (so ``augment`` applies);
    ``apply(g, x)`` is ``rho(g) (x - x0) + x0``.
    """

    def __init__(self, fields: Sequence[Field], group, robot_name: str | None, kind: str):
        self.spec = ObservationSpec(list(fields), group, robot_name=robot_name)
        self.kind = kind
        self.group = group
        self.robot_name = robot_name
        self.terms = list(self.spec.fields)
        self.slices = dict(self.spec.slices)
        self.sizes = {t: s.stop - s.start for t, s in self.slices.items()}
        self.dim = self.spec.dim
        self.rep = self.spec.rep
        self.offset = self.spec.offset.copy()

    def __repr__(self) -> str:
        parts = ", ".join(f"{t}:{self.sizes[t]}" for t in self.terms)
        return f"Layout({self.kind}, {self.group.name}, dim={self.dim}, [{parts}])"

    def __len__(self) -> int:
        return self.dim

    def __deepcopy__(self, memo):  # rsl_rl deep-copies model configs; a layout is immutable and shares its group
        return self

    def apply(self, g, x):
        """rho(g) (x - x0) + x0 on the last axis (NumPy or torch), one gather."""
        return augment(x, self.spec, g)


def _requested(items) -> list[tuple[str, int | None]]:
    if isinstance(items, (str, bytes)) or not isinstance(items, Sequence):
        raise LayoutError(f"terms must be a list of names or (name, size) pairs, got {items!r}")
    out = []
    for it in items:
        if isinstance(it, str):
            out.append((it, None))
        elif isinstance(it, tuple) and len(it) == 2 and isinstance(it[0], str):
            size = it[1]
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
                raise LayoutError(f"term {it[0]!r}: size must be a positive integer, got {size!r}")
            out.append((it[0], int(size)))
        else:
            raise LayoutError(f"cannot interpret term {it!r}: give a name or a (name, size) pair")
    return out


def obs_layout(robot_or_symmetry, terms, *, default_pose=None, action: Layout | None = None,
               height_scan: dict | None = None, feet=None, joint_pos_scale: float = 1.0) -> Layout:
    """The observation layout of ``terms`` (names from :data:`OBS_TERMS` or ``(name, size)`` pairs).

    ``default_pose`` (nq,): the pose joint_pos is relative to (default q0); ``action``: the action layout
    (needed for ``last_actions``); ``height_scan``: ``{"shape": (nx, ny), "spacing": d}``; ``feet``: limb
    names of the foot terms (default all of the robot's limbs, in its order).
    """
    sym = symmetry_of(robot_or_symmetry)
    G = sym.group
    fields = []
    for name, size in _requested(terms):
        if name in ("base_lin_vel", "base_ang_vel", "projected_gravity", "velocity_command") and not sym.floating_base:
            raise LayoutError(f"term {name!r} needs a floating base, robot {sym.robot_name!r} is fixed-base")
        if name in ("base_lin_vel", "projected_gravity"):
            fld = Field(name, F.vector_rep(sym.rep_E3))
        elif name == "base_ang_vel":
            fld = Field(name, F.pseudovector_rep(sym.rep_E3))
        elif name == "velocity_command":
            fld = Field(name, command_rep(sym.rep_E3))
        elif name == "joint_pos":
            qd = _default_pose(sym, default_pose)
            s = _scale(joint_pos_scale, "joint_pos_scale")
            fld = Field(name, sym.rep_Q, s * (sym.q0 - qd))
        elif name == "joint_vel":
            fld = Field(name, sym.rep_TqQ)
        elif name == "last_actions":
            if not isinstance(action, Layout):
                raise LayoutError("term 'last_actions' needs the action layout (action=action_layout(...))")
            if action.group is not G:
                raise LayoutError("the action layout is of another group object than this robot's symmetry")
            fld = Field(name, action.rep, action.offset.copy())
        elif name == "height_scan":
            if not height_scan or "shape" not in height_scan:
                raise LayoutError("term 'height_scan' needs height_scan={'shape': (nx, ny), 'spacing': d}")
            fld = Field(name, F.height_map_rep(sym.rep_E3, height_scan["shape"], height_scan.get("spacing", 0.1)))
        elif name == "foot_contacts":
            fld = Field(name, _limb_rep(sym, feet))
        elif name == "gait_phase":
            fld = Field(name, tensor(_limb_rep(sym, feet), trivial(G, 2)))
        elif name == "clock":
            fld = Field(name, trivial(G, 2))
        else:
            raise LayoutError(f"unknown observation term {name!r}; known terms: {', '.join(OBS_TERMS)}")
        if size is not None and size != fld.dim:
            raise LayoutError(f"term {name!r} has size {fld.dim} for robot {sym.robot_name!r}, got {size}")
        fields.append(fld)
    try:
        return Layout(fields, G, sym.robot_name, "observation")
    except ObservableError as exc:
        raise LayoutError(str(exc)) from None


def action_layout(robot_or_symmetry, kind: str = "joint_targets", *, default_pose=None, scale: float = 1.0,
                  size: int | None = None) -> Layout:
    """The action layout: ``joint_targets`` (a = (q_target - q_default) / scale) or ``joint_torques``."""
    sym = symmetry_of(robot_or_symmetry)
    if kind == "joint_targets":
        qd = _default_pose(sym, default_pose)
        fld = Field(kind, sym.rep_Q, (sym.q0 - qd) / _scale(scale, "action scale"))
    elif kind == "joint_torques":
        fld = Field(kind, sym.rep_TqQ)
    else:
        raise LayoutError(f"unknown action term {kind!r}; known: {', '.join(ACTION_TERMS)}")
    if size is not None and (isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size != fld.dim):
        raise LayoutError(f"action {kind!r} has size {fld.dim} for robot {sym.robot_name!r}, got {size!r}")
    off = fld.offset if fld.offset is not None and np.any(fld.offset != 0) else None
    return Layout([Field(kind, fld.rep, off)], sym.group, sym.robot_name, "action")


def value_layout(group) -> Layout:
    """The invariant one-dimensional layout of a critic's value (trivial rep)."""
    return Layout([Field("value", trivial(group, 1))], group, None, "value")


def concat_layouts(layouts: Sequence[Layout], names: Sequence[str] | None = None) -> Layout:
    """The layout of several layouts concatenated (e.g. observation groups), terms named ``name.term``."""
    if not layouts:
        raise LayoutError("concat_layouts needs at least one layout")
    G = layouts[0].group
    names = list(names) if names is not None else [str(k) for k in range(len(layouts))]
    if len(names) != len(layouts):
        raise LayoutError(f"{len(names)} names for {len(layouts)} layouts")
    if len(layouts) == 1:
        return layouts[0]
    fields = []
    for nm, lay in zip(names, layouts):
        if lay.group is not G:
            raise LayoutError(f"layout {nm!r} is of another group object")
        for t in lay.terms:
            off = lay.offset[lay.slices[t]]
            fields.append(Field(f"{nm}.{t}", lay.spec.field_reps[t], off if np.any(off != 0) else None))
    return Layout(fields, G, layouts[0].robot_name, layouts[0].kind)
