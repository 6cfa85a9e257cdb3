"""Threads on a shared CPU: one process-local worker pool, the OpenMP wait policy, and load-aware thread counts.

``worker_pool(n)`` returns a shared executor with at least ``n`` threads. It is rebuilt after a fork: the child
of a fork has none of the parent's threads, so a pool inherited from the parent would never run its tasks.

``configure_openmp()`` (run by the ``morphsym`` command for its own process; ``import morphsym`` changes nothing)
makes OpenMP threads sleep at the end of a parallel region instead of spinning (``OMP_WAIT_POLICY=PASSIVE``) unless
the user chose a policy. libgomp's default spin (up to ~300,000 iterations after every region) holds a core that
other processes need; on a loaded 2-core machine a torch train step with 2 threads then took 8-15x its
single-thread time (docs/nn.md).
``adaptive_threads()`` is the thread count the spare cores allow: cores - (load average - own threads).

Load-adaptive threading is opt-in (``set_adaptive(True)``; the ``morphsym`` command with
``MORPHSYM_ADAPTIVE_THREADS=1``): by default nothing reads the machine's load or changes torch's thread count, so the
same inputs and seed give bit-identical results at any load. morphsym's own split kernels give the same bits at any
thread count too (``nn.linear._index_add`` splits by entry count, not threads); torch's CPU kernels may not (an
nn.Linear MLP trained with 1 and 2 threads differs in the 8th digit), which is why the thread count is never
chosen from the load unless asked.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

__all__ = ["worker_pool", "configure_openmp", "openmp_wait_policy", "available_cpus", "machine_load",
           "runnable_now", "running_threads_self", "adaptive_threads", "OPENMP_ENV", "set_adaptive", "adaptive_enabled"]

_POOL: tuple[ThreadPoolExecutor, int, int] | None = None  # (executor, threads, pid that made it)
_LOCK = threading.Lock()

#: environment variables through which a user chooses libgomp's waiting; any of them set: morphsym leaves it alone
OPENMP_ENV = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
_CONFIGURED: str | None = None  # what configure_openmp did in this process
_ADAPTIVE = [False]  # set_adaptive: may library code size its thread use by the machine's load?


def set_adaptive(enabled: bool = True) -> bool:
    """Let the library size its thread use by the machine's load (:func:`adaptive_threads`): the CPU kernels' worker
    count and, in the experiments' training loops, torch's thread count per epoch. Returns the previous setting.
    Off by default: torch's own kernels may round differently at another thread count, so with it on results can
    differ in the last digits between a loaded and an idle machine (morphsym's split kernels do not)."""
    if not isinstance(enabled, bool):
        raise TypeError(f"set_adaptive takes True or False, got {type(enabled).__name__}")
    before, _ADAPTIVE[0] = _ADAPTIVE[0], enabled
    return before


def adaptive_enabled() -> bool:
    """Whether :func:`set_adaptive` turned load-adaptive threading on in this process."""
    return _ADAPTIVE[0]


def worker_pool(workers: int) -> ThreadPoolExecutor:
    """A shared executor with at least ``workers`` threads, made in this process."""
    global _POOL
    workers = max(1, int(workers))
    with _LOCK:
        pid = os.getpid()
        if _POOL is None or _POOL[1] < workers or _POOL[2] != pid:
            old = _POOL
            _POOL = (ThreadPoolExecutor(max_workers=workers, thread_name_prefix="morphsym-worker"), workers, pid)
            if old is not None and old[2] == pid:
                old[0].shutdown(wait=False)  # its queued tasks still run
        return _POOL[0]


def configure_openmp(environ=None, torch_loaded: bool | None = None) -> str:
    """Set ``OMP_WAIT_POLICY=PASSIVE`` in ``environ`` (default ``os.environ``) unless the user chose a policy.

    libgomp reads its environment once, when torch loads it, so this only takes effect before ``import torch``
    (morphsym's package import runs it first). Returns what was done: "set", "user" (one of ``OPENMP_ENV``
    is set), or "too-late" (torch was already imported; its threads keep libgomp's default spin).
    """
    global _CONFIGURED
    env = os.environ if environ is None else environ
    loaded = ("torch" in sys.modules) if torch_loaded is None else bool(torch_loaded)
    if any(k in env for k in OPENMP_ENV):
        what = "user"
    elif loaded:
        what = "too-late"
    else:
        env["OMP_WAIT_POLICY"] = "PASSIVE"
        what = "set"
    if environ is None:
        _CONFIGURED = what
    return what


def openmp_wait_policy() -> str:
    """A one-line description of how this process's OpenMP threads wait (for benchmark reports)."""
    chosen = {k: os.environ[k] for k in OPENMP_ENV if k in os.environ}
    if _CONFIGURED == "set":
        return "passive (OMP_WAIT_POLICY=PASSIVE, set by morphsym before torch loaded)"
    if chosen:
        return "user: " + ", ".join(f"{k}={v}" for k, v in chosen.items())
    return "libgomp default (spin ~300,000 iterations per region end): torch was imported before morphsym"


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


_LOAD_CACHE: list = [0.0, None]  # [monotonic time of the reading, 1-minute load average or None]


def machine_load(max_age: float = 1.0) -> float | None:
    """The 1-minute load average (runnable threads, all processes), re-read at most every ``max_age`` s."""
    now = time.monotonic()
    if _LOAD_CACHE[1] is None or now - _LOAD_CACHE[0] > max_age:
        try:
            load = float(os.getloadavg()[0])
        except (AttributeError, OSError):  # no load average on this platform
            load = None
        _LOAD_CACHE[:] = [now, load if load is not None and math.isfinite(load) and load >= 0 else None]
    return _LOAD_CACHE[1]


def runnable_now() -> int | None:
    """Threads runnable on the machine at this instant, all processes (Linux ``/proc/loadavg``), else None.

    Unlike the 1-minute load average it sees a load that started a moment ago; it includes the calling thread.
    """
    try:
        with open("/proc/loadavg", "rb") as f:
            field = f.read(256).split()[3]
        return max(0, int(field.split(b"/")[0]))
    except (OSError, IndexError, ValueError):
        return None


def running_threads_self() -> int:
    """Threads of this process in the running state right now (Linux ``/proc/self/task``), at least 1 (the caller).

    :func:`runnable_now` counts them too: an OpenMP worker still finishing the previous parallel region is this
    process's, not another process's load.
    """
    n = 0
    try:
        for tid in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{tid}/stat", "rb") as f:
                    stat = f.read(512)
            except OSError:
                continue  # the thread ended meanwhile
            state = stat[stat.rfind(b")") + 2:][:1]  # the field after "(comm)"; comm may hold ")" itself
            n += state == b"R"
    except OSError:
        return 1
    return max(1, n)


def adaptive_threads(max_threads: int | None = None, *, load: float | None = None, cpus: int | None = None,
                     own: float | None = None, runnable: int | None = None, own_running: int | None = None) -> int:
    """Threads worth running now: round(cpus - others), clamped to [1, min(cpus, max_threads)].

    others = max(load - own, runnable - own_running): the load average less this process's share, or the
    threads runnable right now less this process's running ones, whichever is larger. ``load``: default
    :func:`machine_load` (unknown: all ``cpus`` are taken as free); ``own``: the runnable threads this process
    contributes to the load (default: torch's intra-op thread count if torch is imported, else 1);
    ``runnable``: default :func:`runnable_now` when ``load`` is not given; ``own_running``: default
    :func:`running_threads_self` when ``runnable`` is read here, else 1 (the caller). A machine whose other
    processes keep every core busy gets 1 thread: a parallel region would wait for a descheduled thread at
    every barrier.
    """
    cpus = available_cpus() if cpus is None else max(1, int(cpus))
    cap = cpus if max_threads is None else max(1, min(cpus, int(max_threads)))
    if load is None:
        load = machine_load()
        if runnable is None:
            runnable = runnable_now()
            if own_running is None and runnable is not None:
                own_running = running_threads_self()
    else:
        load = float(load)
    if load is None or not math.isfinite(load):
        return cap
    if own is None:
        torch = sys.modules.get("torch")
        own = float(torch.get_num_threads()) if torch is not None and hasattr(torch, "get_num_threads") else 1.0
    mine_now = 1 if own_running is None else max(1, int(own_running))
    others = max(0.0, load - min(float(own), cpus), 0.0 if runnable is None else float(runnable) - mine_now)
    return int(min(cap, max(1, math.floor(cpus - others + 0.5))))
