"""The real Mini-Cheetah recording (packaged ``morphsym/data/mini_cheetah_real/asphalt_road_train.npz``, redistributed
from MorphoSymm under its MIT license): loading, its observation spec under the robot's identified C2, and the energy
of every field per isotypic component.

File fields: ``q_js`` (N, 24) interleaved (cos, sin) per joint, ``v_js`` (N, 12), ``torques`` (N, 12),
``imu_ori`` (N, 3) roll, pitch, yaw, ``imu_ang_vel`` (N, 3), ``dt`` (s). Joints are in the robot's Pinocchio
order (FL, FR, RL, RR x hip, thigh, calf): the mean hip torques of the recording alternate in sign between the
left and right legs of each pair, as the sagittal reflection (hip sign -1) predicts. Their reps are the robot's
``q_js_cos_sin``, ``v_js``, ``tau_js``, ``base_euler`` and ``base_ang_vel`` fields.
"""

from __future__ import annotations

import hashlib
import io as _io
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..io import read_regular_file, save_figure
from ..observables import ObservationSpec, decompose_signals
from ..observables.decomposition import SignalDecomposition

__all__ = ["RECORDING_FIELDS", "RecordingError", "load_recording", "recording_spec", "decompose_recording",
           "plot_isotypic_energy", "default_recording_path", "stacked"]

# file field -> (robot observation field, width per joint or None for a fixed width)
RECORDING_FIELDS = {"q_js": ("q_js_cos_sin", 24), "v_js": ("v_js", 12), "torques": ("tau_js", 12),
                    "imu_ori": ("base_euler", 3), "imu_ang_vel": ("base_ang_vel", 3)}
MAX_RECORDING_BYTES = 512 * 1024 * 1024
PACKAGED_SHA256 = "42c3b6403f3b6f41d06cd81f6db773274d99e34d1b988664f6ae3d83151e5d78"


class RecordingError(ValueError):
    """A recording file that is not what the loader expects (missing fields, shapes, non-finite values)."""


def default_recording_path() -> Path:
    """The packaged recording, ``morphsym/data/mini_cheetah_real/asphalt_road_train.npz``."""
    return Path(__file__).resolve().parents[1] / "data" / "mini_cheetah_real" / "asphalt_road_train.npz"


def _read_packaged(path: Path) -> bytes:
    """The packaged recording's bytes, checked against :data:`PACKAGED_SHA256` (a damaged install is one line)."""
    if not path.is_file():
        raise RecordingError(f"the packaged recording {path} is missing; reinstall morphsym or pass a recording path")
    raw = read_regular_file(path, max_bytes=MAX_RECORDING_BYTES, what="recording")
    digest = hashlib.sha256(raw).hexdigest()
    if digest != PACKAGED_SHA256:
        raise RecordingError(f"the packaged recording {path} is damaged (sha256 {digest[:12]}..., expected "
                             f"{PACKAGED_SHA256[:12]}...); reinstall morphsym")
    return raw


def load_recording(path: str | Path | None = None) -> dict[str, np.ndarray]:
    """The recording's arrays (float64) and ``dt``; every field checked for shape, finiteness and unit (cos, sin)."""
    if path is None:
        path = default_recording_path()
        raw = _read_packaged(path)
    else:
        path = Path(path)
        raw = read_regular_file(path, max_bytes=MAX_RECORDING_BYTES, what="recording")
    try:
        with np.load(_io.BytesIO(raw), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except ValueError as exc:  # pickled objects, malformed archive
        raise RecordingError(f"recording {path} is not a plain NPZ archive: {exc}") from None
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:  # truncated or corrupted archive
        raise RecordingError(f"recording {path} is not a readable NPZ archive (truncated or damaged?): {exc}") from None
    missing = [k for k in (*RECORDING_FIELDS, "dt") if k not in data]
    if missing:
        raise RecordingError(f"recording {path} lacks field(s) {missing} (has {sorted(data)})")
    out: dict[str, np.ndarray] = {}
    n = None
    for name, (_, width) in RECORDING_FIELDS.items():
        a = data[name]
        if a.dtype.kind not in "fiu" or a.ndim != 2 or a.shape[1] != width:
            raise RecordingError(f"recording field {name!r} must be a numeric (N, {width}) array, got "
                                 f"{a.dtype} {a.shape}")
        if n is None:
            n = a.shape[0]
        if a.shape[0] != n or n < 2:
            raise RecordingError(f"recording field {name!r} has {a.shape[0]} rows, expected {n} (at least 2)")
        a = a.astype(np.float64)
        if not np.isfinite(a).all():
            row = int(np.argwhere(~np.isfinite(a))[0, 0])
            raise RecordingError(f"recording field {name!r} has a non-finite value in row {row}")
        out[name] = a
    unit = out["q_js"][:, 0::2] ** 2 + out["q_js"][:, 1::2] ** 2
    if np.abs(unit - 1).max() > 1e-2:
        row, j = np.unravel_index(int(np.argmax(np.abs(unit - 1))), unit.shape)
        raise RecordingError(f"recording field 'q_js' is not (cos, sin) pairs: joint {j} in row {row} has "
                             f"cos^2 + sin^2 = {unit[row, j]:.3g}")
    dt = np.asarray(data["dt"], dtype=np.float64)
    if dt.size != 1 or not np.isfinite(dt).all() or float(dt.reshape(-1)[0]) <= 0:
        raise RecordingError(f"recording field 'dt' must be one positive number, got {dt!r}")
    out["dt"] = np.float64(dt.reshape(-1)[0])
    return out


def recording_spec(robot=None) -> ObservationSpec:
    """The spec of [q_js (cos, sin), v_js, torques, imu_ori, imu_ang_vel] under the Mini-Cheetah's C2 (``robot``:
    a loaded Mini-Cheetah or None to load the bundled one); field names are the file's."""
    from ..robots import load_robot

    robot = robot if robot is not None else load_robot("mini_cheetah")
    base = robot.observation([f for f, _ in RECORDING_FIELDS.values()])
    return robot.observation([(name, base.field_reps[f]) for name, (f, _) in RECORDING_FIELDS.items()])


def stacked(data: dict[str, np.ndarray]) -> np.ndarray:
    """The recording's fields side by side, in :data:`RECORDING_FIELDS` order: (N, 54)."""
    return np.concatenate([data[k] for k in RECORDING_FIELDS], axis=1)


def decompose_recording(path: str | Path | None = None, center: bool = True, robot=None) -> SignalDecomposition:
    """Isotypic decomposition of the whole recording (about its mean with ``center``), energies per field."""
    data = load_recording(path)
    return decompose_signals(stacked(data), recording_spec(robot), center=center, keep_components=False)


def plot_isotypic_energy(dec: SignalDecomposition, path: str | Path, title: str = "") -> Path:
    """Bar chart: the share of each field's energy in each isotypic component (PNG/SVG by suffix)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dec.fields)
    fracs = np.array([dec.field_fraction(n) for n in names])  # (fields, irreps)
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    x = np.arange(len(names))
    width = 0.8 / len(dec.irreps)
    for k, ir in enumerate(dec.irreps):
        bars = ax.bar(x + (k - (len(dec.irreps) - 1) / 2) * width, fracs[:, k], width,
                      label=f"{ir}{' (symmetric)' if k == 0 else ''}")
        for b, f in zip(bars, fracs[:, k]):
            ax.text(b.get_x() + b.get_width() / 2, f + 0.01, f"{f:.2f}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [f"{n}\n({dec.fields[n].stop - dec.fields[n].start})" for n in names])
    ax.set_ylabel("share of field energy")
    ax.set_ylim(0, 1.12)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title or "energy per isotypic component", fontsize=10)
    from ..io import plain_texts

    plain_texts(fig)  # names are text, never mathtext (before anything draws)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=120)
    plt.close(fig)
    return out
