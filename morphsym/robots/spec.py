"""Symmetry spec files (YAML or JSON): a robot's DMS group written out, editable, and verified when loaded.

Format (keys)::

    robot: solo                      # bundled name or URDF path
    group: K4                        # name; order must equal len(elements)
    order: 4
    joints: [FL_HAA, ...]            # joint names, the order used by joint_perm/joint_signs
    generators: [g_s, g_t]
    q0: [0.0, ...]                   # reference configuration (nq_j) of the affine action
    elements:                        # (g.q)[i] = joint_signs[i] * (q - q0)[joint_perm[i]] + q0[i]
      - {name: e, joint_perm: [...], joint_signs: [...], base_matrix: [[1,0,0],[0,1,0],[0,0,1]]}
    residuals: {centroidal_momentum: 1e-3, mass_matrix: 1e-4}   # max over elements (informative)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..groups import FiniteGroup
from ..reps import Rep
from .symmetry import RobotSymmetry

__all__ = ["SpecError", "symmetry_to_dict", "spec_dict", "save_spec", "load_spec", "symmetry_from_dict"]

SPEC_VERSION = 1


class SpecError(ValueError):
    """A malformed symmetry spec (missing keys, wrong shapes, elements that do not form a group)."""


def symmetry_to_dict(sym: RobotSymmetry, tolerances: dict | None = None) -> dict:
    """The ``morphsym identify --json`` object: robot, joints, group, order, elements, residuals (max), then
    ``tolerances`` (when given: see :func:`morphsym.robots.verification.identification_tolerances`) and
    ``rejected_candidates`` (every candidate action not in G, with its reason)."""
    elements = []
    for g in sym.group:
        elements.append({"name": g.name, "joint_perm": [int(x) for x in sym.rep_TqQ.perms[g.index]],
                         "joint_signs": [int(x) for x in sym.rep_TqQ.signs[g.index]],
                         "base_matrix": np.round(sym.base_matrix(g), 12).tolist()})
    # NaN marks elements a large group did not verify (RobotSymmetry.verified_elements): the max is over the others
    res = {k: float(max([x for x in sym.residuals.get(k, []) if x == x] or [0.0]))
           for k in ("centroidal_momentum", "mass_matrix")}
    d = {"robot": sym.robot_name, "joints": list(sym.joint_names), "group": sym.group.name,
         "order": len(sym.group), "elements": elements, "residuals": res}
    if tolerances is not None:
        d["tolerances"] = dict(tolerances)
    d["rejected_candidates"] = rejected_candidates(sym)
    return d


def rejected_candidates(sym: RobotSymmetry) -> list[dict]:
    """``[{name, reason}]`` for every candidate action identify() tried that is not an element of G."""
    in_group = [sym.base_matrix(g) for g in sym.group]
    out = []
    for c in sym.candidates:
        R = np.asarray(c["base_matrix"], dtype=np.float64)
        if c.get("matched") and any(np.allclose(R, M, atol=1e-6) for M in in_group):
            continue
        out.append({"name": c["name"], "reason": candidate_reason(c, sym)})
    return out


def candidate_reason(c: dict, sym: RobotSymmetry) -> str:
    """Why a candidate is not in G: its own reason, else gravity, its residual, or the requested subgroup."""
    if c.get("reason"):
        return c["reason"]
    res = c.get("residuals") or {}
    worst = max(res.values()) if res else float("nan")
    R = np.asarray(c["base_matrix"], dtype=np.float64)
    if not np.allclose(R[:, 2], [0, 0, 1], atol=1e-9) and (sym.threshold is None or worst <= sym.threshold):
        return f"flips the vertical axis: a kinetic-energy symmetry broken by gravity (residual {worst:.2e})"
    if sym.threshold is not None and worst > sym.threshold:
        return f"residual {worst:.2e} > threshold {sym.threshold:g}"
    return "not in the requested subgroup"


def spec_dict(sym: RobotSymmetry, robot_ref: str | None = None, spec_path=None,
              tolerances: dict | None = None) -> dict:
    """The spec file content: :func:`symmetry_to_dict` plus generators, q0 and per-element residuals.

    ``robot``: ``robot_ref`` (else the symmetry's source): a bundled name stays a name; a URDF path becomes the
    bundled name when it is a bundled robot's URDF, else (with ``spec_path``) a path relative to the spec's folder.
    """
    d = symmetry_to_dict(sym, tolerances)
    ref = robot_ref or sym.robot_source or sym.robot_name
    d["robot"] = robot_reference(ref, spec_path, sym.floating_base) if spec_path is not None else ref
    d["generators"] = [g.name for g in sym.group.generators]
    d["q0"] = [float(x) for x in sym.q0]
    if all(x == x for v in sym.residuals.values() for x in v):  # not for a large group verified on a subset
        d["element_residuals"] = {k: [float(x) for x in v] for k, v in sym.residuals.items()}
    d["spec_version"] = SPEC_VERSION
    d.pop("rejected_candidates", None)  # informative in `identify --json`, noise in an editable spec
    return d


def save_spec(sym: RobotSymmetry, path, robot_ref: str | None = None, tolerances: dict | None = None) -> Path:
    """Write the spec as YAML (``.yaml``/``.yml``) or JSON (anything else), atomically; ``robot:`` is stored as in
    :func:`spec_dict` (a bundled name or a path relative to the spec file)."""
    from ..io import atomic_write_text, write_json

    path = Path(path)
    d = spec_dict(sym, robot_ref, spec_path=path, tolerances=tolerances)
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        return atomic_write_text(path, _yaml_dump(yaml, d))
    return write_json(path, d)


def _yaml_dump(yaml, d: dict) -> str:
    class _Flow(list):
        pass

    def flow(obj):
        if isinstance(obj, dict):
            return {k: flow(v) for k, v in obj.items()}
        if isinstance(obj, list):
            if all(not isinstance(x, (dict, list)) for x in obj) or all(isinstance(x, list) for x in obj):
                return _Flow(obj)
            return [flow(x) for x in obj]
        return obj

    class _Dumper(yaml.SafeDumper):
        pass

    _Dumper.add_representer(_Flow, lambda dm, data: dm.represent_sequence("tag:yaml.org,2002:seq", data,
                                                                          flow_style=True))
    return yaml.dump(flow(d), Dumper=_Dumper, sort_keys=False, width=120)


#: the keys a spec may hold (``tolerances`` and ``rejected_candidates`` are informative, from ``identify --json``)
SPEC_KEYS = ("robot", "joints", "group", "order", "elements", "generators", "q0", "residuals", "element_residuals",
             "spec_version", "tolerances", "rejected_candidates")
ELEMENT_KEYS = ("name", "joint_perm", "joint_signs", "base_matrix")


def _read(path: Path) -> dict:
    from .spec_input import read_spec_mapping

    return read_spec_mapping(path, SpecError)


def _looks_like_path(ref: str) -> bool:
    return Path(ref).suffix.lower() in (".urdf", ".xml") or "/" in ref or "\\" in ref


def _spec_robot(path: Path, ref: str):
    """The robot a spec names: a bundled name, or a URDF path (relative paths are relative to the spec's folder)."""
    from .robot import load_robot

    if not _looks_like_path(ref):
        return load_robot(ref)
    urdf = Path(ref).expanduser()
    if not urdf.is_absolute():
        urdf = path.parent / urdf
    if not urdf.exists():
        raise FileNotFoundError(f"{path}: robot: URDF file not found: {urdf}")
    return load_robot(urdf)


def robot_reference(ref: str, spec_path, floating_base: bool | None = None) -> str:
    """What a spec at ``spec_path`` stores as ``robot:`` for ``ref`` (a bundled name or a URDF path): the bundled
    name when the URDF is a bundled robot's (with the same base), else the path relative to the spec's folder."""
    import os

    from .library import BUNDLED, resolve
    from .robot import is_bundled

    if not _looks_like_path(ref):
        return ref
    urdf = Path(ref).expanduser().resolve()
    for name, entry in BUNDLED.items():
        try:
            if resolve(name)[1].resolve() == urdf and floating_base in (None, entry.floating_base):
                return name
        except (OSError, ValueError):
            continue
    folder = Path(spec_path).expanduser().resolve().parent
    try:
        rel = os.path.relpath(urdf, folder)
    except ValueError:  # another drive (Windows)
        return str(urdf)
    rel = Path(rel).as_posix()
    # a relative path that reads like a bundled name would load the bundled robot instead
    return rel if _looks_like_path(rel) and not is_bundled(rel) else str(urdf)


def load_spec(path, robot=None, *, verify: bool = True, threshold: float | None = None, n: int = 32):
    """Read a spec file and return its :class:`RobotSymmetry`, verified against ``robot`` (or the robot the spec
    names). Raises :class:`SpecError` for a malformed file and :class:`~.verify.SymmetryError` naming the
    failing elements and joints when the robot's dynamics or kinematic tree reject it."""
    from .morphosymm import is_reference_config, load_reference_config
    from .robot import load_robot
    from .verification import check_sample_count, check_threshold
    from .verification import verify as _verify

    n = check_sample_count(n, "n")
    threshold = None if threshold is None else check_threshold(threshold)
    path = Path(path)
    data = _read(path)
    if is_reference_config(data):  # the reference implementation's (MorphoSymm's) robot-config format
        return load_reference_config(path, robot, verify=verify, threshold=threshold, n=n)
    if robot is None:
        if "robot" not in data:
            raise SpecError(f"{path}: no 'robot' key and no robot given")
        from .spec_input import FieldReader

        robot = _spec_robot(path, FieldReader(str(path), SpecError).string(data["robot"], "robot"))
    else:
        robot = load_robot(robot)
    sym = symmetry_from_dict(data, robot, source=str(path), check_geometry=verify)
    sym.robot_source = getattr(robot, "source", None) or robot.name
    if verify:
        v = _verify(robot, sym, n=n, threshold=threshold)
        v.raise_if_failed(context=f"spec {path}")
        sym.residuals = v.residuals
    return sym


def symmetry_from_dict(data: dict, robot, source: str = "spec", check_geometry: bool = False) -> RobotSymmetry:
    """Build a RobotSymmetry from a spec mapping for ``robot``; with ``check_geometry`` each element's joint
    permutation and signs must agree with the kinematic-tree match of its base matrix (else SymmetryError)."""
    from .identification import _limb_rep
    from .spec_input import FieldReader
    from .verification import expand_joint_action

    f = FieldReader(source, SpecError)
    f.mapping(data, "spec")
    f.keys(data, "spec", SPEC_KEYS, required=("joints", "elements"))
    if "robot" in data:
        f.string(data["robot"], "robot")
    if "spec_version" in data and f.integer(data["spec_version"], "spec_version", minimum=1) > SPEC_VERSION:
        f.fail("spec_version", f"{data['spec_version']} is newer than this morphsym reads ({SPEC_VERSION})")
    joints = f.strings(data["joints"], "joints")
    _check_joints(joints, robot, source)
    nv = robot.nv_j
    els = f.sequence(data["elements"], "elements")
    if not els:
        f.fail("elements", "must be a non-empty list")
    names, perms, signs, Rs = [], [], [], []
    for k, e in enumerate(els):
        where = f"elements[{k}]"
        f.mapping(e, where)
        f.keys(e, where, ELEMENT_KEYS, required=ELEMENT_KEYS)
        nm = f.string(e["name"], f"{where}.name")
        where = f"element {nm!r}"
        p = f.integers(e["joint_perm"], f"{where}: joint_perm", nv)
        sg = f.integers(e["joint_signs"], f"{where}: joint_signs", nv)
        R = f.matrix(e["base_matrix"], f"{where}: base_matrix", 3, 3)
        if sorted(p.tolist()) != list(range(nv)):
            f.fail(f"{where}: joint_perm", f"is not a permutation of 0..{nv - 1}")
        if not np.all(np.isin(sg, (-1, 1))):
            f.fail(f"{where}: joint_signs", "must be +1 or -1")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            f.fail(f"{where}: base_matrix", "must be an orthogonal 3x3 matrix")
        names.append(nm)
        perms.append(p)
        signs.append(sg)
        Rs.append(R)
    if len(set(names)) != len(names):
        raise SpecError(f"{source}: element names must be distinct: {names}")
    q0 = f.numbers(data["q0"], "q0", robot.nq_j) if data.get("q0") is not None else robot.neutral_q()
    group_name = f.string(data["group"], "group") if data.get("group") is not None else None
    n = len(names)
    if "order" in data and f.integer(data["order"], "order", minimum=1) != n:
        f.fail("order", f"{data['order']} but {n} elements")
    gens = f.strings(data["generators"], "generators") if data.get("generators") is not None else []
    res = {}
    if data.get("element_residuals") is not None:
        for key, v in f.mapping(data["element_residuals"], "element_residuals").items():
            res[f.string(key, "element_residuals key")] = [float(x) for x in
                                                           f.numbers(v, f"element_residuals.{key}", n)]
    for key in ("residuals", "tolerances"):
        if data.get(key) is not None:
            f.mapping(data[key], key)
    if check_geometry:
        _check_geometry(robot, names, perms, signs, Rs, q0, source)
    ident = [a for a in range(n) if np.allclose(Rs[a], np.eye(3)) and np.array_equal(perms[a], np.arange(nv))
             and np.all(signs[a] == 1)]
    if not ident:
        raise SpecError(f"{source}: the elements contain no identity")
    order = ident[:1] + [a for a in range(n) if a != ident[0]]
    names = [names[a] for a in order]
    perms = np.stack([perms[a] for a in order])
    signs = np.stack([signs[a] for a in order])
    Rs = np.stack([Rs[a] for a in order])
    table = _cayley_table(Rs, perms, signs, names, source)
    try:
        gen_idx = [names.index(g) for g in gens]
    except ValueError:
        f.fail("generators", f"{gens} are not all element names {names}")
    stack = None
    if n * (3 + nv) ** 2 * 8 <= 64 * 2 ** 20:  # the dense realization only where it is small
        stack = np.zeros((n, 3 + nv, 3 + nv))
        stack[:, :3, :3] = Rs
        for a in range(n):
            stack[a, 3 + np.arange(nv), 3 + perms[a]] = signs[a]
    G = FiniteGroup(table, names, gen_idx or (), name=group_name, realization=stack)
    qp, qs = zip(*(expand_joint_action(robot, perms[a], signs[a]) for a in range(n)))
    limbs, rep_limbs = _limb_rep(robot, G, perms)
    res = {k: [v[a] for a in order] for k, v in res.items()}
    return RobotSymmetry(robot_name=robot.name, group=G, joint_names=joints,
                         # the table was built from these very compositions: homomorphisms by construction, so
                         # the O(|G|^2 nv) check is skipped
                         rep_Q=Rep(G, perms=np.array(qp), signs=np.array(qs), name="Q_js", check=False),
                         rep_TqQ=Rep(G, perms=perms, signs=signs, name="TqQ_js", check=False),
                         rep_E3=Rep(G, matrices=Rs, name="E3"), q0=q0, floating_base=robot.floating_base,
                         limb_names=limbs, rep_limbs=rep_limbs, residuals=res)


def _check_joints(joints: list[str], robot, source: str) -> None:
    """The spec's joints must be the robot's movable joints in model order (else one clause per line)."""
    if joints == list(robot.joint_names):
        return
    have = set(robot.joint_names)
    lines = [f"{source}: joints do not match {robot.name}'s {robot.nv_j} joints in order (the spec lists "
             f"{len(joints)}):"]
    missing = [j for j in robot.joint_names if j not in set(joints)]
    unknown = [j for j in joints if j not in have]
    if missing:
        lines.append(f"  missing: {', '.join(missing[:12])}" + (" ..." if len(missing) > 12 else ""))
    if unknown:
        lines.append(f"  not joints of {robot.name}: {', '.join(unknown[:12])}" + (" ..." if len(unknown) > 12 else ""))
    if not missing and not unknown:
        k = next(i for i, (a, b) in enumerate(zip(joints, robot.joint_names)) if a != b)
        lines.append(f"  order: position {k} is {joints[k]} in the spec but {robot.joint_names[k]} in the model")
    raise SpecError("\n".join(lines))


def _cayley_table(Rs, perms, signs, names, source) -> np.ndarray:
    """The multiplication table of signed permutations with base matrices: (ab).v = a.(b.v), i.e.
    ``R = R_a R_b``, ``perm = perm_b[perm_a]``, ``signs = signs_a * signs_b[perm_a]``."""
    index: dict[bytes, list[int]] = {}
    for a, (p, s) in enumerate(zip(perms, signs)):
        index.setdefault(p.tobytes() + s.tobytes(), []).append(a)
    n = len(names)
    table = np.empty((n, n), dtype=np.int64)
    for a in range(n):
        for b in range(n):
            R = Rs[a] @ Rs[b]
            same_action = index.get(perms[b][perms[a]].tobytes() + (signs[a] * signs[b][perms[a]]).tobytes(), [])
            hit = next((c for c in same_action if np.allclose(Rs[c], R, atol=1e-6)), None)
            if hit is None:
                raise SpecError(f"{source}: the elements do not form a group: {names[a]}*{names[b]} is not listed")
            table[a, b] = hit
    return table


def _check_geometry(robot, names, perms, signs, Rs, q0, source) -> None:
    from .identification import _q0_angles, reference_geometry
    from .verification import SymmetryError, _mismatches

    geo = reference_geometry(robot, q0)
    q0_ang = _q0_angles(robot, q0)
    lines, bad = [], []
    for nm, p, s, R in zip(names, perms, signs, Rs):
        joints, msgs = _mismatches(robot, geo, R, p, s, q0_ang)
        if joints:
            bad.append(nm)
            lines += [f"  element {nm!r}: {m}" for m in msgs]
    if bad:
        plural = len(bad) > 1
        raise SymmetryError(f"{source}: not a symmetry of {robot.name}: {len(bad)} element{'s' if plural else ''} "
                            f"({', '.join(repr(b) for b in bad)}) disagree{'' if plural else 's'} with the "
                            "kinematic tree:\n" + "\n".join(lines))
