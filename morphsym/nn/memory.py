"""Memory estimates for equivariant layers, checked before anything large is allocated.

A layer that does not fit must fail at construction with the figure, not after allocating gigabytes or with a
raw ``MemoryError``. :func:`available_memory` is ``MemAvailable`` from ``/proc/meminfo`` (else
``os.sysconf('SC_AVPHYS_PAGES') * SC_PAGE_SIZE``); the environment variable ``MORPHSYM_AVAILABLE_MEMORY``
overrides it (bytes, or a number with a K/M/G/T suffix; ``unlimited`` turns the check off).
"""

from __future__ import annotations

from .. import memory as _base
from ..memory import ENV_AVAILABLE_MEMORY, format_bytes
from .basis import BasisError

__all__ = ["LayerMemoryError", "available_memory", "check_fits", "format_bytes", "ENV_AVAILABLE_MEMORY"]


class LayerMemoryError(BasisError):
    """Raised when a layer would need more memory than is available."""


def available_memory() -> int | None:
    """Bytes available for new allocations (see :mod:`morphsym.memory`); None when unknown or unlimited."""
    return _base.available_memory(LayerMemoryError)


def check_fits(what: str, need: int, detail: str, hint: str) -> None:
    """Raise :class:`LayerMemoryError` when ``need`` bytes exceed :func:`available_memory`."""
    avail = available_memory()
    if avail is not None and need > avail:
        raise LayerMemoryError(f"{what} needs about {format_bytes(need)} ({detail}) but only {format_bytes(avail)} "
                               f"is available; {hint}; set {ENV_AVAILABLE_MEMORY} to override")
