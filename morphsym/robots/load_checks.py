"""Checks and rewrites of a URDF model at load, between the text checks (:mod:`.urdf_check`) and the `Robot`:

* :func:`drop_world_floating_joint`: a ``world`` link joined to the base by a ``floating`` joint (the
  "simulator-ready" form) is the floating base itself: the world link and that joint are dropped and the model is
  rooted at the base link (a free-flyer, the morphsym form).
* :func:`check_built_inertias`: the inertias Pinocchio built equal the values read from the file. urdfdom refuses
  some numbers that Python reads (``ixz="0.01\\n"``: a trailing line break) and builds the link with a zero
  rotational inertia, printing only a C-level ``Error:`` line; the built model is compared with the file per
  Pinocchio joint, ``sum over the joint's links of placement . (m, c, R I R^T)``, and a mismatch is refused
  naming the link and the attribute.
* :func:`check_mass_range`: masses and inertias too large for the float64 sums of squares that verify a symmetry
  (above :data:`MAX_MASS`) are refused with the figure.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from .model import URDFError

__all__ = ["drop_world_floating_joint", "check_built_inertias", "check_mass_range", "MAX_MASS", "INERTIA_MATCH_RTOL"]

#: the largest total mass (kg) and inertia entry (kg m^2) accepted: the dynamics residuals square mass-matrix
#: entries and sum them, which overflows float64 (1.8e308) near 1e154
MAX_MASS = 1e100
#: Pinocchio sums the inertias of a joint's links with ``lever = (m_a c_a + m_b c_b) / max(m_a + m_b, eps)``
#: (float64 epsilon): for a joint lighter than that its CoM (and so its inertia about the joint) is not the file's,
#: and only the masses compare
PINOCCHIO_MASS_EPS = float(np.finfo(np.float64).eps)
#: relative tolerance of the built-versus-file inertia comparison (of the joint's largest inertia figure)
INERTIA_MATCH_RTOL = 1e-6
_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_IDX = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}


def drop_world_floating_joint(text: str, info, source: str) -> tuple[str, str] | None:
    """(URDF text without the ``world`` link and its ``floating`` joint, a note saying so), or None when the root
    link is not ``world`` or its child joint is not floating. A ``world`` link with a floating joint among other
    child joints is refused (which body is the floating base would be a guess)."""
    if info.root != "world":
        return None
    out = [(j, t, c) for j, (t, p, c) in info.joint_info.items() if p == "world"]
    floating = [j for j, t, _ in out if t == "floating"]
    if not floating:
        return None
    if len(out) > 1:
        raise URDFError(f"{source}: the world link has a floating joint {floating[0]!r} and {len(out) - 1} other "
                        "child joints: only a world link with a single floating joint to the base is read as a "
                        "floating base")
    jname, _, base = out[0]
    root = ET.fromstring(text)
    for el in list(root):
        if (el.tag == "link" and el.get("name") == "world") or (el.tag == "joint" and el.get("name") == jname):
            root.remove(el)
    note = (f"the URDF joins its base link {base!r} to a 'world' link by the floating joint {jname!r}: read as a "
            f"floating base rooted at {base!r} (the world link and {jname!r} dropped)")
    return ET.tostring(root, encoding="unicode"), note


def _rpy(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _file_inertia(values):
    """The link's (mass, CoM, inertia about the CoM in the link frame) from the file's values."""
    mass, xyz, rpy, v = values
    I = np.zeros((3, 3))
    for k, (a, b) in _IDX.items():
        I[a, b] = I[b, a] = v[k]
    R = _rpy(rpy)
    return float(mass), np.asarray(xyz, float), R @ I @ R.T


def _about_origin(m: float, c: np.ndarray, I_c: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, first moment m c, rotational inertia about the origin) of a body with CoM c and inertia I_c."""
    return m, m * c, I_c + m * (float(c @ c) * np.eye(3) - np.outer(c, c))


def check_built_inertias(model, info, source: str, urdfdom_errors: str = "") -> None:
    """Refuse a model whose joint inertias differ from the sum of its links' inertias in the file (see the module
    docstring); the message names the link and the attribute (``mass``, ``origin xyz``, ``ixx`` ...)."""
    import pinocchio as pin

    expected: dict[int, list] = {}
    links_of: dict[int, list] = {}
    for f in model.frames:
        if f.type != pin.FrameType.BODY or f.name not in info.inertials:
            continue
        m, c, I = _file_inertia(info.inertials[f.name])
        R, p = f.placement.rotation, f.placement.translation
        parts = _about_origin(m, R @ c + p, R @ I @ R.T)
        j = int(f.parentJoint)
        acc = expected.setdefault(j, [0.0, np.zeros(3), np.zeros((3, 3))])
        for k in range(3):
            acc[k] = acc[k] + parts[k]
        links_of.setdefault(j, []).append(f)
    for j, (m_e, h_e, I_e) in expected.items():
        B = model.inertias[j]
        m_b, h_b, I_b = _about_origin(float(B.mass), np.asarray(B.lever), np.asarray(B.inertia))
        mass_scale = max(abs(m_e), abs(m_b), 1e-300)
        big = max(np.abs(I_e).max(), np.abs(I_b).max(), 1e-300)
        size = max(np.linalg.norm(h_e) / mass_scale, np.linalg.norm(h_b) / mass_scale, 1.0)
        d = abs(m_e - m_b) / mass_scale
        if m_e >= PINOCCHIO_MASS_EPS:  # below it Pinocchio divides the summed first moments by eps, not the mass
            d = max(d, np.linalg.norm(h_e - h_b) / (mass_scale * size), np.abs(I_e - I_b).max() / big)
        if d <= INERTIA_MATCH_RTOL:
            continue
        said = f"urdfdom: {urdfdom_errors}" if urdfdom_errors else "urdfdom could not read the file's value"
        raise URDFError(f"{source}: {_mismatch(links_of[j], info, B)} in the model Pinocchio built ({said}; e.g. "
                        "a number followed by a line break or a space); write the number alone in its attribute")


def _mismatch(frames, info, built) -> str:
    """Which link and attribute differ: exact for a joint with one inertial link, else the links and quantity."""
    if len(frames) == 1:
        f = frames[0]
        m, c, I = _file_inertia(info.inertials[f.name])
        Rf, pf = f.placement.rotation, f.placement.translation
        b_mass, b_c = float(built.mass), Rf.T @ (np.asarray(built.lever) - pf)  # in the link frame
        b_I = Rf.T @ np.asarray(built.inertia) @ Rf
        mass, xyz, rpy, v = info.inertials[f.name]
        if abs(b_mass - m) > INERTIA_MATCH_RTOL * max(abs(m), 1e-300):
            return f"link {f.name!r}: <mass value> is {m:g} in the file but {b_mass:g}"
        if np.linalg.norm(b_c - c) > INERTIA_MATCH_RTOL * max(np.linalg.norm(c), 1.0):
            return f"link {f.name!r}: <inertial> <origin xyz> is {_vec(c)} in the file but {_vec(b_c)}"
        R = _rpy(rpy)
        I_b = R.T @ b_I @ R  # the built inertia in the file's inertial frame
        big = max(np.abs(I).max(), np.abs(I_b).max(), 1e-300)
        bad = [k for k, (a, b) in _IDX.items() if abs(I_b[a, b] - v[k]) > INERTIA_MATCH_RTOL * big]
        shown = ", ".join(f"{k}={v[k]:g} in the file but {I_b[_IDX[k]]:g}" for k in bad)
        return f"link {f.name!r}: <inertia> {shown or 'differs'}"
    names = ", ".join(repr(f.name) for f in frames)
    return f"the links {names} (one rigid body): their mass, <origin xyz> or <inertia> differ"


def _vec(x) -> str:
    return "[" + " ".join(f"{float(a):g}" for a in x) + "]"


def check_mass_range(model, robot_name: str, source: str) -> None:
    """Refuse masses or inertia entries above :data:`MAX_MASS` (the residuals' sums of squares would overflow)."""
    total = float(sum(float(model.inertias[j].mass) for j in range(model.njoints)))
    inertia = max(float(np.abs(model.inertias[j].inertia).max()) for j in range(model.njoints))
    for what, value, unit in (("total mass", total, "kg"), ("largest inertia entry", inertia, "kg m^2")):
        if not value <= MAX_MASS:
            raise URDFError(f"{robot_name} ({source}): the {what} is {value:.3g} {unit}, above {MAX_MASS:g}: the "
                            "squared dynamics that verify a symmetry would overflow float64; give the model in SI "
                            "units (kg, m) or scale it down")
