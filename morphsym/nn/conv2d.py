"""G-equivariant 2D convolution of fields on a grid that G moves by flips and quarter turns, and a height-map encoder.

A field x (channels, rows, cols) on a grid centred at the origin, cell p = (i - (nx-1)/2, j - (ny-1)/2), moves as

    (g.x)(p) = rho_in(g) x(A_g^-1 p),

with A_g a 2x2 signed permutation (``grid_rep``: flips, quarter turns, the axis swap) and rho_in a channel rep.
This is how :func:`morphsym.observables.fields.height_map_rep` moves a height scan: A_g = R_xy and channel rep
R_zz (:func:`planar_rep`, :func:`height_channel_rep` read both off rho_E3). The cross-correlation
y(p) = sum_s W_s x(p + s) + b is equivariant iff W_{A_g s} rho_in(g) = rho_out(g) W_s and rho_out(g) b = b, i.e.
W (stacked over taps) is a map in_rep -> out_rep (x) P with P(g) the permutation of kernel taps s -> A_g s:
the orbit basis of :class:`~morphsym.nn.linear.EquivariantLinear` over that tensor rep gives the weight tying,
one gather per forward, then one ``F.conv2d``. Exact for odd kernels whose output grid stays centred
((size + 2 padding - kernel) divisible by stride) and, when some A_g swaps the axes, square inputs.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..reps import Rep, copies, invariant_basis, regular, tensor, trivial
from .basis import BasisError
from .inputs import EquivariantShapeError, check_input
from .linear import EquivariantLinear, _EquivariantMap, check_positive_int, signed_gather

__all__ = ["EquivariantConv2d", "HeightMapEncoder", "planar_rep", "height_channel_rep", "kernel_tap_rep"]


def _check_e3(rep_E3: Rep) -> np.ndarray:
    if not isinstance(rep_E3, Rep) or rep_E3.dim != 3:
        raise BasisError(f"rho_E3 must be a Rep on R^3, got {rep_E3!r}")
    mats = rep_E3.matrices()
    if np.abs(mats[:, 2, :2]).max() > 1e-6 or np.abs(mats[:, :2, 2]).max() > 1e-6:
        raise BasisError("rho_E3 mixes z with the ground plane: a grid field on the plane cannot be transformed")
    return mats


def planar_rep(rep_E3: Rep) -> Rep:
    """The action on the ground plane, R_xy = rho_E3(g)[:2, :2] (the grid action A_g of a height scan).

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``), not mixing z with the plane.

    Returns:
        The 2-D rep, the ``grid_rep`` of :class:`EquivariantConv2d` and :class:`HeightMapEncoder`.
    """
    mats = _check_e3(rep_E3)
    return Rep(rep_E3.group, matrices=mats[:, :2, :2], name="planar")


def height_channel_rep(rep_E3: Rep) -> Rep:
    """The 1-D channel rep of heights, g -> R_zz = rho_E3(g)[2, 2] (+-1).

    Args:
        rep_E3: the group's action on R^3.

    Returns:
        The 1-D rep of a height value.
    """
    mats = _check_e3(rep_E3)
    return Rep(rep_E3.group, matrices=mats[:, 2:, 2:], name="height")


def _grid_matrices(grid_rep: Rep) -> np.ndarray:
    """A_g as int (|G|, 2, 2) signed permutation matrices, else a BasisError."""
    if not isinstance(grid_rep, Rep) or grid_rep.dim != 2:
        raise BasisError(f"grid_rep must be a 2-D Rep (the action on the grid's (row, column) axes), got {grid_rep!r}")
    if not grid_rep.is_signed_perm:
        raise BasisError("grid_rep must act by flips and quarter turns (signed permutations of the two grid axes); "
                         "other rotations do not map grid cells onto grid cells")
    return np.rint(grid_rep.matrices()).astype(np.int64)


def kernel_tap_rep(grid_rep: Rep, kernel_size: int) -> Rep:
    """P(g) on the k x k kernel taps s = (a, b), |a|, |b| <= k // 2, index (a + r) k + (b + r): (P v)[s] = v[A^-1 s]."""
    mats = _grid_matrices(grid_rep)
    r = kernel_size // 2
    a, b = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    s = np.stack([a.ravel(), b.ravel()])  # (2, k^2)
    perms = np.empty((len(mats), kernel_size ** 2), np.int64)
    for g, A in enumerate(mats):
        src = A.T @ s  # A^-1 = A^T for a signed permutation
        perms[g] = (src[0] + r) * kernel_size + (src[1] + r)
    return Rep(grid_rep.group, perms=perms, name="kernel_taps")


class EquivariantConv2d(_EquivariantMap):
    """Conv2d on (batch, in_rep.dim, rows, cols) with W_{A_g s} rho_in(g) = rho_out(g) W_s and rho_out(g) b = b.

    ``grid_rep``: the 2-D signed-permutation rep A_g on the (row, column) axes (:func:`planar_rep` of rho_E3 for
    a height scan). ``kernel_size`` odd; ``padding`` defaults to kernel_size // 2 (same size at stride 1).
    ``coefficients``: r = dim Hom_G(in_rep, out_rep (x) P) = ``num_params`` (P: :func:`kernel_tap_rep`), about
    in * out * k^2 / |G|; the bias lies in the invariant subspace of out_rep (one value per orbit of channels).

    Args:
        in_rep: the rep on the input channels.
        out_rep: the rep on the output channels, of the same group.
        kernel_size: the kernel's side (odd).
        grid_rep: the 2-D signed-permutation rep on the grid axes.
        stride: as ``nn.Conv2d``.
        padding: as ``nn.Conv2d`` (default kernel_size // 2).
        bias: learn an invariant bias.

    Shape:
        input (batch, in_rep.dim, rows, cols); output (batch, out_rep.dim, rows_out, cols_out) as ``nn.Conv2d``'s
        (a grid_rep that swaps the axes needs rows = cols).
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, kernel_size: int, grid_rep: Rep, stride: int = 1,
                 padding: int | None = None, bias: bool = True):
        k = check_positive_int("kernel_size", kernel_size)
        if k % 2 == 0:
            raise EquivariantShapeError(f"kernel_size must be odd (a kernel centred on its cell), got {k}")
        self.kernel_size, self.stride = k, check_positive_int("stride", stride)
        padding = k // 2 if padding is None else padding
        if isinstance(padding, bool) or not isinstance(padding, int) or padding < 0:
            raise EquivariantShapeError(f"padding must be an integer >= 0, got {padding!r}")
        self.padding = padding
        taps = kernel_tap_rep(grid_rep, k)
        if not isinstance(out_rep, Rep):
            raise BasisError(f"out_rep must be a morphsym.reps.Rep, got {type(out_rep).__name__}")
        self.grid_rep, self.channel_out_rep = grid_rep, out_rep
        self._kernel_rep = tensor(out_rep, taps)
        super().__init__(in_rep, self._kernel_rep, bias=False, taps=None)
        self.out_rep, self.out_features = out_rep, out_rep.dim
        self.bias_basis: torch.Tensor | None
        if self._signed:  # entries (o, a, b, i) of the (m k^2, n) map reordered to the conv weight's (o, i, a, b)
            assert self.basis_index is not None  # signed: the orbit index
            idx = self.basis_index.view(out_rep.dim, k, k, in_rep.dim).permute(0, 3, 1, 2).reshape(-1)
            self.basis_index = idx.contiguous()
        self.in_channels, self.out_channels = in_rep.dim, out_rep.dim
        self._swaps = bool(np.any(_grid_matrices(grid_rep)[:, 0, 0] == 0))
        if bias:
            B = invariant_basis(out_rep)
            self.register_buffer("bias_basis", torch.as_tensor(B, dtype=torch.float32), persistent=False)
            self.bias_coefficients = nn.Parameter(torch.zeros(B.shape[1]))
            self.num_bias_params = B.shape[1]
        else:
            self.bias_basis = None
        self.reset_parameters()  # out_features = m now: Var(c) = m / (lambda_B gamma), fan-in n k^2

    def _fingerprint_reps(self) -> dict:
        return {"in_rep": self.in_rep, "out_rep": self._kernel_rep}

    def _expand_weight(self) -> torch.Tensor:
        """(m, n, k, k) with standard strides: the orbit index is stored in that order (see __init__).

        Standard strides matter: a permuted view of an (m, 1, k, k) weight looks channels-last to oneDNN, whose
        channels-last outputs made the following ReLU and its backward about 4x slower.
        """
        m, n, k = self.out_features, self.in_features, self.kernel_size
        if self._signed:
            assert self.basis_index is not None  # signed: the orbit index
            return signed_gather(self.coefficients, self.basis_index, *self._layout).view(m, n, k, k)
        w = super()._expand_weight()  # (m k^2, n), row (o, a, b)
        return w.view(m, k, k, n).permute(0, 3, 1, 2).clone(memory_format=torch.contiguous_format)

    def _expand_bias(self) -> torch.Tensor | None:
        cb, basis = self.bias_coefficients, self.bias_basis
        return None if cb is None or basis is None else basis.to(cb.dtype) @ cb  # both or neither (bias=)

    def _check_grid(self, x: torch.Tensor) -> None:
        rows, cols = x.shape[-2], x.shape[-1]
        if self._swaps and rows != cols:
            raise EquivariantShapeError(f"EquivariantConv2d: grid_rep swaps the grid axes, so the grid must be square, "
                                        f"got {rows} x {cols}")
        for n in (rows, cols):
            span = n + 2 * self.padding - self.kernel_size
            if span < 0 or span % self.stride:
                raise EquivariantShapeError(
                    f"EquivariantConv2d(kernel_size={self.kernel_size}, stride={self.stride}, padding={self.padding}) "
                    f"on a {rows} x {cols} grid: (size + 2 padding - kernel_size) must be >= 0 and divisible by the "
                    f"stride, else the output grid is not centred and the flips would not map it onto itself")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_input("EquivariantConv2d", x, self.in_features, self.coefficients.dtype, layout="image")
        self._check_grid(x)
        w, b = self.expanded()
        return F.conv2d(x, w, b, stride=self.stride, padding=self.padding)

    def extra_repr(self) -> str:
        return (f"{self.in_features} -> {self.out_features}, group={self.in_rep.group.name}, params={self.num_params}, "
                f"kernel_size={self.kernel_size}, stride={self.stride}, padding={self.padding}, "
                f"bias={self.bias_coefficients is not None}")


class HeightMapEncoder(nn.Module):
    """Height scan -> features: EquivariantConv2d + ReLU stack, spatial mean, optional EquivariantLinear readout.

    Input: flat scans (..., C nx ny) in the layout's order (channel, row i, column j; C = in_rep.dim) or images
    (batch, C, nx, ny). ``channels``: regular-rep copies per conv layer (regular(G) * c channels, on which ReLU
    commutes with G); ``strides`` per layer (default 1). The mean over the grid is invariant to the grid's
    permutation of cells, so the pooled features carry regular(G) * channels[-1]; with ``out_rep`` they are mapped
    to it (trivial(G, d) for invariant features). ``in_rep`` defaults to the trivial rep (heights that no element
    negates); :func:`height_channel_rep` gives R_zz from rho_E3.

    Args:
        grid_rep: the 2-D signed-permutation rep on the grid axes (:func:`planar_rep`).
        shape: the grid's ``(nx, ny)``.
        channels: regular-rep copies per conv layer.
        kernel_size: the kernels' side (odd).
        strides: one stride per layer (default 1).
        in_rep: the rep of a cell's channels (default trivial, one height).
        out_rep: the readout's rep (default: the pooled regular(G) * channels[-1] features).

    Shape:
        input (..., in_rep.dim nx ny) or (batch, in_rep.dim, nx, ny); output (..., out dim).
    """

    def __init__(self, grid_rep: Rep, shape, channels=(8, 8), kernel_size: int = 3, strides=None,
                 in_rep: Rep | None = None, out_rep: Rep | None = None):
        super().__init__()
        G = grid_rep.group
        try:
            nx, ny = (check_positive_int("height map shape entry", v) for v in shape)
        except (TypeError, ValueError):
            raise EquivariantShapeError(f"shape must be (nx, ny) with positive integers, got {shape!r}") from None
        self.shape = (nx, ny)
        self.in_rep = trivial(G) if in_rep is None else in_rep
        chans = [check_positive_int("channels entry", c) for c in channels]
        if not chans:
            raise EquivariantShapeError("channels is empty: give the regular-rep copies of each conv layer")
        strides = [1] * len(chans) if strides is None else [check_positive_int("strides entry", s) for s in strides]
        if len(strides) != len(chans):
            raise EquivariantShapeError(f"strides has {len(strides)} entries, channels {len(chans)}")
        reg, prev, layers = regular(G), self.in_rep, []
        for c, s in zip(chans, strides):
            layers.append(EquivariantConv2d(prev, copies(reg, c), kernel_size, grid_rep, stride=s))
            prev = copies(reg, c)
        self.convs = nn.ModuleList(layers)
        self.feature_rep = prev
        self.out_rep = prev if out_rep is None else out_rep
        self.readout = None if out_rep is None else EquivariantLinear(prev, out_rep)
        self.in_features = self.in_rep.dim * nx * ny
        self.out_features = self.out_rep.dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c, (nx, ny) = self.in_rep.dim, self.shape
        dtype = self.convs[0].coefficients.dtype
        if isinstance(x, torch.Tensor) and x.dim() == 4 and tuple(x.shape[1:]) == (c, nx, ny):
            lead, z = x.shape[:1], x
        else:
            check_input("HeightMapEncoder", x, self.in_features, dtype,
                        what=f"in_rep.dim * nx * ny = {c} * {nx} * {ny}")
            lead, z = x.shape[:-1], x.reshape(-1, c, nx, ny)
        for conv in self.convs:
            z = torch.relu(conv(z))
        z = F.adaptive_avg_pool2d(z, 1).flatten(-3)  # the mean over the grid (one kernel, backward too)
        if self.readout is not None:
            z = self.readout(z)
        return z.reshape(lead + (z.shape[-1],))
