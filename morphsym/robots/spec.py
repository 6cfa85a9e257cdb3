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
    model:                           # what load_symmetry needs of the robot, without loading it
      floating_base: true
      continuous_joints: []          # joints stored as (cos, sin) pairs in q
      limbs: [[FL_FOOT, FL_KFE], ...]  # end effector and its parent joint
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# SpecError, symmetry_from_dict and the key lists live in .spec_build, below this module and .morphosymm (which
# both read specs), and are importable from here as before
from .spec_build import ELEMENT_KEYS as ELEMENT_KEYS
from .spec_build import SPEC_KEYS as SPEC_KEYS
from .spec_build import SPEC_VERSION, SpecError, model_section, spec_model, symmetry_from_dict
from .symmetry import RobotSymmetry

__all__ = ["SpecError", "symmetry_to_dict", "spec_dict", "save_spec", "load_spec", "load_symmetry",
           "symmetry_from_dict"]


def symmetry_to_dict(sym: RobotSymmetry, tolerances: dict | None = None) -> dict:
    """The ``morphsym identify --json`` object: robot, joints, group, order, elements, residuals (max over the
    elements), ``tolerances`` (when given: see :func:`morphsym.robots.verification.identification_tolerances`),
    ``rejected_candidates`` (every candidate action not in G, with its reason), then ``floating_base``, ``q0`` (the
    reference configuration of the affine action, nq_j entries), ``reference`` (how it was chosen: ``zero``,
    ``mid-range``, ``coplanar g_s``, ``given``, ...; null for a hand-written spec), ``element_residuals`` (per
    element in the order of ``elements``; null where a large group was not verified), ``approximate``
    (:attr:`RobotSymmetry.approximate`) and ``up_axis`` (the file's axis that loading rotated to z)."""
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
    d["floating_base"] = bool(sym.floating_base)
    d["q0"] = [float(x) for x in sym.q0]
    d["reference"] = sym.reference
    d["element_residuals"] = {k: [float(x) if x == x else None for x in v] for k, v in sym.residuals.items()
                              if len(v) == len(sym.group)}
    d["approximate"] = [_approximate_entry(a) for a in sym.approximate]
    d["up_axis"] = sym.up_axis  # the file's axis that loading rotated to z (the robot is loaded again with it)
    return d


def _approximate_entry(a: dict) -> dict:
    """One ``approximate`` JSON entry: plain floats and lists (NaN residuals of unverified elements as null)."""
    return {"name": a["name"], "in_group": bool(a["in_group"]), "ratio": float(a["ratio"]),
            "relative_to": a["relative_to"],
            "residuals": {k: float(v) if v == v else None for k, v in a["residuals"].items()},
            "joint_perm": [int(x) for x in a["joint_perm"]], "joint_signs": [int(x) for x in a["joint_signs"]],
            "base_matrix": [[float(x) for x in row] for row in a["base_matrix"]]}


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
              tolerances: dict | None = None, robot=None) -> dict:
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
    else:
        d.pop("element_residuals", None)
    if robot is not None:
        d["model"] = model_section(robot)
    d["spec_version"] = SPEC_VERSION
    d.pop("rejected_candidates", None)  # informative in `identify --json`, noise in an editable spec
    return d


def save_spec(sym: RobotSymmetry, path, robot_ref: str | None = None, tolerances: dict | None = None,
              robot=None) -> Path:
    """Write the spec as YAML (``.yaml``/``.yml``) or JSON (anything else), atomically; ``robot:`` is stored as in
    :func:`spec_dict` (a bundled name or a path relative to the spec file). With ``robot`` (the Robot the symmetry
    belongs to) the file also holds the ``model`` section, so :func:`load_symmetry` reads it without the robot."""
    from ..io import atomic_write_text, write_json

    path = Path(path)
    d = spec_dict(sym, robot_ref, spec_path=path, tolerances=tolerances, robot=robot)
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


def _read(path: Path) -> dict:
    from .spec_input import read_spec_mapping

    return read_spec_mapping(path, SpecError)


def _looks_like_path(ref: str) -> bool:
    return Path(ref).suffix.lower() in (".urdf", ".xml") or "/" in ref or "\\" in ref


def _spec_robot(path: Path, ref: str, up_axis: str = "z", floating_base: bool | None = None):
    """The robot a spec names: a bundled name, or a URDF path (relative paths are relative to the spec's folder),
    loaded with the spec's up axis and base (``floating_base``, when it has one: a path is otherwise floating unless
    its root link is ``world``)."""
    from .robot import load_robot

    fb = floating_base if isinstance(floating_base, bool) else None  # anything else is refused by the spec check
    if not _looks_like_path(ref):
        return load_robot(ref, floating_base=fb, up_axis=up_axis)
    urdf = Path(ref).expanduser()
    if not urdf.is_absolute():
        urdf = path.parent / urdf
    if not urdf.exists():
        raise FileNotFoundError(f"{path}: robot: URDF file not found: {urdf}")
    return load_robot(urdf, floating_base=fb, up_axis=up_axis)


def _spec_up_axis(path: Path, data: dict) -> str:
    """The spec's ``up_axis`` (z when absent), one of the fixed axes."""
    from .up_axis import UP_AXES

    up = data.get("up_axis", "z")
    if up not in UP_AXES:
        raise SpecError(f"{path}: up_axis must be one of {', '.join(UP_AXES)}, got {up!r}")
    return up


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


def load_symmetry(path) -> RobotSymmetry:
    """The :class:`RobotSymmetry` saved by ``morphsym identify ROBOT --save FILE`` (JSON or YAML), without loading
    the robot: everything layouts, augmentation, equivariant models and export need, in the light core (no
    Pinocchio). The file is checked (a group: identity, closure, signed permutations, orthogonal base matrices) but
    not verified against the robot's dynamics; :func:`load_spec` does that where the ``[robots]`` extra is installed.

    >>> sym = load_symmetry("anymal_c.json")   # written by: morphsym identify anymal_c --save anymal_c.json
    """
    from .morphosymm import is_reference_config

    path = Path(path)
    data = _read(path)
    if is_reference_config(data):
        raise SpecError(f"{path}: a MorphoSymm robot config needs its robot: load it with load_spec (the [robots] "
                        "extra), then save it with save_spec or `morphsym identify ROBOT --spec FILE --save NEW`")
    if not isinstance(data, dict) or not isinstance(data.get("robot", ""), str):
        raise SpecError(f"{path}: a symmetry file is a mapping with a 'robot' name")
    model = spec_model(data, Path(data.get("robot") or path.stem).stem, str(path))
    sym = symmetry_from_dict(data, model, source=str(path), check_geometry=False)
    sym.robot_source = data.get("robot") or None
    return sym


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
    up_axis = _spec_up_axis(path, data)
    if robot is None:
        if "robot" not in data:
            raise SpecError(f"{path}: no 'robot' key and no robot given")
        from .spec_input import FieldReader

        model = data.get("model") if isinstance(data.get("model"), dict) else {}
        base = data.get("floating_base", model.get("floating_base"))
        robot = _spec_robot(path, FieldReader(str(path), SpecError).string(data["robot"], "robot"), up_axis, base)
    elif isinstance(robot, (str, Path)):
        robot = load_robot(robot, up_axis=up_axis)
    elif getattr(robot, "up_axis", "z") != up_axis:
        raise SpecError(f"{path}: the spec is for the robot loaded with up_axis={up_axis!r}, the robot given was "
                        f"loaded with up_axis={robot.up_axis!r}")
    sym = symmetry_from_dict(data, robot, source=str(path), check_geometry=verify)
    sym.robot_source = getattr(robot, "source", None) or robot.name
    sym.up_axis = getattr(robot, "up_axis", "z")
    if verify:
        v = _verify(robot, sym, n=n, threshold=threshold)
        v.raise_if_failed(context=f"spec {path}")
        sym.residuals = v.residuals
    return sym
