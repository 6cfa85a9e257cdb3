"""Helpers the layer benchmarks share: reps of a given dimension and interleaved median timings."""

from __future__ import annotations

import statistics
import time

__all__ = ["rep_of_dim", "median_times", "train_eval_times"]


def rep_of_dim(G, dim: int):
    """regular(G) * (dim // |G|) (+) trivial * (dim % |G|): a rep of dimension ``dim``."""
    from ..reps import direct_sum, regular, trivial

    k, rest = divmod(int(dim), len(G))
    parts = ([regular(G) * k] if k else []) + ([trivial(G, rest)] if rest else [])
    return direct_sum(*parts) if len(parts) > 1 else parts[0]


def _median_times(fns: dict, repeats: int, min_seconds: float = 0.3, max_repeats: int = 200) -> dict[str, float]:
    """Median seconds per call of each function, trials interleaved; fast calls get more trials.

    The trial count is ``repeats``, raised so that each function runs for about ``min_seconds`` in total
    (at most ``max_repeats`` trials), which keeps sub-millisecond layers robust on a busy machine.
    """
    once = {}
    for k, f in fns.items():  # warm-up, and a first estimate of the cost of one call
        f()
        t0 = time.perf_counter()
        f()
        once[k] = time.perf_counter() - t0
    trials = max(repeats, min(max_repeats, int(min_seconds / max(min(once.values()), 1e-6))))
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(trials):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


median_times = _median_times


def train_eval_times(layer, ref, inputs: tuple, repeats: int, device) -> tuple[dict, dict]:
    """Median train step (zero_grad, fwd + bwd of the summed first output) and no-grad forward times of ``layer``
    and ``ref`` on ``layer(*inputs)``, trials interleaved: ``(train, eval)`` dicts with keys ``eq`` and ``ref``."""
    import torch

    sync = torch.cuda.synchronize if str(device).startswith("cuda") else (lambda: None)

    def first(y):
        return y[0] if isinstance(y, tuple) else y

    def train_step(mod):
        def f():
            mod.zero_grad(set_to_none=True)
            first(mod(*inputs)).sum().backward()
            sync()
        return f

    def eval_step(mod):
        def f():
            with torch.no_grad():
                mod(*inputs)
            sync()
        return f

    layer.train(), ref.train()
    tt = _median_times({"eq": train_step(layer), "ref": train_step(ref)}, repeats)
    layer.eval(), ref.eval()
    te = _median_times({"eq": eval_step(layer), "ref": eval_step(ref)}, repeats)
    return tt, te
