"""Thread-count logic on a shared CPU (morphsym.workers): OpenMP wait policy, load-aware thread counts."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from morphsym import workers
from morphsym.nn import linear as lin_mod


@pytest.mark.parametrize("env,loaded,expected,policy", [
    ({}, False, "set", "PASSIVE"),
    ({}, True, "too-late", None),                       # libgomp already read its environment
    ({"OMP_WAIT_POLICY": "ACTIVE"}, False, "user", "ACTIVE"),
    ({"GOMP_SPINCOUNT": "300000"}, False, "user", None),  # a spin count is a choice too: left alone
])
def test_configure_openmp_respects_the_user_and_import_order(env, loaded, expected, policy):
    env = dict(env)
    assert workers.configure_openmp(env, torch_loaded=loaded) == expected
    assert env.get("OMP_WAIT_POLICY") == policy


def test_the_cli_sets_passive_before_torch_loads_and_the_package_import_does_not():
    """The ``morphsym`` CLI's process has OMP_WAIT_POLICY=PASSIVE when torch loads; a library user's
    ``import morphsym`` changes nothing in their process (they may call ``workers.configure_openmp()`` themselves)."""
    report = ("import torch; from morphsym import workers; "
              "print(os.environ.get('OMP_WAIT_POLICY'), workers.openmp_wait_policy().split()[0])")
    cli = ("import os, contextlib, io\nfrom morphsym.cli.main import main\n"
           "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n    main(['--version'])\n"
           + report)
    env = {k: v for k, v in os.environ.items() if k not in workers.OPENMP_ENV}
    outs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120,
                           check=True).stdout.split() for code in (cli, "import os, morphsym; " + report)]
    assert outs[0] == ["PASSIVE", "passive"]
    assert outs[1][0] == "None"


@pytest.mark.parametrize("load,cpus,own,cap,expected", [
    (0.0, 2, 1, None, 2),     # idle: every core
    (1.0, 2, 1, None, 2),     # the load is this process itself
    (2.0, 2, 2, None, 2),     # this process's 2 threads make the whole load
    (3.0, 2, 2, None, 1),     # one other busy process: one core left
    (2.0, 2, 1, None, 1),
    (10.0, 2, 2, None, 1),    # heavily loaded: never below 1
    (1.6, 2, 1, None, 1),     # 1.4 free cores round to 1
    (1.4, 2, 1, None, 2),     # 1.6 free cores round to 2
    (0.0, 16, 1, 4, 4),       # capped by max_threads
    (5.0, 16, 1, None, 12),
    (0.0, 2, 1, 8, 2),        # never more than the CPUs
])
def test_adaptive_threads_rule(load, cpus, own, cap, expected):
    assert workers.adaptive_threads(cap, load=load, cpus=cpus, own=own) == expected


@pytest.mark.parametrize("load,runnable,expected", [
    (0.5, 1, 2),   # only the caller runnable
    (0.5, 3, 1),   # a load that started a moment ago: the 1-minute average has not seen it yet
    (3.0, 1, 1),   # the average still remembers a load that just ended: the larger of the two counts
])
def test_adaptive_threads_sees_runnable_threads_now(load, runnable, expected):
    assert workers.adaptive_threads(load=load, cpus=2, own=1, runnable=runnable) == expected


def test_runnable_now_counts_at_least_the_caller_on_linux():
    n = workers.runnable_now()
    assert n is None or n >= 1


def test_adaptive_threads_without_a_load_average_uses_every_cpu(monkeypatch):
    monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: None)
    monkeypatch.setattr(workers, "runnable_now", lambda: None)
    assert workers.adaptive_threads(cpus=4, own=1) == 4
    assert workers.adaptive_threads(3, cpus=4, own=1) == 3


def test_machine_load_is_a_finite_nonnegative_number_or_none():
    v = workers.machine_load(max_age=0.0)
    assert v is None or (v >= 0 and v == v)


def test_index_add_uses_the_pool_only_with_free_cores_when_adaptive(monkeypatch):
    """Bit-identical sums in every case; the machine's load is read only with set_adaptive(True), and then the pool
    is asked for threads only when the load leaves a core free."""
    n = 4 * lin_mod._PARALLEL_MIN_ENTRIES
    gen = torch.Generator().manual_seed(0)
    index = torch.randint(0, 1000, (n,), generator=gen)
    src = torch.randn(n, generator=gen, dtype=torch.float64)
    calls, loads = [], []
    real_pool = lin_mod.worker_pool
    monkeypatch.setattr(lin_mod, "worker_pool", lambda k: calls.append(k) or real_pool(k))
    monkeypatch.setattr(workers, "runnable_now", lambda: 1)
    threads = torch.get_num_threads()
    outs = []
    try:
        for adaptive, nthreads, load, pooled in ((False, 1, 0.0, False), (False, 2, 1e3, True), (True, 2, 0.0, True),
                                                 (True, 2, 10.0 * workers.available_cpus(), False)):
            calls.clear()
            loads.clear()
            torch.set_num_threads(nthreads)
            monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0, v=load: loads.append(v) or v)
            before = workers.set_adaptive(adaptive)
            try:
                outs.append(lin_mod._index_add(1000, index, src))
            finally:
                workers.set_adaptive(before)
            assert bool(loads) == (adaptive and nthreads >= 2)  # the library reads the load only when asked to
            assert bool(calls) == (pooled and torch.get_num_threads() >= 2 and workers.available_cpus() >= 2)
    finally:
        torch.set_num_threads(threads)
    for out in outs[1:]:
        assert torch.equal(out, outs[0])  # every bit, whatever ran the chunks


def test_gradients_and_training_are_bit_identical_at_any_thread_count_and_load(monkeypatch):
    """Same inputs and seed: the same bits with 1 or 2 threads, adaptive threading on or off, at any load
    (a gather-path layer large enough to split its backward index_add, trained a few Adam steps)."""
    from morphsym.groups import dihedral
    from morphsym.nn import EquivariantLinear
    from morphsym.reps import regular, tensor, trivial

    def run(nthreads: int, adaptive: bool, load: float) -> list[torch.Tensor]:
        monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: load)
        monkeypatch.setattr(workers, "runnable_now", lambda: 1 + int(load))
        torch.set_num_threads(nthreads)
        before = workers.set_adaptive(adaptive)
        try:
            torch.manual_seed(0)
            R = regular(dihedral(4))
            # element-major coordinates (g, k) -> g * 150 + k: an orbit's 8 entries lie in rows far apart, so any
            # split of the entries over chunks reorders their sums. A permutation rep: the gather path, whose
            # backward pass is the index_add
            wide = tensor(R, trivial(R.group, 150))
            layer = EquivariantLinear(wide, wide)
            opt = torch.optim.Adam(layer.parameters(), lr=1e-2)
            x = torch.randn(64, wide.dim)
            for _ in range(3):
                opt.zero_grad()
                layer(x).square().mean().backward()
                opt.step()
            return [p.detach().clone() for p in layer.parameters()]
        finally:
            workers.set_adaptive(before)

    threads = torch.get_num_threads()
    try:
        ref = run(1, False, 0.0)
        assert lin_mod._index_chunks(1200 * 1200) >= 2  # the split backward path is exercised
        for args in ((2, False, 0.0), (2, True, 0.0), (2, True, 50.0), (1, True, 50.0)):
            for a, b in zip(ref, run(*args)):
                assert torch.equal(a, b), args
    finally:
        torch.set_num_threads(threads)


def test_adaptive_threads_does_not_count_this_process_own_running_threads(monkeypatch):
    """The instant runnable count includes this process's threads (an OpenMP worker finishing its region): on an
    idle machine they must not read as another process's load (idle 2-core runs got 1 gather thread before)."""
    monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: 0.1)
    monkeypatch.setattr(workers, "runnable_now", lambda: 2)
    monkeypatch.setattr(workers, "running_threads_self", lambda: 2)
    assert workers.adaptive_threads(cpus=2, own=2) == 2
    monkeypatch.setattr(workers, "running_threads_self", lambda: 1)  # the other runnable thread is someone else's
    assert workers.adaptive_threads(cpus=2, own=2) == 1


def test_running_threads_self_sees_a_busy_thread():
    import threading

    assert workers.running_threads_self() >= 1  # the caller
    stop = threading.Event()

    def spin():  # a thread that releases the GIL while busy: a large numpy sum
        big = np.ones(4_000_000)
        while not stop.is_set():
            big.sum()

    t = threading.Thread(target=spin, daemon=True)
    t.start()
    try:
        seen = max(workers.running_threads_self() for _ in range(200))
    finally:
        stop.set()
        t.join()
    assert seen >= 2


@pytest.mark.parametrize("env,expected", [({}, False), ({"MORPHSYM_ADAPTIVE_THREADS": "1"}, True)])
def test_the_cli_turns_adaptive_threads_on_only_when_asked(env, expected):
    """A thread count read from the load changes the last digits of torch's CPU kernels, so the morphsym command
    keeps the thread count fixed unless MORPHSYM_ADAPTIVE_THREADS=1."""
    code = ("import contextlib, io\nfrom morphsym import workers\nfrom morphsym.cli.main import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
            "    main(['--version'])\nprint(workers.adaptive_enabled())")
    base = {k: v for k, v in os.environ.items() if k != "MORPHSYM_ADAPTIVE_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**base, **env},
                         timeout=120, check=True).stdout.split()
    assert out == [str(expected)]
