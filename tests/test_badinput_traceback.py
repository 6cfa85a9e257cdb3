"""Inputs that used to end in a raw traceback, a hang or a silently wrong result: a bounded ``.mat`` reader, the
device checked before any work, names that are text (never mathtext), the layers' one-line input errors,
``identify(subgroup=[])``, an unreachable ``--ray`` address, Ctrl-C."""

from __future__ import annotations

import os

import numpy as np
import pytest

from morphsym.cli.main import main


def _cli(capsys, *argv) -> tuple[int, str]:
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, (err.strip().splitlines() or [""])[0]


# ------------------------------------------------------------------ .mat recordings: bounded decompression
def _zeros_mat(path, n: int) -> None:
    from scipy.io import savemat

    from morphsym.experiments.contact.loader import FEATURE_KEYS
    from morphsym.experiments.contact.symmetry import FEATURE_BLOCKS

    d = {k: np.zeros((n, c)) for k, c in FEATURE_BLOCKS}
    d["contacts"] = np.zeros((n, 4))
    assert set(FEATURE_KEYS) <= set(d)
    savemat(path, d, do_compression=True)


def test_mat_recording_that_inflates_past_the_bound_is_refused(tmp_path, monkeypatch):
    from morphsym.experiments.contact.loader import ContactDataError, load_mat_recording

    path = tmp_path / "bomb.mat"
    _zeros_mat(path, 20_000)  # 9 MB of arrays in a file of a few kB
    assert path.stat().st_size < 200_000
    with pytest.raises(ContactDataError, match=r"bomb\.mat: its arrays take 9280000 bytes uncompressed, over the "
                                               r"1000000-byte limit"):
        load_mat_recording(path, max_bytes=1_000_000)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1MB")
    with pytest.raises(ContactDataError, match=r"recording bomb\.mat needs about .* available"):
        load_mat_recording(path)
    monkeypatch.delenv("MORPHSYM_AVAILABLE_MEMORY")
    assert load_mat_recording(path).features.shape == (20_000, 54)


def test_mat_recording_that_is_not_a_regular_file_is_refused(tmp_path):
    from morphsym.experiments.contact.loader import ContactDataError, load_mat_recording

    os.mkfifo(tmp_path / "fifo.mat")
    with pytest.raises(ContactDataError, match=r"fifo\.mat is a FIFO; only regular files are read"):
        load_mat_recording(tmp_path / "fifo.mat")
    (tmp_path / "zero.mat").symlink_to("/dev/zero")
    with pytest.raises(ContactDataError, match=r"zero\.mat is a device"):
        load_mat_recording(tmp_path / "zero.mat")


# ------------------------------------------------------------------ --device: checked before any work
@pytest.mark.parametrize("device", ["xla", "vulkan", "privateuseone"])
def test_device_without_a_backend_is_refused_before_any_work(tmp_path, capsys, device):
    rc, line = _cli(capsys, "experiment", "com", "--quick", "--device", device, "--out", tmp_path / "out",
                    "--cache", tmp_path / "cache", "--no-progress")
    assert rc == 2 and line.startswith(f"morphsym: error: device '{device}' cannot hold a tensor here")
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


# ------------------------------------------------------------------ names are text, never mathtext
MATH = "$\\foo{$"


def test_show_draws_a_robot_named_like_broken_mathtext(tmp_path, capsys):
    from xml.sax.saxutils import quoteattr

    from morphsym.robots.library import resolve

    head, rest = resolve("bolt")[1].read_text().split("<robot", 1)
    urdf = tmp_path / "bolt.urdf"
    urdf.write_text(f"{head}<robot name={quoteattr(MATH)}>{rest.split('>', 1)[1]}")
    rc = main(["show", str(urdf), "--out", str(tmp_path / "o.png"), "--cayley", str(tmp_path / "c.png")])
    assert "Traceback" not in capsys.readouterr().err
    assert rc == 0 and (tmp_path / "o.png").stat().st_size > 0 and (tmp_path / "c.png").stat().st_size > 0


def test_sample_efficiency_plot_titled_with_broken_mathtext_keeps_its_log_ticks(tmp_path):
    import matplotlib.image as mpimg

    from morphsym.experiments.com.plots import plot_sample_efficiency

    rows = [{"model": m, "group": MATH, "hidden": 8, "fraction": f, "n_train": int(100 * f), "seed": s,
             "test_mse": 0.1 / f + 0.01 * s, "epochs": 3, "max_epochs": 3, "stopped": "patience"}
            for m in ("mlp", "emlp") for f in (0.1, 1.0) for s in (0, 1)]
    path = plot_sample_efficiency(rows, tmp_path / "se.png", title=f"{MATH} (K4)")
    assert mpimg.imread(path).shape[0] > 100


# ------------------------------------------------------------------ Ctrl-C: what was kept, how to resume
def test_ctrl_c_says_what_was_kept_and_how_to_resume(tmp_path, capsys, monkeypatch):
    from morphsym.experiments.com import sweep

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "run_sweep", interrupted)
    out = tmp_path / "out"
    rc = main(["experiment", "com", "--quick", "--out", str(out), "--cache", str(tmp_path / "cache"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"morphsym: interrupted; the runs that finished are kept in {out}/runs; "
                                            "run the same command again to resume (finished runs are not repeated)")
    from morphsym.robots import identification

    monkeypatch.setattr(identification, "_identify", interrupted)
    assert main(["identify", "bolt"]) == 130
    assert "morphsym: interrupted; every file is written atomically" in capsys.readouterr().err
