"""Bad input to files and writes (morphsym.io): write targets that are not regular files, non-finite ``.npz``,
write errors, figure sizes.

Every CLI case asserts the exit code (or the exception), the first line of the message (never a traceback) and
that no file other than the one requested changed (a snapshot of the whole test folder, links not followed)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from bad_input_checks import cli, snapshot

from morphsym.io import FileWriteError, NonFiniteDataError, WriteTargetError, atomic_write_text, load_npz, save_npz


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


# --- figures: a resolution that is not positive or too large -------------------------------------------------
def test_figure_resolution_is_bounded_before_rendering(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from morphsym.io import FigureSizeError, save_figure

    fig = plt.figure(figsize=(4, 3))
    try:
        with pytest.raises(FigureSizeError, match=r"400000 x 300000 pixel figure at dpi 100000 is too large"):
            save_figure(fig, tmp_path / "f.png", dpi=100000)
        for bad in (0, -1, float("nan"), float("inf")):
            with pytest.raises(FigureSizeError, match="dpi must be a finite number > 0"):
                save_figure(fig, tmp_path / "f.png", dpi=bad)
        assert list(tmp_path.iterdir()) == []
        save_figure(fig, tmp_path / "f.png", dpi=50)
        assert (tmp_path / "f.png").stat().st_size > 0
    finally:
        plt.close(fig)
