"""Constant buffers that stay exact under dtype moves.

A change of basis Q or an endomorphism basis is computed in float64. Stored as a float32 buffer and moved with
``.double()``, it would keep its float32 rounding (Q^T Q = I only to ~1e-7), so a float64 model would be
equivariant only to float32 precision. :class:`ExactConstantsMixin` keeps the float64 source of each such buffer
and re-casts it from that source whenever the module's floating buffers change dtype or device.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

__all__ = ["ExactConstantsMixin"]

if TYPE_CHECKING:  # the mixin is only ever combined with nn.Module (its register_buffer, _apply, _buffers)
    from torch.nn import Module as _MixinBase
else:
    _MixinBase = object


class ExactConstantsMixin(_MixinBase):
    """Mixin for an ``nn.Module`` (list it before ``nn.Module``): :meth:`register_constant` adds a non-persistent
    buffer in the default dtype whose values are re-cast from their float64 source after every ``_apply``
    (``.to``, ``.double``, ``.half``, ``.cuda`` ...)."""

    def register_constant(self, name: str, value) -> None:
        """Register ``value`` (array-like, real) as the non-persistent buffer ``name`` with a float64 source."""
        src = np.asarray(value, dtype=np.float64)
        if "_exact_constants" not in self.__dict__:
            self._exact_constants: dict[str, np.ndarray] = {}
        self._exact_constants[name] = src
        self.register_buffer(name, torch.as_tensor(src, dtype=torch.get_default_dtype()), persistent=False)

    def _apply(self, fn, recurse=True):
        out = super()._apply(fn, recurse)
        for name, src in self.__dict__.get("_exact_constants", {}).items():
            buf = self._buffers.get(name)
            if buf is None or not buf.is_floating_point() or buf.device.type == "meta":
                continue
            self._buffers[name] = torch.as_tensor(src, dtype=buf.dtype, device=buf.device)
        return out
