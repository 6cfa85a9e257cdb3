import json
from pathlib import Path

import numpy as np
import pytest

from morphsym.io import atomic_write_text, load_npz, save_figure, save_npz, write_csv, write_json


def test_round_trips(tmp_path):
    write_json(tmp_path / "a" / "r.json", {"x": np.arange(3), "y": np.float32(1.5)})
    assert json.loads((tmp_path / "a" / "r.json").read_text()) == {"x": [0, 1, 2], "y": 1.5}
    write_csv(tmp_path / "r.csv", [{"model": "emlp", "mse": 0.25}, {"model": "mlp", "mse": 0.5}])
    assert (tmp_path / "r.csv").read_text().splitlines() == ["model,mse", "emlp,0.25", "mlp,0.5"]
    save_npz(tmp_path / "d.npz", q=np.eye(2))
    assert np.array_equal(load_npz(tmp_path / "d.npz")["q"], np.eye(2))


def test_failed_write_leaves_old_file_and_no_temp(tmp_path):
    target = tmp_path / "r.json"
    atomic_write_text(target, "old")
    with pytest.raises(TypeError):
        write_json(target, {"bad": object()})
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_save_figure_writes_png(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    out = save_figure(fig, tmp_path / "sub" / "f.png", dpi=50)
    plt.close(fig)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ write targets (files and writes)
import os  # noqa: E402
import stat  # noqa: E402

from morphsym.io import FileWriteError, NonFiniteDataError, WriteTargetError, atomic_write_bytes, current_umask  # noqa: E402


def _snapshot(folder):
    return {p: (p.lstat().st_mode, p.read_bytes() if p.is_file() and not p.is_symlink() else None)
            for p in sorted(folder.rglob("*"))}


def test_symlink_target_is_refused_and_its_target_untouched(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("keep")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    before = _snapshot(tmp_path)
    with pytest.raises(WriteTargetError, match="symlink"):
        write_json(link, {"a": 1})
    assert link.is_symlink() and real.read_text() == "keep" and _snapshot(tmp_path) == before


def test_fifo_directory_and_device_targets_are_refused(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(WriteTargetError, match="FIFO"):
        atomic_write_text(fifo, "x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    (tmp_path / "d").mkdir()
    with pytest.raises(WriteTargetError, match="directory"):
        atomic_write_text(tmp_path / "d", "x")
    dev = tmp_path / "null"
    try:
        os.mknod(dev, stat.S_IFCHR | 0o600, os.makedev(1, 3))
    except (PermissionError, OSError):
        dev = Path("/dev/null")  # not root: the system's own device node (never written: refused first)
    with pytest.raises(WriteTargetError, match="device"):
        atomic_write_text(dev, "x")
    assert stat.S_ISCHR(os.lstat(dev).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["pipe", "d"] + (["null"] if dev.parent == tmp_path
                                                                                else []))


def test_new_files_get_the_umask_mode_and_replaced_files_keep_theirs(tmp_path):
    old = os.umask(0o027)
    try:
        assert current_umask() == 0o027
        p = atomic_write_text(tmp_path / "new.txt", "x")
        assert stat.S_IMODE(p.stat().st_mode) == 0o640
        os.chmod(p, 0o604)
        atomic_write_text(p, "y")
        assert stat.S_IMODE(p.stat().st_mode) == 0o604 and p.read_text() == "y"
    finally:
        os.umask(old)


def test_os_failures_are_one_line_errors_naming_the_path(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("a file, not a folder")
    with pytest.raises(FileWriteError, match=r"^cannot write .*file/out.json: .*not a directory"):
        write_json(tmp_path / "file" / "out.json", {})

    def denied(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", denied)
    with pytest.raises(FileWriteError) as info:
        atomic_write_bytes(tmp_path / "r.bin", b"x")
    assert str(info.value) == f"cannot write {tmp_path / 'r.bin'}: Permission denied"
    assert isinstance(info.value, OSError) and info.value.cause_errno == 13
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # no temp file left


def test_load_npz_refuses_non_finite_and_non_regular_files(tmp_path):
    save_npz(tmp_path / "d.npz", x=np.array([1.0, np.nan, np.inf]), k=np.arange(3))
    assert np.isnan(load_npz(tmp_path / "d.npz")["x"][1])  # allowed unless asked
    with pytest.raises(NonFiniteDataError, match=r"d.npz: array 'x' holds 2 non-finite"):
        load_npz(tmp_path / "d.npz", finite=True)
    os.mkfifo(tmp_path / "f.npz")
    with pytest.raises(ValueError, match="FIFO"):
        load_npz(tmp_path / "f.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a valid NPZ"):
        load_npz(tmp_path / "bad.npz")
