"""One process-local thread pool for morphsym's CPU kernels (NumPy and torch release the GIL inside them).

``worker_pool(n)`` returns a shared executor with at least ``n`` threads. It is rebuilt after a fork: the child
of a fork has none of the parent's threads, so a pool inherited from the parent would never run its tasks.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

__all__ = ["worker_pool"]

_POOL: tuple[ThreadPoolExecutor, int, int] | None = None  # (executor, threads, pid that made it)
_LOCK = threading.Lock()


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
