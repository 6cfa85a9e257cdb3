"""Batched data augmentation: x -> rho(g) (x - x0) + x0 with a (possibly different) g per sample.

For a signed-permutation rep this is one gather with per-sample index rows ``perm[g_n]`` and one multiply by
``signs[g_n]`` (plus a per-element bias ``x0 - rho(g) x0`` for affine fields); dense reps fall back to one
stacked matrix product. On CPU (NumPy arrays, and torch CPU tensors through a zero-copy NumPy view) the rows
are processed in cache-sized chunks, each chunk one gather + one multiply (the per-sample index rows stay in
cache), the chunks split over a few worker threads (NumPy releases the GIL in its takes; see ``CPU_THREADS``),
and the output is NumPy-allocated (huge-page advice, few page faults) and returned as a tensor sharing that
memory. Torch tensors on other devices (or that need gradients) take one torch gather over the whole batch.
NumPy arrays may be memory-mapped from disk and written chunk by chunk into ``out``.

Shapes: ``x`` is ``(..., dim)``; ``g`` is one element (name, index or GroupElement) or an integer array of
element indices whose shape is a prefix of ``x.shape[:-1]`` (e.g. ``(batch,)`` for ``(batch, time, dim)``:
one g per batch row, shared over time).
"""

from __future__ import annotations

import sys
import weakref

import numpy as np

from ..groups import GroupElement, GroupError
from ..reps import Rep
from ..workers import adaptive_threads, available_cpus, worker_pool
from .fields import ObservableError

__all__ = ["augment", "augment_random", "augment_labels", "random_elements", "cpu_threads", "CPU_CHUNK_ROWS",
           "CPU_THREADS", "ObservationSpecBase"]

#: rows per chunk on CPU (a chunk and its scratch buffers stay in cache)
CPU_CHUNK_ROWS = 4096
#: worker threads for the CPU kernel; None: torch's intra-op thread count if torch is imported (1 inside
#: DataLoader workers), else the CPUs this process may use, in both cases at most the cores that other
#: processes leave free (:func:`morphsym.workers.adaptive_threads`)
CPU_THREADS: int | None = None


def cpu_threads() -> int:
    """Worker threads the CPU augmentation kernel uses (see ``CPU_THREADS``)."""
    if CPU_THREADS is not None:
        return max(1, int(CPU_THREADS))
    torch = sys.modules.get("torch")
    if torch is not None and hasattr(torch, "get_num_threads"):
        wanted = max(1, int(torch.get_num_threads()))
    else:
        wanted = available_cpus()
    return adaptive_threads(wanted)


_TABLE_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class _Tables:
    """Per-rep NumPy tables (perms, signs, bias, dense matrices) and their torch copies per device/dtype."""

    def __init__(self, rep: Rep, offset: np.ndarray | None):
        self.rep = rep
        self.dim = rep.dim
        self.order = len(rep.group)
        self.is_perm = rep.is_signed_perm
        self.unsigned = rep.is_permutation
        if self.is_perm:
            self.perms = rep.perms
            self.signs = rep.signs.astype(np.float64)
        else:
            self.mats = rep.matrices()
        self.bias = None
        if offset is not None and np.any(offset != 0):
            rho_x0 = np.stack([rep.apply(a, offset) for a in range(self.order)])
            self.bias = offset[None, :] - rho_x0  # rho(x - x0) + x0 = rho x + (x0 - rho x0)
        self._torch: dict = {}
        self._plans: dict = {}

    def cpu_plan(self, dtype) -> _CpuPlan:
        key = np.dtype(dtype)
        if key not in self._plans:
            self._plans[key] = _CpuPlan(self, key)
        return self._plans[key]

    def torch_tables(self, device, dtype):
        key = (str(device), dtype)
        if key not in self._torch:
            import torch

            t = {}
            if self.is_perm:
                t["perms"] = torch.as_tensor(self.perms, dtype=torch.int64, device=device)
                t["signs"] = torch.as_tensor(self.signs, dtype=dtype, device=device)
            else:
                # stacked[j, a * dim + i] = M_a[i, j]  so that  x @ stacked = [M_0 x, M_1 x, ...]
                st = np.transpose(self.mats, (2, 0, 1)).reshape(self.dim, self.order * self.dim)
                t["stacked"] = torch.as_tensor(st, dtype=dtype, device=device)
            if self.bias is not None:
                t["bias"] = torch.as_tensor(self.bias, dtype=dtype, device=device)
            self._torch[key] = t
        return self._torch[key]


class ObservationSpecBase:
    """The base of :class:`~.spec.ObservationSpec`, all that this module needs of it: a ``rep``, an ``offset`` x0
    (dim,) and ``is_affine`` (x -> rho(g) (x - x0) + x0). The spec module imports this one (its ``apply`` augments),
    so this one names only the base and imports nothing of the spec module."""

    __slots__ = ()
    rep: Rep  #: the observation's rep rho
    offset: np.ndarray  #: x0, shape (dim,)

    @property
    def is_affine(self) -> bool:
        """True when x0 != 0 (the action x -> rho(g) (x - x0) + x0 is affine, not linear)."""
        raise NotImplementedError


def _resolve(rep_or_spec) -> tuple[Rep, np.ndarray | None]:
    if isinstance(rep_or_spec, ObservationSpecBase):
        return rep_or_spec.rep, (rep_or_spec.offset if rep_or_spec.is_affine else None)
    if isinstance(rep_or_spec, Rep):
        return rep_or_spec, None
    raise ObservableError(f"expected a Rep or an ObservationSpec, got {type(rep_or_spec).__name__}")


def _tables(rep_or_spec) -> _Tables:
    rep, offset = _resolve(rep_or_spec)
    per_rep = _TABLE_CACHE.setdefault(rep, {})
    key = None if offset is None else offset.tobytes()
    if key not in per_rep:
        per_rep[key] = _Tables(rep, offset)
    return per_rep[key]


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch") and hasattr(x, "device")


def _element_indices(g, group, lead_shape: tuple, torch_device=None):
    """g as an integer index array (NumPy or torch) broadcastable over ``lead_shape`` (a prefix of it)."""
    if isinstance(g, (GroupElement, str, int, np.integer)):
        try:
            return group.index(g), True
        except GroupError as exc:
            other = f" of {g.group.name}" if isinstance(g, GroupElement) else ""
            raise ObservableError(f"element {getattr(g, 'name', g)!r}{other} is not an element of this "
                                  f"representation's group {group.name} (another group?): {exc}") from None
    if _is_torch(g):
        import torch

        if g.dtype.is_floating_point or g.dtype == torch.bool:
            raise ObservableError(f"group element indices must be integers, got dtype {g.dtype}")
        arr = g.to(device=torch_device, dtype=torch.int64) if torch_device is not None else g.long().cpu().numpy()
    else:
        arr = np.asarray(g)
        if not np.issubdtype(arr.dtype, np.integer):
            raise ObservableError(f"group element indices must be integers, got dtype {arr.dtype}")
        arr = arr.astype(np.int64)
        if torch_device is not None:
            import torch

            arr = torch.as_tensor(arr, device=torch_device)
    shape = tuple(arr.shape)
    if shape != lead_shape[:len(shape)]:
        raise ObservableError(f"element indices have shape {shape}, which is not a prefix of the data's leading "
                              f"shape {lead_shape}")
    if arr.numel() if _is_torch(arr) else arr.size:
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi >= len(group):
            raise ObservableError(f"element index out of range [0, {len(group)}): got {lo if lo < 0 else hi}")
    return arr, False


def _real_data(x):
    """``x`` as a torch tensor or NumPy array of real numbers; complex, bool, object, string or date data refused.

    A rep acts on real vectors: a complex input would lose its imaginary part in the float cast (split it into
    real channels instead). Integer data is accepted and computed in floating point (float64 / torch's default).
    Sequences (lists, tuples) are converted with ``np.asarray``.
    """
    if _is_torch(x):
        if x.is_complex() or x.dtype == __import__("torch").bool:
            raise ObservableError(f"augment needs real-valued data, got a tensor of dtype {x.dtype} (complex data "
                                  "loses its imaginary part: give real and imaginary parts as separate channels)")
        return x
    if not isinstance(x, np.ndarray):
        if isinstance(x, (str, bytes, dict, set)) or x is None:
            raise ObservableError(f"augment needs a NumPy array or torch tensor, got {type(x).__name__}")
        try:
            x = np.asarray(x)
        except (TypeError, ValueError) as exc:
            raise ObservableError(f"augment needs a rectangular numeric array, got {type(x).__name__}: {exc}") from None
    if x.dtype.kind not in "iuf":
        what = {"c": "complex (the imaginary part would be dropped: give real and imaginary parts as separate "
                     "channels)", "b": "boolean", "O": "object", "U": "string", "S": "bytes",
                "M": "datetime", "m": "timedelta", "V": "structured"}.get(x.dtype.kind, "non-numeric")
        raise ObservableError(f"augment needs real-valued data, got an array of dtype {x.dtype} ({what})")
    return x


def augment(x, rep_or_spec, g, out=None):
    """rho(g) (x - x0) + x0 along the last axis of ``x`` (torch tensor or NumPy array of real numbers).

    Signed-permutation reps run as one gather and one sign multiply (chunked on CPU), dense reps as one stacked
    matmul; gradients flow through the torch path.

    Args:
        x: the data, (..., dim): a torch tensor (any device) or a NumPy array (also a memory map). Complex,
            bool, object and string data are refused.
        rep_or_spec: a :class:`~morphsym.reps.Rep` (x0 = 0) or an :class:`~.spec.ObservationSpec`.
        g: one element (name, index or GroupElement), or integer indices whose shape is a prefix of
            ``x.shape[:-1]`` (one element per sample).
        out: optional NumPy output array (e.g. ``np.lib.format.open_memmap``) for the NumPy path; ``out=x``
            augments in place.

    Returns:
        rho(g) (x - x0) + x0, on x's device and in x's dtype (a tensor for a tensor, an array for an array).

    Shape:
        x: (..., dim); g: () or a prefix of x.shape[:-1]; output: like x.

    Example:
        >>> import torch
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import signed_perm
        >>> rho = signed_perm(cyclic(2), {"r": ([1, 0], [-1, -1])})
        >>> augment(torch.tensor([[1.0, 2.0], [3.0, 4.0]]), rho, torch.tensor([0, 1]))
        tensor([[ 1.,  2.],
                [-4., -3.]])
    """
    tab = _tables(rep_or_spec)
    x = _real_data(x)
    if out is not None and not isinstance(out, np.ndarray):
        raise ObservableError(f"'out' must be a NumPy array, got {type(out).__name__}")
    shape = tuple(x.shape)
    if not shape or shape[-1] != tab.dim:
        raise ObservableError(f"data has last dimension {shape[-1] if shape else None}, the representation has "
                              f"dim {tab.dim}")
    if _is_torch(x):
        if out is not None:
            raise ObservableError("'out' is only supported for NumPy arrays")
        return _augment_torch(x, tab, g)
    return _augment_numpy(x, tab, g, out)


def _augment_torch(x, tab: _Tables, g):
    import torch

    if not x.dtype.is_floating_point:
        x = x.to(torch.get_default_dtype())
    lead = tuple(x.shape[:-1])
    grad = torch.is_grad_enabled() and x.requires_grad
    if x.device.type == "cpu" and not grad and x.dtype in (torch.float32, torch.float64, torch.float16):
        # CPU: the chunked NumPy kernel (cache-resident index rows, worker threads) on a zero-copy view; the
        # element indices are checked in NumPy too (no torch parallel region left spinning on the cores)
        idx, single = _element_indices(g, tab.rep.group, lead)
        xn = x.detach().numpy()
        out = np.empty(xn.shape, dtype=xn.dtype)  # NumPy memory: huge-page advice, far fewer page faults
        _rows_kernel(xn, tab, idx, single, out)
        return torch.from_numpy(out)
    idx, single = _element_indices(g, tab.rep.group, lead, torch_device=x.device)
    t = tab.torch_tables(x.device, x.dtype)
    if single:
        idx = torch.full((), idx, dtype=torch.int64, device=x.device)
    rows_g = idx.reshape(idx.shape + (1,) * (len(lead) - idx.dim())).expand(lead).reshape(-1)
    x2 = x.reshape(-1, tab.dim)
    if tab.is_perm:  # one gather with per-sample index rows, one sign multiply
        y = torch.gather(x2, 1, t["perms"][rows_g])
        if not tab.unsigned:
            y = y * t["signs"][rows_g]
    else:  # dense fallback: one stacked product x @ [M_0^T | M_1^T | ...], then each row's block
        blocks = (x2 @ t["stacked"]).reshape(-1, tab.order, tab.dim)
        y = torch.take_along_dim(blocks, rows_g[:, None, None], dim=1)[:, 0]
    if "bias" in t:
        y = y + t["bias"][rows_g]
    return y.reshape(x.shape)


def _rows_kernel(x: np.ndarray, tab: _Tables, idx, single: bool, out: np.ndarray) -> None:
    """out = rho(g_row) x_row (+ bias) over rows of the flattened (rows, dim) view, CPU_CHUNK_ROWS at a time.

    Chunks are handed to up to :func:`cpu_threads` threads (NumPy releases the GIL in its takes).
    ``idx`` has the shape of a prefix of the leading axes.
    """
    D = tab.dim
    x2 = x.reshape(-1, D)
    out2 = out.reshape(-1, D)
    if out.size and not np.may_share_memory(out2, out):
        raise ObservableError("'out' must be a C-contiguous array")
    n = x2.shape[0]
    lead = x.shape[:-1]
    idx_flat = None if single else np.ascontiguousarray(idx, dtype=np.int64).reshape(-1)
    inner = 1 if single else int(np.prod(lead[np.ndim(idx):], dtype=np.int64))
    step = max(1, min(int(CPU_CHUNK_ROWS), n))
    plan = tab.cpu_plan(x.dtype)
    # out may be x itself (in place: each chunk's take buffers its overlapping output); any other overlap would let
    # one chunk overwrite rows another chunk (possibly on another thread) has yet to read
    if x2.size and np.may_share_memory(x2, out2) and not (
            x2.__array_interface__["data"][0] == out2.__array_interface__["data"][0] and x2.strides == out2.strides):
        raise ObservableError("'out' overlaps the input without being the same array; pass out=x (in place) "
                              "or a separate array")

    starts = iter(range(0, n, step))  # shared by the workers: each takes the next chunk (CPython: atomic)

    def work() -> None:
        bufs = plan.buffers(step)
        for s in starts:
            e = min(n, s + step)
            gc: int | np.ndarray
            if idx_flat is None:
                gc = int(idx)
            else:
                gc = idx_flat[np.arange(s, e) // inner] if inner > 1 else idx_flat[s:e]
            plan.apply(x2[s:e], gc, out2[s:e], bufs)

    n_chunks = -(-n // step) if n else 0
    # (one chunk: no thread count needed, so no /proc reads on a training loop's small batches)
    workers = 1 if not plan.threadable or n_chunks < 2 else max(1, min(cpu_threads(), n_chunks))
    # the caller works too; chunks are handed out dynamically, so a descheduled core only slows its own chunks
    futures = [worker_pool(workers - 1).submit(work) for _ in range(workers - 1)] if workers > 1 else []
    try:
        work()
    finally:
        for f in futures:
            f.result()  # waits for the helpers; re-raises a worker's error


class _CpuPlan:
    """How one chunk is augmented on CPU, for one rep and one dtype.

    Signed perms: one take with flat per-entry indices ``row * dim + perm[g_row]`` and one sign multiply (one
    column take when all rows share g). Dense reps: one stacked matmul and a block pick (single-threaded:
    BLAS has its own threads).
    """

    def __init__(self, tab: _Tables, dt):
        self.tab, self.dt = tab, np.dtype(dt)
        self.is_perm = self.threadable = tab.is_perm
        self.signs = None if (not tab.is_perm or tab.unsigned) else tab.signs.astype(dt)
        self.bias = None if tab.bias is None else tab.bias.astype(dt)
        if tab.is_perm:
            ident = np.arange(tab.dim)
            self.trivial = [np.array_equal(p, ident) and (self.signs is None or bool(np.all(self.signs[a] == 1)))
                            for a, p in enumerate(tab.perms)]
        else:
            self.stacked = np.transpose(tab.mats, (2, 0, 1)).reshape(tab.dim, tab.order * tab.dim).astype(dt)

    def buffers(self, step: int) -> dict:
        """Per-thread scratch buffers, reused across chunks ('clip' takes write straight into them)."""
        D, b = self.tab.dim, {}
        if self.is_perm:
            b["idx"] = np.empty((step, D), dtype=np.int64)
            b["off"] = (np.arange(step, dtype=np.int64) * D)[:, None]
        if self.signs is not None or self.bias is not None:
            b["val"] = np.empty((step, D), dtype=self.dt)
        return b

    def apply(self, xc: np.ndarray, gc, oc: np.ndarray, bufs: dict) -> None:
        """oc = rho(g_row) xc_row (+ bias) for one chunk; ``gc`` is one element index (int) or one per row."""
        m = xc.shape[0]
        single = isinstance(gc, int)
        if not self.is_perm:
            blocks = (xc @ self.stacked).reshape(m, self.tab.order, self.tab.dim)
            oc[...] = blocks[:, gc] if single else blocks[np.arange(m), gc]
        elif single:
            if self.trivial[gc]:
                np.copyto(oc, xc)
            else:
                np.take(xc, self.tab.perms[gc], axis=1, out=oc)
                if self.signs is not None:
                    np.multiply(oc, self.signs[gc], out=oc)
        else:
            flat = self.tab.perms.take(gc, axis=0, out=bufs["idx"][:m], mode="clip")
            flat += bufs["off"][:m]
            np.take(np.ascontiguousarray(xc).reshape(-1), flat, out=oc, mode="clip")  # in range by construction
            if self.signs is not None:
                np.multiply(oc, self.signs.take(gc, axis=0, out=bufs["val"][:m], mode="clip"), out=oc)
        if self.bias is not None:
            if single:
                np.add(oc, self.bias[gc], out=oc)
            else:
                np.add(oc, self.bias.take(gc, axis=0, out=bufs["val"][:m], mode="clip"), out=oc)


def _augment_numpy(x: np.ndarray, tab: _Tables, g, out):
    if not np.issubdtype(x.dtype, np.floating):
        x = x.astype(np.float64)
    idx, single = _element_indices(g, tab.rep.group, tuple(x.shape[:-1]))
    if out is None:
        out = np.empty(x.shape, dtype=x.dtype)
    elif tuple(out.shape) != tuple(x.shape):
        raise ObservableError(f"'out' has shape {tuple(out.shape)}, data has shape {tuple(x.shape)}")
    elif not out.flags.c_contiguous:
        raise ObservableError("'out' must be a C-contiguous array")
    elif out.dtype != x.dtype:
        raise ObservableError(f"'out' has dtype {out.dtype}, data has dtype {x.dtype}")
    _rows_kernel(x, tab, idx, single, out)
    return out


def random_elements(group, n, generator=None, device=None):
    """``n`` independent uniformly random element indices (torch if a torch generator/device is given).

    Args:
        group: the group.
        n: how many (an int or a shape; ``()`` for one).
        generator: a ``torch.Generator``, a ``np.random.Generator`` or an int seed.
        device: the torch device of the result.

    Returns:
        Integer indices in ``0..|G|-1``, a NumPy array or a torch tensor.
    """
    if isinstance(generator, (np.random.Generator, int, np.integer)) or (generator is None and device is None):
        rng = generator if isinstance(generator, np.random.Generator) else np.random.default_rng(generator)
        return rng.integers(0, len(group), size=n, dtype=np.int64)
    import torch

    gen_dev = generator.device if generator is not None else "cpu"
    idx = torch.randint(0, len(group), (n,) if np.ndim(n) == 0 else tuple(n), generator=generator,
                        device=gen_dev)
    return idx.to(device) if device is not None else idx


def augment_random(x, rep_or_spec, generator=None):
    """Augment each sample (first axis) with an independent uniformly random g; returns ``(x_aug, g_indices)``.

    Args:
        x: the data (batch, ..., dim), a torch tensor or NumPy array; a 1-D ``x`` is one sample. For
            ``(batch, time, dim)`` one g per batch row is shared over time.
        rep_or_spec: a :class:`~morphsym.reps.Rep` or an :class:`~.spec.ObservationSpec`.
        generator: a ``torch.Generator`` for tensors, a ``np.random.Generator`` or seed for arrays.

    Returns:
        ``(x_aug, g)``: the augmented data and the (batch,) element indices, to apply to the targets with
        :func:`augment`.

    Example:
        >>> import torch
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import regular
        >>> rho = regular(cyclic(3))
        >>> x_aug, g = augment_random(torch.randn(5, 3), rho, generator=torch.Generator().manual_seed(0))
        >>> x_aug.shape, g.shape
        (torch.Size([5, 3]), torch.Size([5]))
    """
    rep, _ = _resolve(rep_or_spec)
    x = _real_data(x)
    if x.ndim == 0:
        raise ObservableError("data must have at least one axis (..., dim)")
    n = x.shape[0] if x.ndim >= 2 else ()
    if _is_torch(x):
        if isinstance(generator, (np.random.Generator, int)):
            raise ObservableError("use a torch.Generator to augment torch tensors")
        g = random_elements(rep.group, n, generator, device=x.device)
    else:
        if generator is not None and not isinstance(generator, (np.random.Generator, int, np.integer)):
            raise ObservableError("use a np.random.Generator (or an int seed) to augment NumPy arrays")
        g = random_elements(rep.group, n, generator)
    return augment(x, rep_or_spec, g), g


def augment_labels(labels, rep: Rep, g):
    """Class-index targets of a permutation rep on one-hot classes: label s -> s' with e_s' = rho(g) e_s.

    For the 16 Mini-Cheetah contact states this maps y to g.y of the paper's supp. table 3.

    Args:
        labels: integer class indices (...,), NumPy or torch.
        rep: an unsigned permutation rep on the one-hot classes (e.g. :func:`~.fields.contact_state_rep`).
        g: one element or per-label indices.

    Returns:
        The mapped labels, like ``labels``.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import permutation
        >>> states = permutation(cyclic(2), {"r": [0, 2, 1, 3]})     # two legs swapped: states 01 <-> 10
        >>> augment_labels(np.array([0, 1, 2, 3]), states, "r").tolist()
        [0, 2, 1, 3]
    """
    if not isinstance(rep, Rep) or not rep.is_permutation:
        raise ObservableError("label augmentation needs an unsigned permutation rep on the classes")
    # (rho(g) e_s)[i] = e_s[perm[i]] -> i = perm^-1[s]
    inv = np.argsort(rep.perms, axis=1)
    if _is_torch(labels):
        import torch

        if labels.dtype.is_floating_point:
            raise ObservableError(f"labels must be integer class indices, got dtype {labels.dtype}")
        if labels.numel():
            _check_labels(int(labels.min()), int(labels.max()), rep)
        inv_t = torch.as_tensor(inv, device=labels.device)
        gi, single = _element_indices(g, rep.group, tuple(labels.shape), torch_device=labels.device)
        if single:
            return inv_t[gi][labels]
        gi = gi.reshape(gi.shape + (1,) * (labels.dim() - gi.dim())).expand(labels.shape)
        return inv_t[gi, labels]
    lab = np.asarray(labels)
    if not np.issubdtype(lab.dtype, np.integer):
        raise ObservableError(f"labels must be integer class indices, got dtype {lab.dtype}")
    if lab.size:
        _check_labels(int(lab.min()), int(lab.max()), rep)
    gi, single = _element_indices(g, rep.group, tuple(lab.shape))
    if single:
        return inv[gi][lab]
    return inv[np.broadcast_to(gi.reshape(gi.shape + (1,) * (lab.ndim - gi.ndim)), lab.shape), lab]


def _check_labels(lo: int, hi: int, rep: Rep) -> None:
    if lo < 0 or hi >= rep.dim:
        raise ObservableError(f"class label out of range [0, {rep.dim}): got {lo if lo < 0 else hi}")
