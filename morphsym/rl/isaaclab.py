"""Isaac Lab-style tasks (Isaac Lab, mjlab) without importing them: layouts from a plain description of the
observation groups and actions, rsl_rl's ``symmetry_cfg``, and the description read from a live env.

A description is what the task's config says, in the simulator's order::

    obs_groups = {"policy": [("base_lin_vel", 3), ("base_ang_vel", 3), ("projected_gravity", 3),
                             ("velocity_commands", 3), ("joint_pos", 12), ("joint_vel", 12), ("actions", 12)]}
    action_joints = ["LF_HAA", "LH_HAA", "RF_HAA", "RH_HAA", "LF_HFE", ...]   # the action term's joint order

Term names are the env's (``velocity_commands``, ``command``, ``actions``, ``foot_contact``, ...; see
:data:`ALIASES`); each maps to a term of :mod:`morphsym.rl.layout` whose size is checked. A term the adapter does
not know is refused unless declared: ``invariant_terms=[name]`` (g x = x) or ``term_reps={name: Rep}`` /
``{name: (Rep, offset)}`` (x -> rho(g)(x - x0) + x0). A whole group passes through unchanged only when named in
``invariant_groups``. Height scans follow ``height_scan={"size": (lx, ly), "resolution": d, "ordering": "xy"}``
(Isaac Lab's and mjlab's ``GridPatternCfg``; ``"xy"`` = x inner, the default of both) or ``{"shape": (nx, ny)}``.

:func:`rsl_symmetry_cfg` returns the dict for rsl_rl's ``algorithm.symmetry_cfg``; its
``data_augmentation_func`` binds to the env on the first call (checks its action count and, where the env
exposes them, its action joint names and observation sizes), so the config can be written before the env exists.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Mapping, Sequence

import numpy as np

from ..observables import Field, ObservableError
from ..reps import Rep, trivial
from .augmentation import SymmetryAugmentation
from .layout import (
    ACTION_TERMS,
    OBS_TERMS,
    Layout,
    LayoutError,
    action_layout,
    in_order,
    obs_layout,
    symmetry_of,
)

__all__ = ["ALIASES", "FOOT_SCALAR_TERMS", "TaskLayouts", "isaaclab_layouts", "describe_env", "rsl_symmetry_cfg",
           "LazySymmetryFunction", "joint_values"]

#: env term names -> morphsym.rl.layout terms (Isaac Lab's velocity task and mjlab's)
ALIASES = {"velocity_commands": "velocity_command", "command": "velocity_command",
           "base_velocity": "velocity_command", "actions": "last_actions", "last_action": "last_actions",
           "joint_pos_rel": "joint_pos", "joint_vel_rel": "joint_vel", "foot_contact": "foot_contacts",
           "feet_contact": "foot_contacts"}
#: per-foot scalars (one value per foot, permuted with the feet): mjlab's critic terms
FOOT_SCALAR_TERMS = ("foot_height", "foot_air_time", "feet_air_time")
DESCRIPTION_KEYS = ("obs_groups", "action_joints", "action", "action_scale", "default_pose", "joint_order",
                    "feet_order", "height_scan", "invariant_terms", "term_reps", "invariant_groups", "aliases")


def joint_values(spec, names: Sequence[str], what: str) -> np.ndarray:
    """One value per joint of ``names`` from a number, a sequence in that order, or a mapping of names or regular
    expressions (Isaac Lab's ``{".*_HFE": 0.4}``) to values; a joint no key matches, or two keys give different
    values, is refused."""
    names = list(names)
    if isinstance(spec, Mapping):
        out = []
        for n in names:
            vals = {float(v) for k, v in spec.items() if k == n or re.fullmatch(str(k), n)}
            if not vals:
                raise LayoutError(f"{what}: no entry of {list(spec)} matches joint {n!r}")
            if len(vals) > 1:
                raise LayoutError(f"{what}: joint {n!r} matches entries with different values {sorted(vals)}")
            out.append(vals.pop())
        return np.array(out)
    arr = np.asarray(spec, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(len(names), float(arr))
    if arr.shape != (len(names),):
        raise LayoutError(f"{what} has {arr.size} entries for {len(names)} joints {names}")
    return arr


class TaskLayouts:
    """The layouts of an Isaac Lab-style task: ``obs_layouts`` (group -> Layout), ``act_layout``, ``symmetry``
    (in the simulator's joint order), and :meth:`augmentation` (rsl_rl's ``data_augmentation_func``).

    Args:
        symmetry: the RobotSymmetry in the simulator's joint order.
        obs_layouts: observation group -> Layout.
        act_layout: the action Layout.
    """

    def __init__(self, symmetry, obs_layouts: dict[str, Layout], act_layout: Layout):
        self.symmetry = symmetry
        self.obs_layouts = obs_layouts
        self.act_layout = act_layout

    def __repr__(self) -> str:
        groups = ", ".join(f"{k}:{v.dim}" for k, v in self.obs_layouts.items())
        return (f"TaskLayouts({self.symmetry.robot_name}, {self.symmetry.group.name}, [{groups}], "
                f"actions {self.act_layout.dim})")

    def __deepcopy__(self, memo):
        return self

    def augmentation(self, elements=None) -> SymmetryAugmentation:
        return SymmetryAugmentation(self.obs_layouts, self.act_layout, elements)


def _group_terms(group: str, terms) -> list[tuple[str, int]]:
    if isinstance(terms, (str, bytes)) or not isinstance(terms, Sequence):
        raise LayoutError(f"observation group {group!r} must be a list of (term, size) pairs, got {terms!r}")
    out = []
    for t in terms:
        if not (isinstance(t, (tuple, list)) and len(t) == 2 and isinstance(t[0], str)):
            raise LayoutError(f"observation group {group!r}: expected (term, size) pairs, got {t!r}")
        size = t[1]
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
            raise LayoutError(f"observation group {group!r}, term {t[0]!r}: size must be a positive integer, got "
                              f"{size!r}")
        out.append((t[0], int(size)))
    names = [n for n, _ in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise LayoutError(f"observation group {group!r} names terms {dupes} more than once")
    return out


def _grid(height_scan) -> dict | None:
    """``{"shape", "spacing", "ordering"}`` from a GridPatternCfg-like ``size`` + ``resolution`` or a shape."""
    if height_scan is None:
        return None
    if not isinstance(height_scan, Mapping):
        raise LayoutError(f"height_scan must be a mapping (size, resolution, ordering), got {height_scan!r}")
    hs = dict(height_scan)
    unknown = sorted(set(hs) - {"size", "resolution", "shape", "spacing", "ordering"})
    if unknown:
        raise LayoutError(f"height_scan has unknown keys {unknown}; known: size, resolution, shape, spacing, ordering")
    ordering = hs.get("ordering", "xy")
    if "shape" in hs:
        return {"shape": hs["shape"], "spacing": hs.get("spacing", hs.get("resolution", 0.1)), "ordering": ordering}
    if "size" not in hs or "resolution" not in hs:
        raise LayoutError("height_scan needs 'size' and 'resolution' (GridPatternCfg) or 'shape' (nx, ny)")
    res = float(hs["resolution"])
    if not np.isfinite(res) or res <= 0:
        raise LayoutError(f"height_scan resolution must be positive, got {hs['resolution']!r}")
    shape = tuple(int(round(float(s) / res)) + 1 for s in hs["size"])
    return {"shape": shape, "spacing": res, "ordering": ordering}


def _declared(name: str, size: int, G, invariant_terms, term_reps) -> Field | None:
    if name in term_reps:
        spec = term_reps[name]
        rep, off = spec if isinstance(spec, tuple) else (spec, None)
        if not isinstance(rep, Rep) or rep.group != G:
            raise LayoutError(f"term_reps[{name!r}] must be a Rep of the robot's group {G.name}")
        if rep.dim != size:
            raise LayoutError(f"term_reps[{name!r}] has dim {rep.dim}, the term has size {size}")
        if off is not None:
            off = np.asarray(off, dtype=np.float64).reshape(-1)
            if off.shape != (size,):
                raise LayoutError(f"term_reps[{name!r}] offset has {off.size} entries, the term has size {size}")
        return Field(name, rep, off)
    if name in invariant_terms:
        return Field(name, trivial(G, size))
    return None


def isaaclab_layouts(robot_or_symmetry, obs_groups: Mapping, action_joints: Sequence[str], *,
                     action: str = "joint_targets", action_scale=1.0, default_pose=None, joint_order=None,
                     feet_order=None, height_scan=None, invariant_terms=(), term_reps=None, invariant_groups=(),
                     aliases=None) -> TaskLayouts:
    """Layouts from an Isaac Lab-style description (see the module docstring).

    Args:
        robot_or_symmetry: a Robot or a RobotSymmetry (e.g. from ``morphsym.load_symmetry``).
        obs_groups: observation group name -> list of ``(term, size)`` pairs (or names), in the env's order.
        action_joints: the action term's joint names in its order.
        action: the action kind (``"joint_targets"`` or ``"joint_torques"``).
        action_scale: a number, a sequence in ``action_joints`` order, or a mapping of joint names / regular
            expressions.
        default_pose: likewise.
        joint_order: the joint order of the joint observations (default ``action_joints``).
        feet_order: the foot order of the foot terms.
        height_scan: the height scan's grid (``GridPatternCfg``-style ``size`` / ``resolution`` or ``shape``).
        invariant_terms: env terms declared invariant (g x = x).
        term_reps: env terms with a declared rep (``{name: Rep}`` or ``{name: (Rep, offset)}``).
        invariant_groups: observation groups passed through unchanged.
        aliases: env term name -> layout term, added to :data:`ALIASES`.

    Returns:
        The :class:`TaskLayouts` (observation layouts, action layout, the symmetry in the simulator's order).

    Raises:
        LayoutError: for an unknown term (not declared), a size that does not match the robot, or joint names
            that are not the robot's.
    """
    sym = symmetry_of(robot_or_symmetry)
    G = sym.group
    if not isinstance(obs_groups, Mapping) or not obs_groups:
        raise LayoutError(f"obs_groups must map group names to (term, size) lists, got {obs_groups!r}")
    if action not in ACTION_TERMS:
        raise LayoutError(f"unknown action {action!r}; known: {', '.join(ACTION_TERMS)}")
    term_reps = dict(term_reps or {})
    invariant_terms, invariant_groups = set(invariant_terms), set(invariant_groups)
    both = sorted(invariant_terms & set(term_reps))
    if both:
        raise LayoutError(f"terms {both} are declared both invariant and with a rep")
    unknown_groups = sorted(invariant_groups - set(obs_groups))
    if unknown_groups:
        raise LayoutError(f"invariant_groups {unknown_groups} are not observation groups ({list(obs_groups)})")
    names = dict(ALIASES, **(aliases or {}))
    act_sym = in_order(sym, action_joints)
    obs_joints = list(joint_order) if joint_order is not None else list(action_joints)
    obs_sym = in_order(sym, obs_joints, feet_order)
    qd = None if default_pose is None else joint_values(default_pose, action_joints, "default_pose")
    scale = action_scale if np.ndim(action_scale) == 0 and not isinstance(action_scale, Mapping) else \
        joint_values(action_scale, action_joints, "action_scale")
    act = action_layout(act_sym, action, default_pose=qd, scale=scale)
    obs_qd = None if qd is None else qd[[list(action_joints).index(n) for n in obs_joints]]
    kw = dict(default_pose=obs_qd, action=act, height_scan=_grid(height_scan))
    layouts = {}
    for group, terms in obs_groups.items():
        terms = _group_terms(group, terms)
        if group in invariant_groups:
            fields = [Field(group, trivial(G, sum(s for _, s in terms)))]
        else:
            fields = [_field(obs_sym, group, t, s, names, invariant_terms, term_reps, kw) for t, s in terms]
        try:
            layouts[group] = Layout(fields, G, sym.robot_name, "observation",
                                    joint_order=None if group in invariant_groups else obs_sym.joint_names,
                                    feet_order=None if group in invariant_groups else obs_sym.limb_names)
        except ObservableError as exc:
            raise LayoutError(f"observation group {group!r}: {exc}") from None
    return TaskLayouts(act_sym, layouts, act)


def _field(sym, group: str, name: str, size: int, names: Mapping, invariant_terms, term_reps, kw) -> Field:
    """A term's field: declared (term_reps, invariant_terms) or known (an alias of a layout term)."""
    term = names.get(name, name)
    if name in invariant_terms and (term in OBS_TERMS or term in FOOT_SCALAR_TERMS) and term != "clock":
        raise LayoutError(f"observation group {group!r}: term {name!r} is the known term {term!r}, which G does "
                          "not leave unchanged; remove it from invariant_terms (or give its rep in term_reps)")
    fld = _declared(name, size, sym.group, invariant_terms, term_reps)
    if fld is not None:
        return fld
    if term in FOOT_SCALAR_TERMS:
        term = "foot_contacts"
    if term not in OBS_TERMS:
        raise LayoutError(f"observation group {group!r}: unknown term {name!r} (size {size}); declare it with "
                          f"invariant_terms=[{name!r}] or term_reps={{{name!r}: rep}}, or add an alias to one of "
                          f"{', '.join(OBS_TERMS)}")
    if term == "height_scan" and kw["height_scan"] is None:  # the grid in the GridPatternCfg's words, not the layout's
        raise LayoutError(f"observation group {group!r}, term {name!r}: give the scan's grid, height_scan={{'size': "
                          "(lx, ly), 'resolution': d, 'ordering': 'xy'} (the GridPatternCfg) or {'shape': (nx, ny)}")
    try:
        lay = obs_layout(sym, [(term, size)], **kw)
    except LayoutError as exc:
        raise LayoutError(f"observation group {group!r}, term {name!r}: {exc}") from None
    return Field(name, lay.rep, lay.offset.copy() if np.any(lay.offset) else None)


# ------------------------------------------------------------------------------------ reading a live env
def _robot_entity(base, asset_name: str):
    scene = getattr(base, "scene", None)
    try:
        return scene[asset_name] if scene is not None else None
    except (KeyError, TypeError, AttributeError):
        return None


def _row(value, n: int):
    """A scalar or the first env's row of a (num_envs, n) tensor/array, as floats (None if neither)."""
    if isinstance(value, (int, float)):
        return float(value)
    arr = np.asarray(value.detach().cpu() if hasattr(value, "detach") else value, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == n:
        return arr[0]
    if arr.ndim == 1 and arr.shape[0] == n:
        return arr
    return None


def _action_description(base) -> dict:
    am = getattr(base, "action_manager", None)
    if am is None:
        return {}
    terms = list(getattr(am, "active_terms", []))
    if len(terms) != 1:
        raise LayoutError(f"the env has action terms {terms}; describe_env reads one joint action term (give "
                          "action_joints by hand)")
    term = am.get_term(terms[0])
    joints = next((list(getattr(term, a)) for a in ("joint_names", "target_names", "_joint_names", "_target_names")
                   if getattr(term, a, None) is not None), None)
    if joints is None:
        return {}
    cls = type(term).__name__.lower()
    out = {"action_joints": joints, "action": "joint_torques" if "effort" in cls else "joint_targets"}
    if "position" not in cls and "effort" not in cls:
        raise LayoutError(f"action term {terms[0]!r} is a {type(term).__name__}; joint position or effort actions "
                          "are supported")
    scale = _row(getattr(term, "scale", getattr(term, "_scale", 1.0)), len(joints))
    if scale is not None:
        out["action_scale"] = scale
    return out


def describe_env(env, asset_name: str = "robot") -> dict:
    """The description of a live Isaac Lab-style env, read from its managers (duck-typed, nothing imported):
    ``obs_groups`` (``observation_manager.active_terms`` and ``group_obs_term_dim``), ``action_joints``,
    ``action`` and ``action_scale`` (the one joint action term), ``joint_order`` and ``default_pose`` (the
    ``scene[asset_name]`` entity's ``joint_names`` and ``data.default_joint_pos``). Keys it cannot read are left
    out; height scans and undeclared terms still need the caller.

    Args:
        env: the env (or a wrapper with ``unwrapped``).
        asset_name: the scene entity of the robot.

    Returns:
        The description, keyword arguments of :func:`isaaclab_layouts`.

    Raises:
        LayoutError: for an observation manager without ``active_terms`` / ``group_obs_term_dim``.
    """
    base = getattr(env, "unwrapped", env)
    om = getattr(base, "observation_manager", None)
    if om is None:
        raise LayoutError(f"{type(env).__name__} has no observation_manager; describe the task by hand "
                          "(obs_groups=..., action_joints=...)")
    active, dims = getattr(om, "active_terms", None), getattr(om, "group_obs_term_dim", None)
    if not isinstance(active, Mapping) or not isinstance(dims, Mapping):
        raise LayoutError("the env's observation_manager has no active_terms / group_obs_term_dim mappings")
    out: dict = {"obs_groups": {g: [(t, int(np.prod(d))) for t, d in zip(ts, dims[g])] for g, ts in active.items()}}
    out.update(_action_description(base))
    robot = _robot_entity(base, asset_name)
    names = getattr(robot, "joint_names", None)
    if names is not None:
        out["joint_order"] = list(names)
        data = getattr(robot, "data", None)
        pose = _row(getattr(data, "default_joint_pos", None), len(names)) if data is not None else None
        if pose is not None and np.ndim(pose) == 1:
            out["default_pose"] = dict(zip(names, (float(v) for v in pose)))
    if isinstance(out.get("action_scale"), np.ndarray) and "action_joints" in out:
        out["action_scale"] = dict(zip(out["action_joints"], out["action_scale"].tolist()))
    return out


# ------------------------------------------------------------------------------------ rsl_rl symmetry_cfg
def _resolve(path: str):
    """``"package.module:attr.attr"`` -> the object (importlib), or a LayoutError saying what did not resolve."""
    if path.count(":") != 1 or not all(path.split(":")):
        raise LayoutError(f"data_augmentation_func {path!r} must be written 'module:function'")
    mod_name, attr = path.split(":")
    try:
        obj = importlib.import_module(mod_name)
    except ImportError as exc:
        raise LayoutError(f"data_augmentation_func {path!r} does not resolve: cannot import {mod_name!r} ({exc})") \
            from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise LayoutError(f"data_augmentation_func {path!r} does not resolve: {mod_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def _is_robot(obj) -> bool:
    try:
        symmetry_of(obj)
    except LayoutError:
        return False
    return True


def _call_factory(fn, env):
    """``fn(env=env)`` when fn takes ``env`` (or **kwargs), else ``fn()``."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return fn(env=env)
    takes_env = "env" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    return fn(env=env) if takes_env else fn()


class LazySymmetryFunction:
    """rsl_rl's ``data_augmentation_func`` that builds its layouts when first called (with rsl_rl's ``env=``).

    ``source``: TaskLayouts, a SymmetryAugmentation, a Robot / RobotSymmetry (with ``description``, or the
    description read by :func:`describe_env` from the env, overridden by the keys given), a callable taking
    ``env=`` (or nothing) that returns one of these, or ``"module:function"`` naming one (resolved at the first
    call). At binding the env's action count, and where the env exposes them its action joint names and
    observation group sizes, must match the layouts.
    """

    def __init__(self, source, description: Mapping | None = None, elements=None):
        self.source = source
        self.description = dict(description or {})
        self.elements = elements
        self._aug: SymmetryAugmentation | None = None

    def __deepcopy__(self, memo):  # rsl_rl copies configs; the binding is shared
        return self

    def __repr__(self) -> str:
        from ..robots import RobotSymmetry

        state = "bound" if self._aug is not None else "unbound"
        src = self.source  # a RobotSymmetry by its name and group, not its dataclass repr of every rep and residual
        what = f"RobotSymmetry({src.robot_name}, {src.group.name})" if isinstance(src, RobotSymmetry) else repr(src)
        return f"LazySymmetryFunction({what}, {state})"

    @property
    def bound(self) -> bool:
        return self._aug is not None

    def _build(self, obj, env, depth: int = 0) -> SymmetryAugmentation:
        if isinstance(obj, str):
            obj = _resolve(obj)
        if isinstance(obj, SymmetryAugmentation):
            return obj
        if isinstance(obj, TaskLayouts):
            return obj.augmentation(self.elements)
        if _is_robot(obj):
            desc = dict(self.description)
            if "obs_groups" not in desc or "action_joints" not in desc:
                if env is None:
                    raise LayoutError("the symmetry function has no description and was called without env=")
                desc = {**describe_env(env), **desc}
            return isaaclab_layouts(obj, **desc).augmentation(self.elements)
        if callable(obj) and depth == 0:
            return self._build(_call_factory(obj, env), env, depth + 1)
        raise LayoutError(f"data_augmentation_func source gave {type(obj).__name__}; expected TaskLayouts, a "
                          "SymmetryAugmentation, a Robot / RobotSymmetry, or a callable returning one")

    def bind(self, env=None) -> SymmetryAugmentation:
        """Build (once) and check against ``env``; returns the SymmetryAugmentation."""
        if self._aug is None:
            aug = self._build(self.source, env)
            _check_env(aug, env)
            self._aug = aug
        return self._aug

    def __call__(self, env=None, obs=None, actions=None):
        return self.bind(env)(env=env, obs=obs, actions=actions)


def _check_env(aug: SymmetryAugmentation, env) -> None:
    """The env's action count, action joint names and observation group sizes (those it exposes) must match."""
    if env is None:
        return
    n = getattr(env, "num_actions", None)
    if isinstance(n, (int, np.integer)) and int(n) != aug.act_layout.dim:
        raise LayoutError(f"the env has {int(n)} actions, the action layout {aug.act_layout.dim}")
    try:
        desc = describe_env(env)
    except LayoutError:
        return
    joints = desc.get("action_joints")
    built = aug.act_layout.joint_order
    if joints is not None and built is not None and list(joints) != list(built):
        raise LayoutError(f"the env's action joints are {list(joints)}, the layouts were built for "
                          f"{list(built)}")
    for group, terms in desc.get("obs_groups", {}).items():
        lay = aug.obs_layouts.get(group)
        size = sum(s for _, s in terms)
        if lay is not None and lay.dim != size:
            raise LayoutError(f"the env's observation group {group!r} has size {size}, its layout {lay.dim}")


def rsl_symmetry_cfg(source, *, use_data_augmentation: bool = True, use_mirror_loss: bool = False,
                     mirror_loss_coeff: float | None = None, elements=None, **description) -> dict:
    """rsl_rl's ``algorithm["symmetry_cfg"]`` (rsl-rl-lib 5/6: ``use_data_augmentation``, ``use_mirror_loss``,
    ``data_augmentation_func``, ``mirror_loss_coeff``; rsl_rl adds ``env`` itself).

    ``source`` and ``description`` (the keyword arguments of :func:`isaaclab_layouts`) as for
    :class:`LazySymmetryFunction`; a Robot with ``obs_groups`` and ``action_joints`` is built now, so a bad
    description fails here. ``mirror_loss_coeff`` defaults to 1.0 with the mirror loss, else 0.0.

    Args:
        source: TaskLayouts, a SymmetryAugmentation, a Robot / RobotSymmetry, a callable taking ``env=`` that
            returns one of these, or ``"module:function"`` naming one (resolved on the first call).
        use_data_augmentation: rsl_rl's flag.
        use_mirror_loss: rsl_rl's flag.
        mirror_loss_coeff: rsl_rl's coefficient (default as above).
        elements: group element indices to stack (default all of G).
        **description: the keyword arguments of :func:`isaaclab_layouts` (read from the env on the first call
            where left out, :func:`describe_env`).

    Returns:
        The dict to put under ``algorithm["symmetry_cfg"]``.
    """
    unknown = sorted(set(description) - set(DESCRIPTION_KEYS))
    if unknown:
        raise LayoutError(f"rsl_symmetry_cfg got unknown keys {unknown}; description keys: "
                          f"{', '.join(DESCRIPTION_KEYS)}")
    for flag, v in (("use_data_augmentation", use_data_augmentation), ("use_mirror_loss", use_mirror_loss)):
        if not isinstance(v, bool):
            raise LayoutError(f"{flag} must be True or False, got {v!r}")
    coeff = (1.0 if use_mirror_loss else 0.0) if mirror_loss_coeff is None else mirror_loss_coeff
    if isinstance(coeff, bool) or not isinstance(coeff, (int, float)) or not np.isfinite(coeff) or coeff < 0:
        raise LayoutError(f"mirror_loss_coeff must be a finite number >= 0, got {mirror_loss_coeff!r}")
    if use_mirror_loss and coeff == 0:
        raise LayoutError("use_mirror_loss with mirror_loss_coeff 0 adds nothing to the loss")
    if not isinstance(source, str) and _is_robot(source) and "obs_groups" in description \
            and "action_joints" in description:
        source = isaaclab_layouts(source, **description)
    func = LazySymmetryFunction(source, description, elements)
    return {"use_data_augmentation": use_data_augmentation, "use_mirror_loss": use_mirror_loss,
            "data_augmentation_func": func, "mirror_loss_coeff": float(coeff)}
