"""Several runs of one architecture trained as one stacked model: their weights stacked along a leading axis
(``torch.func.stack_module_state``) and the forward pass vmapped over it, so S runs cost about one run's
Python and kernel-launch overhead per step.

The runs stay independent: the loss is ``sum_s L_s(theta_s)``, so the gradient w.r.t. ``theta_s`` is run s's own
gradient, and Adam is elementwise, so one Adam over the stack is S independent Adams (same rate, same state
per element). Each run keeps its own data, initialization (its model, built by the caller) and
``torch.Generator`` (shuffling and augmentation draws in the same order as :func:`common.train`), its own
early stopping and best weights. Only the floating-point order of the batched products differs from the
one-run path, so results agree in distribution and, in practice, to float32 round-off for a while before the
trajectories part. A run that stops keeps training inside the stack (its best weights are already saved);
the stack ends when every run has stopped or reached the cap. MSE loss and the constant learning rate only.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence

import torch

from . import common

__all__ = ["StackError", "train_stacked"]


class StackError(ValueError):
    """Runs that cannot share one stacked model (different architectures or data sizes, a schedule)."""


def _check(models, train_sets, val_sets, generators, augments, config) -> None:
    """Refuse what the stack cannot train exactly like :func:`common.train` would, one run at a time."""
    s = len(models)
    if s == 0:
        raise StackError("no runs to stack")
    if not (len(train_sets) == len(val_sets) == len(generators) == len(augments) == s):
        raise StackError(f"{s} models need as many training sets, validation sets, generators and augmentations")
    if config.lr_schedule != "constant":
        raise StackError(f"stacked runs share one learning rate: lr_schedule must be 'constant', got "
                         f"{config.lr_schedule!r}")
    shapes = [{k: tuple(v.shape) for k, v in m.state_dict().items()} for m in models]
    if any(sh != shapes[0] for sh in shapes[1:]) or any(type(m) is not type(models[0]) for m in models):
        raise StackError("stacked runs must share one architecture (same module type and parameter shapes)")
    for name, sets in (("training", train_sets), ("validation", val_sets)):
        sizes = {(tuple(x.shape), tuple(y.shape)) for x, y in sets}
        if len(sizes) != 1:
            raise StackError(f"stacked runs need {name} sets of one size, got {sorted(sizes)}")
    if train_sets[0][0].shape[0] == 0 or val_sets[0][0].shape[0] == 0:
        raise StackError("training and validation sets must be non-empty")


def train_stacked(models: Sequence[torch.nn.Module], train_sets: Sequence[tuple[torch.Tensor, torch.Tensor]],
                  val_sets: Sequence[tuple[torch.Tensor, torch.Tensor]], config: common.TrainConfig,
                  generators: Sequence[torch.Generator], augments: Sequence[Callable | None]
                  ) -> list[common.TrainResult]:
    """Train ``models`` (one per run, same architecture) on their own data with MSE, Adam and early stopping;
    each model ends with its best weights, and its :class:`common.TrainResult` is returned in order."""
    from torch.func import functional_call, stack_module_state

    _check(models, train_sets, val_sets, generators, augments, config)
    params, buffers = stack_module_state(list(models))
    params = {k: v.detach().clone().requires_grad_(True) for k, v in params.items()}
    base = copy.deepcopy(models[0]).to("meta")
    forward = torch.vmap(lambda p, b, x: functional_call(base, (p, b), (x,)))
    opt = torch.optim.Adam(list(params.values()), lr=config.lr, weight_decay=config.weight_decay)
    xtr, ytr = (torch.stack(t) for t in zip(*train_sets))
    xva, yva = (torch.stack(t) for t in zip(*val_sets))
    s, bs = xtr.shape[0], config.batch_size
    results = [common.TrainResult() for _ in range(s)]
    best = [{k: v[i].detach().clone() for k, v in params.items()} for i in range(s)]
    active, bad = [True] * s, [0] * s
    threads = common.EpochThreads(config.threads)
    t0 = time.perf_counter()
    for epoch in range(1, config.max_epochs + 1):
        n_threads = threads.next_epoch()
        base.train()
        train_loss = _epoch(forward, params, buffers, opt, xtr, ytr, bs, generators, augments)
        base.eval()
        val = _evaluate(forward, params, buffers, xva, yva, config.eval_batch_size)
        for i in range(s):
            if active[i]:
                active[i] = _bookkeep(results[i], best[i], params, i, epoch, float(train_loss[i]), float(val[i]),
                                      time.perf_counter() - t0, n_threads, config, bad)
        if not any(active):
            break
    seconds = time.perf_counter() - t0
    for i, m in enumerate(models):
        state = m.state_dict()
        state.update(best[i])
        m.load_state_dict(state)
        results[i].seconds = seconds
    return results


def _epoch(forward, params, buffers, opt, xtr, ytr, bs, generators, augments) -> torch.Tensor:
    """One pass over every run's data (run s in the order of its own generator); mean loss per run."""
    s, n = xtr.shape[0], xtr.shape[1]
    perms = torch.stack([torch.randperm(n, generator=g) for g in generators]).to(xtr.device)
    rows = torch.arange(s, device=xtr.device)[:, None]
    running = torch.zeros(s, dtype=torch.float64, device=xtr.device)
    for i in range(0, n, bs):
        idx = perms[:, i:i + bs]
        xb, yb = xtr[rows, idx], ytr[rows, idx]
        if any(a is not None for a in augments):
            pairs = [a(xb[k], yb[k], generators[k]) if a is not None else (xb[k], yb[k])
                     for k, a in enumerate(augments)]
            xb, yb = torch.stack([p[0] for p in pairs]), torch.stack([p[1] for p in pairs])
        losses = ((forward(params, buffers, xb) - yb) ** 2).flatten(1).mean(1)  # each run's MSE
        opt.zero_grad(set_to_none=True)
        losses.sum().backward()
        opt.step()
        running += losses.detach().double() * idx.shape[1]
    return running / n


@torch.no_grad()
def _evaluate(forward, params, buffers, xva, yva, batch_size: int) -> torch.Tensor:
    """Each run's validation MSE (chunk means weighted by chunk size, as :func:`common.evaluate`)."""
    total = torch.zeros(xva.shape[0], dtype=torch.float64, device=xva.device)
    for i in range(0, xva.shape[1], batch_size):
        xb, yb = xva[:, i:i + batch_size], yva[:, i:i + batch_size]
        total += ((forward(params, buffers, xb) - yb) ** 2).flatten(1).mean(1).double() * xb.shape[1]
    return total / xva.shape[1]


def _bookkeep(result, best, params, i, epoch, train_loss, val, seconds, n_threads, config, bad) -> bool:
    """Record run i's epoch as :func:`common.train` does (history, best weights, patience, divergence); whether
    it goes on."""
    result.history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": val, "seconds": seconds,
                           "threads": n_threads, "lr": config.lr})
    if val < result.best_val_loss * (1.0 - config.min_delta) or not math.isfinite(result.best_val_loss):
        result.best_val_loss, result.best_epoch, bad[i] = val, epoch, 0
        best.update({k: v[i].detach().clone() for k, v in params.items()})
    else:
        bad[i] += 1
    result.epochs = epoch
    if bad[i] >= config.patience:
        result.stopped_early, result.stopped = True, "patience"
        return False
    if not math.isfinite(val):
        result.stopped = "diverged"
        return False
    return True
