"""G-equivariant recurrent layers: ``EquivariantGRU`` and ``EquivariantLSTM``, drop-ins for torch.nn.GRU / LSTM.

The input x_t carries ``in_rep``, the hidden (and LSTM cell) state a permutation rep ``hidden_rep`` (by default
copies of the regular rep, as in the EMLP). Each layer's gates (GRU: r, z, n; LSTM: i, f, g, o) are stacked into
one vector carrying ``hidden_rep * gates``, so the input-to-hidden and hidden-to-hidden maps are ONE fused
:class:`~morphsym.nn.linear.EquivariantLinear` each (W_ih: in -> gates, W_hh: hidden -> gates), with biases in the
invariant subspace (constant on each regular copy). For every g:

    W_ih rho_in(g) = rho_gates(g) W_ih,   W_hh rho_h(g) = rho_gates(g) W_hh,   rho_gates(g) b = b,

and sigmoid, tanh and the products r * (.), (1 - z) * n + z * h, f * c + i * g, o * tanh(c) are pointwise, so they
commute with a permutation of coordinates (not with a sign flip: sigmoid is not odd, hence ``hidden_rep`` must be
a permutation rep). So one step maps (rho_in(g) x_t, rho_h(g) h_{t-1}) to rho_h(g) h_t, and by induction the whole
sequence is equivariant: f(g.x_1..T, g.h_0) = g.f(x_1..T, h_0). Exactness: the tied weights are gathered from the
coefficients (equal entries are the same float, no projection or approximation), so the two sides differ only
by the rounding of the matmul sums (float32: about 1e-7 relative per step). Each forward expands the weights
once and runs torch's fused GRU / LSTM kernels (``torch._VF.gru`` / ``lstm``; on CUDA cuDNN first copies them
into its flat weight buffer, a copy as large as the expansion, and its warning about that is silenced); in eval
mode without gradients the expanded weights (readout included) are cached, keyed on the parameters' versions, so
a batch-1 policy step costs one kernel call and one ``F.linear``.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from typing import cast

import torch
import torch.nn.functional as F
from torch import _VF, nn

from ..reps import Rep, copies, regular
from .basis import BasisError
from .inputs import EquivariantShapeError, check_input
from .linear import EquivariantLinear, check_positive_int

__all__ = ["EquivariantGRU", "EquivariantLSTM", "RecurrentError"]


class RecurrentError(BasisError):
    """A hidden rep that is not a permutation rep, a hidden size that is not a multiple of |G|, a bad state."""


def _hidden_rep(in_rep: Rep, hidden) -> Rep:
    """``hidden`` as a permutation rep: a Rep as given, an int H as regular(G) * (H / |G|)."""
    if isinstance(hidden, Rep):
        if hidden.group != in_rep.group:
            raise RecurrentError(f"hidden_rep is a rep of {hidden.group.name}, in_rep of {in_rep.group.name}")
        if not hidden.is_permutation:
            raise RecurrentError("hidden_rep must be a permutation rep (no sign flips): the sigmoid gates are "
                                 "pointwise and not odd, so they commute with permutations only")
        return hidden
    n = len(in_rep.group)
    size = check_positive_int("hidden_size", hidden)
    if size % n:
        raise RecurrentError(f"hidden_size {size} is not a multiple of |G| = {n} ({in_rep.group.name}): the hidden "
                             f"state is copies of the regular rep; use {n * max(1, round(size / n))} or pass a Rep")
    return copies(regular(in_rep.group), size // n)


@contextlib.contextmanager
def _quiet_cudnn_compaction():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RNN module weights are not part of single contiguous chunk")
        yield


class _EquivariantRNN(nn.Module):
    """Shared machinery: per layer one EquivariantLinear in -> gates and one hidden -> gates, an optional readout."""

    GATES = 0

    def __init__(self, in_rep: Rep, hidden_rep, num_layers: int = 1, bias: bool = True, batch_first: bool = False,
                 out_rep: Rep | None = None):
        super().__init__()
        if not isinstance(in_rep, Rep):
            raise RecurrentError(f"in_rep must be a morphsym.reps.Rep, got {type(in_rep).__name__}")
        self.in_rep = in_rep
        self.hidden_rep = _hidden_rep(in_rep, hidden_rep)
        self.num_layers = check_positive_int("num_layers", num_layers)
        self.bias, self.batch_first = bool(bias), bool(batch_first)
        self.input_size, self.hidden_size = in_rep.dim, self.hidden_rep.dim
        gates = copies(self.hidden_rep, self.GATES)
        self.ih = nn.ModuleList(EquivariantLinear(in_rep if k == 0 else self.hidden_rep, gates, bias=bias)
                                for k in range(self.num_layers))
        self.hh = nn.ModuleList(EquivariantLinear(self.hidden_rep, gates, bias=bias) for _ in range(self.num_layers))
        self.out_rep = out_rep
        self.readout = None if out_rep is None else EquivariantLinear(self.hidden_rep, out_rep)
        self._cache: tuple[list[torch.Tensor], tuple | None] | None = None
        self._cache_key: tuple | None = None
        self._linears = (*self.ih, *self.hh) + (() if self.readout is None else (self.readout,))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """torch.nn.GRU/LSTM's scale: every weight and bias entry with std 1/sqrt(3 H) (uniform(-k, k), k = 1/sqrt(H)).

        Each entry of an orbit-basis weight is +-one coefficient, so the coefficients get that std.
        """
        std = 1.0 / math.sqrt(3 * self.hidden_size)
        maps = self._gate_maps()
        for lin in [ih for ih, _ in maps] + [hh for _, hh in maps]:  # all ih then all hh: the init's RNG order
            lin.reset_parameters(std=std)
            if lin.bias_coefficients is not None:
                with torch.no_grad():
                    lin.bias_coefficients.normal_(0.0, std)
                lin.clear_cache()
        self.clear_cache()

    def clear_cache(self) -> None:
        """Drop the eval-mode weights (needed only after edits through ``.data``, which bypass versioning)."""
        self._cache = self._cache_key = None

    def train(self, mode: bool = True):
        self.clear_cache()
        return super().train(mode)

    def _apply(self, fn, *args, **kwargs):
        self.clear_cache()
        return super()._apply(fn, *args, **kwargs)

    @property
    def num_params(self) -> int:
        """Trainable parameters (coefficients and bias coefficients), readout included."""
        return sum(p.numel() for p in self.parameters())

    def _gate_maps(self) -> list[tuple[EquivariantLinear, EquivariantLinear]]:
        """The (input-to-hidden, hidden-to-hidden) gate maps of each layer."""
        return cast(list[tuple[EquivariantLinear, EquivariantLinear]], list(zip(self.ih, self.hh)))

    def flat_weights(self) -> list[torch.Tensor]:
        """[W_ih, W_hh, b_ih, b_hh] per layer, expanded, in torch.nn.GRU / LSTM's ``_flat_weights`` order."""
        out = []
        for ih, hh in self._gate_maps():
            (w_ih, b_ih), (w_hh, b_hh) = ih.expanded(), hh.expanded()
            out += [w_ih, w_hh]
            if b_ih is not None and b_hh is not None:  # bias=True
                out += [b_ih, b_hh]
        return out

    def _weights(self) -> tuple[list[torch.Tensor], tuple | None]:
        """(flat weights, readout (W, b) or None): expanded afresh when training or under autograd, else cached."""
        params = [p for lin in self._linears for p in (lin.coefficients, lin.bias_coefficients) if p is not None]
        if self.training or torch.jit.is_tracing() or (torch.is_grad_enabled() and any(p.requires_grad
                                                                                         for p in params)):
            return self.flat_weights(), None if self.readout is None else self.readout.expanded()
        key = tuple((id(p), p._version) for p in params)  # .to() / .train() clear the cache (_apply, train)
        if self._cache is None or self._cache_key != key:
            with torch.no_grad():
                self._cache = (self.flat_weights(), None if self.readout is None else self.readout.expanded())
            self._cache_key = key
        return self._cache

    @staticmethod
    def _kernel_context(x: torch.Tensor):
        """On CUDA, cuDNN copies weights that are not one flat buffer (the expanded weights never are) into one at
        every call, a copy as large as the expansion, and warns each time: the warning is silenced there."""
        return _quiet_cudnn_compaction() if x.device.type == "cuda" else contextlib.nullcontext()

    def _check(self, x) -> bool:
        """Refuse a bad input; True when it is batched (3-D)."""
        check_input(type(self).__name__, x, self.input_size, self.ih[0].coefficients.dtype)
        if x.dim() not in (2, 3):
            order = "(batch, time, {n})" if self.batch_first else "(time, batch, {n})"
            raise EquivariantShapeError(f"{type(self).__name__} expects inputs {order.format(n=self.input_size)} "
                                        f"or (time, {self.input_size}), got shape {tuple(x.shape)}")
        return x.dim() == 3

    def _state(self, h, batch: int | None, x: torch.Tensor, what: str) -> torch.Tensor:
        """A given state checked against (num_layers, batch, H) (or (num_layers, H) unbatched), else zeros."""
        shape = (self.num_layers, self.hidden_size) if batch is None else (self.num_layers, batch, self.hidden_size)
        if h is None:
            return x.new_zeros(shape)
        if not isinstance(h, torch.Tensor) or tuple(h.shape) != shape:
            got = tuple(h.shape) if isinstance(h, torch.Tensor) else type(h).__name__
            raise RecurrentError(f"{type(self).__name__} {what} must have shape {shape} (num_layers, batch, "
                                 f"hidden_size), got {got}")
        if h.dtype != x.dtype:
            raise RecurrentError(f"{type(self).__name__} {what} has dtype {h.dtype}, the input {x.dtype}")
        return h

    def _run(self, x: torch.Tensor, hx, batched: bool, weights: list[torch.Tensor]):
        raise NotImplementedError  # pragma: no cover

    def forward(self, x: torch.Tensor, hx=None):
        batched = self._check(x)
        weights, readout = self._weights()
        if not batched:
            x = x.unsqueeze(0 if self.batch_first else 1)
        out, state = self._run(x, hx, batched, weights)
        if not batched:
            out = out.squeeze(0 if self.batch_first else 1)
        if readout is not None:
            out = F.linear(out, *readout)
        return out, state

    def extra_repr(self) -> str:
        return (f"{self.input_size} -> {self.hidden_size}, group={self.in_rep.group.name}, "
                f"num_layers={self.num_layers}, bias={self.bias}, batch_first={self.batch_first}"
                + ("" if self.out_rep is None else f", out={self.out_rep.dim}") + f", params={self.num_params}")


class EquivariantGRU(_EquivariantRNN):
    """torch.nn.GRU with equivariant weights: ``out, h_n = gru(x, h0)``, out rho_h (or ``out_rep`` via the readout).

    No dropout (a random mask is not equivariant). h_n is the last hidden state of every layer. Parameters are
    about 1/|G| of nn.GRU's: dim Hom_G(V, regular^k) = k dim V.

    Args:
        in_rep: the inputs' rep.
        hidden_rep: a permutation Rep, or an int hidden size H (a multiple of |G|: regular(G) * (H / |G|)).
        num_layers: as torch.nn.GRU.
        bias: as torch.nn.GRU.
        batch_first: as torch.nn.GRU.
        out_rep: when given, ``out`` is the EquivariantLinear readout of the hidden sequence to that rep.

    Shape:
        x (time, batch, in) ((batch, time, in) with batch_first) or (time, in); h0 (num_layers, batch, H), zeros
        when None; out (time, batch, H or out_rep.dim); h_n (num_layers, batch, H).

    Example:
        >>> import torch
        >>> from morphsym.groups import klein4
        >>> from morphsym.reps import regular
        >>> R = regular(klein4())
        >>> gru = EquivariantGRU(R * 2, 16, batch_first=True)      # hidden regular(K4) * 4
        >>> out, h_n = gru(torch.randn(3, 10, 8))
        >>> out.shape, h_n.shape
        (torch.Size([3, 10, 16]), torch.Size([1, 3, 16]))
    """

    GATES = 3

    def _run(self, x, hx, batched, weights):
        batch = x.shape[0 if self.batch_first else 1]
        h0 = self._state(hx, batch if batched else None, x, "h0")
        if not batched:
            h0 = h0.unsqueeze(1)
        with self._kernel_context(x):
            out, h_n = _VF.gru(x, h0, weights, self.bias, self.num_layers, 0.0, self.training, False,
                               self.batch_first)
        return out, (h_n if batched else h_n.squeeze(1))


class EquivariantLSTM(_EquivariantRNN):
    """torch.nn.LSTM with equivariant weights: ``out, (h_n, c_n) = lstm(x, (h0, c0))``; h and c carry ``hidden_rep``.

    Same parameters and shapes as :class:`EquivariantGRU` (four gates i, f, g, o instead of three; no proj_size).

    Args:
        in_rep: the inputs' rep.
        hidden_rep: a permutation Rep, or an int hidden size (a multiple of |G|).
        num_layers: as torch.nn.LSTM.
        bias: as torch.nn.LSTM.
        batch_first: as torch.nn.LSTM.
        out_rep: the readout's rep, if any.

    Shape:
        as :class:`EquivariantGRU`, with the state a pair (h, c) of (num_layers, batch, H) tensors.
    """

    GATES = 4

    def _run(self, x, hx, batched, weights):
        batch = x.shape[0 if self.batch_first else 1] if batched else None
        if hx is not None and (not isinstance(hx, (tuple, list)) or len(hx) != 2):
            raise RecurrentError(f"EquivariantLSTM state must be a pair (h0, c0), got {type(hx).__name__}")
        h0, c0 = (None, None) if hx is None else hx
        h0, c0 = self._state(h0, batch, x, "h0"), self._state(c0, batch, x, "c0")
        if not batched:
            h0, c0 = h0.unsqueeze(1), c0.unsqueeze(1)
        with self._kernel_context(x):
            out, h_n, c_n = _VF.lstm(x, (h0, c0), weights, self.bias, self.num_layers, 0.0, self.training,
                                     False, self.batch_first)
        return out, ((h_n, c_n) if batched else (h_n.squeeze(1), c_n.squeeze(1)))
