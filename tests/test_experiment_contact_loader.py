"""Loader of the contact .mat recordings: windows, normalisation, split, errors; the real lcm sample."""

from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from morphsym.experiments.contact.loader import (
    PAPER_TEST_RECORDINGS,
    PAPER_TRAIN_RECORDINGS,
    ContactDataError,
    WindowDataset,
    load_mat_folder,
    load_mat_recording,
    load_paper_splits,
    make_splits,
    zscore_windows,
)

# shared/ lies beside the repository (CI: beside the clone); fall back to the development machine's copy
LCM = next((p for p in (Path(__file__).resolve().parents[2] / "shared/data/umich_contact/lcm_sample",
                        Path("/work/shared/data/umich_contact/lcm_sample")) if p.is_dir()),
           Path("/work/shared/data/umich_contact/lcm_sample"))
KEYS = {"q": 12, "qd": 12, "p": 12, "v": 12, "imu_acc": 3, "imu_omega": 3}


def fake_mat(path, n, seed, drop=None, bad_shape=None):
    """A recording in the format of Lin et al.: float64 arrays (N, k) plus extra keys, contacts (N, 4)."""
    rng = np.random.default_rng(seed)
    d = {k: rng.normal(size=(n, c)) + seed for k, c in KEYS.items()}
    # mark each sample with its recording id and time so windows can be traced
    d["q"][:, 0] = seed * 10000 + np.arange(n)
    d["contacts"] = rng.integers(0, 2, size=(n, 4)).astype(np.float64)
    for extra, c in (("tau_est", 12), ("imu_rpy", 3), ("imu_quat", 4), ("F_contacts", 12), ("imu_time", 1),
                     ("gait_cycle_contacts", 4)):
        d[extra] = rng.normal(size=(n, c))
    if drop:
        del d[drop]
    if bad_shape:
        d[bad_shape] = d[bad_shape][:, :-1]
    savemat(path, d)
    return d


def test_windows_labels_and_zscore(tmp_path):
    d = fake_mat(tmp_path / "a.mat", 200, 1)
    rec = load_mat_recording(tmp_path / "a.mat")
    assert rec.features.shape == (200, 54) and rec.features.dtype == np.float32
    # feature order q, qd, imu_acc, imu_omega, p, v
    order = np.concatenate([d[k] for k in ("q", "qd", "imu_acc", "imu_omega", "p", "v")], axis=1)
    np.testing.assert_allclose(rec.features, order, rtol=1e-6)
    ds = WindowDataset([rec])
    assert len(ds) == 200 - 150 + 1
    # strided views, not copies
    assert np.shares_memory(ds.windows[0], rec.features)
    raw = ds.raw([0, 50])
    np.testing.assert_allclose(raw[1], order[50:200].T, rtol=1e-6)
    x, y = ds.batch([0, 50])
    c = d["contacts"].astype(int)
    expect = 8 * c[:, 0] + 4 * c[:, 1] + 2 * c[:, 2] + c[:, 3]
    assert y.tolist() == [expect[149], expect[199]]
    # per-window per-feature z-score over the window's own 150 steps
    np.testing.assert_allclose(x.mean(axis=2), 0, atol=1e-4)
    np.testing.assert_allclose(x.std(axis=2), 1, atol=1e-3)
    w = order[50:200].T
    np.testing.assert_allclose(x[1], (w - w.mean(1, keepdims=True)) / w.std(1, keepdims=True), atol=1e-4)


def test_zscore_constant_feature_is_finite():
    x = np.ones((2, 3, 150), np.float32)
    assert np.all(zscore_windows(x) == 0)


def test_split_no_cross_recording_windows(tmp_path):
    for k, (name, n) in enumerate([("r1", 1100), ("r2", 1140), ("t1", 380)]):
        fake_mat(tmp_path / f"{name}.mat", n, k + 1)
    recs = load_mat_folder(tmp_path)
    assert sorted(recs) == ["r1", "r2", "t1"]
    sp = make_splits(recs, ["r1", "r2"], ["t1"])
    cuts = [int(round(0.85 * 1100)), int(round(0.85 * 1140))]  # first 85% of each recording trains
    assert len(sp.train) == sum(c - 149 for c in cuts)
    assert len(sp.val) == (1100 - cuts[0] - 149) + (1140 - cuts[1] - 149)
    assert len(sp.test) == 380 - 149
    for ds in (sp.train, sp.val):
        stamps = ds.raw(np.arange(len(ds)))[:, 0, :]  # seed * 10000 + sample index along each window
        rec_id = np.floor(stamps / 10000)
        assert np.all(rec_id == rec_id[:, :1]), "a window mixes two recordings"
        assert np.all(np.diff(stamps, axis=1) == 1), "windows must be stride-1 consecutive samples"
    tr = sp.train.raw(np.arange(len(sp.train)))[:, 0, :]
    va = sp.val.raw(np.arange(len(sp.val)))[:, 0, :]
    for k, cut in enumerate(cuts):
        base = 10000 * (k + 1)
        assert tr[np.floor(tr[:, 0] / 10000) == k + 1].max() - base == cut - 1  # train ends before the cut
        assert va[np.floor(va[:, 0] / 10000) == k + 1].min() - base == cut  # validation starts at the cut
    xt = sp.test.raw(np.arange(len(sp.test)))
    assert np.all(np.floor(xt[:, 0, :] / 10000) == 3)
    with pytest.raises(ContactDataError, match="both train and test"):
        make_splits(recs, ["r1", "t1"], ["t1"])


def test_errors(tmp_path):
    fake_mat(tmp_path / "nokey.mat", 200, 1, drop="imu_omega")
    with pytest.raises(ContactDataError, match="imu_omega"):
        load_mat_recording(tmp_path / "nokey.mat")
    fake_mat(tmp_path / "shape.mat", 200, 1, bad_shape="p")
    with pytest.raises(ContactDataError, match="'p' must be"):
        load_mat_recording(tmp_path / "shape.mat")
    with pytest.raises(FileNotFoundError):
        load_mat_recording(tmp_path / "absent.mat")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file")
    with pytest.raises(ContactDataError, match="junk"):
        load_mat_recording(tmp_path / "junk.mat")
    with pytest.raises(ContactDataError, match="missing recordings"):
        load_paper_splits(tmp_path)
    with pytest.raises(FileNotFoundError):
        load_mat_folder(tmp_path / "nowhere")
    fake_mat(tmp_path / "short.mat", 100, 1)
    with pytest.raises(ContactDataError, match="shorter than one window"):
        WindowDataset([load_mat_recording(tmp_path / "short.mat")])


def test_paper_split_names(tmp_path):
    assert len(PAPER_TRAIN_RECORDINGS) == 10 and len(PAPER_TEST_RECORDINGS) == 5
    assert not set(PAPER_TRAIN_RECORDINGS) & set(PAPER_TEST_RECORDINGS)
    for k, name in enumerate(PAPER_TRAIN_RECORDINGS + PAPER_TEST_RECORDINGS):
        fake_mat(tmp_path / f"{name}.mat", 1100, k % 7)
    sp = load_paper_splits(tmp_path)
    assert len(sp.test) == 5 * (1100 - 149)
    assert len(sp.train) == 10 * (935 - 149)
    assert sp.train.names == list(PAPER_TRAIN_RECORDINGS)


@pytest.mark.skipif(not (LCM / "test_lcm.npy").is_file(), reason="lcm sample not available")
def test_real_lcm_sample_format():
    x = np.load(LCM / "test_lcm.npy")
    c = np.load(LCM / "test_label_lcm.npy")
    assert x.shape == (75, 54) and c.shape == (75, 4)
    from morphsym.experiments.contact.loader import Recording

    rec = Recording("lcm", x.astype(np.float32), c.astype(np.uint8))
    ds = WindowDataset([rec], window=75)
    xb, yb = ds.batch([0])
    assert xb.shape == (1, 54, 75)
    assert yb[0] == 8 * c[-1, 0] + 4 * c[-1, 1] + 2 * c[-1, 2] + c[-1, 3]
    # feature layout: gravity on imu_acc z (index 26), feet below the hips (p_z < 0), right feet at y < 0
    assert 8.0 < x[:, 26].mean() < 11.0
    p = x[:, 30:42].reshape(75, 4, 3)
    assert np.all(p[:, :, 2] < -0.15)
    assert np.all(p[:, [0, 2], 1] < 0) and np.all(p[:, [1, 3], 1] > 0)  # RF, RH right; LF, LH left
