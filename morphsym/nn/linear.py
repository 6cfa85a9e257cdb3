"""G-equivariant linear layer: W rho_in(g) = rho_out(g) W for all g, parameterized by orbit coefficients.

``EquivariantLinear(in_rep, out_rep)`` is a drop-in for ``torch.nn.Linear(in_rep.dim, out_rep.dim)`` on the
last dimension. Its weight is W = sum_k c_k B_k with B the +-1 orbit basis of :mod:`morphsym.nn.basis`,
expanded by one gather from ``ext = [c, -c, 0]`` through a single int32 index buffer (4 bytes per weight
entry; unused parts of ext are left out); the backward is one index_add, split over threads on CPU. Wide
layers between copies of small blocks train without forming W: the lift (:class:`~morphsym.nn.basis.LiftPlan`)
or the block lift (:mod:`morphsym.nn.blocklift`), picked by the cost model of :mod:`morphsym.nn.planner`
(:func:`~morphsym.nn.planner.linear_path`).
The bias lies in the invariant subspace of out_rep (b = rho_out(g) b). Any other orthogonal rep goes through the
isotypic (Schur) basis (:class:`~morphsym.nn.schur.SchurMap`): the coefficients are the Schur blocks in an
orthonormal parameterization, O(r + p^2) memory, no dense nullspace. The state dict carries a fingerprint of
the group and reps (:mod:`morphsym.nn.fingerprint`); layers that would not fit in memory are refused before
anything is allocated (:mod:`morphsym.nn.memory`).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.autograd.function import once_differentiable

from ..irreps import _copies_of
from ..reps import Rep, hom_dim
from ..workers import adaptive_enabled, adaptive_threads, worker_pool
from . import init as _init
from .basis import BasisError, check_same_group, coordinate_orbit_basis, copy_blocks, lift_plan, orbit_basis
from .blocklift import BlockLiftPlan, block_lift_buffers, block_lift_plan, block_lifted_linear, register_block_lift
from .blocklift import transpose_add as _transpose_add
from .fingerprint import FingerprintMixin
from .inputs import EquivariantInputError, EquivariantShapeError, check_input
from .memory import check_fits, format_bytes
from .planner import BLOCK_GATHER_FACTOR, LIFT_ROWS_FACTOR, MACS_PER_VALUE, OUT_LIFT_FACTOR, linear_path  # noqa: F401
from .schur import SchurMap

__all__ = ["EquivariantLinear", "EquivariantShapeError", "EquivariantInputError", "signed_gather"]


#: the train-path cost model (gather, lift, output-side lift, block lift) lives in :mod:`morphsym.nn.planner`
#: layers with fewer weight entries always gather (the lift's index buffers would not pay for themselves)
LIFT_MIN_ENTRIES = 1 << 16

_PARALLEL_MIN_ENTRIES = 1 << 18
_MAX_CHUNKS = 4  # the backward pass's index_add: at most 4 chunks (buffers) whatever the thread count


def _index_chunks(n: int) -> int:
    """How many chunks ``_index_add`` splits ``n`` entries into: a function of ``n`` alone (never of threads or
    load), so the summation order, hence every bit of the result, is the same on any machine state."""
    return max(1, min(_MAX_CHUNKS, n // _PARALLEL_MIN_ENTRIES))


def _index_add(size: int, index: torch.Tensor, src: torch.Tensor) -> torch.Tensor:
    """zeros(size, ...).index_add_(0, index, src), split into chunks on CPU.

    CPU index_add over a 1-D target runs on one thread; each of the :func:`_index_chunks` chunks accumulates into
    its own buffer and the buffers are summed in chunk order, so the result is bit-identical whether the chunks
    run on one thread or several (torch releases the GIL inside the op). Workers: torch's thread count, or with
    :func:`morphsym.workers.set_adaptive` only the cores other processes leave free (on a loaded machine a
    hand-off to a pool thread waits for a scheduler slot: measured 2.2x slower than one thread at load 13).
    """
    shape = (size,) + tuple(src.shape[1:])
    n = index.shape[0]
    chunks = _index_chunks(n)
    if src.device.type != "cpu" or chunks < 2:
        return src.new_zeros(shape).index_add_(0, index, src)
    workers = min(chunks, torch.get_num_threads())
    if workers >= 2 and adaptive_enabled():
        workers = adaptive_threads(workers)
    bounds = [n * k // chunks for k in range(chunks + 1)]
    bufs = [src.new_zeros(shape) for _ in range(chunks)]

    def run(k: int) -> torch.Tensor:
        return bufs[k].index_add_(0, index[bounds[k]:bounds[k + 1]], src[bounds[k]:bounds[k + 1]])

    if workers < 2:
        parts = [run(k) for k in range(chunks)]
    else:
        pool = worker_pool(workers - 1)
        futs = {k: pool.submit(run, k) for k in range(chunks) if k % workers}
        parts = [futs[k].result() if k in futs else run(k) for k in range(chunks)]
    out = parts[0]
    for part in parts[1:]:
        out.add_(part)
    return out


def _extended(coeffs: torch.Tensor, has_negative: bool, has_zero: bool) -> torch.Tensor:
    """ext = cat([c, -c, 0]) along dim 0, leaving out the parts a layout does not use."""
    parts = [coeffs]
    if has_negative:
        parts.append(-coeffs)
    if has_zero:
        parts.append(coeffs.new_zeros((1,) + tuple(coeffs.shape[1:])))
    return torch.cat(parts) if len(parts) > 1 else coeffs


class _SignedGather(torch.autograd.Function):
    """out[e] = ext[index[e]] with ext = [c, -c, 0] (unused parts left out) along dim 0."""

    @staticmethod
    def forward(ctx, coeffs: torch.Tensor, index: torch.Tensor, has_negative: bool, has_zero: bool):
        ctx.save_for_backward(index)
        ctx.layout = (coeffs.shape[0], has_negative, has_zero)
        return _extended(coeffs, has_negative, has_zero).index_select(0, index)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: torch.Tensor):
        (index,) = ctx.saved_tensors
        r, has_negative, has_zero = ctx.layout
        size = r * (1 + int(has_negative)) + int(has_zero)
        g_ext = _index_add(size, index, grad.contiguous())
        g = g_ext[:r] - g_ext[r:2 * r] if has_negative else g_ext[:r]
        return g, None, None, None


class _LiftedLinear(torch.autograd.Function):
    """y = x W^T for W built from ``coeffs`` by a :class:`~morphsym.nn.basis.LiftPlan`, without forming W.

    Forward: Z = sigma * x[:, lift] (N, d_out k_in r) and Y = Z.view(N d_out, k_in r) @ C^T; backward: two
    matmuls and one gather-and-sum for dx. FLOPs equal a dense Linear's; no mn-sized tensor is touched.
    """

    @staticmethod
    def forward(ctx, x, coeffs, bias, lift, fold, sigma, d_out: int, k_out: int):
        N = x.shape[0]
        z = x.index_select(1, lift)
        if sigma is not None:
            z.mul_(sigma)
        zv = z.view(N * d_out, -1)
        cm = coeffs.view(k_out, -1)
        y = _transpose_add((zv @ cm.t()).view(N, d_out, k_out), bias, k_out, d_out)
        ctx.save_for_backward(zv, cm, fold, sigma)
        ctx.dims = (N, d_out, k_out)
        return y

    @staticmethod
    @once_differentiable
    def backward(ctx, gy):
        zv, cm, fold, sigma = ctx.saved_tensors
        N, d_out, k_out = ctx.dims
        gY = gy.reshape(N, k_out, d_out).transpose(1, 2).reshape(N * d_out, k_out)
        gx = gc = None
        if ctx.needs_input_grad[1]:
            gc = (gY.t() @ zv).reshape(-1)
        if ctx.needs_input_grad[0]:
            gz = (gY @ cm).view(N, -1)
            if sigma is not None:
                gz.mul_(sigma)
            gx = gz.index_select(1, fold).view(N, d_out, -1).sum(1)
        gb = gy.sum(0) if ctx.needs_input_grad[2] else None
        return gx, gc, gb, None, None, None, None, None


class _OutputLiftedLinear(torch.autograd.Function):
    """y = x W^T by the output-side form of a :class:`~morphsym.nn.basis.LiftPlan`, without forming W.

    V = x.view(N d_in, k_in) @ Cm with Cm[b, (t, a)] = C[a, b, t]; y[n, a, h] = sum_t sigma V[n, J[h, t], t, a].
    """

    @staticmethod
    def forward(ctx, x, coeffs, bias, gather, back, sigma, sigma_back, dims):
        d_in, r, k_in, k_out = dims
        N = x.shape[0]
        xp = x.view(N, k_in, d_in).transpose(1, 2).reshape(N * d_in, k_in)
        cm = coeffs.view(k_out, k_in, r).permute(1, 2, 0).reshape(k_in, r * k_out)
        v = (xp @ cm).view(N, d_in * r, k_out)
        yg = v.index_select(1, gather)
        if sigma is not None:
            yg.mul_(sigma.view(1, -1, 1))
        y = _transpose_add(yg.view(N, d_in, r, k_out).sum(2), bias, k_out, d_in)
        ctx.save_for_backward(xp, cm, back, sigma_back)
        ctx.dims = (N, d_in, r, k_in, k_out)
        return y

    @staticmethod
    @once_differentiable
    def backward(ctx, gy):
        xp, cm, back, sigma_back = ctx.saved_tensors
        N, d_in, r, k_in, k_out = ctx.dims
        gY = gy.reshape(N, k_out, d_in).transpose(1, 2).contiguous()
        gv = gY.index_select(1, back)
        if sigma_back is not None:
            gv.mul_(sigma_back.view(1, -1, 1))
        gvm = gv.view(N * d_in, r * k_out)
        gx = gc = None
        if ctx.needs_input_grad[1]:
            gc = (xp.t() @ gvm).view(k_in, r, k_out).permute(2, 0, 1).reshape(-1)
        if ctx.needs_input_grad[0]:
            gx = (gvm @ cm.t()).view(N, d_in, k_in).transpose(1, 2).reshape(N, k_in * d_in)
        gb = gy.sum(0) if ctx.needs_input_grad[2] else None
        return gx, gc, gb, None, None, None, None, None


def signed_gather(coeffs: torch.Tensor, index: torch.Tensor, has_negative: bool = True,
                  has_zero: bool = True) -> torch.Tensor:
    """``cat([c, -c, 0])[index]`` along dim 0 (parts per the flags).

    Large CPU gathers use :class:`_SignedGather` (threaded index_add backward); small ones, other devices and
    ``torch.jit.trace`` use native autograd ops (cheaper per call; TorchScript cannot save a Python Function).
    """
    if not torch.jit.is_tracing() and coeffs.device.type == "cpu" and index.shape[0] >= 2 * _PARALLEL_MIN_ENTRIES:
        return _SignedGather.apply(coeffs, index, has_negative, has_zero)
    return _extended(coeffs, has_negative, has_zero).index_select(0, index)


#: layers with fewer weight entries skip the memory check (they need at most a few tens of MB)
MEMORY_CHECK_MIN_ENTRIES = 1 << 20


def estimate_bytes(in_rep: Rep, out_rep: Rep, taps: int = 1) -> tuple[int, str, str]:
    """(bytes, what they are, what to do instead) for an equivariant map with ``taps`` kernel taps.

    Orbit path (signed permutations): the int32 index (4 m n, plus build temporaries: 2 m n more when the block
    basis is tiled, 13 m n for the direct pass) and, in training, the float32 weight and its gradient
    (8 m n taps). Isotypic path: coefficients and gradients (8 r taps), the changes of basis (12 p^2 per rep,
    float64 and float32) and the eval-mode expanded weight (4 m n taps).
    """
    m, n = out_rep.dim, in_rep.dim
    mn = m * n
    r = hom_dim(in_rep, out_rep)
    iso_hint = (f"the isotypic path stores only the dim Hom_G = {r} block coefficients (about "
                f"{format_bytes(8 * r * taps)} with gradients): morphsym.nn.isotypic.IsotypicLinear, "
                "make_emlp(..., basis='isotypic') or build_model('emlp', ..., basis='isotypic')")
    if in_rep.is_signed_perm and out_rep.is_signed_perm:
        bi, bo = copy_blocks(in_rep), copy_blocks(out_rep)
        tiled = bi is not None and bo is not None and bi[1] * bo[1] > 1
        build = mn * (4 + (2 if tiled else 13))
        need = max(build, mn * (4 + 8 * taps))
        return need, (f"int32 orbit index {format_bytes(4 * mn)}, float32 weight and gradient "
                      f"{format_bytes(8 * mn * taps)}"), iso_hint
    cs_in, cs_out = _copies_of(in_rep), _copies_of(out_rep)
    p_in = cs_in[0].dim if cs_in is not None else n
    p_out = cs_out[0].dim if cs_out is not None else m
    need = 8 * r * taps + 12 * (p_in ** 2 + p_out ** 2) + 4 * mn * taps
    return need, (f"{r} coefficients and gradients {format_bytes(8 * r * taps)}, changes of basis "
                  f"{format_bytes(12 * (p_in ** 2 + p_out ** 2))}, eval-mode weight {format_bytes(4 * mn * taps)}"), \
        "use smaller reps, or order a wide rep as copies of a small one (rep * k) so its change of basis stays small"


class _EquivariantMap(FingerprintMixin, nn.Module):
    """Shared machinery of equivariant linear maps with ``taps`` coefficient copies (1 for Linear).

    Subclasses give the weight layout: the expanded weight has shape (m, n) for taps=None, (m, n, k) else.
    Signed-permutation reps use the orbit basis; any other orthogonal reps the isotypic basis (``schur``).
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, bias: bool = True, taps: int | None = None):
        super().__init__()
        check_same_group(in_rep, out_rep)
        self.in_rep, self.out_rep = in_rep, out_rep
        self.in_features, self.out_features = in_rep.dim, out_rep.dim
        self.taps = taps
        k = 1 if taps is None else int(taps)
        m, n = out_rep.dim, in_rep.dim
        self._signed = bool(in_rep.is_signed_perm and out_rep.is_signed_perm)
        if m * n * k >= MEMORY_CHECK_MIN_ENTRIES:  # taps count: a huge kernel of a small conv is as large
            need, detail, hint = estimate_bytes(in_rep, out_rep, k)
            check_fits(f"{type(self).__name__} {n} -> {m} ({in_rep.group.name})", need, detail, hint)
        self.basis_matrix: torch.Tensor | None = None  # no dense basis is ever built
        self.bias_matrix: torch.Tensor | None = None
        # signed-permutation reps: orbit index buffers, schur None; other reps: the isotypic SchurMap
        self.schur: SchurMap | None
        self.basis_index: torch.Tensor | None
        self.bias_index: torch.Tensor | None
        self.bias_coefficients: nn.Parameter | None
        if self._signed:
            ob = orbit_basis(in_rep, out_rep)
            r, lam = ob.num_params, ob.lambda_B
            self._layout = (ob.has_negative, ob.has_zero)
            self.register_buffer("basis_index", torch.from_numpy(ob.index), persistent=False)
            self.schur = None
        else:
            self.schur = SchurMap(in_rep, out_rep)
            r = self.schur.num_params
            lam = float(r)  # orthonormal basis: sum of squared entries = number of basis elements
            self.basis_index = None
        self.num_params = int(r)
        self.lambda_B = float(lam) * k
        shape = (r,) if taps is None else (k, r)
        self.coefficients = nn.Parameter(torch.empty(shape))
        if bias:
            if self._signed:
                bb = coordinate_orbit_basis(out_rep)
                rb = bb.num_params
                self._bias_layout = (bb.has_negative, bb.has_zero)
                self.register_buffer("bias_index", torch.from_numpy(bb.index), persistent=False)
            else:
                assert self.schur is not None  # not signed
                rb = self.schur.bias_size
                self.bias_index = None
            self.bias_coefficients = nn.Parameter(torch.zeros(rb))
        else:
            self.register_parameter("bias_coefficients", None)
            self.bias_index = None
        self.num_bias_params = 0 if self.bias_coefficients is None else int(self.bias_coefficients.numel())
        self._cache: tuple[torch.Tensor, torch.Tensor | None] | None = None
        self._cache_key: tuple | None = None
        self._shape = (m, n) if taps is None else (m, n, k)
        self.reset_parameters()

    # ------------------------------------------------------------------ init
    def reset_parameters(self, mode: str = "fan_in", nonlinearity: str = "relu", std: float | None = None) -> None:
        """Var(c) = m / (lambda_B gamma) ("fan_in") or n / (lambda_B gamma) ("fan_out"); or a constant ``std``.

        gamma: relu 1/2, selu 1, linear 1, tanh 1/(5/3)^2 (see :mod:`morphsym.nn.init`). Bias starts at 0.
        """
        if std is None:
            std = _init.equivariant_std(self.out_features, self.in_features, self.lambda_B, mode, nonlinearity)
        _init.init_coefficients(self.coefficients, std)
        if self.bias_coefficients is not None:
            with torch.no_grad():
                self.bias_coefficients.zero_()
        self.clear_cache()

    # ------------------------------------------------------------------ expansion
    def _fingerprint_reps(self) -> dict:
        return {"in_rep": self.in_rep, "out_rep": self.out_rep}

    def _expand_weight(self) -> torch.Tensor:
        c: torch.Tensor = self.coefficients
        if self.schur is not None:  # not signed
            if self.taps is None:
                return self.schur.dense(c)
            return torch.stack([self.schur.dense(c[t]) for t in range(c.shape[0])], dim=-1)
        assert self.basis_index is not None  # signed: the orbit basis
        if self.taps is not None:
            c = c.t()  # (r, k): one row per orbit
        w = signed_gather(c, self.basis_index, *self._layout)
        return w.reshape(self._shape)

    def _expand_bias(self) -> torch.Tensor | None:
        cb = self.bias_coefficients
        if cb is None:
            return None
        if self.bias_index is not None:
            return signed_gather(cb, self.bias_index, *self._bias_layout)
        assert self.schur is not None  # not signed
        return self.schur.bias_vector(cb)

    def _expand_weight_and_bias(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(W, b) expanded afresh from the coefficients."""
        return self._expand_weight(), self._expand_bias()

    def _key(self) -> tuple:
        """Identity, version counter, storage, device and dtype of the coefficient tensors."""
        c, cb = self.coefficients, self.bias_coefficients
        key = (id(c), c._version, c.data_ptr(), c.device, c.dtype)
        return key if cb is None else key + (id(cb), cb._version, cb.data_ptr())

    def expanded(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(weight, bias) expanded from the coefficients; cached in eval mode when no gradient is needed.

        Under ``torch.jit.trace`` always expanded afresh by native ops (no cache, whose tensors the trace would
        freeze as constants; no custom autograd Function, which TorchScript cannot save).
        """
        c, cb = self.coefficients, self.bias_coefficients
        if torch.jit.is_tracing():
            return self._expand_weight(), self._expand_bias()
        if self.training or (torch.is_grad_enabled() and (c.requires_grad or (cb is not None and cb.requires_grad))):
            return self._expand_weight(), self._expand_bias()
        try:
            key = self._key()
        except RuntimeError:  # coefficients without storage (batched by torch.func.vmap): nothing to cache on
            return self._expand_weight(), self._expand_bias()
        if self._cache is None or self._cache_key != key:
            with torch.no_grad():
                self._cache = (self._expand_weight(), self._expand_bias())
            self._cache_key = key
        return self._cache

    @property
    def weight(self) -> torch.Tensor:
        """The expanded equivariant weight (m, n) (or (m, n, k) for convolutions)."""
        return self.expanded()[0]

    @property
    def bias(self) -> torch.Tensor | None:
        """The expanded invariant bias (m,), or None."""
        return self.expanded()[1]

    def clear_cache(self) -> None:
        """Drop the eval-mode cache (needed only after edits through ``.data``, which bypass versioning)."""
        self._cache = None
        self._cache_key = None

    def train(self, mode: bool = True):
        self.clear_cache()
        return super().train(mode)

    def _apply(self, fn, *args, **kwargs):
        self.clear_cache()
        return super()._apply(fn, *args, **kwargs)

    # ------------------------------------------------------------------ introspection
    def stored_bytes(self) -> int:
        """Bytes held by the layer's basis buffers (index or dense basis, weight and bias)."""
        total = 0
        for b in (self.basis_index, self.basis_matrix, self.bias_index, self.bias_matrix,
                  *(getattr(self, k, None) for k in ("lift_index", "fold_index", "lift_sigma", "out_gather",
                                                      "out_back", "out_sigma", "out_sigma_back"))):
            if b is not None:
                total += b.numel() * b.element_size()
        block = getattr(self, "_block", None)  # EquivariantLinear's block-lift plan
        if block is not None:
            total += sum(b.numel() * b.element_size() for b in block_lift_buffers(self, block))
        return total + (self.schur.stored_bytes() if self.schur is not None else 0)

    @property
    def hom_dim(self) -> int:
        """dim Hom_G(in, out) from characters (equals num_params)."""
        return hom_dim(self.in_rep, self.out_rep)

    def extra_repr(self) -> str:
        kind = "orbit" if self._signed else "isotypic"
        return (f"{self.in_features} -> {self.out_features}, group={self.in_rep.group.name}, params={self.num_params}"
                f", basis={kind}, bias={self.bias_coefficients is not None}")


class EquivariantLinear(_EquivariantMap):
    """y = W x + b with W rho_in(g) = rho_out(g) W and rho_out(g) b = b for every g in G.

    Acts on the last dimension of the input like ``nn.Linear``. ``num_params`` = dim Hom_G(in, out) =
    (1/|G|) sum_g chi_in(g^-1) chi_out(g); ``weight`` / ``bias`` are the expanded (out, in) weight and (out,)
    bias (cached in eval mode). Signed-permutation reps use the orbit basis (one int32 signed index per weight
    entry), any other orthogonal reps the isotypic basis.

    Args:
        in_rep: the input rep rho_in.
        out_rep: the output rep rho_out, of the same group.
        bias: learn an invariant bias (rho_out(g) b = b).

    Shape:
        input (..., in_rep.dim); output (..., out_rep.dim).

    Example:
        >>> import torch
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular
        >>> R = regular(klein4())
        >>> layer = EquivariantLinear(R * 16, R * 8)          # a drop-in for nn.Linear(64, 32)
        >>> layer.num_params, layer(torch.randn(10, 64)).shape
        (512, torch.Size([10, 32]))
        >>> x, g = torch.randn(3, 64), torch.as_tensor((R * 16).matrix("a"), dtype=torch.float32)
        >>> g_out = torch.as_tensor((R * 8).matrix("a"), dtype=torch.float32)
        >>> torch.allclose(layer(x @ g.T), layer(x) @ g_out.T, atol=1e-5)
        True
    """

    def __init__(self, in_rep: Rep, out_rep: Rep, bias: bool = True):
        super().__init__(in_rep, out_rep, bias=bias, taps=None)
        big = in_rep.dim * out_rep.dim >= LIFT_MIN_ENTRIES
        plan = lift_plan(in_rep, out_rep) if self._signed and big else None
        self._lift: tuple[int, int] | None = None if plan is None else (plan.d_out, plan.k_out)
        self._out_lift = None if plan is None or plan.out_gather is None else (plan.d_in, plan.r, plan.k_in,
                                                                                plan.k_out)
        for name, arr in (("lift_index", None if plan is None else plan.lift_index),
                          ("fold_index", None if plan is None else plan.fold_index),
                          ("lift_sigma", None if plan is None else plan.sigma),
                          ("out_gather", None if plan is None else plan.out_gather),
                          ("out_back", None if plan is None else plan.out_back),
                          ("out_sigma", None if plan is None else plan.out_sigma),
                          ("out_sigma_back", None if plan is None else plan.out_sigma_back)):
            self.register_buffer(name, None if arr is None else torch.from_numpy(arr.copy()), persistent=False)
        self._block: BlockLiftPlan | None = (block_lift_plan(in_rep, out_rep) if self._signed and big and plan is None
                                             else None)
        if self._block is not None:
            register_block_lift(self, self._block)

    def _train_path(self, rows: int) -> str:
        """"gather", "lift", "out_lift" or "block" for a training call on ``rows`` samples:
        :func:`morphsym.nn.planner.linear_path` (values touched; shapes only)."""
        block = None if self._block is None else (self._block.gathered_per_row, self._block.macs_per_row)
        return linear_path(self.out_features, self.in_features, rows,
                           None if self._lift is None else self._lift[0],
                           None if self._out_lift is None else self._out_lift[0], block)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_input("EquivariantLinear", x, self.in_features, self.coefficients.dtype)
        if torch.jit.is_tracing():  # one traceable path, whatever the mode: W expanded, then F.linear
            w, b = self.expanded()
            return F.linear(x, w, b)
        rows = x.numel() // max(self.in_features, 1)
        if self.schur is not None and (self.training or torch.is_grad_enabled()):
            y = self.schur(x.reshape(rows, self.in_features), self.coefficients,
                           self.bias_coefficients)  # block products, no W formed
            return y.reshape(x.shape[:-1] + (self.out_features,))
        path = self._train_path(rows) if (self._lift is not None or self._block is not None) and (
            self.training or torch.is_grad_enabled()) else "gather"
        if path != "gather":
            c, b = self.coefficients, self._expand_bias()
            x2 = x.reshape(rows, self.in_features)
            if path == "block":
                assert self._block is not None  # the block path needs the plan
                y = block_lifted_linear(x2, c, b, self._block, self)
            elif path == "lift":
                assert self._lift is not None  # the lift path needs the plan
                y = _LiftedLinear.apply(x2, c, b, self.lift_index, self.fold_index, self.lift_sigma, *self._lift)
            else:
                y = _OutputLiftedLinear.apply(x2, c, b, self.out_gather, self.out_back, self.out_sigma,
                                              self.out_sigma_back, self._out_lift)
            return y.reshape(x.shape[:-1] + (self.out_features,))
        w, b = self.expanded()
        return F.linear(x, w, b)


def check_positive_int(name: str, value) -> int:
    """``value`` as an int if it is a positive integer, else a :class:`BasisError` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise BasisError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
