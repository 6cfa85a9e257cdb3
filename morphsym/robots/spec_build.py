"""A :class:`RobotSymmetry` from a spec mapping: the checks that :func:`.spec.load_spec` and the MorphoSymm
config loader (:mod:`.morphosymm`) share. Both build on this module, which imports neither (see :mod:`.spec` for the
format).
"""

from __future__ import annotations

import numpy as np

from ..groups import FiniteGroup
from ..reps import Rep
from .matching import joint_mismatches, q0_angles, reference_geometry
from .spec_input import FieldReader
from .symmetry import RobotSymmetry, limb_rep
from .verification import SymmetryError, expand_joint_action

__all__ = ["SpecError", "symmetry_from_dict", "SPEC_VERSION", "SPEC_KEYS", "ELEMENT_KEYS", "MODEL_KEYS",
           "SpecModel", "model_section"]

SPEC_VERSION = 2  # 2 adds the ``model`` section (base, continuous joints, limbs) that load_symmetry needs


class SpecError(ValueError):
    """A malformed symmetry spec (missing keys, wrong shapes, elements that do not form a group)."""


#: the keys a spec may hold (``tolerances``, ``rejected_candidates``, ``floating_base``, ``reference`` and
#: ``approximate`` are informative, from ``identify --json``)
SPEC_KEYS = ("robot", "joints", "group", "order", "elements", "generators", "q0", "residuals", "element_residuals",
             "spec_version", "tolerances", "rejected_candidates", "model", "up_axis", "floating_base", "reference",
             "approximate")
ELEMENT_KEYS = ("name", "joint_perm", "joint_signs", "base_matrix")


def symmetry_from_dict(data: dict, robot, source: str = "spec", check_geometry: bool = False) -> RobotSymmetry:
    """Build a RobotSymmetry from a spec mapping for ``robot``; with ``check_geometry`` each element's joint
    permutation and signs must agree with the kinematic-tree match of its base matrix (else SymmetryError)."""
    f = FieldReader(source, SpecError)
    f.mapping(data, "spec")
    f.keys(data, "spec", SPEC_KEYS, required=("joints", "elements"))
    if "robot" in data:
        f.string(data["robot"], "robot")
    if "spec_version" in data and f.integer(data["spec_version"], "spec_version", minimum=1) > SPEC_VERSION:
        f.fail("spec_version", f"{data['spec_version']} is newer than this morphsym reads ({SPEC_VERSION})")
    joints = f.strings(data["joints"], "joints")
    _check_joints(joints, robot, source)
    model = data.get("model")
    for key, fb in (("floating_base", data.get("floating_base")),
                    ("model.floating_base", model.get("floating_base") if isinstance(model, dict) else None)):
        if fb is not None and not isinstance(fb, bool):
            f.fail(key, f"must be true or false, got {type(fb).__name__} {fb!r}")
        if fb is not None and fb != bool(robot.floating_base):
            f.fail(key, f"{str(fb).lower()} but {robot.name} is loaded with a "
                   f"{'floating' if robot.floating_base else 'fixed'} base (the action on the base differs): load it "
                   f"with {'--fixed-base' if robot.floating_base else '--floating-base'} (load_robot(..., "
                   f"floating_base={not robot.floating_base}))")
    for key, kinds, what in (("reference", str, "a string"), ("approximate", list, "a list")):
        if data.get(key) is not None and not isinstance(data[key], kinds):
            f.fail(key, f"must be {what} (informative), got {type(data[key]).__name__}")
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
            # null: an element a large group did not verify (``identify --json``)
            vals = f.sequence(v, f"element_residuals.{key}", n)
            res[f.string(key, "element_residuals key")] = [
                float("nan") if x is None else float(f.number(x, f"element_residuals.{key}[{k}]"))
                for k, x in enumerate(vals)]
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
    limbs, rep_limbs = limb_rep(robot, G, perms)
    res = {k: [v[a] for a in order] for k, v in res.items()}
    return RobotSymmetry(robot_name=robot.name, group=G, joint_names=joints,
                         # the table was built from these very compositions: homomorphisms by construction, so
                         # the O(|G|^2 nv) check is skipped
                         rep_Q=Rep(G, perms=np.array(qp), signs=np.array(qs), name="Q_js", check=False),
                         rep_TqQ=Rep(G, perms=perms, signs=signs, name="TqQ_js", check=False),
                         rep_E3=Rep(G, matrices=Rs, name="E3"), q0=q0, floating_base=robot.floating_base,
                         limb_names=limbs, rep_limbs=rep_limbs, residuals=res)


#: the ``model`` section of a spec file: what a RobotSymmetry needs of the robot beyond the joint names
MODEL_KEYS = ("floating_base", "continuous_joints", "limbs")


class SpecModel:
    """The robot as a spec file's ``model`` section describes it: joint names in model order, which of them are
    continuous (stored as (cos, sin) pairs), the base, and each limb's end-effector name with its parent joint.

    It stands in for a :class:`~.model.Robot` where only the symmetry is needed (no Pinocchio): a continuous joint
    takes two configuration coordinates, every other joint one; the neutral configuration is 0 (cos 1, sin 0)."""

    def __init__(self, name: str, joint_names: list[str], continuous: list[str], floating_base: bool,
                 limbs: list[tuple[str, str]]):
        self.name, self.joint_names, self.floating_base = name, list(joint_names), bool(floating_base)
        self.is_continuous = np.array([j in set(continuous) for j in self.joint_names], dtype=bool)
        self.joint_nq = np.where(self.is_continuous, 2, 1)
        self.nv_j, self.nq_j = len(self.joint_names), int(self.joint_nq.sum())
        self.joint_ids = list(range(self.nv_j))
        self.limb_names = [a for a, _ in limbs]
        self.limb_joint_ids = [self.joint_names.index(j) for _, j in limbs]
        self.source = None

    def neutral_q(self) -> np.ndarray:
        """Joint configuration at zero angles (nq_j,): 0 for a 1-coordinate joint, (1, 0) for a continuous one."""
        return np.concatenate([[1.0, 0.0] if c else [0.0] for c in self.is_continuous]) if self.nv_j else np.zeros(0)


def model_section(robot) -> dict:
    """The ``model`` section written into spec files: base, continuous joints, limbs as ``[end effector, joint]``."""
    joint_of = {jid: name for jid, name in zip(robot.joint_ids, robot.joint_names)}
    limbs = [[str(limb), joint_of[jid]] for limb, jid in zip(robot.limb_names, robot.limb_joint_ids) if jid in joint_of]
    return {"floating_base": bool(robot.floating_base),
            "continuous_joints": [j for j, c in zip(robot.joint_names, robot.is_continuous) if c],
            "limbs": limbs if len(limbs) == len(robot.limb_names) else []}


def spec_model(data: dict, name: str, source: str) -> SpecModel:
    """The :class:`SpecModel` of a spec mapping's ``model`` section, checked against its ``joints``."""
    f = FieldReader(source, SpecError)
    if data.get("model") is None:
        raise SpecError(f"{source}: no 'model' section (base, continuous joints, limbs): the file was written "
                        "before spec_version 2; save it again with `morphsym identify ROBOT --save FILE`, or load it "
                        "with its robot (load_spec, which needs the [robots] extra)")
    m = f.mapping(data["model"], "model")
    f.keys(m, "model", MODEL_KEYS, required=MODEL_KEYS)
    joints = f.strings(f.sequence(data.get("joints"), "joints"), "joints")
    if len(set(joints)) != len(joints):
        f.fail("joints", "names a joint more than once")
    if not isinstance(m["floating_base"], bool):
        f.fail("model.floating_base", f"must be true or false, got {m['floating_base']!r}")
    cont = f.strings(m["continuous_joints"], "model.continuous_joints")
    if set(cont) - set(joints):
        f.fail("model.continuous_joints", f"not in joints: {sorted(set(cont) - set(joints))}")
    limbs = []
    for k, pair in enumerate(f.sequence(m["limbs"], "model.limbs")):
        pair = f.strings(pair, f"model.limbs[{k}]")
        if len(pair) != 2 or pair[1] not in joints:
            f.fail(f"model.limbs[{k}]", f"must be [end effector, one of the joints], got {pair}")
        limbs.append((pair[0], pair[1]))
    return SpecModel(name, joints, cont, m["floating_base"], limbs)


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
    geo = reference_geometry(robot, q0)
    q0_ang = q0_angles(robot, q0)
    lines, bad = [], []
    for nm, p, s, R in zip(names, perms, signs, Rs):
        joints, msgs = joint_mismatches(robot, geo, R, p, s, q0_ang)
        if joints:
            bad.append(nm)
            lines += [f"  element {nm!r}: {m}" for m in msgs]
    if bad:
        plural = len(bad) > 1
        raise SymmetryError(f"{source}: not a symmetry of {robot.name}: {len(bad)} element{'s' if plural else ''} "
                            f"({', '.join(repr(b) for b in bad)}) disagree{'' if plural else 's'} with the "
                            "kinematic tree:\n" + "\n".join(lines))
