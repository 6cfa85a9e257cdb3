"""Bad input, files and writes: each class through the CLI and the API.

Every case asserts the exit code (or the exception), the first line of the message (never a traceback) and
that no file other than the one requested changed (a snapshot of the whole test folder, links not followed).
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from morphsym.cli.main import main
from morphsym.io import FileWriteError, NonFiniteDataError, WriteTargetError, atomic_write_text, load_npz, save_npz


def snapshot(root: Path) -> dict:
    """{path: (file type, content hash or link target)} of everything under ``root`` (lstat, links kept)."""
    snap = {}
    for p in sorted(root.rglob("*")):
        st = os.lstat(p)
        if stat.S_ISREG(st.st_mode):
            snap[p] = ("file", hashlib.sha256(p.read_bytes()).hexdigest(), stat.S_IMODE(st.st_mode))
        elif stat.S_ISLNK(st.st_mode):
            snap[p] = ("link", os.readlink(p))
        else:
            snap[p] = (stat.S_IFMT(st.st_mode),)
    return snap


def cli(capsys, *argv) -> tuple[int, str]:
    """(exit code, first line of stderr); stderr must hold no traceback."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, (err.strip().splitlines() or [""])[0]


# ------------------------------------------------------------------ write targets that are not regular files
def _device(tmp_path: Path) -> Path:
    dev = tmp_path / "fake_null"
    try:
        os.mknod(dev, stat.S_IFCHR | 0o600, os.makedev(1, 3))
    except OSError:
        pytest.skip("cannot create a device node here (not root)")
    return dev


@pytest.mark.parametrize("kind", ["symlink", "fifo", "device", "directory"])
def test_identify_save_refuses_a_target_that_is_not_a_regular_file(tmp_path, capsys, kind):
    target = tmp_path / "spec.json"
    if kind == "symlink":
        (tmp_path / "real.json").write_text("keep me")
        target.symlink_to(tmp_path / "real.json")
    elif kind == "fifo":
        os.mkfifo(target)
    elif kind == "device":
        target = _device(tmp_path)
    else:
        target.mkdir()
    before = snapshot(tmp_path)
    rc, line = cli(capsys, "identify", "solo", "--save", target)
    assert rc == 2
    word = {"symlink": "a symlink", "fifo": "a FIFO", "device": "a device", "directory": "a directory"}[kind]
    assert line == (f"morphsym: error: refusing to write {target}: it is {word}; only a regular file is replaced "
                    "(or a new one created)")
    assert snapshot(tmp_path) == before


def test_api_write_to_a_symlink_is_refused(tmp_path):
    (tmp_path / "real.txt").write_text("keep")
    (tmp_path / "l.txt").symlink_to(tmp_path / "real.txt")
    before = snapshot(tmp_path)
    with pytest.raises(WriteTargetError, match=r"^refusing to write .*l\.txt: it is a symlink"):
        atomic_write_text(tmp_path / "l.txt", "x")
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------ the OS refuses the write
def test_identify_save_under_a_regular_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    before = snapshot(tmp_path)
    rc, line = cli(capsys, "identify", "solo", "--save", tmp_path / "afile" / "spec.json")
    assert rc == 2 and line == (f"morphsym: error: cannot write {tmp_path / 'afile' / 'spec.json'}: "
                                f"{tmp_path / 'afile'} is not a directory")
    assert snapshot(tmp_path) == before


def test_identify_save_permission_denied(tmp_path, capsys, monkeypatch):
    # root bypasses file modes, so the refusal comes from a patched rename (as a read-only folder would give)
    def denied(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", denied)
    before = snapshot(tmp_path)
    rc, line = cli(capsys, "identify", "solo", "--save", tmp_path / "spec.json")
    assert rc == 2 and line == f"morphsym: error: cannot write {tmp_path / 'spec.json'}: Permission denied"
    assert snapshot(tmp_path) == before  # and no temp file left behind


def test_identify_save_into_proc_is_one_line(tmp_path, capsys):
    rc, line = cli(capsys, "identify", "solo", "--save", "/proc/morphsym-no-such-dir/spec.json")
    assert rc == 2 and line.startswith("morphsym: error: cannot write /proc/morphsym-no-such-dir/spec.json: ")


def test_experiment_com_out_under_a_regular_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    before = snapshot(tmp_path)
    rc, line = cli(capsys, "experiment", "com", "--robot", "solo", "--samples", "40", "--hidden", "8",
                   "--fractions", "1", "--seeds", "1", "--max-epochs", "1", "--models", "mlp", "--cache",
                   tmp_path / "cache", "--out", tmp_path / "afile" / "out", "--no-progress", "--device", "cpu")
    assert rc == 2 and line.startswith(f"morphsym: error: cannot write {tmp_path / 'afile' / 'out'}")
    after = snapshot(tmp_path)
    assert {p: v for p, v in after.items() if tmp_path / "cache" not in p.parents and p != tmp_path / "cache"} \
        == before  # only the requested data cache was written


# ------------------------------------------------------------------ caches and summaries
COM = ["experiment", "com", "--robot", "solo", "--samples", "40", "--hidden", "8", "--fractions", "1",
       "--seeds", "1", "--max-epochs", "1", "--patience", "1", "--no-progress", "--device", "cpu"]


def test_com_non_finite_cache_is_refused_naming_the_file(tmp_path, capsys):
    from morphsym.experiments.com import dataset as cds

    cache = tmp_path / "cache"
    assert cli(capsys, *COM, "--models", "mlp", "--cache", cache, "--out", tmp_path / "o1")[0] == 0
    [path] = cache.glob("*.npz")
    z = load_npz(path)
    z["y"][0, 0] = np.inf
    save_npz(path, **z)
    before = snapshot(tmp_path)
    rc, line = cli(capsys, *COM, "--models", "mlp", "--cache", cache, "--out", tmp_path / "o2")
    assert rc == 2
    assert line == (f"morphsym: error: dataset cache {path}: array 'y' holds 1 non-finite value(s) (NaN or inf) of "
                    f"{z['y'].size}; delete it to regenerate")
    assert snapshot(tmp_path) == before  # in particular no o2 folder
    with pytest.raises(NonFiniteDataError):
        load_npz(path, finite=True)
    assert cds.FORMAT_VERSION >= 2


def test_com_second_sweep_keeps_the_first_and_another_setting_is_refused(tmp_path, capsys):
    import csv

    cache, out = tmp_path / "cache", tmp_path / "out"
    assert cli(capsys, *COM, "--models", "mlp", "--cache", cache, "--out", out)[0] == 0
    assert cli(capsys, *COM, "--models", "emlp", "--cache", cache, "--out", out)[0] == 0
    with open(out / "results.csv") as fh:
        assert sorted(r["model"] for r in csv.DictReader(fh)) == ["emlp", "mlp"]
    before = snapshot(tmp_path)
    argv = [a if a != "1" or i != COM.index("--max-epochs") + 1 else "2" for i, a in enumerate(COM)]
    rc, line = cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", out)
    assert rc == 2 and line.startswith(f"morphsym: error: {out} already holds runs of another setting (")
    assert "max_epochs 1 there, 2 now" in line
    assert snapshot(tmp_path) == before


def test_com_edited_urdf_gets_a_new_dataset_and_its_runs_are_not_mixed(tmp_path, capsys):
    from test_experiment_com_files import _solo_copy

    urdf = _solo_copy(tmp_path / "robot")
    cache, out = tmp_path / "cache", tmp_path / "out"
    argv = [a if a != "solo" else str(urdf) for a in COM]
    assert cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", out)[0] == 0
    assert sorted(p.name for p in (tmp_path / "robot").iterdir()) == ["solo12.urdf"]  # cache not next to it
    _solo_copy(tmp_path / "robot", mass_factor=2.0)
    before = snapshot(tmp_path)
    rc, line = cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", out)
    assert rc == 2 and line.startswith(f"morphsym: error: {out} already holds runs of another setting (")
    assert "model_hash" in line
    assert snapshot(tmp_path) == before  # refused before any work
    # into another folder: a new data set is generated for the edited model, in --cache only
    assert cli(capsys, *argv, "--models", "mlp", "--cache", cache, "--out", tmp_path / "out2")[0] == 0
    new = set(snapshot(tmp_path)) - set(before)
    assert [p for p in new if p.suffix == ".npz"] and all(p.parent == cache for p in new if p.suffix == ".npz")
    assert len(list(cache.glob("*.npz"))) == 2
    assert all(tmp_path / "out2" in p.parents or p == tmp_path / "out2" or p.parent == cache for p in new)


def test_contact_second_call_adds_runs_and_another_setting_is_refused(tmp_path, capsys):
    import csv

    base = ["experiment", "contact", "--sim", "--data-dir", tmp_path / "sim", "--sim-duration", "10",
            "--sim-recordings", "asphalt_road,sidewalk,small_pebble", "--seeds", "1", "--max-train-windows",
            "20", "--max-eval-windows", "20", "--out", tmp_path / "run", "--no-progress", "--no-plots",
            "--device", "cpu"]
    assert cli(capsys, *base, "--models", "cnn", "--epochs", "1")[0] == 0
    assert cli(capsys, *base, "--models", "ecnn", "--epochs", "1")[0] == 0
    with open(tmp_path / "run" / "results.csv") as fh:
        assert sorted(r["model"] for r in csv.DictReader(fh)) == ["cnn", "ecnn"]
    assert sorted(np.load(tmp_path / "run" / "confusion.npz").files) == ["cnn__frac1", "ecnn__frac1"]
    before = snapshot(tmp_path)
    rc, line = cli(capsys, *base, "--models", "cnn", "--epochs", "2")
    assert rc == 2 and line.startswith(f"morphsym: error: {tmp_path / 'run'} already holds runs of another setting")
    assert "epochs 1 there, 2 now" in line
    assert snapshot(tmp_path) == before


def test_api_non_finite_npz_names_the_file(tmp_path):
    save_npz(tmp_path / "d.npz", y=np.array([0.0, np.nan]))
    before = snapshot(tmp_path)
    with pytest.raises(NonFiniteDataError, match=rf"^NPZ file {tmp_path / 'd.npz'}: array 'y' holds 1 non-finite"):
        load_npz(tmp_path / "d.npz", finite=True)
    assert snapshot(tmp_path) == before


def test_api_write_error_is_an_oserror_with_one_line(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(FileWriteError) as info:
        atomic_write_text(tmp_path / "f" / "g.txt", "x")
    assert isinstance(info.value, OSError) and len(str(info.value).splitlines()) == 1
