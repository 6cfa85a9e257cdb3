"""Bad input shared by the experiments: devices, training configs, learning rates, results tables and runs
folders, ``experiment init`` and ``memory-table`` settings."""

from __future__ import annotations

import math

import pytest
import torch
from bad_input_checks import cli_or_usage


# ------------------------------------------------------------------ devices
@pytest.mark.parametrize("name", ["meta", torch.device("meta")])
def test_meta_device_is_refused(name):
    """The meta device holds no data: it is refused, never timed or trained on."""
    from morphsym.experiments.common import choose_device

    with pytest.raises(ValueError, match="holds no data"):
        choose_device(name)


def test_cuda_index_beyond_the_devices_is_refused(monkeypatch):
    from morphsym.experiments.common import choose_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert choose_device("cuda:0") == torch.device("cuda:0")
    with pytest.raises(ValueError, match=r"'cuda:1' requested but only 1 CUDA device"):
        choose_device("cuda:1")


# ------------------------------------------------------------------ result folders
_READERS = {
    "read_run_jsons": "from morphsym.experiments.common import read_run_jsons as f",
    "com _read_runs": "from morphsym.experiments.com.sweep import _read_runs as f",
    "contact _read_contact_runs": "from morphsym.experiments.contact.train import _read_contact_runs as f",
}


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="needs POSIX FIFOs")
@pytest.mark.parametrize("reader", list(_READERS))
def test_a_fifo_in_a_runs_folder_is_refused_instead_of_blocking(reader, tmp_path):
    """A FIFO named x.json in a runs folder is refused, never blocking the sweep (nor is a huge file read whole).
    Run in a subprocess so that a regression times out."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    os.mkfifo(tmp_path / "x.json")
    code = (f"{_READERS[reader]}\nfrom pathlib import Path\ntry:\n    f(Path({str(tmp_path)!r}))\n"
            "except ValueError as exc:\n    print('refused:', exc)\n")
    repo = Path(__file__).resolve().parents[1]
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "PYTHONPATH": str(repo)})
    except subprocess.TimeoutExpired:
        pytest.fail(f"{reader} blocked on a FIFO named x.json")
    assert proc.returncode == 0, proc.stderr[-800:]
    assert proc.stdout.startswith("refused:") and "x.json" in proc.stdout and "FIFO" in proc.stdout, proc.stdout


@pytest.mark.parametrize("field,value", [("lr", math.inf), ("lr", -1.0), ("patience", 2.5), ("max_epochs", 0),
                                         ("weight_decay", math.nan), ("weight_decay", -1.0), ("min_delta", math.inf),
                                         ("batch_size", "64")])
def test_train_config_refuses_each_bad_field(field, value):
    from morphsym.experiments.common import TrainConfig

    with pytest.raises(ValueError, match=rf"^{field}"):
        TrainConfig(**{field: value})


@pytest.mark.parametrize("field,value", [("width", 0), ("layers", -1), ("batch", 1), ("seed", -1), ("draws", 0),
                                         ("max_points", 0), ("layers", 2.0)])
def test_init_study_config_refuses_each_bad_field(field, value):
    from morphsym.experiments.init_study import InitStudyConfig

    with pytest.raises(ValueError, match=rf"^{field} must be an integer >= "):
        InitStudyConfig(**{field: value})


def test_memory_table_and_torque_study_refuse_empty_or_bad_settings(tmp_path, monkeypatch):
    from morphsym.experiments import mini_cheetah_torques as mct
    from morphsym.experiments.memory_table import memory_table

    with pytest.raises(ValueError, match="layers is empty"):
        memory_table([])
    monkeypatch.setattr(mct, "torque_regression_data", lambda path: pytest.fail("the recording was read"))
    for kw, msg in (({"fractions": []}, "fractions must be a non-empty"), ({"fractions": [0.0]}, "fractions must be"),
                    ({"fractions": [math.nan]}, "fractions must be"), ({"seeds": [-1]}, "seeds must be"),
                    ({"models": ["cnn"]}, "unknown model"), ({"max_epochs": 0}, "max_epochs"),
                    ({"patience": 1.5}, "patience"), ({"hidden": 0}, "hidden")):
        with pytest.raises(ValueError, match=msg):
            mct.run_study(tmp_path / "out", **kw)
    assert list(tmp_path.iterdir()) == []


def test_an_unforeseen_memory_error_is_one_line(capsys, monkeypatch):
    import morphsym.experiments.memory_table as mt

    def boom(**kw):
        raise MemoryError("Unable to allocate 87.3 TiB")

    monkeypatch.setattr(mt, "memory_table", boom)
    rc, line = cli_or_usage(["memory-table", "--no-progress"], capsys)
    assert rc == 2 and line == "morphsym: error: out of memory: Unable to allocate 87.3 TiB", line


# --- learning-rate tables and flags: a rate beyond any use or a csv field over csv's limit is one ValueError line
def test_learning_rates_beyond_any_use_are_refused_everywhere(tmp_path):
    from morphsym.experiments.com.train import RunConfig
    from morphsym.experiments.common import TrainConfig
    from morphsym.experiments.contact.train import ContactRunConfig
    from morphsym.experiments.lr_search import MAX_LR, LrTableError, lr_grid, parse_lr_range, read_lr_table

    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,val_loss,chosen\necnn,1e300,0.5,1\n")
    with pytest.raises(LrTableError, match=r"line 2: lr 1e\+300 must be a finite number > 0 \(at most 1000\)"):
        read_lr_table(table)
    for make in (lambda: lr_grid(3, 1e-3, 1e300), lambda: parse_lr_range("1e-3,1e300"),
                 lambda: RunConfig(lr=1e300), lambda: TrainConfig(lr=1e300),
                 lambda: ContactRunConfig(models=["ecnn"], lr={"ecnn": 1e300})):
        with pytest.raises(ValueError, match="1000"):
            make()
    assert lr_grid(2, 1e-3, MAX_LR)[-1] == MAX_LR and RunConfig(lr=MAX_LR).lr == MAX_LR


def test_a_csv_field_over_the_csv_limit_is_a_table_error(tmp_path):
    from morphsym.experiments.lr_search import LrTableError, read_lr_table

    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,chosen\necnn,0.001,1," + "x" * 200_000 + "\n")
    with pytest.raises(LrTableError, match="line 2: not a CSV"):
        read_lr_table(table)
