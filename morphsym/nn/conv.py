"""G-equivariant 1D convolution: every kernel tap W[:, :, t] satisfies W_t rho_in(g) = rho_out(g) W_t.

The group acts on channels only (time is untouched), so y = conv1d(x, W) + b is equivariant exactly when
each tap is an equivariant linear map: one copy of the orbit coefficients per tap, shape (k, r).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..reps import Rep
from .inputs import EquivariantShapeError, check_input, check_length
from .linear import _EquivariantMap, check_positive_int

__all__ = ["EquivariantConv1d"]


class EquivariantConv1d(_EquivariantMap):
    """Conv1d on inputs (batch, in_rep.dim, time) with channel constraint W_t rho_in(g) = rho_out(g) W_t.

    ``coefficients`` has shape (kernel_size, r) with r = dim Hom_G(in, out) = ``num_params``; the bias lies
    in the invariant subspace of out_rep. ``lambda_B`` sums over all taps, so the init rule matches
    Kaiming's fan_in = n * kernel_size for an unconstrained layer.

    Args:
        in_rep: the rep on the input channels.
        out_rep: the rep on the output channels, of the same group.
        kernel_size: taps of the kernel.
        stride: as ``nn.Conv1d``.
        padding: as ``nn.Conv1d``.
        bias: learn an invariant bias.

    Shape:
        input (batch, in_rep.dim, time); output (batch, out_rep.dim, time_out), time_out as ``nn.Conv1d``'s.

    Example:
        >>> import torch
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular
        >>> R = regular(klein4())
        >>> conv = EquivariantConv1d(R * 4, R * 8, kernel_size=3, padding=1)
        >>> conv(torch.randn(2, 16, 50)).shape
        torch.Size([2, 32, 50])
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, kernel_size: int, stride: int = 1, padding: int = 0,
                 bias: bool = True):
        kernel_size = check_positive_int("kernel_size", kernel_size)
        self.stride = check_positive_int("stride", stride)
        if isinstance(padding, bool) or not isinstance(padding, int) or padding < 0:
            raise EquivariantShapeError(f"padding must be an integer >= 0, got {padding!r}")
        self.padding = padding
        self.kernel_size = kernel_size
        super().__init__(in_rep, out_rep, bias=bias, taps=kernel_size)
        self.in_channels, self.out_channels = self.in_features, self.out_features

    @property
    def min_length(self) -> int:
        """Shortest input sequence the layer accepts: max(1, kernel_size - 2 padding) time steps."""
        return max(1, self.kernel_size - 2 * self.padding)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_input("EquivariantConv1d", x, self.in_features, self.coefficients.dtype, layout="conv")
        check_length(f"EquivariantConv1d(kernel_size={self.kernel_size}, padding={self.padding})", x,
                     self.min_length)
        w, b = self.expanded()
        return F.conv1d(x, w, b, stride=self.stride, padding=self.padding)

    def extra_repr(self) -> str:
        return (super().extra_repr() + f", kernel_size={self.kernel_size}, stride={self.stride}, "
                f"padding={self.padding}")
