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

Simulator orders. Joint terms are in the model's joint order (``RobotSymmetry.joint_names``, Pinocchio's
depth-first order) unless ``joint_order=[names]`` gives the simulator's order (Isaac Lab's type-major
``LF_HAA, LH_HAA, RF_HAA, RH_HAA, LF_HFE, ...``); foot terms follow ``feet_order=[names]`` likewise. With P the
permutation matrix from the model order to the simulator's (x_sim = P x_model), every joint rep becomes
P rho(g) P^T and the offsets, q0 and the default pose are read in the simulator's order (:func:`in_order`, once
for all terms). Height scans are ordered ``"yx"`` (x outer, y inner: cell (i, j) at i ny + j, the default) or
``"xy"`` (x inner: j nx + i, Isaac Lab's ``GridPatternCfg`` default), ``height_scan={"ordering": ...}``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ..observables import Field, ObservableError, ObservationSpec, augment
from ..observables import fields as F
from ..reps import Rep, tensor, trivial

__all__ = ["LayoutError", "Layout", "OBS_TERMS", "ACTION_TERMS", "HEIGHT_SCAN_ORDERINGS", "obs_layout",
           "action_layout", "value_layout", "concat_layouts", "command_rep", "symmetry_of", "in_order",
           "name_order", "reindex_rep", "height_scan_rep", "check_order"]

OBS_TERMS = ("base_lin_vel", "base_ang_vel", "projected_gravity", "velocity_command", "joint_pos", "joint_vel",
             "last_actions", "height_scan", "foot_contacts", "gait_phase", "clock")
ACTION_TERMS = ("joint_targets", "joint_torques")
#: height-scan cell orders: "yx" (x outer, y inner; i * ny + j) and "xy" (x inner; j * nx + i)
HEIGHT_SCAN_ORDERINGS = ("yx", "xy")
JOINT_TERMS = ("joint_pos", "joint_vel", "last_actions", "joint_targets", "joint_torques")
FOOT_TERMS = ("foot_contacts", "gait_phase")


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


def name_order(order, model_names: Sequence[str], what: str) -> np.ndarray:
    """``idx`` with ``order[k] == model_names[idx[k]]``: the simulator's k-th coordinate is the model's idx[k]-th.

    ``order`` must name every model name exactly once; names not in the model, missing or repeated are refused.
    """
    if isinstance(order, (str, bytes)) or not hasattr(order, "__iter__"):
        raise LayoutError(f"{what} must be a list of names, got {type(order).__name__} {order!r}")
    names = list(order)
    bad = [n for n in names if not isinstance(n, str)]
    if bad:
        raise LayoutError(f"{what} must list names (strings), got {bad}")
    model = list(model_names)
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
    problems = []
    unknown = [n for n in names if n not in model]
    repeated = [n for n, c in seen.items() if c > 1]
    missing = [n for n in model if n not in seen]
    if unknown:
        problems.append(f"not in the model: {unknown}")
    if repeated:
        problems.append(f"repeated: {repeated}")
    if missing:
        problems.append(f"missing: {missing}")
    if problems:
        raise LayoutError(f"{what} is not an order of the model's {len(model)} names ({'; '.join(problems)}); the "
                          f"model's order is {model}")
    return np.array([model.index(n) for n in names], dtype=np.int64)


def reindex_rep(rep: Rep, idx) -> Rep:
    """The rep on ``y = x[idx]``: P rho(g) P^T with P the permutation matrix of idx (y = P x).

    Signed permutations stay signed permutations: ``(rho'(g) y)[k] = s[idx[k]] y[inv[perm[idx[k]]]]``.
    """
    idx = np.asarray(idx, dtype=np.int64)
    if np.array_equal(idx, np.arange(rep.dim)):
        return rep
    inv = np.empty_like(idx)
    inv[idx] = np.arange(idx.size)
    if rep.is_signed_perm:
        return Rep(rep.group, perms=inv[rep.perms[:, idx]], signs=rep.signs[:, idx], name=rep.name, check=False)
    return Rep(rep.group, matrices=rep.matrices()[:, idx][:, :, idx], name=rep.name, check=False)


def in_order(robot_or_symmetry, joint_order=None, feet_order=None):
    """The robot's symmetry with its joints in ``joint_order`` and its feet in ``feet_order`` (names).

    rep_Q, rep_TqQ (and rep_limbs) are conjugated by the permutation from the model order to the given one,
    q0 is permuted with them; ``None`` keeps the model's order. The group object stays the same.

    Args:
        robot_or_symmetry: a Robot or a RobotSymmetry.
        joint_order: the simulator's joint names, a permutation of the model's ``joint_names``.
        feet_order: the simulator's foot names, a permutation of the model's ``limb_names``.

    Returns:
        The RobotSymmetry in those orders.

    Raises:
        LayoutError: for names that are not a permutation of the model's (the message names the missing and
            unknown ones).

    Example:
        >>> from morphsym.rl import quadruped_symmetry
        >>> sym = quadruped_symmetry(["g_s"])
        >>> sim = in_order(sym, list(reversed(sym.joint_names)))
        >>> sim.joint_names == list(reversed(sym.joint_names)), sim.group is sym.group
        (True, True)
    """
    sym = symmetry_of(robot_or_symmetry)
    changes = {}
    if joint_order is not None:
        idx = name_order(joint_order, sym.joint_names, "joint_order")
        if sym.rep_Q.dim != sym.rep_TqQ.dim:
            raise LayoutError(f"joint_order: robot {sym.robot_name!r} has continuous joints stored as (cos, sin) "
                              "pairs, which have no one-coordinate-per-joint order")
        changes.update(joint_names=[sym.joint_names[i] for i in idx], rep_Q=reindex_rep(sym.rep_Q, idx),
                       rep_TqQ=reindex_rep(sym.rep_TqQ, idx), q0=sym.q0[idx])
    if feet_order is not None:
        if sym.rep_limbs is None:
            raise LayoutError(f"feet_order: robot {sym.robot_name!r} has no limb representation")
        idx = name_order(feet_order, sym.limb_names, "feet_order")
        changes.update(limb_names=[sym.limb_names[i] for i in idx], rep_limbs=reindex_rep(sym.rep_limbs, idx))
    return replace(sym, **changes) if changes else sym


def height_scan_rep(rep_E3: Rep, height_scan) -> Rep:
    """The signed cell permutation of a height scan ``{"shape": (nx, ny), "spacing": d, "ordering": "yx"}``.

    ``"yx"``: x outer, y inner (cell (i, j) at i ny + j); ``"xy"``: x inner (at j nx + i), Isaac Lab's
    ``GridPatternCfg(ordering="xy")``; the "xy" rep is the "yx" one reindexed.
    """
    if not isinstance(height_scan, dict) or "shape" not in height_scan:
        raise LayoutError("term 'height_scan' needs height_scan={'shape': (nx, ny), 'spacing': d, "
                          "'ordering': 'yx' or 'xy'}")
    unknown = sorted(set(height_scan) - {"shape", "spacing", "ordering"})
    if unknown:
        raise LayoutError(f"height_scan has unknown keys {unknown}; known: shape, spacing, ordering")
    ordering = height_scan.get("ordering", "yx")
    if ordering not in HEIGHT_SCAN_ORDERINGS:
        raise LayoutError(f"height_scan ordering must be 'yx' or 'xy', got {ordering!r}")
    rep = F.height_map_rep(rep_E3, height_scan["shape"], height_scan.get("spacing", 0.1))
    if ordering == "yx":
        return rep
    nx, ny = (int(v) for v in height_scan["shape"])
    idx = (np.arange(nx)[None, :] * ny + np.arange(ny)[:, None]).ravel()  # k = j nx + i holds cell i ny + j
    return reindex_rep(rep, idx)


def command_rep(rep_E3: Rep) -> Rep:
    """(vx, vy, yaw rate): R's xy block on the planar velocity, det(R) R_zz on the yaw rate.

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).

    Returns:
        The rep of a velocity command on R^3.
    """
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


def _joint_scales(value, sym) -> np.ndarray | float:
    """A positive scale, or one per joint constant on the joint orbits (so diag(scale) commutes with rho_Q)."""
    if np.ndim(value) == 0:
        return _scale(value, "action scale")
    s = np.asarray(value, dtype=np.float64).reshape(-1)
    if s.shape != (sym.rep_Q.dim,):
        raise LayoutError(f"action scale has {s.size} entries, robot {sym.robot_name!r} has {sym.rep_Q.dim} joints")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise LayoutError(f"action scales must be positive and finite, got {s.tolist()}")
    if not sym.rep_Q.is_signed_perm:
        M = sym.rep_Q.matrices()
        if not np.allclose(M * s[None, None, :], s[None, :, None] * M):
            raise LayoutError("per-joint action scales do not commute with the joint rep: the scaled action would "
                              "not be symmetric")
        return s
    for a in range(len(sym.group)):
        bad = np.flatnonzero(~np.isclose(s[sym.rep_Q.perms[a]], s, rtol=1e-9, atol=0))
        if bad.size:
            k = int(bad[0])
            j = int(sym.rep_Q.perms[a, k])
            raise LayoutError(f"action scale {s[k]} of {sym.joint_names[k]!r} differs from {s[j]} of "
                              f"{sym.joint_names[j]!r}, which {sym.group.names[a]!r} maps onto it: the scaled "
                              "action would not be symmetric")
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
    """An ordered list of terms: ``terms``, ``sizes``, ``slices``, ``dim``, ``rep``, ``offset``, ``spec``,
    ``joint_order`` / ``feet_order`` (the names the joint / foot terms are ordered by, None without such terms).

    ``spec`` is the :class:`~morphsym.observables.ObservationSpec` of the terms (so ``augment`` applies);
    ``apply(g, x)`` is ``rho(g) (x - x0) + x0``. Built by :func:`obs_layout`, :func:`action_layout`,
    :func:`value_layout` and :func:`concat_layouts`.

    Args:
        fields: the terms as observation fields, in order.
        group: their group.
        robot_name: the robot's name.
        kind: ``"observation"``, ``"action"`` or ``"value"``.
        joint_order: the joint names the joint terms are ordered by.
        feet_order: the foot names the foot terms are ordered by.
    """

    def __init__(self, fields: Sequence[Field], group, robot_name: str | None, kind: str, *,
                 joint_order: Sequence[str] | None = None, feet_order: Sequence[str] | None = None):
        self.spec = ObservationSpec(list(fields), group, robot_name=robot_name)
        #: joint names in the order of the joint terms (None: no joint term), likewise the foot terms' feet
        self.joint_order = tuple(joint_order) if joint_order is not None else None
        self.feet_order = tuple(feet_order) if feet_order is not None else None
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
    out: list[tuple[str, int | None]] = []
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
               height_scan: dict | None = None, feet=None, joint_pos_scale: float = 1.0, joint_order=None,
               feet_order=None) -> Layout:
    """The observation layout of ``terms`` (names from :data:`OBS_TERMS` or ``(name, size)`` pairs).

    Args:
        robot_or_symmetry: a Robot or a RobotSymmetry (also one read by ``morphsym.load_symmetry``).
        terms: term names (``base_lin_vel``, ``base_ang_vel``, ``projected_gravity``, ``velocity_command``,
            ``joint_pos``, ``joint_vel``, ``last_actions``, ``height_scan``, ``foot_contacts``, ``gait_phase``,
            ``clock``) or ``(name, size)`` pairs, whose sizes are checked.
        default_pose: (nq,) the pose joint_pos is relative to, in ``joint_order`` (default q0).
        action: the action layout (needed for ``last_actions``).
        height_scan: ``{"shape": (nx, ny), "spacing": d, "ordering": "yx" | "xy"}`` for ``height_scan``.
        feet: a subset of the limbs for the foot terms, in its own order (instead of ``feet_order``).
        joint_pos_scale: the factor joint_pos is multiplied by.
        joint_order: the simulator's joint names in its order (default the model's, ``joint_names``).
        feet_order: its foot names in its order (default the model's ``limb_names``).

    Returns:
        The layout: ``dim``, ``slices``, ``rep`` and ``offset`` x0 (x -> rho(g) (x - x0) + x0).

    Raises:
        LayoutError: for an unknown term, a size that does not match the robot, a term a fixed-base robot lacks,
            or an order that is not a permutation of the model's names.

    Example:
        >>> from morphsym.rl import quadruped_symmetry
        >>> sym = quadruped_symmetry(["g_s"])          # the bundled quadruped's sagittal C2
        >>> act = action_layout(sym, "joint_targets", scale=0.25)
        >>> obs_layout(sym, ["base_ang_vel", "projected_gravity", ("joint_pos", 12), "joint_vel", "last_actions"],
        ...            action=act)
        Layout(observation, C2, dim=42, [base_ang_vel:3, projected_gravity:3, joint_pos:12, joint_vel:12,
               last_actions:12])
    """
    if feet is not None and feet_order is not None:
        raise LayoutError("give feet (a subset of limbs) or feet_order (all limbs in the simulator's order), not both")
    sym = in_order(robot_or_symmetry, joint_order, feet_order)
    G = sym.group
    fields, joints, feet_names = [], None, None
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
            fld = Field(name, height_scan_rep(sym.rep_E3, height_scan))
        elif name == "foot_contacts":
            fld = Field(name, _limb_rep(sym, feet))
        elif name == "gait_phase":
            fld = Field(name, tensor(_limb_rep(sym, feet), trivial(G, 2)))
        elif name == "clock":
            fld = Field(name, trivial(G, 2))
        else:
            raise LayoutError(f"unknown observation term {name!r}; known terms: {', '.join(OBS_TERMS)} (Isaac Lab's "
                              "and mjlab's names, e.g. velocity_commands, actions: morphsym.rl.isaaclab_layouts)")
        if size is not None and size != fld.dim:
            raise LayoutError(f"term {name!r} has size {fld.dim} for robot {sym.robot_name!r}, got {size}")
        if name in ("joint_pos", "joint_vel"):
            joints = sym.joint_names
        elif name == "last_actions" and joints is None and action is not None:  # a Layout: checked above
            joints = action.joint_order
        elif name in FOOT_TERMS:
            feet_names = list(feet) if feet is not None else sym.limb_names
        fields.append(fld)
    try:
        return Layout(fields, G, sym.robot_name, "observation", joint_order=joints, feet_order=feet_names)
    except ObservableError as exc:
        raise LayoutError(str(exc)) from None


def action_layout(robot_or_symmetry, kind: str = "joint_targets", *, default_pose=None,
                  scale: float | Sequence[float] | np.ndarray = 1.0,
                  size: int | None = None, joint_order=None) -> Layout:
    """The action layout: ``joint_targets`` (a = (q_target - q_default) / scale) or ``joint_torques``.

    Args:
        robot_or_symmetry: a Robot or a RobotSymmetry.
        kind: ``"joint_targets"`` (transforms like joint positions about the default pose) or
            ``"joint_torques"``.
        default_pose: (nq,) q_default, in ``joint_order`` (default q0).
        scale: the action scale, one number or one per joint (equal on joints the group maps onto each other),
            in ``joint_order``.
        size: the expected size, checked.
        joint_order: the simulator's joint names in the action's order (default the model's).

    Returns:
        The action layout (one term, ``kind``).

    Raises:
        LayoutError: for an unknown kind, a wrong size, or per-joint scales the group does not preserve.

    Example:
        >>> from morphsym.rl import quadruped_symmetry
        >>> action_layout(quadruped_symmetry(["g_s"]), "joint_targets", scale=0.25)
        Layout(action, C2, dim=12, [joint_targets:12])
    """
    sym = in_order(robot_or_symmetry, joint_order)
    if kind == "joint_targets":
        qd = _default_pose(sym, default_pose)
        fld = Field(kind, sym.rep_Q, (sym.q0 - qd) / _joint_scales(scale, sym))
    elif kind == "joint_torques":
        fld = Field(kind, sym.rep_TqQ)
    else:
        raise LayoutError(f"unknown action term {kind!r}; known: {', '.join(ACTION_TERMS)}")
    if size is not None and (isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size != fld.dim):
        raise LayoutError(f"action {kind!r} has size {fld.dim} for robot {sym.robot_name!r}, got {size!r}")
    off = fld.offset if fld.offset is not None and np.any(fld.offset != 0) else None
    return Layout([Field(kind, fld.rep, off)], sym.group, sym.robot_name, "action", joint_order=sym.joint_names)


def value_layout(group_or_robot, *, joint_order=None, feet_order=None) -> Layout:
    """The invariant one-dimensional layout of a critic's value (trivial rep).

    Args:
        group_or_robot: the group, or a robot / RobotSymmetry whose ``joint_order`` / ``feet_order`` are checked
            (a value has no joint coordinates, so they change nothing else).
        joint_order: the simulator's joint order (checked only).
        feet_order: the simulator's foot order (checked only).

    Returns:
        The layout of one invariant term ``value`` (an ``out_layout`` for :func:`~morphsym.rl.is_equivariant`).
    """
    from ..groups import FiniteGroup

    if isinstance(group_or_robot, FiniteGroup):
        if joint_order is not None or feet_order is not None:
            raise LayoutError("value_layout: joint_order / feet_order need the robot, not only its group")
        group = group_or_robot
    else:
        group = in_order(group_or_robot, joint_order, feet_order).group
    return Layout([Field("value", trivial(group, 1))], group, None, "value")


def concat_layouts(layouts: Sequence[Layout], names: Sequence[str] | None = None) -> Layout:
    """The layout of several layouts concatenated (e.g. observation groups), terms named ``name.term``.

    Args:
        layouts: layouts of one group object.
        names: a prefix per layout (default ``0``, ``1``, ...).

    Returns:
        The concatenated layout (rep the direct sum, offsets concatenated).
    """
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
    return Layout(fields, G, layouts[0].robot_name, layouts[0].kind,
                  joint_order=_common(lay.joint_order for lay in layouts),
                  feet_order=_common(lay.feet_order for lay in layouts))


def _common(orders):
    """The one joint or feet order of the layouts that have one; None when they differ (then not checked)."""
    have = {o for o in orders if o is not None}
    return next(iter(have)) if len(have) == 1 else None


def check_order(layout: Layout, joint_order=None, feet_order=None, what: str = "layout") -> None:
    """Refuse a layout whose joint / foot terms are in another order than the names given (None: not checked)."""
    for given, have, name in ((joint_order, layout.joint_order, "joint_order"),
                              (feet_order, layout.feet_order, "feet_order")):
        if given is None or have is None:
            continue
        if isinstance(given, (str, bytes)) or list(given) != list(have):
            raise LayoutError(f"{what} was built with {name} {list(have)}, not the given {name} {given!r}")
