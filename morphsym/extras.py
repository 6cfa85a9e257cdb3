"""Optional dependencies: which ``pip install morphsym[EXTRA]`` provides a module, and a one-line error when it is
missing.

The light core (groups, reps, irreps, nn, observables, rl layouts / symmetry functions / models, load_symmetry)
needs only numpy, torch and pyyaml. Everything else is an extra; a function or command that needs one raises
:class:`MissingExtraError` naming it (the CLI prints it as ``morphsym: error: ...``, exit 2).
"""

from __future__ import annotations

import functools
import importlib

__all__ = ["EXTRA_OF", "MissingExtraError", "require_extra", "missing_extra", "needs_extras"]

#: top-level module -> the extra that installs it
EXTRA_OF = {
    "pinocchio": "robots", "example_robot_data": "robots", "scipy": "robots", "tqdm": "robots",
    "mujoco": "mjcf", "gymnasium": "mjcf", "dm_control": "mjcf",
    "matplotlib": "viz", "viser": "viz", "trimesh": "viz", "PIL": "viz",
    "rsl_rl": "rl", "tensordict": "rl",
    "onnx": "export", "onnxruntime": "export", "onnxscript": "export",
    "ray": "dev", "pytest": "dev",
}


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def _message(module: str, what: str | None = None, extra: str | None = None) -> str:
    extra = extra or EXTRA_OF.get(module.split(".")[0], "all")
    need = f"{what} needs" if what else "this needs"
    return f"{need} {module.split('.')[0]}, which is not installed: pip install 'morphsym[{extra}]'"


def missing_extra(exc: BaseException, what: str | None = None, extra: str | None = None) -> MissingExtraError | None:
    """The :class:`MissingExtraError` for a ``ModuleNotFoundError`` of an optional dependency (``what`` needs it,
    ``extra`` installs it), else None."""
    if isinstance(exc, MissingExtraError):
        return exc
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    top = exc.name.split(".")[0]
    if top not in EXTRA_OF:
        return None
    return MissingExtraError(_message(top, what, extra), name=top)


def require_extra(module: str, what: str | None = None, extra: str | None = None):
    """``importlib.import_module(module)``, or :class:`MissingExtraError` naming the extra that installs it
    (``extra``, else the one :data:`EXTRA_OF` names)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        err = missing_extra(exc, what, extra)
        if err is None:
            raise
        raise err from None


def needs_extras(func=None, *, extra: str | None = None):
    """Decorator (``@needs_extras`` or ``@needs_extras(extra="rl")``): an optional dependency missing inside the
    function raises :class:`MissingExtraError` naming the extra (``extra``, else the one :data:`EXTRA_OF` names)
    instead of a bare ``No module named 'pinocchio'``."""
    if func is None:
        return functools.partial(needs_extras, extra=extra)

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except ModuleNotFoundError as exc:
            err = missing_extra(exc, f"{func.__qualname__}()", extra)
            if err is None or err is exc:
                raise
            raise err from None
    return wrapper
