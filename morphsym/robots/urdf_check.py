"""Checks of a URDF's text before Pinocchio builds it: numbers, inertial parameters and the kinematic tree.

urdfdom turns an unparsable number such as ``nan`` into 0 (printing only its own C++ line) and silently drops
links that the root cannot reach, so morphsym reads the file itself (``xml.etree``) and refuses

* non-finite numbers in any ``origin``, ``axis``, ``limit``, ``mass`` or ``inertia`` attribute, zero axes and
  ``lower > upper`` limits;
* non-physical inertial parameters: negative mass; a rotational inertia (about the CoM) that is not positive
  semi-definite, violates the triangle inequality ``I1 + I2 >= I3`` of its principal moments, or belongs to a
  massless link. The defect (``-I1``, ``I3 - I1 - I2``, or ``I3`` for a massless link, in kg m^2) is refused when it
  exceeds both :data:`INERTIA_RTOL` of the link's largest moment (rounding) and
  :data:`INERTIA_ROBOT_FRACTION` of the robot's inertia (negligible links, which real URDFs contain);
* a tree that is not one tree: several root links, a link with two parent joints, joints naming links that do
  not exist, or links and joints the root does not reach (e.g. a cycle detached from the root).

Every message names the file and the link or joint.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

__all__ = ["UrdfInfo", "check_urdf_text", "INERTIA_RTOL", "INERTIA_ROBOT_FRACTION", "MAX_TREE_DEPTH"]

#: relative tolerance of the inertia checks (of the largest principal moment): real URDFs round their
#: inertias to a few digits, so their triangle inequality or smallest eigenvalue can miss by that much
INERTIA_RTOL = 1e-2
#: ... and a defect below this fraction of the robot's inertia (the sum over links of their largest principal
#: moment) is tolerated as negligible: real files have such links (anymal_c's hatch, romeo's shoulders, allegro's
#: finger tips, tiago's antennas, bolt's massless feet with a small inertia)
INERTIA_ROBOT_FRACTION = 2e-2
#: the deepest kinematic tree (links from the root to a leaf) accepted: Pinocchio's URDF parser recurses once per
#: link and overflows the C stack (a segmentation fault, no Python error) at about 3,500 on an 8 MB stack
MAX_TREE_DEPTH = 1000
_MOVABLE = ("revolute", "continuous", "prismatic")
_JOINT_TYPES = _MOVABLE + ("fixed", "floating", "planar")


class _Refused(ValueError):
    pass


class _Unparsable(_Refused):
    pass


@dataclass
class UrdfInfo:
    """What the checks found: robot name, root link, link and joint names (file order), total link mass."""

    name: str | None
    root: str
    links: list[str]
    joints: list[str]
    total_mass: float
    masses: dict[str, float] = field(default_factory=dict)
    #: per link with an <inertial>: (mass, CoM xyz, CoM rpy, {ixx: .., ixy: .., ...}) as the checks read them
    inertials: dict[str, tuple] = field(default_factory=dict)
    #: per <mimic> joint: (joint, mimicked joint, multiplier, offset), ``q_joint = multiplier q_mimicked + offset``
    mimics: list[tuple[str, str, float, float]] = field(default_factory=list)
    #: joint name -> (type, parent link, child link)
    joint_info: dict[str, tuple[str, str, str]] = field(default_factory=dict)


def _numbers(el, attr: str, count: int, where: str, default: str | None = None) -> np.ndarray | None:
    raw = el.get(attr, default)
    if raw is None:
        return None
    parts = raw.split()
    try:
        vals = np.array([float(x) for x in parts], dtype=np.float64)
    except ValueError:
        raise _Refused(f"{where}: {attr}={raw!r} is not {count} number{'s' if count > 1 else ''}") from None
    if vals.size != count:
        raise _Refused(f"{where}: {attr}={raw!r} needs {count} number{'s' if count > 1 else ''}, got {vals.size}")
    if not np.all(np.isfinite(vals)):
        raise _Refused(f"{where}: {attr}={raw!r} is not finite")
    return vals


def _origin(parent, where: str) -> None:
    o = parent.find("origin")
    if o is not None:
        _numbers(o, "xyz", 3, f"{where} <origin>")
        _numbers(o, "rpy", 3, f"{where} <origin>")


def _read_inertial(link, lname: str, values: dict | None = None) -> tuple[float, np.ndarray]:
    """The link's mass and the principal moments of its rotational inertia (zeros without <inertial>); ``values``
    receives ``lname -> (mass, xyz, rpy, {ixx: ...})`` as read."""
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, np.zeros(3)
    where = f"link {lname!r}"
    _origin(inertial, f"{where} <inertial>")
    o = inertial.find("origin")
    xyz = rpy = np.zeros(3)
    if o is not None:
        xyz = _numbers(o, "xyz", 3, f"{where} <inertial> <origin>", default="0 0 0")
        rpy = _numbers(o, "rpy", 3, f"{where} <inertial> <origin>", default="0 0 0")
    m_el = inertial.find("mass")
    mass = 0.0
    if m_el is not None:
        mass = float(_numbers(m_el, "value", 1, f"{where} <mass>", default="")[0])
        if mass < 0:
            raise _Refused(f"{where}: negative mass {mass:g}")
    i_el = inertial.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    v = {k: 0.0 for k in keys} if i_el is None else \
        {k: float(_numbers(i_el, k, 1, f"{where} <inertia>", default="0")[0]) for k in keys}
    if values is not None:
        values[lname] = (mass, xyz, rpy, v)
    if i_el is None:
        return mass, np.zeros(3)
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    return mass, np.linalg.eigvalsh(inertia)


def _check_inertias(inertials: dict[str, tuple[float, np.ndarray]]) -> None:
    """Refuse a link whose inertia defect is significant both for the link and for the robot (module docstring)."""
    budget = math.fsum(float(np.abs(w).max()) for _, w in inertials.values())
    for lname, (mass, w) in inertials.items():
        big = float(np.abs(w).max())
        if big == 0.0:
            continue
        kinds = (("an inertia that is not positive semi-definite", max(0.0, -w[0])),
                 ("zero mass with a non-zero inertia", big if mass == 0.0 else 0.0),
                 ("an inertia that violates the triangle inequality I1 + I2 >= I3", max(0.0, w[2] - w[0] - w[1])))
        for what, defect in kinds:
            if defect > INERTIA_RTOL * big and defect > INERTIA_ROBOT_FRACTION * budget:
                raise _Refused(f"link {lname!r}: {what} (principal moments {_fmt(w)} kg m^2, mass {mass:g} kg; "
                               f"the defect {defect:.3g} is {defect / budget:.1%} of the robot's inertia)")


def _fmt(x) -> str:
    return "[" + ", ".join(f"{float(a):.4g}" for a in x) + "]"


def _check_joint(joint, jname: str) -> tuple[str, str]:
    where = f"joint {jname!r}"
    jtype = joint.get("type")
    if jtype not in _JOINT_TYPES:
        raise _Refused(f"{where}: unknown type {jtype!r} (expected one of {', '.join(_JOINT_TYPES)})")
    ends = []
    for tag in ("parent", "child"):
        el = joint.find(tag)
        if el is None or not el.get("link"):
            raise _Refused(f"{where}: no <{tag} link=...>")
        ends.append(el.get("link"))
    _origin(joint, where)
    axis_el = joint.find("axis")
    if axis_el is not None:
        axis = _numbers(axis_el, "xyz", 3, f"{where} <axis>")
        if axis is not None and jtype in _MOVABLE and not np.linalg.norm(axis) > 0:
            raise _Refused(f"{where}: zero <axis xyz={axis_el.get('xyz')!r}>")
    lim = joint.find("limit")
    if lim is not None:
        vals = {a: _numbers(lim, a, 1, f"{where} <limit>") for a in ("lower", "upper", "effort", "velocity")}
        lo, hi = vals["lower"], vals["upper"]
        if jtype in ("revolute", "prismatic") and lo is not None and hi is not None and lo[0] > hi[0]:
            raise _Refused(f"{where}: <limit> lower {lo[0]:g} is above upper {hi[0]:g}")
        for a in ("effort", "velocity"):
            if vals[a] is not None and vals[a][0] < 0:
                raise _Refused(f"{where}: negative <limit {a}={lim.get(a)!r}>")
    for tag, attrs in (("dynamics", ("damping", "friction")), ("mimic", ("multiplier", "offset")),
                       ("safety_controller", ("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity")),
                       ("calibration", ("rising", "falling"))):
        el = joint.find(tag)
        if el is not None:
            for a in attrs:
                _numbers(el, a, 1, f"{where} <{tag}>")
    return ends[0], ends[1]


def check_urdf_text(text: str, source: str) -> UrdfInfo:
    """Parse and check URDF ``text`` (``source`` names it in messages); raises ``ValueError`` on the first problem."""
    try:
        return _check(text)
    except _Unparsable as exc:
        raise ValueError(f"cannot parse URDF {source}: {exc}") from None
    except _Refused as exc:
        raise ValueError(f"{source}: {exc}") from None


def _check(text: str) -> UrdfInfo:
    if "<!ENTITY" in text:
        raise _Unparsable("XML entity declarations are not supported in a URDF")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise _Unparsable(f"not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise _Refused(f"the root element is <{root.tag}>, not <robot>")
    links, masses, inertials, values = [], {}, {}, {}
    for link in root.findall("link"):
        lname = link.get("name")
        if not lname:
            raise _Refused("a <link> without a name")
        if lname in masses:
            raise _Refused(f"link {lname!r} is defined twice")
        inertials[lname] = _read_inertial(link, lname, values)
        masses[lname] = inertials[lname][0]
        links.append(lname)
    if not links:
        raise _Refused("no <link> elements")
    _check_inertias(inertials)
    joints, parent_of, children = [], {}, {name: [] for name in links}
    seen, mimics, joint_info = set(), [], {}
    for joint in root.findall("joint"):
        jname = joint.get("name")
        if not jname:
            raise _Refused("a <joint> without a name")
        if jname in seen:
            raise _Refused(f"joint {jname!r} is defined twice")
        seen.add(jname)
        parent, child = _check_joint(joint, jname)
        for end, role in ((parent, "parent"), (child, "child")):
            if end not in masses:
                raise _Refused(f"joint {jname!r}: its {role} link {end!r} is not defined")
        if child in parent_of:
            raise _Refused(f"link {child!r} has two parent joints ({parent_of[child][0]!r} and {jname!r})")
        parent_of[child] = (jname, parent)
        children[parent].append((jname, child))
        joints.append(jname)
        joint_info[jname] = (joint.get("type"), parent, child)
        mim = joint.find("mimic")
        if mim is not None:
            if not mim.get("joint"):
                raise _Refused(f"joint {jname!r}: <mimic> without a joint=...")
            mult, off = (_numbers(mim, a, 1, f"joint {jname!r} <mimic>", default=d) for a, d in
                         (("multiplier", "1"), ("offset", "0")))
            mimics.append((jname, mim.get("joint"), float(mult[0]), float(off[0])))
    roots = [name for name in links if name not in parent_of]
    if not roots:
        raise _Refused("no root link: every link has a parent joint (the joints form a cycle)")
    if len(roots) > 1:
        raise _Refused(f"{len(roots)} root links ({_names(roots)}): the links do not form one tree")
    reached, stack = {roots[0]}, [(roots[0], 1)]
    while stack:
        link, depth = stack.pop()
        if depth > MAX_TREE_DEPTH:
            raise _Refused(f"the kinematic tree is more than {MAX_TREE_DEPTH} links deep (at link {link!r}): "
                           "deeper trees are refused, Pinocchio's URDF parser would overflow the stack")
        for _, child in children[link]:
            if child not in reached:
                reached.add(child)
                stack.append((child, depth + 1))
    lost = [name for name in links if name not in reached]
    if lost:
        lost_joints = [j for child, (j, _) in parent_of.items() if child not in reached]
        raise _Refused(f"links {_names(lost)} and joints {_names(lost_joints)} are not connected to the root link "
                       f"{roots[0]!r} (a cycle of joints detached from the tree)")
    name = root.get("name")
    return UrdfInfo(name, roots[0], links, joints, float(math.fsum(masses.values())), masses, values, mimics,
                    joint_info)


def _names(items: list[str], limit: int = 8) -> str:
    shown = ", ".join(repr(x) for x in items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")
