"""Per-epoch torch thread counts of the experiment training loops (morphsym.experiments.common.EpochThreads).

Machine load is monkeypatched (no timing): 2 CPUs, and a load average / runnable-thread count per epoch.
"""

import pytest
import torch

import morphsym.workers as workers
from morphsym.experiments import common


@pytest.fixture
def machine(monkeypatch):
    """Fake 2-core machine whose load the test sets: machine["load"] = (load average, runnable threads now)."""
    state = {"load": (0.0, 1)}
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(workers, "available_cpus", lambda: 2)
    monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: state["load"][0])
    monkeypatch.setattr(workers, "runnable_now", lambda: state["load"][1])
    monkeypatch.setattr(workers, "running_threads_self", lambda: 1)
    before = torch.get_num_threads()
    torch.set_num_threads(common._IMPORT_THREADS)
    monkeypatch.setattr(common, "_LAST_SET", [None])
    adaptive = workers.set_adaptive(True)  # as the morphsym command runs it
    yield state
    workers.set_adaptive(adaptive)
    torch.set_num_threads(before)


def test_a_library_caller_keeps_its_thread_count_unless_adaptive_is_on(machine):
    """Without set_adaptive(True) (the CLI's choice for its own processes) the loop never changes torch's threads."""
    workers.set_adaptive(False)
    t = common.EpochThreads()
    start = torch.get_num_threads()
    for load in ((0.0, 1), (6.0, 7)):
        machine["load"] = load
        assert t.next_epoch() == start and torch.get_num_threads() == start


def test_adaptive_count_follows_the_spare_cores(machine):
    t = common.EpochThreads()
    assert t.pinned is None
    machine["load"] = (0.0, 1)  # idle: both cores
    assert t.next_epoch() == 2 and torch.get_num_threads() == 2
    machine["load"] = (4.0, 5)  # two other busy processes and more: one thread
    assert t.next_epoch() == 1 and torch.get_num_threads() == 1
    machine["load"] = (1.0, 2)  # the load average still counts this process's 1 thread: 1 other, 1 spare core
    assert t.next_epoch() == 1
    machine["load"] = (0.5, 1)
    assert t.next_epoch() == 2


@pytest.mark.parametrize("how", ["flag", "env", "torch"])
def test_a_pinned_count_is_never_changed(machine, monkeypatch, how):
    if how == "env":
        monkeypatch.setenv("OMP_NUM_THREADS", "1")
        torch.set_num_threads(1)
        t = common.EpochThreads()
        assert t.pinned == "OMP_NUM_THREADS"
    elif how == "torch":  # the user called torch.set_num_threads with a count torch did not start with
        torch.set_num_threads(1 if common._IMPORT_THREADS != 1 else 2)
        pinned = torch.get_num_threads()
        t = common.EpochThreads()
        assert t.pinned == "torch.set_num_threads" and t.threads == pinned
    else:
        t = common.EpochThreads(threads=1)
        assert t.pinned == "flag"
    want = torch.get_num_threads()
    for load in ((0.0, 1), (6.0, 7), (0.0, 1)):
        machine["load"] = load
        assert t.next_epoch() == want and torch.get_num_threads() == want


def test_a_count_set_by_an_earlier_loop_is_not_a_user_pin(machine):
    machine["load"] = (4.0, 5)
    assert common.EpochThreads().next_epoch() == 1
    t = common.EpochThreads()  # torch now has 1 thread, set by the loop above: still adaptive
    assert t.pinned is None
    machine["load"] = (0.0, 1)
    assert t.next_epoch() == 2


def test_train_records_the_count_of_every_epoch(machine, monkeypatch):
    loads = iter([(0.0, 1), (5.0, 6), (0.0, 1)])
    monkeypatch.setattr(common.EpochThreads, "next_epoch",
                        lambda self, _orig=common.EpochThreads.next_epoch: (machine.update(load=next(loads)),
                                                                            _orig(self))[1])
    gen = common.seed_everything(0)
    x, y = torch.randn(64, 3, generator=gen), torch.randn(64, 1, generator=gen)
    model = torch.nn.Linear(3, 1)
    res = common.train(model, (x, y), (x, y), torch.nn.functional.mse_loss,
                       common.TrainConfig(max_epochs=3, patience=5, batch_size=16), generator=gen)
    assert [h["threads"] for h in res.history] == [2, 1, 2]


def test_bad_thread_flag_is_refused():
    with pytest.raises(ValueError, match="threads"):
        common.TrainConfig(threads=0)
