"""Load the Mini-Cheetah contact recordings (Lin et al. 2021) from a folder of MATLAB ``.mat`` files.

Each recording holds float arrays with N rows: ``q, qd, p, v`` (N x 12), ``imu_acc, imu_omega`` (N x 3) and
``contacts`` (N x 4, 0/1, legs RF, LF, RH, LH). A sample is ``z_t = [q, qd, imu_acc, imu_omega, p, v]_t``
(54 features); window t is ``x = z[t-149 .. t]`` (stride 1, never across two recordings), z-scored per feature
over its own 150 steps, labelled with the state of its last sample ``y = 8 RF + 4 LF + 2 RH + LH``.

Windows are strided views (``numpy.lib.stride_tricks.sliding_window_view``) of each recording; a
:class:`WindowDataset` normalises them only when a batch is drawn, so memory stays O(N x 54) per recording.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .symmetry import FEATURE_BLOCKS, state_index

__all__ = [
    "WINDOW",
    "FEATURE_KEYS",
    "PAPER_TRAIN_RECORDINGS",
    "PAPER_TEST_RECORDINGS",
    "ContactDataError",
    "Recording",
    "WindowDataset",
    "ContactSplits",
    "load_mat_recording",
    "load_mat_folder",
    "make_splits",
    "zscore_windows",
]

WINDOW = 150
FEATURE_KEYS = tuple(name for name, _ in FEATURE_BLOCKS)
NUM_FEATURES = sum(d for _, d in FEATURE_BLOCKS)
PAPER_TRAIN_RECORDINGS = (
    "air_walking_gait", "asphalt_road", "concrete_difficult_slippery", "concrete_galloping",
    "concrete_left_circle", "grass", "middle_pebble", "old_asphalt_road", "rock_road", "sidewalk",
)
PAPER_TEST_RECORDINGS = ("air_jumping_gait", "concrete_pronking", "concrete_right_circle", "forest", "small_pebble")
TRAIN_FRACTION = 0.85


class ContactDataError(ValueError):
    """A contact recording is missing, malformed, or too short."""


@dataclass
class Recording:
    """One recording: ``features`` (N, 54) float32 in sample order, ``contacts`` (N, 4) uint8."""

    name: str
    features: np.ndarray
    contacts: np.ndarray
    meta: dict = field(default_factory=dict)  # free-form facts (e.g. simulation statistics)

    def __post_init__(self):
        if self.features.ndim != 2 or self.features.shape[1] != NUM_FEATURES:
            raise ContactDataError(f"{self.name}: features must be (N, {NUM_FEATURES}), got {self.features.shape}")
        if self.contacts.shape != (self.features.shape[0], 4):
            raise ContactDataError(f"{self.name}: contacts must be (N={self.features.shape[0]}, 4), "
                                   f"got {self.contacts.shape}")
        if not np.all(np.isin(self.contacts, (0, 1))):
            raise ContactDataError(f"{self.name}: contacts must be 0/1")
        if not np.all(np.isfinite(self.features)):
            raise ContactDataError(f"{self.name}: features contain NaN or inf")

    def __len__(self) -> int:
        return self.features.shape[0]

    @property
    def labels(self) -> np.ndarray:
        """(N,) contact state per sample."""
        return state_index(self.contacts)

    def part(self, start: int, stop: int, name: str | None = None) -> Recording:
        return Recording(name or self.name, self.features[start:stop], self.contacts[start:stop])


def _array(mat: dict, key: str, cols: int, name: str) -> np.ndarray:
    if key not in mat:
        raise ContactDataError(f"{name}: missing key {key!r} (has: {sorted(k for k in mat if not k.startswith('__'))})")
    a = np.asarray(mat[key])
    if a.ndim == 1 and cols == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] != cols:
        if a.ndim == 2 and a.shape[0] == cols and a.shape[1] != cols:
            a = a.T  # MATLAB row-major vs column layout
        else:
            raise ContactDataError(f"{name}: {key!r} must be (N, {cols}), got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.number):
        raise ContactDataError(f"{name}: {key!r} is not numeric (dtype {a.dtype})")
    return a


#: largest uncompressed size of the arrays read from one ``.mat`` recording (the paper's longest is ~40 MB)
MAX_MAT_BYTES = 2 * 1024 ** 3
_MAT_ITEMSIZE = {"double": 8, "single": 4, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4,
                 "uint32": 4, "int64": 8, "uint64": 8, "logical": 1, "char": 2}


def _check_mat_size(path: Path, keys: Sequence[str], max_bytes: int) -> None:
    """Refuse a recording whose arrays ``keys`` would take more than ``max_bytes`` (or more memory than is
    available) once decompressed, from the variable headers alone (``scipy.io.whosmat``: no data inflated)."""
    from scipy.io import whosmat

    from ...memory import check_memory

    total = 0
    for name, shape, cls in whosmat(path):
        if name not in keys:
            continue
        if cls not in _MAT_ITEMSIZE:
            raise ContactDataError(f"{path.name}: {name!r} is a MATLAB {cls}, not a numeric array")
        total += int(np.prod([int(d) for d in shape], dtype=object)) * _MAT_ITEMSIZE[cls]
    if total > max_bytes:
        raise ContactDataError(f"{path.name}: its arrays take {total} bytes uncompressed, over the {max_bytes}-byte "
                               "limit of a recording (a compressed file that inflates far beyond its size?)")
    check_memory(f"recording {path.name}", 2 * total, "its arrays uncompressed, and a float32 copy",
                 "use a machine with more memory", error=ContactDataError)


def load_mat_recording(path: str | Path, max_bytes: int = MAX_MAT_BYTES) -> Recording:
    """One ``.mat`` recording as a :class:`Recording` (features in the order q, qd, imu_acc, imu_omega, p, v).

    The file must be a regular file; only the arrays named in :data:`FEATURE_KEYS` and ``contacts`` are read,
    and only when their headers say they fit in ``max_bytes`` uncompressed (and in the available memory)."""
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    from ...io import MAX_INPUT_BYTES, FileInputError, check_regular_file

    path = Path(path)
    try:
        check_regular_file(path, "recording", 32 * MAX_INPUT_BYTES)
    except FileNotFoundError:
        raise FileNotFoundError(f"no such recording: {path}") from None
    except (FileInputError, IsADirectoryError) as exc:
        raise ContactDataError(str(exc)) from None
    keys = [*FEATURE_KEYS, "contacts"]
    try:
        _check_mat_size(path, keys, max_bytes)
        mat = loadmat(path, variable_names=keys)
    except MemoryError:
        raise ContactDataError(f"{path.name}: not enough memory to decompress it") from None
    except (MatReadError, ValueError, OSError, TypeError, NotImplementedError, EOFError) as exc:
        if isinstance(exc, ContactDataError):
            raise
        raise ContactDataError(f"{path.name}: not a readable MATLAB file ({exc})") from None
    name = path.stem
    blocks = [_array(mat, key, d, name) for key, d in FEATURE_BLOCKS]
    contacts = _array(mat, "contacts", 4, name)
    n = {b.shape[0] for b in blocks} | {contacts.shape[0]}
    if len(n) != 1:
        sizes = {k: b.shape[0] for (k, _), b in zip(FEATURE_BLOCKS, blocks)} | {"contacts": contacts.shape[0]}
        raise ContactDataError(f"{name}: arrays have different numbers of rows: {sizes}")
    if not np.all(np.isin(contacts, (0, 1))):
        raise ContactDataError(f"{name}: 'contacts' must be 0/1")
    return Recording(name, np.concatenate(blocks, axis=1).astype(np.float32), contacts.astype(np.uint8))


def load_mat_folder(folder: str | Path, names: Sequence[str] | None = None) -> dict[str, Recording]:
    """All (or the named) ``<name>.mat`` recordings of a folder, by name; a missing named one is an error."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"the data folder {folder} is a file, not a folder of .mat recordings")
    if not folder.is_dir():
        raise FileNotFoundError(f"no such data folder: {folder}")
    if names is None:
        files = sorted(folder.glob("*.mat"))
        if not files:
            raise ContactDataError(f"{folder}: no .mat recordings found")
    else:
        files = [folder / f"{n}.mat" for n in names]
        missing = [f.stem for f in files if not f.is_file()]
        if missing:
            raise ContactDataError(f"{folder}: missing recordings {missing}")
    return {f.stem: load_mat_recording(f) for f in files}


def zscore_windows(x: np.ndarray, eps: float = 1e-8) -> np.ndarray:
    """Per-window, per-feature z-score over time: (x - mean_t) / std_t on (..., features, time) arrays."""
    x = np.asarray(x, dtype=np.float32)
    mean = x.mean(axis=-1, keepdims=True)
    std = x.std(axis=-1, keepdims=True)
    return (x - mean) / np.maximum(std, eps)


class WindowDataset:
    """The stride-1 windows of some recordings: ``x[i]`` (54, 150) z-scored, ``y[i]`` the last-sample state.

    ``windows[k]`` are read-only strided views (recording k, shape (n_k, 54, 150)); nothing is copied until
    :meth:`batch` / ``__getitem__`` gathers and normalises the requested windows.
    """

    def __init__(self, recordings: Sequence[Recording], window: int = WINDOW):
        self.window = int(window)
        self.names, self.windows, self.labels = [], [], []
        for rec in recordings:
            if len(rec) < self.window:
                raise ContactDataError(f"{rec.name}: {len(rec)} samples is shorter than one window ({self.window})")
            view = np.lib.stride_tricks.sliding_window_view(rec.features, self.window, axis=0)  # (n, 54, W)
            self.names.append(rec.name)
            self.windows.append(view)
            self.labels.append(rec.labels[self.window - 1:])
        counts = np.array([len(lab) for lab in self.labels], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(counts)])
        self.y = np.concatenate(self.labels) if self.labels else np.zeros(0, np.int64)
        self.recording_of = np.repeat(np.arange(len(counts)), counts)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def raw(self, idx) -> np.ndarray:
        """Un-normalised windows (len(idx), 54, W) for global indices ``idx``."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"window index out of range 0..{len(self) - 1}")
        out = np.empty((idx.size, NUM_FEATURES, self.window), np.float32)
        rec = self.recording_of[idx]
        for k in np.unique(rec):
            sel = rec == k
            out[sel] = self.windows[k][idx[sel] - self.offsets[k]]
        return out

    def batch(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """(z-scored windows (B, 54, W) float32, labels (B,) int64)."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        return zscore_windows(self.raw(idx)), self.y[idx]

    def __getitem__(self, i):
        x, y = self.batch([i])
        return x[0], y[0]

    def subset_indices(self, fraction: float) -> np.ndarray:
        """Indices of the first ``fraction`` of each recording's windows (a contiguous, causal sub-sample)."""
        if not 0 < fraction <= 1:
            raise ContactDataError(f"fraction must be in (0, 1], got {fraction}")
        out = []
        for k in range(len(self.windows)):
            n = int(self.offsets[k + 1] - self.offsets[k])
            out.append(self.offsets[k] + np.arange(max(1, int(round(fraction * n)))))
        return np.concatenate(out)


@dataclass
class ContactSplits:
    train: WindowDataset
    val: WindowDataset
    test: WindowDataset


def make_splits(recordings: dict[str, Recording], train_names: Sequence[str], test_names: Sequence[str],
                train_fraction: float = TRAIN_FRACTION, window: int = WINDOW) -> ContactSplits:
    """Recording-level split: train/val recordings cut at ``train_fraction`` of their samples, test whole.

    The cut is on samples, so a validation window never overlaps a training window's samples.
    """
    missing = [n for n in list(train_names) + list(test_names) if n not in recordings]
    if missing:
        raise ContactDataError(f"missing recordings {missing}; have {sorted(recordings)}")
    overlap = set(train_names) & set(test_names)
    if overlap:
        raise ContactDataError(f"recordings in both train and test: {sorted(overlap)}")
    tr, va = [], []
    for n in train_names:
        rec = recordings[n]
        cut = int(round(train_fraction * len(rec)))
        tr.append(rec.part(0, cut))
        va.append(rec.part(cut, len(rec)))
    te = [recordings[n] for n in test_names]
    return ContactSplits(WindowDataset(tr, window), WindowDataset(va, window), WindowDataset(te, window))


def load_paper_splits(folder: str | Path) -> ContactSplits:
    """The paper's split (supp. E.4.2) of the 15 real recordings in ``folder``."""
    recs = load_mat_folder(folder, PAPER_TRAIN_RECORDINGS + PAPER_TEST_RECORDINGS)
    return make_splits(recs, PAPER_TRAIN_RECORDINGS, PAPER_TEST_RECORDINGS)
