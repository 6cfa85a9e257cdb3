"""Observation specs: a named, ordered list of fields concatenated into one vector with one representation.

``spec = observation(robot, ["q_js", "v_js", "base_ang_vel", "feet_pos"])`` gives ``spec.rep`` (the direct sum
of the field reps), ``spec.dim``, ``spec.slices[name]``, and ``spec.offset`` x0 (non-zero only on affine fields
such as ``q_js`` with q0 != 0) so that the whole observation transforms as x -> rho(g) (x - x0) + x0.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..groups import FiniteGroup
from ..reps import Rep, direct_sum
from . import fields as F
from .augmentation import ObservationSpecBase, augment
from .fields import ObservableError

__all__ = ["Field", "ObservationSpec", "observation", "FIELD_NAMES", "field_rep"]


@dataclass(frozen=True)
class Field:
    """One named block of an observation: its rep and its affine offset (``None`` for a linear field).

    Args:
        name: the field's name (unique within an observation).
        rep: how the group acts on the block.
        offset: x0 of the affine action x -> rho(g) (x - x0) + x0, shape (rep.dim,); None for x0 = 0.
    """

    name: str
    rep: Rep
    offset: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return self.rep.dim


def _symmetry_of(obj):
    """(RobotSymmetry | None, FiniteGroup) from a Robot, a RobotSymmetry or a bare FiniteGroup."""
    from ..robots.symmetry import RobotSymmetry

    if isinstance(obj, RobotSymmetry):
        return obj, obj.group
    sym = getattr(obj, "symmetry", None)
    if isinstance(sym, RobotSymmetry):
        return sym, sym.group
    if isinstance(obj, FiniteGroup):
        return None, obj
    raise ObservableError(f"expected a Robot, a RobotSymmetry or a FiniteGroup, got {type(obj).__name__}")


def _need_limbs(sym) -> Rep:
    if sym.rep_limbs is None:
        raise ObservableError(f"robot {sym.robot_name!r} has no limb representation (rep_limbs is None); "
                              "per-limb fields (feet_pos, feet_vel, contact_forces, contacts, contact_state) "
                              "need it")
    return sym.rep_limbs


def _need_base(sym, name: str) -> None:
    if not sym.floating_base:
        raise ObservableError(f"field {name!r} needs a floating base, but robot {sym.robot_name!r} is fixed-base")


def _q_cos_sin(sym) -> Field:
    if sym.rep_Q.dim != sym.rep_TqQ.dim:
        raise ObservableError("'q_js_cos_sin' needs one angle per joint; this robot's rep_Q already stores "
                              "continuous joints as (cos, sin) pairs, use 'q_js'")
    return Field("q_js_cos_sin", F.cos_sin_rep(sym.rep_Q, sym.q0))


def _base(fn: Callable[[Rep], Rep]):
    def build(sym, name):
        _need_base(sym, name)
        return Field(name, fn(sym.rep_E3))
    return build


_BUILDERS: dict[str, Callable] = {
    "q_js": lambda s, n: Field(n, s.rep_Q, s.q0.copy() if np.any(s.q0 != 0) else None),
    "q_js_cos_sin": lambda s, n: _q_cos_sin(s),
    "v_js": lambda s, n: Field(n, s.rep_TqQ),
    "a_js": lambda s, n: Field(n, s.rep_TqQ),
    "tau_js": lambda s, n: Field(n, s.rep_TqQ),
    "base_pos": _base(F.vector_rep),
    "base_lin_vel": _base(F.vector_rep),
    "base_ang_vel": _base(F.pseudovector_rep),
    "base_lin_acc": _base(F.vector_rep),
    "base_ori": _base(F.rotation_rep),
    "base_quat": _base(F.quaternion_rep),
    "base_euler": _base(F.euler_rep),
    "gravity": lambda s, n: Field(n, F.vector_rep(s.rep_E3)),
    "feet_pos": lambda s, n: Field(n, F.limb_stack_rep(_need_limbs(s), F.vector_rep(s.rep_E3))),
    "feet_vel": lambda s, n: Field(n, F.limb_stack_rep(_need_limbs(s), F.vector_rep(s.rep_E3))),
    "contact_forces": lambda s, n: Field(n, F.limb_stack_rep(_need_limbs(s), F.vector_rep(s.rep_E3))),
    "contacts": lambda s, n: Field(n, _need_limbs(s)),
    "contact_state": lambda s, n: Field(n, F.contact_state_rep(_need_limbs(s))),
    "com_momentum": lambda s, n: Field(n, F.momentum_rep(s.rep_E3)),
}

#: the built-in field names understood by :func:`observation`
FIELD_NAMES: tuple[str, ...] = tuple(_BUILDERS)


def field_rep(robot_or_symmetry, name: str) -> Rep:
    """The rep of one built-in field of a robot (see :data:`FIELD_NAMES`).

    Args:
        robot_or_symmetry: a Robot or a RobotSymmetry.
        name: a built-in field name.

    Returns:
        The field's rep (its offset, if any, is the spec's: :func:`observation`).
    """
    sym, _ = _symmetry_of(robot_or_symmetry)
    return _builtin(sym, name).rep


#: names of the RL layouts (:mod:`morphsym.rl.layout`) and the observation field of the same quantity; not aliases,
#: since the RL terms are relative to a default pose / scaled, so the error says which one to use
RL_TERM_FIELDS = {"joint_pos": "q_js", "joint_vel": "v_js", "joint_torques": "tau_js", "joint_targets": "q_js",
                  "last_actions": "q_js", "projected_gravity": "gravity", "foot_contacts": "contacts"}


def _builtin(sym, name: str) -> Field:
    if name not in _BUILDERS:
        hint = ""
        if name in RL_TERM_FIELDS:
            hint = (f"; {name!r} is a term of the RL layouts (morphsym.rl.obs_layout / action_layout: joint terms "
                    f"relative to a default pose, in the simulator's joint order); the observation field of the same "
                    f"quantity is {RL_TERM_FIELDS[name]!r}")
        raise ObservableError(f"unknown field {name!r}{hint}; known fields: {', '.join(FIELD_NAMES)} "
                              "(or give a user field as (name, rep) or (name, rep, offset))")
    if sym is None:
        raise ObservableError(f"built-in field {name!r} needs a robot or RobotSymmetry, not a bare group")
    return _BUILDERS[name](sym, name)


def _user_field(item, group: FiniteGroup) -> Field:
    if isinstance(item, Field):
        fld = item
    elif isinstance(item, tuple) and len(item) in (2, 3) and isinstance(item[0], str):
        fld = Field(item[0], item[1], None if len(item) == 2 or item[2] is None else item[2])
    else:
        raise ObservableError(f"cannot interpret field {item!r}: give a built-in name, (name, rep) or "
                              "(name, rep, offset)")
    if not isinstance(fld.rep, Rep):
        raise ObservableError(f"field {fld.name!r}: expected a Rep, got {type(fld.rep).__name__}")
    if fld.rep.group != group:
        raise ObservableError(f"field {fld.name!r} has a rep of group {fld.rep.group.name}, not of the "
                              f"robot's group {group.name} (build it from the same FiniteGroup object)")
    if fld.offset is not None:
        off = np.asarray(fld.offset, dtype=np.float64).reshape(-1)
        if off.shape != (fld.rep.dim,):
            raise ObservableError(f"field {fld.name!r}: offset has {off.size} entries, its rep has dim "
                                  f"{fld.rep.dim}")
        if not np.all(np.isfinite(off)):
            raise ObservableError(f"field {fld.name!r}: offset has non-finite entries (every augmented value "
                                  "would be NaN)")
        fld = Field(fld.name, fld.rep, off if np.any(off != 0) else None)
    return fld


class ObservationSpec(ObservationSpecBase):
    """An ordered list of :class:`Field` s; the observation x transforms as x -> rho(g) (x - x0) + x0.

    Attributes: ``rep`` (direct sum), ``dim``, ``fields`` (names, in order), ``slices`` (name -> slice),
    ``offset`` (x0, shape (dim,)), ``field_reps`` (name -> Rep), ``group``, ``robot_name``.
    Usually built by :func:`observation` (or ``robot.observation(...)``).

    Args:
        fields: the fields, in order (distinct names, reps of ``group``).
        group: the group they are reps of.
        robot_name: the robot the fields describe, if any.

    Raises:
        ObservableError: for no fields, duplicate names, reps of another group, or offsets of the wrong shape or
            with non-finite entries.
    """

    def __init__(self, fields: Sequence[Field], group: FiniteGroup, robot_name: str | None = None):
        if not fields:
            raise ObservableError("an observation needs at least one field")
        names = [f.name for f in fields]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ObservableError(f"duplicate field names in observation: {dup}")
        for f in fields:
            if not isinstance(f, Field) or not isinstance(f.rep, Rep):
                raise ObservableError(f"an ObservationSpec takes Fields with a Rep, got {f!r}")
            if f.rep.group != group:
                raise ObservableError(f"field {f.name!r} has a rep of group {f.rep.group.name}, not of the spec's "
                                      f"group {group.name}: element indices would mean other elements")
        self.group = group
        self.robot_name = robot_name
        self.fields = names
        self.field_reps = {f.name: f.rep for f in fields}
        self.slices: dict[str, slice] = {}
        start = 0
        for f in fields:
            self.slices[f.name] = slice(start, start + f.dim)
            start += f.dim
        self.dim = start
        self.rep = direct_sum(*[f.rep for f in fields], name="observation")
        self.offset = np.zeros(self.dim)
        for f in fields:
            if f.offset is not None:
                off = np.asarray(f.offset, dtype=np.float64)
                if off.shape != (f.dim,):  # a length-1 offset used to broadcast over the whole field
                    raise ObservableError(f"field {f.name!r}: offset has shape {off.shape}, its rep has dim {f.dim}")
                if not np.all(np.isfinite(off)):
                    raise ObservableError(f"field {f.name!r}: offset has non-finite entries")
                self.offset[self.slices[f.name]] = off

    @property
    def is_affine(self) -> bool:
        """True when some field has a non-zero offset (x -> rho (x - x0) + x0 is not linear)."""
        return bool(np.any(self.offset != 0))

    def __repr__(self) -> str:
        parts = ", ".join(f"{n}:{self.slices[n].stop - self.slices[n].start}" for n in self.fields)
        return f"ObservationSpec({self.group.name}, dim={self.dim}, [{parts}])"

    def __len__(self) -> int:
        return self.dim

    def _check_dim(self, x) -> None:
        shape = tuple(x.shape)
        if not shape or shape[-1] != self.dim:
            raise ObservableError(f"observation has last dimension {shape[-1] if shape else None}, the spec "
                                  f"{self!r} has dim {self.dim}")

    def split(self, x) -> dict:
        """Field name -> ``x[..., slice]`` (views) for an array or tensor with last dimension ``dim``."""
        self._check_dim(x)
        return {n: x[..., s] for n, s in self.slices.items()}

    def join(self, parts: Mapping):
        """Concatenate ``{name: (..., field_dim)}`` along the last axis in spec order (NumPy or torch)."""
        missing = [n for n in self.fields if n not in parts]
        extra = [n for n in parts if n not in self.slices]
        if missing or extra:
            raise ObservableError(f"join needs exactly the fields {self.fields}; missing {missing}, extra {extra}")
        blocks = []
        for n in self.fields:
            b = parts[n]
            want = self.slices[n].stop - self.slices[n].start
            if b.shape[-1] != want:
                raise ObservableError(f"field {n!r} has last dimension {b.shape[-1]}, expected {want}")
            blocks.append(b)
        first = blocks[0]
        if hasattr(first, "detach"):  # torch
            import torch

            return torch.cat(blocks, dim=-1)
        return np.concatenate(blocks, axis=-1)

    def check_group(self, robot_or_symmetry_or_group) -> None:
        """Raise unless ``robot_or_symmetry_or_group`` has this spec's group object."""
        _, G = _symmetry_of(robot_or_symmetry_or_group)
        if G != self.group:
            raise ObservableError(f"this observation spec is for group {self.group.name} "
                                  f"(robot {self.robot_name!r}), not for the given {G.name}")

    def apply(self, g, x):
        """rho(g) (x - x0) + x0 for one element g (see :func:`morphsym.observables.augment`)."""
        return augment(x, self, g)


def observation(robot_or_symmetry, fields: Sequence) -> ObservationSpec:
    """The observation spec of ``fields`` (built-in names from :data:`FIELD_NAMES` or user fields).

    Args:
        robot_or_symmetry: a Robot, a RobotSymmetry (also one read by ``morphsym.load_symmetry``), or a
            FiniteGroup (user fields only).
        fields: built-in names (``q_js``, ``v_js``, ``base_lin_vel``, ``base_ang_vel``, ``gravity``, ``feet_pos``,
            ``contact_state``, ... :data:`FIELD_NAMES`) or user fields ``(name, rep)``, ``(name, rep, offset)`` or
            :class:`Field`, with ``rep`` a rep of the robot's group.

    Returns:
        The spec: x transforms as rho(g) (x - x0) + x0 with rho the direct sum of the fields' reps.

    Raises:
        ObservableError: for an unknown name (the message lists the known ones), a field a fixed-base robot
            lacks, or a user field of another group.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import regular, trivial
        >>> G = cyclic(2)
        >>> spec = observation(G, [("pair", regular(G)), ("height", trivial(G), [0.3])])
        >>> spec, spec.slices["height"], spec.is_affine
        (ObservationSpec(C2, dim=3, [pair:2, height:1]), slice(2, 3, None), True)
    """
    sym, G = _symmetry_of(robot_or_symmetry)
    if isinstance(fields, (str, bytes)) or not isinstance(fields, Sequence):
        raise ObservableError(f"fields must be a list of names or (name, rep) pairs, got {fields!r}")
    built = [_builtin(sym, f) if isinstance(f, str) else _user_field(f, G) for f in fields]
    return ObservationSpec(built, G, robot_name=sym.robot_name if sym is not None else None)
