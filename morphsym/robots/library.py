"""The bundled robot library: names -> URDF files (example-robot-data, package data, generated TriFinger).

Every entry says whether the robot has a floating base (a free-flyer root joint) or is fixed to the world
(arms, hands). URDFs are parsed for kinematics and inertias only; meshes are never needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

__all__ = ["RobotEntry", "BUNDLED", "bundled_names", "resolve", "build_trifinger_urdf", "DATA_DIR"]

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "robots"


@dataclass(frozen=True)
class RobotEntry:
    name: str
    source: str  # "erd" (example-robot-data), "data" (package data)
    relpath: str
    floating_base: bool
    description: str


BUNDLED: dict[str, RobotEntry] = {e.name: e for e in [
    RobotEntry("solo", "erd", "solo_description/robots/solo12.urdf", True, "Solo12 quadruped"),
    RobotEntry("bolt", "erd", "bolt_description/robots/bolt.urdf", True, "Bolt biped"),
    RobotEntry("a1", "erd", "a1_description/urdf/a1.urdf", True, "Unitree A1 quadruped"),
    RobotEntry("go1", "erd", "go1_description/urdf/go1.urdf", True, "Unitree Go1 quadruped"),
    RobotEntry("go2", "erd", "go2_description/urdf/go2.urdf", True, "Unitree Go2 quadruped"),
    RobotEntry("anymal_b", "erd", "anymal_b_simple_description/robots/anymal.urdf", True, "ANYmal B quadruped"),
    RobotEntry("anymal_c", "erd", "anymal_c_simple_description/urdf/anymal.urdf", True, "ANYmal C quadruped"),
    RobotEntry("hyq", "erd", "hyq_description/robots/hyq_no_sensors.urdf", True, "HyQ quadruped"),
    RobotEntry("talos", "erd", "talos_data/robots/talos_reduced.urdf", True, "Talos humanoid (reduced)"),
    RobotEntry("g1", "erd", "g1_description/urdf/g1_29dof_rev_1_0.urdf", True, "Unitree G1 humanoid (29 DoF)"),
    RobotEntry("icub", "erd", "icub_description/robots/icub_reduced.urdf", True, "iCub humanoid (reduced)"),
    RobotEntry("baxter", "erd", "baxter_description/urdf/baxter.urdf", False, "Baxter dual-arm robot"),
    RobotEntry("ur5", "erd", "ur_description/urdf/ur5_robot.urdf", False, "UR5 arm"),
    RobotEntry("ur3", "erd", "ur_description/urdf/ur3_robot.urdf", False, "UR3 arm"),
    RobotEntry("ur10", "erd", "ur_description/urdf/ur10_robot.urdf", False, "UR10 arm"),
    RobotEntry("b1", "erd", "b1_description/urdf/b1.urdf", True, "Unitree B1 quadruped"),
    RobotEntry("trifinger", "data", "trifinger/trifinger.urdf", False,
               "TriFinger: three finger_edu fingers at 120 degrees about z"),
    RobotEntry("mini_cheetah", "data", "mini_cheetah/miniCheetah.urdf", True, "MIT Mini-Cheetah quadruped"),
    RobotEntry("atlas", "data", "atlas/atlas_v4_with_multisense.urdf", True, "Atlas v4 humanoid"),
]}

ALIASES = {"solo12": "solo", "anymal": "anymal_c", "minicheetah": "mini_cheetah", "mini-cheetah": "mini_cheetah"}


def bundled_names() -> list[str]:
    return list(BUNDLED)


def _erd_dir() -> Path:
    """example-robot-data's ``robots`` folder (installed by the cmeel wheel under ``cmeel.prefix/share``)."""
    import sysconfig

    candidates = [Path(sysconfig.get_paths()[k]) / "cmeel.prefix" for k in ("purelib", "platlib")]
    try:
        import pinocchio

        candidates.append(Path(pinocchio.__file__).resolve().parents[4])
    except ImportError:  # pragma: no cover - a dependency
        pass
    for prefix in candidates:
        d = prefix / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    import importlib.util

    from ..extras import MissingExtraError

    if importlib.util.find_spec("example_robot_data") is None:
        raise MissingExtraError("the bundled robots need example-robot-data, which is not installed: "
                                "pip install 'morphsym[robots]'", name="example_robot_data")
    raise FileNotFoundError("example-robot-data is installed but its robots folder was not found under "
                            f"{', '.join(str(c) for c in candidates)}; reinstall it: pip install 'morphsym[robots]'")


def resolve(name: str) -> tuple[RobotEntry, Path]:
    """The library entry and URDF path of a bundled robot name; ValueError for an unknown name."""
    key = ALIASES.get(name.lower(), name.lower())
    if key not in BUNDLED:
        raise UnknownRobotError(f"unknown robot {name!r}: not a bundled name ({', '.join(BUNDLED)}) "
                                "and not an existing URDF or MJCF file")
    entry = BUNDLED[key]
    if entry.source == "erd":
        path = _erd_dir() / entry.relpath
    else:
        path = DATA_DIR / entry.relpath
        if entry.name == "trifinger" and not path.exists():
            try:
                build_trifinger_urdf(path)
            except OSError:  # read-only install: generate into the temp folder instead
                import tempfile

                path = Path(tempfile.gettempdir()) / "morphsym" / "trifinger.urdf"
                build_trifinger_urdf(path)
    if not path.exists():
        raise FileNotFoundError(f"URDF of bundled robot {entry.name!r} not found at {path}")
    return entry, path


class UnknownRobotError(ValueError):
    """An unknown robot name."""


# ------------------------------------------------------------------ TriFinger
def _finger_edu_path() -> Path:
    return _erd_dir() / "finger_edu_description" / "robots" / "finger_edu.urdf"


def build_trifinger_urdf(out_path: str | Path | None = None, radius: float = 0.06) -> str:
    """A TriFinger URDF: finger_edu's links and joints copied three times, rotated by 0/120/240 degrees about z.

    Finger k's base frame sits at ``Rz(theta_k) [0, radius, 0.283]`` with yaw ``theta_k - pi/2`` so all three
    tips meet near the z axis. Visual/collision geometry is dropped (no meshes). Returns the URDF text and,
    with ``out_path``, writes it atomically.
    """
    import xml.etree.ElementTree as ET

    from ..io import atomic_write_text

    src = ET.parse(_finger_edu_path()).getroot()
    robot = ET.Element("robot", name="trifinger")
    base = ET.SubElement(robot, "link", name="base_link")
    inert = ET.SubElement(base, "inertial")
    ET.SubElement(inert, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inert, "mass", value="1")
    ET.SubElement(inert, "inertia", ixx="4.2e-06", ixy="0", ixz="0", iyy="4.2e-06", iyz="0", izz="4.2e-06")
    for deg in (0, 120, 240):
        sfx = f"_{deg}"
        for link in src.findall("link"):
            if link.get("name") == "base_link":
                continue
            new = ET.SubElement(robot, "link", name=link.get("name") + sfx)
            for inertial in link.findall("inertial"):
                new.append(inertial)
        for joint in src.findall("joint"):
            parent = joint.find("parent").get("link")
            new = ET.SubElement(robot, "joint", name=joint.get("name") + sfx, type=joint.get("type"))
            ET.SubElement(new, "parent", link=parent + sfx if parent != "base_link" else "base_link")
            ET.SubElement(new, "child", link=joint.find("child").get("link") + sfx)
            if parent == "base_link":
                th = math.radians(deg)
                ET.SubElement(new, "origin", xyz=f"{radius * -math.sin(th):.12g} {radius * math.cos(th):.12g} 0.283",
                              rpy=f"0 0 {th:.15g}")
            else:
                for tag in ("origin", "axis", "limit"):
                    el = joint.find(tag)
                    if el is not None:
                        new.append(el)
    ET.indent(robot)
    text = ("<?xml version=\"1.0\"?>\n<!-- generated by morphsym.robots.library.build_trifinger_urdf from "
            "example-robot-data finger_edu.urdf -->\n" + ET.tostring(robot, encoding="unicode") + "\n")
    if out_path is not None:
        atomic_write_text(out_path, text)
    return text
