"""A simulated contact dataset with the layout of Lin et al. (2021): 54 features, 150-step windows, 16 states.

The bundled quadruped (:mod:`.quadruped`) is simulated in MuJoCo (2 ms steps, recorded at 100 Hz) under a
joint PD controller tracking open-loop gait trajectories: each leg ``k`` follows a periodic foot path in its
hip frame with phase ``phi_k = f t + offset_k``; the foot is in stance for ``phi mod 1 < duty`` (a straight
sweep backwards) and swings otherwise (a raised arc forwards), with attitude feedback that levels the trunk.
Gaits (phase offsets RF, LF, RH, LH; duty): trot, pace, bound, pronk, walk. Each recording varies the gait,
floor friction, frequency, stride and height. Signals per sample: joint q, qd; IMU accelerometer and gyro in
the trunk frame; foot position and velocity relative to the abduction joint in the trunk frame; ground-truth
foot contacts (a foot sphere touching the floor with normal force > 1 N).

Recordings are stored as NPZ (one per recording, keys as in the ``.mat`` files) plus ``manifest.json`` under
a cache folder (default ``~/.cache/morphsym/contact_sim``) and reused while the configuration is unchanged.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ...io import load_npz, save_npz, write_json
from .loader import FEATURE_KEYS, ContactDataError, Recording
from .quadruped import DEFAULT_SPEC, LEG_PREFIX, QuadrupedSpec, leg_ik, quadruped_mjcf, quadruped_urdf
from .symmetry import LEG_NAMES

__all__ = ["GAITS", "SimRecordingConfig", "DEFAULT_SIM_RECORDINGS", "simulate_recording", "generate_sim_dataset",
           "load_sim_dataset", "default_cache_dir", "sim_symmetry", "SIM_TRAIN", "SIM_TEST"]

#: gait -> (phase offsets in leg order RF, LF, RH, LH; stance duty factor)
GAITS = {
    "trot": ((0.0, 0.5, 0.5, 0.0), 0.55),
    "pace": ((0.0, 0.5, 0.0, 0.5), 0.55),
    "bound": ((0.0, 0.0, 0.5, 0.5), 0.45),
    "pronk": ((0.0, 0.0, 0.0, 0.0), 0.5),
    "walk": ((0.0, 0.5, 0.75, 0.25), 0.75),
}
SIM_VERSION = 1
RECORD_HZ = 100
ROLL_GAIN = 1.2
PITCH_GAIN = 3.0


@dataclass(frozen=True)
class SimRecordingConfig:
    name: str
    gait: str
    friction: float = 0.8
    frequency: float = 2.0  # gait cycles per second
    stride: float = 0.10  # stance sweep length (m)
    height: float = 0.30  # nominal hip height (m)
    duration: float = 20.0  # seconds recorded
    seed: int = 0

    def __post_init__(self):
        if self.gait not in GAITS:
            raise ContactDataError(f"unknown gait {self.gait!r}; choose from {', '.join(GAITS)}")


def _rec(name, gait, friction, frequency, stride, height, seed):
    return SimRecordingConfig(name, gait, friction, frequency, stride, height, seed=seed)


#: the default set: several gaits x friction; the test recordings hold unseen (gait, friction) pairs
DEFAULT_SIM_RECORDINGS = (
    _rec("trot_concrete", "trot", 0.9, 2.2, 0.10, 0.30, 1),
    _rec("trot_slippery", "trot", 0.35, 2.0, 0.08, 0.30, 2),
    _rec("pace_grass", "pace", 0.7, 2.0, 0.08, 0.29, 3),
    _rec("bound_asphalt", "bound", 1.0, 2.4, 0.10, 0.30, 4),
    _rec("pronk_concrete", "pronk", 0.9, 2.2, 0.06, 0.30, 5),
    _rec("walk_rock", "walk", 0.8, 1.2, 0.10, 0.31, 6),
    _rec("walk_slippery", "walk", 0.4, 1.0, 0.08, 0.30, 7),
    _rec("trot_fast_grass", "trot", 0.6, 2.8, 0.14, 0.29, 8),
    _rec("trot_sidewalk", "trot", 0.75, 2.5, 0.12, 0.31, 9),
    _rec("pace_slippery", "pace", 0.45, 2.3, 0.10, 0.30, 10),
    _rec("bound_grass", "bound", 0.65, 2.0, 0.08, 0.29, 11),
    _rec("walk_asphalt", "walk", 0.95, 1.4, 0.12, 0.30, 12),
)
SIM_TRAIN = ("trot_concrete", "trot_slippery", "pace_grass", "bound_asphalt", "pronk_concrete", "walk_rock",
             "walk_slippery", "trot_fast_grass")
SIM_TEST = ("trot_sidewalk", "pace_slippery", "bound_grass", "walk_asphalt")


def default_cache_dir() -> Path:
    """Root of the simulation caches (one sub-folder per configuration hash)."""
    return Path.home() / ".cache" / "morphsym" / "contact_sim"


def _foot_targets(cfg: SimRecordingConfig, t: float, offsets, duty):
    """Foot (x, z) targets relative to each hip-pitch joint and stance flags, legs in data order.

    Stance (phase < duty) sweeps x from +stride/2 to -stride/2 at z = -height; swing returns on a raised arc.
    """
    phase = (cfg.frequency * t + np.asarray(offsets)) % 1.0
    stance = phase < duty
    s = np.where(stance, phase / duty, (phase - duty) / max(1.0 - duty, 1e-9))
    half = cfg.stride / 2
    x = np.where(stance, half - cfg.stride * s, -half + cfg.stride * (0.5 - 0.5 * np.cos(np.pi * s)))
    lift = 0.06 if cfg.gait != "walk" else 0.05
    z = np.where(stance, -cfg.height, -cfg.height + lift * np.sin(np.pi * s))
    return x, z, stance


def simulate_recording(cfg: SimRecordingConfig, spec: QuadrupedSpec = DEFAULT_SPEC, kp: float = 100.0,
                       kd: float = 2.5, timestep: float = 0.002) -> Recording:
    """Simulate one recording; returns a :class:`Recording` with features [q, qd, acc, gyro, p, v]."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(quadruped_mjcf(spec, cfg.friction, timestep))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(cfg.seed)
    offsets, duty = GAITS[cfg.gait]
    jid = {leg: [model.joint(f"{p}_{j}_joint").id for j in ("hip", "thigh", "calf")] for leg, p in LEG_PREFIX.items()}
    qadr = np.array([model.jnt_qposadr[i] for leg in LEG_NAMES for i in jid[leg]])
    dadr = np.array([model.jnt_dofadr[i] for leg in LEG_NAMES for i in jid[leg]])
    act = np.array([model.actuator(f"{LEG_PREFIX[leg]}_{j}").id for leg in LEG_NAMES for j in ("hip", "thigh", "calf")])
    foot_geom = np.array([model.geom(f"{LEG_PREFIX[leg]}_foot").id for leg in LEG_NAMES])
    foot_site = np.array([model.site(f"{LEG_PREFIX[leg]}_foot").id for leg in LEG_NAMES])
    hip_body = np.array([model.body(f"{LEG_PREFIX[leg]}_hip").id for leg in LEG_NAMES])
    trunk = model.body("trunk").id
    floor = model.geom("floor").id
    acc_adr = model.sensor("imu_acc").adr[0]
    gyro_adr = model.sensor("imu_gyro").adr[0]
    sides = np.array([spec.side(leg) for leg in LEG_NAMES])
    fronts = np.array([1.0 if leg[1] == "F" else -1.0 for leg in LEG_NAMES])

    # start standing
    t1, t2 = leg_ik(spec, np.zeros(4), np.full(4, -cfg.height))
    q_stand = np.stack([np.zeros(4), t1, t2], axis=1).reshape(-1)
    data.qpos[qadr] = q_stand
    data.qpos[2] = cfg.height + spec.foot_radius + 0.01
    mujoco.mj_forward(model, data)

    sub = int(round(1.0 / (RECORD_HZ * timestep)))
    settle = int(1.0 / timestep)
    n_rec = int(cfg.duration * RECORD_HZ)
    rows, contacts = [], []
    prev_p = None
    step = falls = 0
    # slowly varying perturbations (smooth random walk) of the feet's fore-aft offset, height and abduction
    wobble = np.zeros(3)
    while len(rows) < n_rec:
        t = max(0.0, (step - settle) * timestep)
        blend = min(1.0, max(0.0, (step - settle / 2) / (settle / 2)))
        if step % sub == 0:
            wobble = 0.98 * wobble + 0.02 * rng.normal(0.0, 1.0, 3)
        x, z, _ = _foot_targets(cfg, t, offsets, duty)
        x, z = blend * (x + 0.01 * wobble[0]), blend * z + (1 - blend) * (-cfg.height)
        z = z + 0.01 * wobble[1]
        # attitude feedback: lower the legs on the side/end that is high, keeping the trunk level
        quat = data.qpos[3:7]
        w, qx, qy, qz = quat
        roll = np.arctan2(2 * (w * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        pitch = np.arcsin(np.clip(2 * (w * qy - qz * qx), -1, 1))
        z = z + ROLL_GAIN * roll * sides * spec.hip_y - PITCH_GAIN * pitch * fronts * spec.hip_x
        t1, t2 = leg_ik(spec, x, z)
        abd = 0.03 * wobble[2] * sides
        q_des = np.stack([abd, t1, t2], axis=1).reshape(-1)
        tau = kp * (q_des - data.qpos[qadr]) - kd * data.qvel[dadr]
        data.ctrl[act] = np.clip(tau, -spec.torque_limit, spec.torque_limit)
        mujoco.mj_step(model, data)
        step += 1
        if step < settle or step % sub:
            continue
        R = data.xmat[trunk].reshape(3, 3)
        foot = data.site_xpos[foot_site]
        hips = data.xpos[hip_body]
        p = (foot - hips) @ R  # R^T (foot - hip) per leg
        if prev_p is None:
            prev_p = p
        v = (p - prev_p) * RECORD_HZ
        prev_p = p
        row = np.concatenate([data.qpos[qadr], data.qvel[dadr], data.sensordata[acc_adr:acc_adr + 3],
                              data.sensordata[gyro_adr:gyro_adr + 3], p.reshape(-1), v.reshape(-1)])
        rows.append(row)
        contacts.append(_foot_contacts(model, data, foot_geom, floor))
        if R[2, 2] < 0.3:  # fell over: stand up again in place (counted in the manifest)
            falls += 1
            data.qpos[3:7] = (1, 0, 0, 0)
            data.qpos[2] = cfg.height + spec.foot_radius + 0.01
            data.qvel[:] = 0
            data.qpos[qadr] = q_stand
            mujoco.mj_forward(model, data)
    feats = np.asarray(rows, dtype=np.float64)
    return Recording(cfg.name, feats.astype(np.float32), np.asarray(contacts, dtype=np.uint8),
                     meta={"falls": falls, "contact_rate": np.asarray(contacts).mean(0).round(3).tolist()})


def _foot_contacts(model, data, foot_geom, floor, min_force: float = 1.0) -> np.ndarray:
    import mujoco

    out = np.zeros(len(foot_geom), np.uint8)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g = {int(c.geom1), int(c.geom2)}
        if floor not in g:
            continue
        for k, fg in enumerate(foot_geom):
            if int(fg) in g:
                mujoco.mj_contactForce(model, data, i, f6)
                if f6[0] > min_force:
                    out[k] = 1
    return out


def _config_hash(configs, spec) -> str:
    blob = json.dumps({"v": SIM_VERSION, "spec": asdict(spec), "recs": [asdict(c) for c in configs]},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def generate_sim_dataset(out_dir: str | Path | None = None, configs=DEFAULT_SIM_RECORDINGS,
                         spec: QuadrupedSpec = DEFAULT_SPEC, duration: float | None = None,
                         progress: bool = True, force: bool = False) -> Path:
    """Simulate ``configs`` into ``out_dir`` (NPZ per recording + manifest.json + model files); cached.

    Without ``out_dir`` the folder is ``~/.cache/morphsym/contact_sim/<config hash>``; an existing folder whose
    manifest has the same configuration hash is reused as is. Returns the folder.
    """
    from tqdm import tqdm

    from ...io import atomic_write_text

    if duration is not None:
        configs = tuple(SimRecordingConfig(**{**asdict(c), "duration": float(duration)}) for c in configs)
    if not configs:
        raise ContactDataError("no recordings to simulate")
    key = _config_hash(configs, spec)
    out = Path(out_dir) if out_dir is not None else default_cache_dir() / key
    manifest = out / "manifest.json"
    if not force and manifest.is_file():
        try:
            if json.loads(manifest.read_text()).get("config_hash") == key:
                return out
        except json.JSONDecodeError:
            pass
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "quadruped.xml", quadruped_mjcf(spec))
    atomic_write_text(out / "quadruped.urdf", quadruped_urdf(spec))
    names = [c.name for c in configs]
    stats = {}
    for cfg in tqdm(configs, desc="simulating recordings", disable=not progress):
        rec = simulate_recording(cfg, spec)
        stats[cfg.name] = rec.meta
        f = rec.features.astype(np.float64)
        cols = {}
        o = 0
        for key_, d in zip(FEATURE_KEYS, (12, 12, 3, 3, 12, 12)):
            cols[key_] = f[:, o:o + d]
            o += d
        save_npz(out / f"{cfg.name}.npz", contacts=rec.contacts, **cols)
    train = [n for n in names if n in SIM_TRAIN]
    test = [n for n in names if n in SIM_TEST]
    if not train or not test:  # a custom set: the first two thirds train, the rest test
        if len(names) < 2:
            raise ContactDataError("a simulated dataset needs at least 2 recordings (train and test)")
        k = max(1, (2 * len(names)) // 3)
        train, test = names[:k], names[k:]
    write_json(manifest, {"config_hash": key, "record_hz": RECORD_HZ, "recordings": [asdict(c) for c in configs],
                          "train": train, "test": test, "spec": asdict(spec), "stats": stats})
    return out


def load_sim_dataset(folder: str | Path) -> tuple[dict[str, Recording], list[str], list[str]]:
    """(recordings by name, train/val names, test names) of a generated simulation folder."""
    folder = Path(folder)
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        raise FileNotFoundError(f"{folder}: no manifest.json (generate with `morphsym experiment contact --sim`)")
    meta = json.loads(manifest.read_text())
    recs = {}
    for c in meta["recordings"]:
        path = folder / f"{c['name']}.npz"
        if not path.is_file():
            raise ContactDataError(f"{folder}: missing recording {c['name']}.npz")
        z = load_npz(path)
        missing = [k for k in FEATURE_KEYS + ("contacts",) if k not in z]
        if missing:
            raise ContactDataError(f"{path.name}: missing keys {missing}")
        feats = np.concatenate([z[k] for k in FEATURE_KEYS], axis=1).astype(np.float32)
        recs[c["name"]] = Recording(c["name"], feats, z["contacts"].astype(np.uint8))
    return recs, list(meta["train"]), list(meta["test"])


def sim_symmetry(folder: str | Path | None = None):
    """The contact reps of the simulated quadruped, identified by ``morphsym.robots`` from its URDF.

    The URDF of the bundled model is identified through Pinocchio (its straight-leg reference pose gives K4);
    the contact reps use the sagittal reflection's C2, as for the real Mini-Cheetah.
    """
    from ...io import atomic_write_text
    from .symmetry import contact_symmetry_from_robot

    folder = Path(folder) if folder is not None else default_cache_dir()
    urdf = folder / "quadruped.urdf"
    if not urdf.is_file():
        atomic_write_text(urdf, quadruped_urdf())
    from ...robots import identify, load_robot

    return contact_symmetry_from_robot(identify(load_robot(str(urdf), floating_base=True)))
