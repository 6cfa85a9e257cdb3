"""Loading a robot: :func:`load_robot` (a bundled name, or a URDF or MJCF file) into a :class:`Robot`.

The class itself, :class:`Robot` (with :class:`URDFError` and the sampling defaults), lives in :mod:`.model`, below
this module and :mod:`.mjcf`, and is importable from here as before.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from ..extras import needs_extras
from .library import BUNDLED, resolve
from .model import DEFAULT_POSITION_RANGE, DEFAULT_VELOCITY_LIMIT, Robot, URDFError

__all__ = ["Robot", "load_robot", "URDFError", "DEFAULT_VELOCITY_LIMIT", "DEFAULT_POSITION_RANGE"]


def _build_model(text: str, source: str, floating_base: bool):
    """(pin.buildModelFromXML on the already-read URDF text (Pinocchio never reopens the file), urdfdom's C-level
    output): that output is folded into the raised URDFError when the build fails."""
    import pinocchio as pin

    def build():
        if floating_base:
            return pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
        return pin.buildModelFromXML(text)

    model, exc, c_err = _capture_c_stderr(build)
    if exc is None:
        return model, c_err
    if not isinstance(exc, (RuntimeError, ValueError)):
        raise exc
    detail = " ".join(line.strip() for line in c_err.splitlines() if line.strip().startswith("Error"))
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    raise URDFError(f"cannot parse URDF {source}: {first}" + (f" ({detail.removeprefix('Error:').strip()})"
                                                               if detail else "")) from None


def _c_errors(c_err: str) -> str:
    """urdfdom's ``Error:`` lines, joined into one."""
    return "; ".join(line.strip().removeprefix("Error:").strip() for line in c_err.splitlines()
                     if line.strip().startswith("Error"))


def _check_urdf(text: str, path: Path):
    """The checked structure (:mod:`.urdf_check`) of the URDF text read from ``path``."""
    from .urdf_check import check_urdf_text

    if "<robot" not in text:
        raise URDFError(f"{path} is not a URDF (no <robot> element) nor an MJCF (root <mujoco>)")
    try:
        return check_urdf_text(text, str(path))
    except ValueError as exc:
        raise URDFError(str(exc)) from None


def _check_model_complete(model, info, source: str) -> None:
    """Every link and joint of the file is a frame of the built model (else the file is refused naming them)."""
    import pinocchio as pin

    body, joint, fixed = pin.FrameType.BODY, pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT
    missing = [f"link {n!r}" for n in info.links if not model.existFrame(n, body)]
    missing += [f"joint {n!r}" for n in info.joints if not (model.existFrame(n, joint) or model.existFrame(n, fixed))]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise URDFError(f"{source}: the model Pinocchio built lacks {shown} of the file")


def _check_masses(model, robot_name: str, source: str) -> None:
    """The moving bodies must have mass: the dynamics that verify a symmetry are zero otherwise."""
    moving = [float(model.inertias[j].mass) for j in range(1, model.njoints)]
    if not moving or not np.isfinite(moving).all() or sum(moving) <= 0.0:
        raise URDFError(f"{robot_name} ({source}): every moving link has zero mass, so the centroidal momentum and "
                        "mass matrix that verify a symmetry are zero; give the links their <mass> and <inertia>")
    if sum(moving) < 1e-100:  # squared momenta underflow float64: every residual would be 0/0 -> 0, vacuous
        raise URDFError(f"{robot_name} ({source}): the moving links weigh {sum(moving):.3g} kg in all, too little "
                        "for the float64 dynamics that verify a symmetry (below 1e-100 kg); give the masses in kg")


def _capture_c_stderr(fn):
    """Run fn() with file descriptor 2 redirected to a temporary file; returns (result, exception, text)."""
    import os
    import tempfile

    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no real stderr: nothing to capture
        try:
            return fn(), None, ""
        except Exception as exc:  # noqa: BLE001 - re-raised by the caller
            return None, exc, ""
    result, error = None, None
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - re-raised by the caller
            error = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace")
    return result, error, text


@needs_extras
def load_robot(name_or_path, *, floating_base: bool | None = None, name: str | None = None,
               up_axis: str = "z") -> Robot:
    """A bundled robot by name (``morphsym.robots.bundled_names()``) or any URDF or MJCF file by path.

    Floating-base robots get a free-flyer root joint. For a URDF path, ``floating_base`` defaults to True
    unless the URDF's root link is named ``world``; a ``world`` link joined to the base by a ``floating`` joint is
    read as a floating base rooted at the base link (:mod:`.load_checks`). Meshes are never loaded.

    ``up_axis``: the axis that points up (against gravity) in the file, ``x``, ``y``, ``z`` (default), ``-x``,
    ``-y``, ``-z`` or ``auto``; the model is rotated at load so that it is z (:mod:`.up_axis`). What loading
    changed or detected is listed in ``robot.load_notes`` (the CLI prints them).

    The file is read once (a regular file of bounded size, :func:`morphsym.io.read_regular_text`) and checked
    before Pinocchio builds the model from that text (:mod:`.urdf_check`: finite numbers, physical inertial
    parameters, one tree holding every link and joint); every link and joint must then be in the model with the
    file's masses and inertias, and the moving links must have mass. Violations raise :class:`URDFError` naming
    the file and the link or joint.
    """
    if isinstance(name_or_path, Robot):
        if up_axis not in ("z", None):
            raise ValueError(f"{name_or_path.name}: up_axis applies when a robot is loaded; pass up_axis="
                             f"{up_axis!r} to load_robot with its name or file instead of a loaded Robot")
        return name_or_path
    _check_up_axis(up_axis)
    s = str(name_or_path)
    p = Path(s).expanduser()
    looks_like_path = p.suffix.lower() in (".urdf", ".xml") or "/" in s or "\\" in s
    notes: list[str] = []
    if looks_like_path or (p.is_file() and not is_bundled(s)):
        from ..io import read_regular_text
        from .mjcf import load_mjcf, root_element  # an MJCF file by content (root element <mujoco>)

        text = read_regular_text(p, what="URDF file" if p.suffix.lower() == ".urdf" else "robot model file")
        if root_element(text) == "mujoco":
            robot = load_mjcf(p, floating_base=floating_base, name=name, text=text)
            return _apply_up_axis(robot, up_axis)
        text, info, note = _checked_urdf(text, p)
        if floating_base is None:
            floating_base = info.root != "world" or note is not None
        notes += [note] if note else []
        model, c_err = _build_model(text, str(p), floating_base)
        robot_name = name or info.name or p.stem
        robot = Robot(robot_name, model, p.resolve(), floating_base)
    else:
        entry, path = resolve(s)
        fb = entry.floating_base if floating_base is None else floating_base
        from ..io import read_regular_text

        text, info, note = _checked_urdf(read_regular_text(path, what="URDF file"), path)
        notes += [note] if note else []
        model, c_err = _build_model(text, str(path), fb)
        robot = Robot(name or entry.name, model, path, fb, source=entry.name)
    from .load_checks import check_built_inertias, check_mass_range

    _check_model_complete(robot.model, info, str(robot.urdf_path))
    robot._check_joint_model()
    if not robot.joint_ids:
        raise URDFError(f"{robot.name}: the URDF has no movable joints")
    _check_masses(robot.model, robot.name, str(robot.urdf_path))
    check_mass_range(robot.model, robot.name, str(robot.urdf_path))
    check_built_inertias(robot.model, info, str(robot.urdf_path), _c_errors(c_err))
    if c_err.strip():  # urdfdom's lines about a model that passed every check (warnings)
        sys.stderr.write(c_err)
    robot.mimics = [m for m in info.mimics if m[1] in info.joint_info]
    notes += [f"joint {j!r}: <mimic joint={t!r}> names no joint of the file; the relation is ignored"
              for j, t, _, _ in info.mimics if t not in info.joint_info]
    robot.load_notes = notes
    for note in notes:
        warnings.warn(f"{robot.name}: {note}", stacklevel=2)
    return _apply_up_axis(robot, up_axis)


def _checked_urdf(text: str, path: Path):
    """(text, checked structure, note): the text without a world link's floating joint (note says so), checked."""
    from .load_checks import drop_world_floating_joint

    info = _check_urdf(text, path)
    dropped = drop_world_floating_joint(text, info, str(path))
    if dropped is None:
        return text, info, None
    text, note = dropped
    return text, _check_urdf(text, path), note


def _check_up_axis(up_axis) -> None:
    from .up_axis import UP_AXES

    if up_axis not in UP_AXES + ("auto",):
        raise ValueError(f"up_axis must be one of {', '.join(UP_AXES)} or auto, got {up_axis!r}")


def _apply_up_axis(robot: Robot, up_axis: str) -> Robot:
    """Rotate the robot's world so that ``up_axis`` is z (``auto``: detected, with a note either way)."""
    from .up_axis import detect_up_axis, gravity_up_axis, rotate_world, up_rotation

    notes = robot.load_notes
    g_axis = gravity_up_axis(robot)  # an MJCF's <option gravity>: the model's own statement of "down"
    down = None if g_axis is None else ("+" if g_axis.startswith("-") else "-") + g_axis[-1]
    detected = up_axis == "auto"
    if detected and g_axis is not None:
        notes.append(f"--up-axis auto: detected {g_axis} up (the MJCF's gravity points along {down})")
        up_axis = g_axis
    elif g_axis is not None and g_axis != up_axis:
        notes.append(f"the MJCF's gravity points along {down}, but the up axis is {up_axis}: pass --up-axis "
                     f"{g_axis} (or auto) to identify under its gravity")
        warnings.warn(f"{robot.name}: {notes[-1]}", stacklevel=3)
    if up_axis == "auto":
        found, why = detect_up_axis(robot)
        if found is None:
            notes.append(f"--up-axis auto: kept z up ({why})")
            return robot
        notes.append(f"--up-axis auto: detected {found} up ({why})")
        up_axis = found
    robot.up_axis = up_axis
    R = up_rotation(up_axis)
    robot.world_rotation = R
    if up_axis != "z":
        rotate_world(robot.model, R, robot.floating_base)
        if not detected:
            notes.append(f"the world is rotated so that the file's {up_axis} axis points up (z)")
    return robot


def is_bundled(name: str) -> bool:
    from .library import ALIASES

    return name.lower() in BUNDLED or name.lower() in ALIASES
