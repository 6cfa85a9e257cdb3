"""`morphsym show`: load a robot, pick a configuration, render its orbit (and optionally the Cayley diagram)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ConfigError", "ShowResult", "robot_geometry", "resolve_configuration", "show"]


class ConfigError(ValueError):
    """A --config value that is neither 'random', 'neutral' nor a readable JSON/NPZ file of the right size."""


@dataclass
class ShowResult:
    robot: object
    picture: object  # OrbitPicture
    orbit_path: Path | None
    cayley_path: Path | None
    seconds: float


def robot_geometry(robot, max_faces: int | None = None):
    """The robot's visual meshes when its URDF's mesh files exist, else an empty geometry (skeleton)."""
    from .geometry import MAX_FACES_PER_PART, load_geometry, visual_model_from_urdf

    if max_faces is None:
        max_faces = MAX_FACES_PER_PART
    elif isinstance(max_faces, bool) or not isinstance(max_faces, (int, np.integer)) or int(max_faces) < 1:
        raise ValueError(f"max_faces must be an integer >= 1 (faces per mesh part), got {max_faces!r}")
    visual = getattr(robot, "visual_model", None)
    if visual is None and getattr(robot, "urdf_path", None) is not None:
        visual = visual_model_from_urdf(robot.model, robot.urdf_path)
    return load_geometry(robot.model, visual, int(max_faces))


def _full_from_joints(model, nq_base: int, q_js: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    q = pin.neutral(model)
    q[nq_base:] = q_js
    return q


def _finite_vector(value, key: str, path) -> np.ndarray:
    """``value`` as a flat float64 vector of real, finite numbers; anything else is a ConfigError naming the file
    and the key (a complex, boolean or string entry is refused, never cast)."""
    if isinstance(value, (list, tuple)) and any(isinstance(x, bool) for x in value):
        raise ConfigError(f"'{key}' in {path} must hold real numbers, got a boolean")  # JSON true is not 1.0
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged lists
        raise ConfigError(f"'{key}' in {path} is not an array of numbers ({exc})") from None
    if arr.dtype.kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "objects"}.get(
            arr.dtype.kind, f"dtype {arr.dtype}")
        raise ConfigError(f"'{key}' in {path} must hold real numbers, got {what}")
    arr = arr.astype(np.float64).reshape(-1)
    bad = int(np.count_nonzero(~np.isfinite(arr)))
    if bad:
        raise ConfigError(f"'{key}' in {path} holds {bad} non-finite value(s) (NaN or inf) of {arr.size}")
    return arr


def resolve_configuration(robot, config: str = "random", seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) in Pinocchio coordinates for ``config``: 'random' (the mid-range pose with a small seeded
    offset, base upright: :func:`~morphsym.viz.orbit.readable_configuration`), 'neutral' (with a seeded random
    velocity so the momentum arrows show), or a JSON ({"q": [...], "v": [...]}) / NPZ (arrays q, v) file whose
    q has nq entries or only the nq_j joint coordinates (base at the origin)."""
    import pinocchio as pin

    from .orbit import readable_configuration

    model = robot.model
    nq_base = model.nq - robot.symmetry.rep_Q.dim
    nv_base = model.nv - robot.symmetry.rep_TqQ.dim
    rng = np.random.default_rng(seed)
    if config == "random":
        return readable_configuration(model, nq_base, rng)
    if config == "neutral":
        return pin.neutral(model), 0.5 * rng.standard_normal(model.nv)
    path = Path(config)
    if not path.is_file():
        raise ConfigError(f"--config must be 'random', 'neutral' or a JSON/NPZ file; {config!r} is none of these")
    try:
        if path.suffix.lower() == ".npz":
            from ..io import load_npz

            raw = load_npz(path)
        else:
            from ..io import read_json

            raw = read_json(path, what="configuration file")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read configuration file {path}: {exc}") from None
    if not isinstance(raw, dict) or "q" not in raw:
        raise ConfigError(f"configuration file {path} must hold a 'q' entry (and optionally 'v')")
    q = _finite_vector(raw["q"], "q", path)
    if q.size == model.nq - nq_base and nq_base:
        q = _full_from_joints(model, nq_base, q)
    if q.size != model.nq:
        raise ConfigError(f"'q' in {path} has {q.size} entries; {robot.name} needs {model.nq} "
                          f"(or {model.nq - nq_base} joint coordinates)")
    v = _finite_vector(raw.get("v", np.zeros(model.nv)), "v", path)
    if v.size == model.nv - nv_base and nv_base:
        v = np.concatenate([np.zeros(nv_base), v])
    if v.size != model.nv:
        raise ConfigError(f"'v' in {path} has {v.size} entries; {robot.name} needs {model.nv}")
    return q, v


def show(robot_or_urdf, *, config: str = "random", out: str | os.PathLike | None = "orbit.png",
         cayley: str | os.PathLike | None = None, seed: int = 0, dpi: int = 100,
         floating_base: bool | None = None) -> ShowResult:
    """Render the orbit of ``robot_or_urdf`` (a bundled name, a URDF path or a loaded Robot) to ``out``.

    ``floating_base`` as in :func:`morphsym.robots.load_robot` (only for a name or path).
    """
    from .cayley import draw_cayley
    from .render import render_orbit

    t0 = time.perf_counter()
    if isinstance(robot_or_urdf, (str, os.PathLike)):
        from ..robots import load_robot

        robot = load_robot(robot_or_urdf, floating_base=floating_base)
    else:
        robot = robot_or_urdf
    sym = robot.symmetry
    q, v = resolve_configuration(robot, config, seed)
    picture = render_orbit(robot.model, sym, q, v, geometry=robot_geometry(robot), path=out, dpi=dpi)
    import matplotlib.pyplot as plt

    plt.close(picture.figure)
    if cayley is not None:
        plt.close(draw_cayley(sym.group, cayley, title=f"{robot.name}: Cayley diagram of {sym.group.name}"))
    return ShowResult(robot, picture, Path(out) if out else None, Path(cayley) if cayley else None,
                      time.perf_counter() - t0)
