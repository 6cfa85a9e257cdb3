"""The reference implementation's (MorphoSymm's) robot configuration files: export, import and cross-check.

A MorphoSymm robot config is a YAML mapping with a ``group_label`` (``C2``, ``C3``, ``K4``, ``D4``, ``DH2``) and,
for each generator of the escnn group that label names, in escnn's generator order, a one-line permutation and
a list of signs per joint-space coordinate: ``permutation_Q_js`` / ``reflection_Q_js`` on the ``nq_j`` position
coordinates and ``permutation_TqQ_js`` / ``reflection_TqQ_js`` on the ``nv_j`` velocity coordinates, in
Pinocchio's joint order. The convention is morphsym's: ``(rho(g) q)[i] = s_i q[perm_i]``, acting on the joint
positions measured from ``q_zero`` (the full ``nq = 7 + nq_j`` configuration of the free-flyer model), which is
morphsym's affine offset ``q0``. The Euclidean action of each generator is fixed by the label (see
:data:`REFERENCE_GENERATORS`, read from the reference's ``generate_euclidean_space_representations``).

:func:`reference_config` / :func:`export_reference_config` write a :class:`RobotSymmetry` in that format;
:func:`spec_from_reference` turns such a mapping into a morphsym spec mapping (joint names mapped, the closure
of the generators computed); :func:`cross_check` compares a config with morphsym's identification generator
by generator and names the first difference.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .spec_build import SpecError

__all__ = ["MorphoSymmConfigError", "QZeroExpressionError", "ReferenceMismatchError", "REFERENCE_GENERATORS",
           "is_reference_config", "reference_generators", "reference_label", "reference_config",
           "export_reference_config", "read_reference_config", "spec_from_reference", "load_reference_config",
           "cross_check", "CrossCheck", "parse_number_expression"]

#: keys whose presence marks a mapping as a MorphoSymm robot config (a morphsym spec has ``elements`` instead)
DETECT_KEYS = ("group_label", "permutation_Q_js")
#: base configuration of the free-flyer model the reference always builds (position, quaternion x y z w)
BASE_NEUTRAL = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


class MorphoSymmConfigError(SpecError):
    """A MorphoSymm robot config that cannot be read or written (unknown label, wrong sizes, bad entries)."""


class QZeroExpressionError(MorphoSymmConfigError):
    """A ``q_zero`` entry that is not a number or a plain arithmetic expression of numbers and pi."""


class ReferenceMismatchError(MorphoSymmConfigError):
    """A MorphoSymm config whose generators disagree with morphsym's identification of the robot."""


def _rot_z(n: int) -> np.ndarray:
    c, s = math.cos(2 * math.pi / n), math.sin(2 * math.pi / n)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R[np.abs(R) < 1e-15] = 0.0
    return R


_HY, _HX, _HZ = np.diag([1.0, -1.0, 1.0]), np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0])
#: the Euclidean action (rho_E3) of each generator of the reference's group, in its generator order, as its
#: ``get_escnn_group`` + ``generate_euclidean_space_representations`` build them (morpho-symm 0.1.10, escnn 1.0.11):
#: C2 the sagittal reflection, Cn (n >= 3) the rotation by 2 pi / n about z, K4 [sagittal, transversal],
#: D4 (dihedral of order 4) [rotation by pi about z, sagittal], DH2 [sagittal, transversal, vertical]
REFERENCE_GENERATORS = {"C2": [_HY], "K4": [_HY, _HX], "D4": [np.diag([-1.0, -1.0, 1.0]), _HY],
                        "DH2": [_HY, _HX, _HZ]}
#: group orders of the labels (Cn: n)
_ORDERS = {"C2": 2, "K4": 4, "D4": 4, "DH2": 8}


def reference_generators(label: str) -> list[np.ndarray]:
    """The 3x3 Euclidean action of each generator of the reference's group ``label``, in its generator order."""
    key = str(label).strip().upper()
    if key in REFERENCE_GENERATORS:
        return [R.copy() for R in REFERENCE_GENERATORS[key]]
    m = re.fullmatch(r"C(\d+)", key)
    if m and int(m.group(1)) >= 3:
        return [_rot_z(int(m.group(1)))]
    raise MorphoSymmConfigError(
        f"group_label {label!r} is not one the reference implementation can build with a Euclidean action "
        f"(C2, C3, C4, ..., K4, D4, DH2; its D labels name the order, and only D4 has an E3 representation there)")


def _label_order(label: str) -> int:
    key = str(label).strip().upper()
    return _ORDERS[key] if key in _ORDERS else int(key[1:])


def is_reference_config(data) -> bool:
    """True for a mapping in the reference's robot-config format: a ``group_label`` or a hydra ``defaults`` list
    (whose parents hold the rest) and no ``elements`` (a morphsym spec has ``group``, ``joints``, ``elements``)."""
    return isinstance(data, dict) and ("group_label" in data or "defaults" in data) and "elements" not in data


# ------------------------------------------------------------------ q_zero expressions
def parse_number_expression(text, what: str = "q_zero entry") -> float:
    """:func:`.safe_expr.parse_number_expression` raising :class:`QZeroExpressionError`: a number or a plain
    arithmetic expression (``"np.pi/2"``, ``"-pi/2"``, ``"1.5708"``, ``"np.cos(np.pi/3)"``), never ``eval``-ed."""
    from .safe_expr import parse_number_expression as parse

    return parse(text, what=what, error=QZeroExpressionError)


# ------------------------------------------------------------------ export
def reference_label(sym) -> tuple[str, list[int]]:
    """The reference's group label for ``sym.group`` and, per reference generator, the index of the element of
    ``sym.group`` with that Euclidean action. Raises :class:`MorphoSymmConfigError` when the reference has no
    group whose generators' Euclidean actions generate exactly this group."""
    G = sym.group
    Rs = sym.rep_E3.matrices()
    n = len(G)
    labels = [f"C{n}"] if n >= 3 else []
    labels += [lab for lab, o in _ORDERS.items() if o == n]
    for label in labels:
        idx = []
        for R in reference_generators(label):
            hits = [a for a in range(n) if np.allclose(Rs[a], R, atol=1e-6)]
            if len(hits) != 1:
                break
            idx.append(hits[0])
        else:
            H, _ = G.subgroup(idx)
            if len(H) == n:
                return label, idx
    acts = ", ".join(f"{g.name} {np.round(Rs[g.index], 3).tolist()}" for g in G if g.index)
    raise MorphoSymmConfigError(
        f"{sym.robot_name}'s group {G.name} (elements {acts}) has no counterpart in the reference implementation, "
        f"whose C2 is the sagittal reflection diag(1,-1,1), Cn the rotation about z by 360/n, K4 the sagittal and "
        f"transversal reflections, D4 the rotation by 180 deg about z with the sagittal reflection")


def reference_config(sym, *, name: str | None = None) -> dict:
    """The reference's robot-config mapping for ``sym`` (a :class:`~.symmetry.RobotSymmetry`).

    ``name`` is the robot-description name the reference's loader uses (default: ``sym.robot_name``). The
    lists are per reference generator (its order for the label); ``q_zero`` is the full free-flyer
    configuration ``[0 0 0 0 0 0 1] + q0``; ``joints`` (an extra key the reference ignores) names the joint
    order of the lists, so that :func:`spec_from_reference` can map them onto another joint order.
    """
    label, idx = reference_label(sym)
    pq, sq = sym.rep_Q.perms, sym.rep_Q.signs
    pv, sv = sym.rep_TqQ.perms, sym.rep_TqQ.signs
    return {
        "name": str(name or sym.robot_name),
        "group_label": label,
        "rep_fields": "real",
        "permutation_Q_js": [[int(x) for x in pq[a]] for a in idx],
        "reflection_Q_js": [[int(x) for x in sq[a]] for a in idx],
        "permutation_TqQ_js": [[int(x) for x in pv[a]] for a in idx],
        "reflection_TqQ_js": [[int(x) for x in sv[a]] for a in idx],
        "q_zero": [float(x) for x in BASE_NEUTRAL] + [float(x) for x in sym.q0],
        "init_q": None,
        "fix_base": not sym.floating_base,
        "hip_height": 1.0,
        "endeff_names": list(sym.limb_names) or None,
        "joints": list(sym.joint_names),
        "generators": [sym.group.names[a] for a in idx],
    }


def export_reference_config(sym, path, *, name: str | None = None) -> Path:
    """Write :func:`reference_config` as YAML (atomically); lists of numbers in flow style, one line each."""
    import yaml

    from ..io import atomic_write_text

    d = reference_config(sym, name=name)

    class _Flow(list):
        pass

    class _Dumper(yaml.SafeDumper):
        pass

    _Dumper.add_representer(_Flow, lambda dm, data: dm.represent_sequence("tag:yaml.org,2002:seq", data,
                                                                          flow_style=True))
    out = {k: ([_Flow(x) for x in v] if k.startswith(("permutation_", "reflection_")) else
               _Flow(v) if isinstance(v, list) else v) for k, v in d.items()}
    head = (f"# {d['name']}: {sym.group.name} symmetry identified by morphsym, in the robot-config format of the "
            f"reference implementation (MorphoSymm).\n# One list per generator of its group {d['group_label']} "
            f"(morphsym elements {', '.join(d['generators'])}); coordinates in the joint order of `joints`.\n")
    return atomic_write_text(path, head + yaml.dump(out, Dumper=_Dumper, sort_keys=False, width=200))


# ------------------------------------------------------------------ import
def read_reference_config(path) -> dict:
    """Read a YAML robot config (safe_load, regular and size-bounded files) as the reference's loader does: its
    ``defaults`` (other configs in the same folder, ``_self_`` aside) merged under it, the file's own keys winning,
    then ``${.key}`` / ``${robot.key}`` references resolved. A missing ``base_robot`` parent is skipped (it holds
    only defaults: nulls and the TqQ-equals-Q references); any other missing parent is an error."""
    path = Path(path)
    data = _resolve(_load_hierarchy(path, depth=0), str(path))
    if not (is_reference_config(data) and all(k in data for k in DETECT_KEYS)):
        raise MorphoSymmConfigError(f"{path}: not a MorphoSymm robot config (needs keys {', '.join(DETECT_KEYS)})")
    return data


def _load_yaml_mapping(path: Path, what: str = "MorphoSymm robot config") -> dict:
    import yaml

    from ..io import NestingError, parse_yaml, read_regular_text

    try:
        data = parse_yaml(read_regular_text(path, what=what), what=str(path))
    except yaml.YAMLError as exc:
        raise MorphoSymmConfigError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    except NestingError as exc:
        raise MorphoSymmConfigError(str(exc)) from None
    if not isinstance(data, dict):
        raise MorphoSymmConfigError(f"{path}: a robot config must be a YAML mapping, got {type(data).__name__}")
    return data


def _load_hierarchy(path: Path, depth: int) -> dict:
    if depth > 8:
        raise MorphoSymmConfigError(f"{path}: defaults nest more than 8 levels (a cycle?)")
    data = _load_yaml_mapping(path)
    parents = data.pop("defaults", None) or []
    if not isinstance(parents, list) or not all(isinstance(x, str) for x in parents):
        raise MorphoSymmConfigError(f"{path}: defaults must be a list of config names")
    for name in parents:
        if name == "_self_":
            continue
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.startswith("."):
            raise MorphoSymmConfigError(f"{path}: defaults entry {name!r} is not a config name in the same folder")
        parent = path.parent / f"{name}.yaml"
        if not parent.exists() and name == "base_robot":
            continue
        if not parent.exists():
            raise MorphoSymmConfigError(f"{path}: defaults names {name!r}, but {parent} does not exist")
        data = {**_load_hierarchy(parent, depth + 1), **data}
    return data


_REF = re.compile(r"\$\{(?:robot)?\.?([A-Za-z_][A-Za-z0-9_]*)\}")


def _resolve(data: dict, source: str) -> dict:
    out = dict(data)
    for key, val in data.items():
        seen = {key}
        while isinstance(val, str) and (m := _REF.fullmatch(val.strip())):
            ref = m.group(1)
            if ref in seen or ref not in data:
                raise MorphoSymmConfigError(f"{source}: {key} refers to {val!r}, which does not resolve")
            seen.add(ref)
            val = data[ref]
        out[key] = val
    return out


def _int_lists(data: dict, key: str, n_gen: int, dim: int, source: str, values=None) -> list[np.ndarray]:
    raw = data.get(key)
    if not isinstance(raw, list) or not raw or not all(isinstance(x, list) for x in raw):
        raise MorphoSymmConfigError(f"{source}: {key} must be a list of lists (one per generator), got "
                                    f"{type(raw).__name__}")
    if len(raw) < n_gen:
        raise MorphoSymmConfigError(f"{source}: {key} has {len(raw)} lists, the group {data['group_label']} has "
                                    f"{n_gen} generators")
    out = []
    for k, row in enumerate(raw[:n_gen]):
        if len(row) != dim:
            raise MorphoSymmConfigError(f"{source}: {key}[{k}] has {len(row)} entries, the robot has {dim} such "
                                        f"coordinates")
        if not all(isinstance(x, int) and not isinstance(x, bool) for x in row):
            raise MorphoSymmConfigError(f"{source}: {key}[{k}] must hold integers, got {row[:6]}")
        arr = np.asarray(row, dtype=np.int64)
        if values is None and sorted(arr.tolist()) != list(range(dim)):
            raise MorphoSymmConfigError(f"{source}: {key}[{k}] is not a permutation of 0..{dim - 1}")
        if values is not None and not np.all(np.isin(arr, values)):
            raise MorphoSymmConfigError(f"{source}: {key}[{k}] must hold only +1 and -1")
        out.append(arr)
    return out


def _joint_map(robot, data: dict, source: str):
    """Robot coordinate -> file coordinate maps (velocity, position) from the file's optional ``joints``."""
    nv_idx = np.arange(robot.nv_j)
    nq_idx = np.arange(robot.nq_j)
    names = data.get("joints")
    if names is None:
        return nv_idx, nq_idx
    if not isinstance(names, list) or not all(isinstance(x, str) for x in names):
        raise MorphoSymmConfigError(f"{source}: joints must be a list of joint names")
    if sorted(names) != sorted(robot.joint_names) or len(set(names)) != len(names):
        missing = sorted(set(robot.joint_names) - set(names))
        extra = sorted(set(names) - set(robot.joint_names))
        raise MorphoSymmConfigError(f"{source}: joints do not name {robot.name}'s {robot.nv_j} joints (missing "
                                    f"{missing[:5]}, unknown {extra[:5]})")
    f = np.array([names.index(j) for j in robot.joint_names], dtype=np.int64)  # robot joint i -> file joint f[i]
    nq = np.asarray(robot.joint_nq, dtype=np.int64)
    nq_file = nq[np.argsort(f)]
    f_start = np.concatenate([[0], np.cumsum(nq_file)[:-1]])
    fq = np.concatenate([f_start[f[i]] + np.arange(nq[i]) for i in range(robot.nv_j)]) if robot.nv_j else nq_idx
    return f, fq


def _to_robot_order(perm: np.ndarray, signs: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A file-order action (g x)_file[a] = s[a] x_file[p[a]] in robot order, x_robot[i] = x_file[f[i]]."""
    finv = np.argsort(f)
    return finv[perm[f]], signs[f]


def _name(R: np.ndarray) -> str | None:
    """identify.element_name, quiet for the point inversion -I (which it cannot name)."""
    from .identification import element_name

    with np.errstate(invalid="ignore", divide="ignore"):
        return element_name(R)


def reference_generator_actions(data: dict, robot, source: str = "MorphoSymm config") -> list[tuple]:
    """Per reference generator of ``data``'s label: (Euclidean action R, joint perm, joint signs) on the robot's
    nv_j coordinates in its joint order, from the TqQ lists (the Q lists when nq_j == nv_j), checked against the
    Q lists."""
    from .verification import expand_joint_action

    label = data.get("group_label")
    if not isinstance(label, str):
        raise MorphoSymmConfigError(f"{source}: group_label must be a string like C2, K4, C3, got {label!r}")
    gens_R = reference_generators(label)
    n_gen = len(gens_R)
    nq, nv = robot.nq_j, robot.nv_j
    f, fq = _joint_map(robot, data, source)
    pq = _int_lists(data, "permutation_Q_js", n_gen, nq, source)
    sq = _int_lists(data, "reflection_Q_js", n_gen, nq, source, values=(-1, 1))
    tq_keys = ("permutation_TqQ_js", "reflection_TqQ_js")
    has_tq = all(isinstance(data.get(k), list) for k in tq_keys)
    if has_tq:
        pv = _int_lists(data, tq_keys[0], n_gen, nv, source)
        sv = _int_lists(data, tq_keys[1], n_gen, nv, source, values=(-1, 1))
    elif nq != nv:
        raise MorphoSymmConfigError(f"{source}: {robot.name} has continuous joints (nq_j {nq} != nv_j {nv}): the "
                                    f"config needs permutation_TqQ_js and reflection_TqQ_js")
    else:
        pv, sv = pq, sq
    extra = [k for k in ("permutation_Q_js", "reflection_Q_js") + (tq_keys if has_tq else ()) if len(data[k]) > n_gen]
    if extra:
        warnings.warn(f"{source}: {', '.join(extra)} hold more lists than the {n_gen} generators of {label}; the "
                      f"reference implementation uses the first {n_gen}, and so does morphsym", stacklevel=3)
    out = []
    for k in range(n_gen):
        p, s = _to_robot_order(pv[k], sv[k], f)
        try:
            ep, es = expand_joint_action(robot, p, s)
        except ValueError as exc:
            raise MorphoSymmConfigError(f"{source}: generator {k}: {exc}") from None
        fp, fs = _to_robot_order(pq[k], sq[k], fq)
        bad = np.flatnonzero((ep != fp) | (es != fs))
        if bad.size:
            raise MorphoSymmConfigError(f"{source}: permutation_Q_js/reflection_Q_js[{k}] disagree with the TqQ "
                                        f"lists at position coordinate {int(bad[0])} (robot order)")
        out.append((gens_R[k], p, s))
    return out


def spec_from_reference(data: dict, robot, source: str = "MorphoSymm config") -> dict:
    """A morphsym spec mapping (see :mod:`.spec`) for ``robot`` from a MorphoSymm robot-config mapping: the
    generators of :func:`reference_generator_actions` closed into the group of the label."""
    from ..groups import GroupError, from_generators

    label = data.get("group_label")
    acts = reference_generator_actions(data, robot, source)
    nv = robot.nv_j
    gens = []
    for R, p, s in acts:
        M = np.zeros((3 + nv, 3 + nv))
        M[:3, :3] = R
        M[3 + np.arange(nv), 3 + p] = s
        gens.append(M)
    names = [_name(R) or f"g{k + 1}" for k, (R, _, _) in enumerate(acts)]
    if len(set(names)) != len(names):
        names = [f"g{k + 1}" for k in range(len(acts))]
    try:
        G = from_generators(gens, names)
    except GroupError as exc:
        raise MorphoSymmConfigError(f"{source}: the generators do not close into a group: {exc}") from None
    if len(G) != _label_order(label):
        raise MorphoSymmConfigError(f"{source}: the joint actions do not satisfy the relations of {label}: their "
                                    f"closure has {len(G)} elements, {label} has {_label_order(label)}")
    elements = []
    for a in range(len(G)):
        M = G.realization[a]
        R = M[:3, :3]
        B = M[3:, 3:]
        perm = np.argmax(np.abs(B), axis=1)
        elements.append({"name": _name(R) or G.names[a], "joint_perm": perm.tolist(),
                         "joint_signs": np.sign(B[np.arange(nv), perm]).astype(int).tolist(),
                         "base_matrix": np.round(R, 12).tolist()})
    if len({e["name"] for e in elements}) != len(elements):
        for e, nm in zip(elements, G.names):
            e["name"] = nm
    return {"robot": data.get("name") or robot.name, "joints": list(robot.joint_names), "group": label.upper(),
            "order": len(G), "generators": [elements[g]["name"] for g in G.generator_indices],
            "q0": reference_q0(data, robot, source).tolist(), "elements": elements}


def reference_q0(data: dict, robot, source: str = "MorphoSymm config") -> np.ndarray:
    """morphsym's ``q0`` (nq_j, robot joint order) from ``q_zero`` (the full free-flyer nq = 7 + nq_j; None or
    absent: the neutral configuration)."""
    raw = data.get("q_zero")
    if raw is None:
        return robot.neutral_q()
    if not isinstance(raw, list):
        raise MorphoSymmConfigError(f"{source}: q_zero must be a list, got {type(raw).__name__}")
    if len(raw) != 7 + robot.nq_j:
        raise MorphoSymmConfigError(f"{source}: q_zero has {len(raw)} entries, the reference needs nq = 7 + "
                                    f"{robot.nq_j} (base position and quaternion, then the joints)")
    vals = np.array([parse_number_expression(x, what=f"{source}: q_zero[{k}]") for k, x in enumerate(raw)])
    _, fq = _joint_map(robot, data, source)
    return vals[7:][fq]


def load_reference_config(path, robot=None, *, verify: bool = True, threshold: float | None = None, n: int = 32):
    """:func:`morphsym.robots.spec.load_spec` for a MorphoSymm robot config: the :class:`RobotSymmetry` it
    describes, verified against ``robot`` (default: the robot its ``name`` names)."""
    from .robot import load_robot
    from .spec_build import symmetry_from_dict
    from .verification import verify as _verify

    data = read_reference_config(path)
    if robot is None:
        if not isinstance(data.get("name"), str):
            raise MorphoSymmConfigError(f"{path}: no robot given and no 'name' key")
        robot = data["name"]
    robot = load_robot(robot)
    spec = spec_from_reference(data, robot, source=str(path))
    sym = symmetry_from_dict(spec, robot, source=str(path), check_geometry=verify)
    sym.robot_source = robot.name
    if verify:
        v = _verify(robot, sym, n=n, threshold=threshold)
        v.raise_if_failed(context=f"MorphoSymm config {path}")
        sym.residuals = v.residuals
    return sym


# ------------------------------------------------------------------ cross-check
@dataclass
class CrossCheck:
    """Generator-by-generator comparison of a MorphoSymm config with morphsym's identification."""

    label: str
    identified_group: str
    lines: list[str] = field(default_factory=list)
    first_difference: str | None = None

    @property
    def agrees(self) -> bool:
        return self.first_difference is None

    def report(self) -> str:
        head = (f"MorphoSymm config ({self.label}) " + ("agrees with" if self.agrees else "differs from") +
                f" morphsym's identification ({self.identified_group}):")
        return "\n".join([head] + [f"  {x}" for x in self.lines])


def cross_check(data: dict, robot, *, source: str = "MorphoSymm config", threshold: float | None = None,
                n_samples: int = 16, check_limits: bool = True) -> CrossCheck:
    """Compare each generator of a MorphoSymm config with the element of morphsym's identification (at the
    config's ``q_zero``) that has the same Euclidean action: joint by joint, in the robot's joint names."""
    from .identification import DEFAULT_THRESHOLD, identify
    from .matching import match_joints, q0_angles, reference_geometry
    from .robot import load_robot

    robot = load_robot(robot)
    acts = reference_generator_actions(data, robot, source)
    q0 = reference_q0(data, robot, source)
    sym = identify(robot, q0=q0, threshold=DEFAULT_THRESHOLD if threshold is None else threshold,
                   n_samples=n_samples, check_limits=check_limits, allow_trivial=True)
    Rs = sym.rep_E3.matrices()
    out = CrossCheck(label=str(data["group_label"]).upper(),
                     identified_group=f"{sym.group.name}: {', '.join(sym.group.names)}")
    names = robot.joint_names
    geo, q0_ang = None, None
    for k, (R, p, s) in enumerate(acts):
        what = f"generator {k} ({_name(R) or f'g{k + 1}'}, base {np.round(R, 3).tolist()})"
        hits = [a for a in range(len(sym.group)) if np.allclose(Rs[a], R, atol=1e-6)]
        if hits:
            a = hits[0]
            p_id, s_id = sym.rep_TqQ.perms[a], sym.rep_TqQ.signs[a]
            src = f"identified element {sym.group.names[a]}"
        else:
            if geo is None:
                geo, q0_ang = reference_geometry(robot, q0), q0_angles(robot, q0)
            p_id, s_id, reason = match_joints(geo, R, q0_ang, check_limits=check_limits)
            if p_id is None:
                diff = f"{what}: not in the identified group; its kinematic-tree match fails: {reason}"
                out.first_difference = out.first_difference or diff
                out.lines.append(diff)
                continue
            kin = any(np.allclose(np.asarray(c["base_matrix"]), R, atol=1e-6) for c in sym.kinetic_only)
            src = ("the kinetic-energy-only symmetry (gravity breaks it, so it is not in G)" if kin else
                   "the kinematic-tree match (rejected from G by the dynamics residual or closure)")
        bad = np.flatnonzero((p != p_id) | (s != s_id))
        if bad.size:
            i = int(bad[0])
            diff = (f"{what}: joint {names[i]}: the config takes {int(s[i]):+d} * {names[p[i]]}, {src} takes "
                    f"{int(s_id[i]):+d} * {names[p_id[i]]} ({bad.size} of {len(names)} joints differ)")
            out.first_difference = out.first_difference or diff
            out.lines.append(diff)
        else:
            out.lines.append(f"{what}: equals {src} on all {len(names)} joints")
    return out


# ------------------------------------------------------------------ CLI helpers
EXPORT_FORMATS = ("morphosymm",)


def check_export_format(fmt: str) -> str:
    """The export format name, lower-cased; :class:`MorphoSymmConfigError` for an unknown one."""
    key = str(fmt).strip().lower()
    if key not in EXPORT_FORMATS:
        raise MorphoSymmConfigError(f"--export: unknown format {fmt!r} (known: {', '.join(EXPORT_FORMATS)})")
    return key


def cross_check_file(path, robot, **kwargs) -> str | None:
    """The agreement report of a MorphoSymm config file with identification (None for any other spec file);
    raises :class:`ReferenceMismatchError` naming the first difference when they disagree."""
    try:
        raw = _load_yaml_mapping(Path(path), what="symmetry spec")  # not yet known to be a MorphoSymm config
    except MorphoSymmConfigError:
        return None  # not YAML or not a mapping: the spec loader reports it
    if not is_reference_config(raw):
        return None
    data = read_reference_config(path)
    result = cross_check(data, robot, source=str(path), **kwargs)
    if not result.agrees:
        raise ReferenceMismatchError(f"{path}: {result.first_difference}")
    return result.report()
