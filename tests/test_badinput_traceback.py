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
