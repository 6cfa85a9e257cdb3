"""The one input check every layer and model runs first: a torch tensor of the module's dtype and shape.

``nn.Linear`` refuses a NumPy array (TypeError) and a dtype other than its weight's (RuntimeError from the
matmul); here both, and a last dimension other than rep.dim, are one :class:`EquivariantInputError` /
:class:`EquivariantShapeError` line naming what was expected and what came. Cost: one isinstance, one shape
and one dtype comparison per call (no per-element work). Under ``torch.autocast`` a floating input of another
dtype passes, as autocast casts it.
"""

from __future__ import annotations

import warnings

import torch

__all__ = ["EquivariantShapeError", "EquivariantInputError", "check_input", "check_length", "quiet_while_tracing"]


class EquivariantShapeError(ValueError):
    """Raised when an input's shape does not match the layer's representation dimensions."""


class EquivariantInputError(EquivariantShapeError, TypeError):
    """Raised when a layer's input is not a torch tensor, or its dtype is not that of the layer's parameters."""


#: the accepted layouts: name -> (allowed numbers of dimensions (None: any >= 1), axis of the features, text)
_LAYOUTS = {
    "last": (None, -1, "(..., {n})"),
    "conv": ((2, 3), -2, "(batch, {n}, time) or ({n}, time)"),
    "channels": ((2, 3), 1, "(batch, {n}) or (batch, {n}, time)"),
    "image": ((3, 4), -3, "(batch, {n}, rows, cols) or ({n}, rows, cols)"),
}


def _dtype_name(dtype: torch.dtype) -> str:
    return str(dtype).removeprefix("torch.")


def quiet_while_tracing(check):
    """Run a shape check without TracerWarnings under ``torch.jit.trace``: there the sizes are traced values,
    and the check runs once, on the example input (the traced graph holds no checks)."""
    def wrapped(*args, **kwargs):
        if not torch.jit.is_tracing():
            return check(*args, **kwargs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            return check(*args, **kwargs)
    wrapped.__doc__, wrapped.__name__, wrapped.__wrapped__ = check.__doc__, check.__name__, check
    return wrapped


@quiet_while_tracing
def check_input(owner: str, x, features: int, dtype: torch.dtype | None, layout: str = "last",
                what: str = "in_rep.dim") -> None:
    """Refuse ``x`` unless it is a tensor of ``dtype`` whose feature axis (per ``layout``) has ``features`` entries.

    ``owner`` names the module in the message; ``what`` names the expected size (``in_rep.dim``, ``in_dim``).
    ``dtype`` None (a module without parameters) accepts any real floating dtype.
    """
    if not isinstance(x, torch.Tensor):
        hint = "; convert it with torch.as_tensor(x, dtype=torch.float32)" if hasattr(x, "__array__") or \
            isinstance(x, (list, tuple)) else ""
        raise EquivariantInputError(f"{owner} expects a torch.Tensor input, got {type(x).__module__}."
                                    f"{type(x).__qualname__}{hint}".replace("builtins.", ""))
    ndims, axis, text = _LAYOUTS[layout]
    if (x.dim() == 0 if ndims is None else x.dim() not in ndims) or x.shape[axis] != features:
        raise EquivariantShapeError(f"{owner} expects inputs {text.format(n=features)}: "
                                    f"{'last' if axis == -1 else 'channel'} dimension {features} ({what} = "
                                    f"{features}), got shape {tuple(x.shape)}")
    if x.dtype != dtype:
        if x.is_floating_point() and (dtype is None or torch.is_autocast_enabled(x.device.type)):
            return
        dtype = torch.get_default_dtype() if dtype is None else dtype
        kind = ("real floating point" if x.is_floating_point() else
                "complex" if x.is_complex() else "integer or bool")
        fix = (f"convert the input with x.to(torch.{_dtype_name(dtype)}) or the module with "
               f".to(torch.{_dtype_name(x.dtype)})" if x.is_floating_point() else
               "the layers are real-valued: pass real and imaginary parts separately" if x.is_complex() else
               f"convert the input with x.to(torch.{_dtype_name(dtype)})")
        raise EquivariantInputError(f"{owner} expects {_dtype_name(dtype)} input (the dtype of its parameters), "
                                    f"got {_dtype_name(x.dtype)} ({kind}) of shape {tuple(x.shape)}; {fix}")


@quiet_while_tracing
def check_length(owner: str, x: torch.Tensor, minimum: int) -> None:
    """Refuse a sequence input (..., channels, time) with fewer than ``minimum`` time steps, naming ``owner``."""
    if x.shape[-1] < minimum:
        raise EquivariantShapeError(f"{owner} needs inputs of at least {minimum} time step"
                                    f"{'s' if minimum != 1 else ''}, got length {x.shape[-1]} (shape "
                                    f"{tuple(x.shape)})")
