"""A simulated contact dataset with the layout of Lin et al. (2021): 54 features, 150-step windows, 16 states.

The bundled quadruped (:mod:`.quadruped`) is simulated in MuJoCo (2 ms steps, recorded at 100 Hz) on
periodic gaits: each leg ``k`` has phase ``phi_k = f t + offset_k``; the foot is in stance for
``phi mod 1 < duty`` (a sweep backwards, and sideways in a turn) and swings otherwise (a raised arc forwards).
The legs are driven by a joint PD on the foot path with attitude feedback on the foot heights (the default; its
hind feet carry more of the load in the bound, gallop and pronk: the front/hind imbalance of
docs/experiment_contact.md) or, ``controller="balance"``, by the stance-force balance controller of
:mod:`.balance` (the stance feet produce the body wrench that holds height, roll and pitch, ``tau = J^T F``;
balanced, but not the default: see the docs). The balance controller's recordings are driven as a joystick drives
a real robot (:mod:`.bouts`): they start standing (four feet down; legs still in the air), stop and start again,
and their speed varies within a gait bout (cadence and stride each times ``sqrt(k)``).
Gaits (phase offsets RF, LF, RH, LH; duty): walk, trot, pace, bound, pronk and a transverse gallop (which has a
lead leg: it changes lead halfway through a recording, so a recording holds both chiralities). A recording
varies the gait, the floor (friction: slippery below 0.45; ``softness``: the contact's solref time constant;
``roughness``: the height of the flat stones scattered on it), frequency, stride, height, turning
(``turn`` > 0 shortens the left legs' strides: a left circle) and ``air`` (the trunk held in the air: legs
swing, nothing touches).

Labels are *static-friction-regime* contacts, as in the paper: a leg is in contact when its foot sphere
touches the floor with a normal force above 1 N **and** the contact point does not slip (tangential speed
below :data:`SLIP_SPEED`). Signals per sample: joint q, qd; IMU accelerometer and gyro in the trunk frame;
foot position and velocity relative to the abduction joint in the trunk frame; plus sensor noise and a
per-recording IMU bias (:data:`NOISE_STD`, :data:`BIAS_STD`; typical encoder / MEMS figures, not measured on
the real robot).

Mirror symmetry by construction: ``mirrored=True`` simulates the mirror world (left/right gait phases and
turning swapped, the stones at -y, the noise and bias the mirror images of the original's), and
gives exactly :func:`mirror_features` of the original's features and the mirrored labels (tested).

Recordings are stored as NPZ (one per recording, keys as in the ``.mat`` files) plus ``manifest.json`` under
a cache folder (default ``~/.cache/morphsym/contact_sim``) and reused while the configuration and the simulator's
source are unchanged.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ...io import load_npz, read_json, save_npz, write_json
from . import balance, bouts
from .bouts import GaitSchedule
from .loader import FEATURE_KEYS, ContactDataError, Recording
from .quadruped import DEFAULT_SPEC, LEG_PREFIX, QuadrupedSpec, leg_ik, quadruped_mjcf, quadruped_urdf
from .symmetry import LEG_NAMES, state_index

__all__ = ["GAITS", "SimRecordingConfig", "DEFAULT_SIM_RECORDINGS", "simulate_recording", "generate_sim_dataset",
           "load_sim_dataset", "default_cache_dir", "sim_symmetry", "SIM_TRAIN", "SIM_TEST", "mirror_features",
           "mirror_contacts", "state_frequencies", "SLIP_SPEED", "NOISE_STD", "BIAS_STD"]

#: gait -> (phase offsets in leg order RF, LF, RH, LH; stance duty factor)
GAITS = {
    "trot": ((0.0, 0.5, 0.5, 0.0), 0.55),
    "pace": ((0.0, 0.5, 0.0, 0.5), 0.55),
    "bound": ((0.0, 0.0, 0.5, 0.5), 0.45),
    "pronk": ((0.0, 0.0, 0.0, 0.0), 0.5),
    "walk": ((0.0, 0.5, 0.75, 0.25), 0.75),
    "gallop": ((0.6, 0.5, 0.1, 0.0), 0.4),  # transverse gallop, right lead; changes lead halfway
}
#: gaits with a lead leg: the recording switches to the mirrored phases halfway (both chiralities)
LEAD_CHANGE = ("gallop",)
SIM_VERSION = 3
RECORD_HZ = 100
ROLL_GAIN = 1.2
PITCH_GAIN = 3.0
ROLL_RATE_GAIN = 0.0
PITCH_RATE_GAIN = 0.0
#: swing height of the feet (m)
SWING_LIFT = 0.06
#: gait amplitude (bouts.GaitSchedule) below which a start's or a stop's swing clearance shrinks with it (a
#: clearance shrinking all along a stop tripped a walk on a stone: it fell while standing after the stop)
LIFT_RAMP = 0.3
#: tangential speed (m/s) of the foot's contact point above which a touching foot slips (label 0)
SLIP_SPEED = 0.1
#: sensor noise (white, per sample at 100 Hz) per feature block: rad, rad/s, m/s^2, rad/s, m, m/s
NOISE_STD = {"q": 1e-3, "qd": 0.05, "imu_acc": 0.15, "imu_omega": 0.01, "p": 1e-3, "v": 0.02}
#: per-recording constant bias of the IMU (m/s^2, rad/s)
BIAS_STD = {"imu_acc": 0.1, "imu_omega": 0.005}
_BLOCK_DIMS = (("q", 12), ("qd", 12), ("imu_acc", 3), ("imu_omega", 3), ("p", 12), ("v", 12))
#: left/right mirror of the data: legs RF<->LF, RH<->LH; per leg joint signs (abduction flips), vector signs
_LEG_SWAP = np.array([1, 0, 3, 2])
_SIGNS = {"q": (-1, 1, 1), "qd": (-1, 1, 1), "imu_acc": (1, -1, 1), "imu_omega": (-1, 1, -1), "p": (1, -1, 1),
          "v": (1, -1, 1)}


def mirror_features(f: np.ndarray) -> np.ndarray:
    """The sagittal (y -> -y) mirror of (..., 54) features: legs RF<->LF and RH<->LH with the abduction angle and
    every y component negated; the gyro is a pseudo-vector (x and z negated). Written from the layout; the
    tests compare it with the rep identified from the robot."""
    f = np.asarray(f)
    out = np.empty_like(f)
    o = 0
    for name, d in _BLOCK_DIMS:
        block = f[..., o:o + d]
        sign = np.array(_SIGNS[name], dtype=f.dtype)
        if d == 12:
            block = block.reshape(*block.shape[:-1], 4, 3)[..., _LEG_SWAP, :] * sign
            block = block.reshape(*block.shape[:-2], 12)
        else:
            block = block * sign
        out[..., o:o + d] = block
        o += d
    return out


def mirror_contacts(c: np.ndarray) -> np.ndarray:
    """(..., 4) leg contacts of the mirror image (RF<->LF, RH<->LH)."""
    return np.asarray(c)[..., _LEG_SWAP]


def state_frequencies(labels: np.ndarray) -> np.ndarray:
    """(16,) fraction of samples in each contact state ``y = 8 RF + 4 LF + 2 RH + LH``."""
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    if labels.size == 0:
        raise ContactDataError("no labels to count")
    return np.bincount(labels, minlength=16)[:16] / labels.size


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
    softness: float = 0.02  # floor contact solref time constant (s); 0.02 is stiff ground
    roughness: float = 0.0  # largest height (m) of the stones on the floor; 0: a plane
    turn: float = 0.0  # > 0: left legs take shorter strides (turns left); < 0: right
    air: bool = False  # trunk held in the air: the legs swing, nothing touches
    noise: bool = True  # sensor noise and IMU bias
    mirrored: bool = False  # simulate the mirror world (see the module docstring)

    def __post_init__(self):
        if self.gait not in GAITS:
            raise ContactDataError(f"unknown gait {self.gait!r}; choose from {', '.join(GAITS)}")
        checks = {"friction": (0.05, 3.0), "frequency": (0.2, 6.0), "stride": (0.0, 0.3), "height": (0.15, 0.38),
                  "duration": (0.5, 3600.0), "softness": (0.002, 0.5), "roughness": (0.0, 0.1), "turn": (-0.9, 0.9)}
        for key, (lo, hi) in checks.items():
            v = float(getattr(self, key))
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ContactDataError(f"simulated recording {self.name!r}: {key} {v!r} outside [{lo:g}, {hi:g}]")


def _rec(name, gait, friction, frequency, stride, height, seed, **kw):
    return SimRecordingConfig(name, gait, friction, frequency, stride, height, seed=seed, **kw)


#: the default set, modelled on the 15 real recordings (ground, gait) and the paper's split: 10 train/val,
#: 5 test, the test ones with unseen (gait, ground) pairs; the right circle only in test (as in the paper)
DEFAULT_SIM_RECORDINGS = (
    _rec("air_walking_gait", "walk", 0.8, 1.2, 0.10, 0.30, 1, air=True),
    _rec("asphalt_road", "trot", 0.9, 2.2, 0.10, 0.30, 2),
    _rec("concrete_difficult_slippery", "trot", 0.3, 2.0, 0.10, 0.30, 3),
    _rec("concrete_galloping", "gallop", 0.9, 2.4, 0.10, 0.30, 4),
    _rec("concrete_left_circle", "trot", 0.9, 2.2, 0.10, 0.30, 5, turn=0.4),
    _rec("grass", "trot", 0.7, 2.0, 0.08, 0.29, 6, softness=0.06),
    _rec("middle_pebble", "walk", 0.8, 1.2, 0.08, 0.30, 7, roughness=0.025),
    _rec("old_asphalt_road", "bound", 0.8, 2.4, 0.10, 0.30, 8),
    _rec("rock_road", "trot", 0.8, 2.0, 0.08, 0.30, 9, roughness=0.035),
    _rec("sidewalk", "pace", 0.85, 2.0, 0.08, 0.30, 10),
    _rec("air_jumping_gait", "pronk", 0.8, 2.0, 0.06, 0.30, 11, air=True),
    _rec("concrete_pronking", "pronk", 0.9, 2.2, 0.06, 0.30, 12),
    _rec("concrete_right_circle", "trot", 0.9, 2.2, 0.10, 0.30, 13, turn=-0.4),
    _rec("forest", "walk", 0.6, 1.4, 0.10, 0.30, 14, softness=0.05, roughness=0.03),
    _rec("small_pebble", "trot", 0.8, 2.5, 0.12, 0.31, 15, roughness=0.015),
)
SIM_TRAIN = ("air_walking_gait", "asphalt_road", "concrete_difficult_slippery", "concrete_galloping",
             "concrete_left_circle", "grass", "middle_pebble", "old_asphalt_road", "rock_road", "sidewalk")
SIM_TEST = ("air_jumping_gait", "concrete_pronking", "concrete_right_circle", "forest", "small_pebble")


def default_cache_dir() -> Path:
    """Root of the simulation caches (one sub-folder per configuration hash)."""
    return Path.home() / ".cache" / "morphsym" / "contact_sim"


def _offsets(cfg: SimRecordingConfig, t: float) -> np.ndarray:
    """Phase offsets (RF, LF, RH, LH) at time t: mirrored for the mirror world, and for a lead-changing gait
    after half the recording."""
    offsets = np.asarray(GAITS[cfg.gait][0], dtype=np.float64)
    flip = cfg.mirrored ^ (cfg.gait in LEAD_CHANGE and t >= cfg.duration / 2)
    return offsets[_LEG_SWAP] if flip else offsets


def _foot_targets(cfg: SimRecordingConfig, t: float, offsets, duty, sides=None, scale: float = 1.0,
                  lift: float = SWING_LIFT, cycles: float | None = None):
    """Foot (x, z) targets relative to each hip-pitch joint and stance flags, legs in data order.

    Stance (phase < duty) sweeps x from +stride/2 to -stride/2 at z = -height; swing returns on a raised arc
    ``lift`` high. Turning scales leg k's stride by ``1 - turn * side_k`` (side +1 left; the mirror world negates
    ``turn``); ``scale`` scales every stride (a start, a stop, a change of speed). The phase is
    ``cycles + offset_k`` (``cycles``: the gait cycles run so far, by default ``frequency * t``).
    """
    cycles = cfg.frequency * t if cycles is None else cycles
    phase = (cycles + np.asarray(offsets)) % 1.0
    stance = phase < duty
    s = np.where(stance, phase / duty, (phase - duty) / max(1.0 - duty, 1e-9))
    turn = -cfg.turn if cfg.mirrored else cfg.turn
    stride = cfg.stride * (1.0 - turn * np.asarray(sides)) if sides is not None else cfg.stride
    stride = stride * scale
    half = stride / 2
    x = np.where(stance, half - stride * s, -half + stride * (0.5 - 0.5 * np.cos(np.pi * s)))
    # (SWING_LIFT: a 5 cm walk swing let the hind feet scuff the ground and touch longer than the front ones)
    z = np.where(stance, -cfg.height, -cfg.height + lift * np.sin(np.pi * s))
    return x, z, stance


#: stones of an uneven floor: how many, and the area (x range, half width in y) they are scattered over
STONES = 600
STONE_AREA = ((-3.0, 11.0), 5.0)


def _stones(cfg: SimRecordingConfig) -> list[tuple[float, float, float, float, float]]:
    """Flat boxes ``(x, y, half_x, half_y, height)`` scattered on the floor, heights up to ``roughness``,
    seeded by the recording; the mirror world negates every y."""
    if cfg.roughness <= 0:
        return []
    rng = np.random.default_rng([int(cfg.seed), 7])
    (x0, x1), half_y = STONE_AREA
    x = rng.uniform(x0, x1, STONES)
    y = rng.uniform(-half_y, half_y, STONES)
    sx, sy = rng.uniform(0.04, 0.15, (2, STONES))
    h = rng.uniform(0.2, 1.0, STONES) * cfg.roughness
    keep = (np.abs(x) > 0.6) | (np.abs(y) > 0.4)  # a clear patch to stand up on
    if cfg.mirrored:
        y = -y
    return [tuple(float(v) for v in row) for row in zip(x[keep], y[keep], sx[keep], sy[keep], h[keep])]


def _sensor_noise(cfg: SimRecordingConfig, n: int) -> np.ndarray:
    """(n, 54) additive noise + IMU bias of a recording (zero without ``noise``); the mirror world gets the
    mirror image of the original's, so the mirrored recording is exactly the mirrored data."""
    if not cfg.noise:
        return np.zeros((n, 54))
    rng = np.random.default_rng([int(cfg.seed), 13])
    std = np.concatenate([np.full(d, NOISE_STD[name]) for name, d in _BLOCK_DIMS])
    bias_std = np.concatenate([np.full(d, BIAS_STD.get(name, 0.0)) for name, d in _BLOCK_DIMS])
    noise = rng.normal(size=(n, 54)) * std + rng.normal(size=54) * bias_std
    return mirror_features(noise) if cfg.mirrored else noise


#: leg controllers: "joint_pd" (joint PD on the gait's joint targets, attitude feedback on the foot heights) and
#: "balance" (stance-force balance controller and Cartesian swing PD, :mod:`.balance`)
CONTROLLERS = ("joint_pd", "balance")
#: the controller of every function here and of `morphsym experiment contact --sim` when none is named
DEFAULT_CONTROLLER = "balance"


def simulate_recording(cfg: SimRecordingConfig, spec: QuadrupedSpec = DEFAULT_SPEC, kp: float = 100.0,
                       kd: float = 2.5, timestep: float = 0.002, controller: str = DEFAULT_CONTROLLER) -> Recording:
    """Simulate one recording; returns a :class:`Recording` with features [q, qd, acc, gyro, p, v] and
    static-friction contact labels. ``controller``: one of :data:`CONTROLLERS`."""
    import mujoco

    if controller not in CONTROLLERS:
        raise ContactDataError(f"unknown leg controller {controller!r}; choose from {', '.join(CONTROLLERS)}")

    model = mujoco.MjModel.from_xml_string(quadruped_mjcf(spec, cfg.friction, timestep,
                                                          soft_timeconst=cfg.softness, stones=_stones(cfg),
                                                          fixed_base=cfg.air))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(cfg.seed)
    duty = GAITS[cfg.gait][1]
    jid = {leg: [model.joint(f"{p}_{j}_joint").id for j in ("hip", "thigh", "calf")] for leg, p in LEG_PREFIX.items()}
    qadr = np.array([model.jnt_qposadr[i] for leg in LEG_NAMES for i in jid[leg]])
    dadr = np.array([model.jnt_dofadr[i] for leg in LEG_NAMES for i in jid[leg]])
    act = np.array([model.actuator(f"{LEG_PREFIX[leg]}_{j}").id for leg in LEG_NAMES for j in ("hip", "thigh", "calf")])
    foot_geom = np.array([model.geom(f"{LEG_PREFIX[leg]}_foot").id for leg in LEG_NAMES])
    foot_site = np.array([model.site(f"{LEG_PREFIX[leg]}_foot").id for leg in LEG_NAMES])
    hip_body = np.array([model.body(f"{LEG_PREFIX[leg]}_hip").id for leg in LEG_NAMES])
    trunk = model.body("trunk").id
    floor = {int(model.geom("floor").id)} | {i for i in range(model.ngeom) if model.geom(i).name.startswith("stone")}
    acc_adr = model.sensor("imu_acc").adr[0]
    gyro_adr = model.sensor("imu_gyro").adr[0]
    sides = np.array([spec.side(leg) for leg in LEG_NAMES])
    fronts = np.array([1.0 if leg[1] == "F" else -1.0 for leg in LEG_NAMES])
    free = not cfg.air
    speed = cfg.stride * cfg.frequency / duty  # the stance sweep's speed
    omega = balance.turn_rate(spec, speed, -cfg.turn if cfg.mirrored else cfg.turn)  # the strides' yaw rate
    if controller == "balance":
        x_hips = np.array([spec.leg_origin(leg)[0] for leg in LEG_NAMES])
        ctrl = balance.BalanceController(model, spec, height=cfg.height, speed=speed, omega=omega, kp=kp, kd=kd,
                                         sigma=balance.support_fraction(GAITS[cfg.gait][0], duty),
                                         swing_lift=SWING_LIFT, free=free)

    # start standing (on an uneven floor: above its highest point)
    t1, t2 = leg_ik(spec, np.zeros(4), np.full(4, -cfg.height))
    q_stand = np.stack([np.zeros(4), t1, t2], axis=1).reshape(-1)
    z0 = cfg.height + spec.foot_radius + 0.01
    data.qpos[qadr] = q_stand
    if free:
        data.qpos[2] = z0
    mujoco.mj_forward(model, data)

    sub = int(round(1.0 / (RECORD_HZ * timestep)))
    # 1 s standing, not recorded (the drop onto the floor). Joint PD: the gait's foot path is blended in over its
    # second half and the gait runs from the first recorded sample on. Balance: the recording follows a GaitSchedule
    # (it starts standing, then gait bouts with stops, starts and speed changes, as a joystick drives the robot; a
    # standing robot has all four feet in stance, with the support fraction 1 in the weight's feed-forward)
    stand = int(1.0 / timestep)
    n_rec = int(cfg.duration * RECORD_HZ)
    schedule = GaitSchedule(cfg.seed, cfg.duration) if controller == "balance" else None
    rows, contacts, touches, yaw_rates, amplitudes, commanded_yaw = [], [], [], [], [], []
    prev_p = None
    step = falls = 0
    fall_times = []
    amp, k, cycles = 1.0, 1.0, 0.0
    joined, prev_phase = np.zeros(4, bool), np.zeros(4)  # balance: the legs that have joined the running gait
    # slowly varying perturbations (smooth random walk) of the feet's fore-aft offset, height and abduction
    wobble = np.zeros(3)
    while len(rows) < n_rec:
        t = (max(step, stand) - stand) * timestep  # the gait's clock: 0 at the first recorded sample
        if step % sub == 0:
            wobble = 0.98 * wobble + 0.02 * rng.normal(0.0, 1.0, 3)
        if controller == "balance":
            # the speed factor k is shared by the cadence and the stride (each times sqrt(k)); the phase integrates
            # the cadence
            t_schedule = (step - stand) * timestep  # < 0 while settling
            amp, k = schedule.amplitude(t_schedule), schedule.speed(t_schedule)
            frequency = cfg.frequency * np.sqrt(k)
            cycles += frequency * timestep
            scale = amp * np.sqrt(k)
            lift = SWING_LIFT * min(1.0, amp / LIFT_RAMP)  # full clearance until the last steps of a stop
            x, z, _ = _foot_targets(cfg, t, _offsets(cfg, t), duty, sides, scale=scale, lift=lift, cycles=cycles)
            phase = (cycles + _offsets(cfg, t)) % 1.0
            standing = amp <= 0.0
            # a start lifts no leg mid-cycle: each leg joins the gait when its next stance begins (its phase wraps)
            joined = np.zeros(4, bool) if standing else joined | (phase < prev_phase)
            prev_phase = phase
            x, z = np.where(joined, x, 0.0), np.where(joined, z, -cfg.height)
            x, z = x + 0.01 * wobble[0], z + 0.01 * wobble[1]
            stance = ((phase < duty) & joined) | ~joined
            swing_s = np.clip((phase - duty) / (1.0 - duty), 0.0, 1.0)
            ctrl.speed, ctrl.omega, ctrl.swing_lift = speed * amp * k, omega * amp * k, lift
            y = balance.lateral_sweep(phase, duty, frequency, omega * amp * k, x_hips)
            tau = ctrl.torques(data, x, y, z, stance, swing_s, 0.0 if standing else 1.0, wobble)
        else:
            blend = min(1.0, max(0.0, (step - stand / 2) / (stand / 2)))
            x, z, _ = _foot_targets(cfg, t, _offsets(cfg, t), duty, sides)
            x, z = blend * (x + 0.01 * wobble[0]), blend * z + (1 - blend) * (-cfg.height)
            z = z + 0.01 * wobble[1]
            tau = _joint_pd_torques(data, spec, x, z, sides, fronts, wobble, free, gyro_adr, qadr, dadr, kp, kd)
        data.ctrl[act] = np.clip(tau, -spec.torque_limit, spec.torque_limit)
        mujoco.mj_step(model, data)
        step += 1
        if step < stand or step % sub:
            continue
        amplitudes.append(amp)
        commanded_yaw.append(omega * amp * k if controller == "balance" else omega)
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
        yaw_rates.append(data.sensordata[gyro_adr + 2])
        touch, slip = _foot_contacts(model, data, foot_geom, floor)
        touches.append(touch)
        contacts.append(touch & (slip < SLIP_SPEED))
        if free and R[2, 2] < 0.3:  # fell over: stand up again in place (counted in the manifest)
            falls += 1
            fall_times.append(round(len(rows) / RECORD_HZ, 2))
            data.qpos[3:7] = (1, 0, 0, 0)
            data.qpos[2] = z0
            data.qvel[:] = 0
            data.qpos[qadr] = q_stand
            mujoco.mj_forward(model, data)
    feats = np.asarray(rows, dtype=np.float64) + _sensor_noise(cfg, len(rows))
    contacts = np.asarray(contacts, dtype=np.uint8)
    touches = np.asarray(touches, dtype=np.uint8)
    gait = np.asarray(amplitudes) > 0.0  # the samples not standing
    meta = {"falls": falls, "fall_s": fall_times, "contact_rate": contacts.mean(0).round(3).tolist(),
            "touch_rate": touches.mean(0).round(3).tolist(),
            "gait_touch_rate": touches[gait].mean(0).round(3).tolist() if gait.any() else [0.0] * 4,
            "slip_rate": (touches.astype(bool) & ~contacts.astype(bool)).mean(0).round(3).tolist(),
            "state_freq": state_frequencies(state_index(contacts)).round(4).tolist(),
            "yaw_rate": round(float(np.mean(yaw_rates)), 3),
            "turn_rate": round(float(np.mean(commanded_yaw)) if free else 0.0, 3),
            "standing": round(float(np.mean(np.asarray(amplitudes) <= 0.0)), 3)}
    return Recording(cfg.name, feats.astype(np.float32), contacts, meta=meta)


def _joint_pd_torques(data, spec, x, z, sides, fronts, wobble, free, gyro_adr, qadr, dadr, kp, kd):
    """Joint PD on the joint targets of the feet's (x, z), with attitude feedback on the foot heights."""
    # attitude feedback: lower the legs on the side/end that is high, keeping the trunk level
    if free:  # the current attitude (xmat is that of the previous step's forward pass)
        w, qx, qy, qz = data.qpos[3:7]
        roll = np.arctan2(2 * (w * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        pitch = np.arcsin(np.clip(2 * (w * qy - qz * qx), -1, 1))
    else:
        roll = pitch = 0.0
    wx, wy = data.sensordata[gyro_adr], data.sensordata[gyro_adr + 1]
    z = z + (ROLL_GAIN * roll + ROLL_RATE_GAIN * wx) * sides * spec.hip_y \
        - (PITCH_GAIN * pitch + PITCH_RATE_GAIN * wy) * fronts * spec.hip_x
    t1, t2 = leg_ik(spec, x, z)
    abd = 0.03 * wobble[2] * sides
    q_des = np.stack([abd, t1, t2], axis=1).reshape(-1)
    tau = kp * (q_des - data.qpos[qadr]) - kd * data.qvel[dadr]
    return tau


def _foot_contacts(model, data, foot_geom, floor, min_force: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Per foot: (touching with a normal force > ``min_force``, largest tangential speed of its contact
    points in m/s; 0 where not touching)."""
    import mujoco

    touch = np.zeros(len(foot_geom), np.uint8)
    slip = np.zeros(len(foot_geom))
    f6 = np.zeros(6)
    vel = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g = {int(c.geom1), int(c.geom2)}
        if not g & floor:
            continue
        for k, fg in enumerate(foot_geom):
            if int(fg) in g:
                mujoco.mj_contactForce(model, data, i, f6)
                if f6[0] > min_force:
                    touch[k] = 1
                    # velocity of the foot's material point at the contact: v_centre + w x (p - centre)
                    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_GEOM, int(fg), vel, 0)
                    pv = vel[3:] + np.cross(vel[:3], c.pos - data.geom_xpos[fg])
                    n = c.frame[:3]
                    slip[k] = max(slip[k], float(np.linalg.norm(pv - (pv @ n) * n)))
    return touch, slip


#: the simulator's source files: their content is part of the cache key
SIMULATOR_SOURCES = (Path(__file__), Path(balance.__file__), Path(bouts.__file__),
                     Path(quadruped_mjcf.__code__.co_filename))


def _simulator_digest() -> str:
    """Digest of the simulator itself (:data:`SIMULATOR_SOURCES` and MuJoCo's version): a changed simulator gives
    a new cache key."""
    import mujoco

    h = hashlib.sha256(mujoco.__version__.encode())
    for path in SIMULATOR_SOURCES:
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _config_hash(configs, spec, controller: str = DEFAULT_CONTROLLER) -> str:
    blob = json.dumps({"v": SIM_VERSION, "sim": _simulator_digest(), "spec": asdict(spec), "controller": controller,
                       "recs": [asdict(c) for c in configs]}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def generate_sim_dataset(out_dir: str | Path | None = None, configs=DEFAULT_SIM_RECORDINGS,
                         spec: QuadrupedSpec = DEFAULT_SPEC, duration: float | None = None,
                         progress: bool = True, force: bool = False, controller: str = DEFAULT_CONTROLLER) -> Path:
    """Simulate ``configs`` into ``out_dir`` (NPZ per recording + manifest.json + model files); cached.
    ``controller``: the leg controller of :func:`simulate_recording` (part of the cache key).

    Without ``out_dir`` the folder is ``~/.cache/morphsym/contact_sim/<config hash>``; an existing folder whose
    manifest has the same configuration hash is reused as is. Returns the folder.
    """
    from tqdm import tqdm

    from ...io import atomic_write_text

    if duration is not None:
        configs = tuple(SimRecordingConfig(**{**asdict(c), "duration": float(duration)}) for c in configs)
    if not configs:
        raise ContactDataError("no recordings to simulate")
    if controller not in CONTROLLERS:
        raise ContactDataError(f"unknown leg controller {controller!r}; choose from {', '.join(CONTROLLERS)}")
    key = _config_hash(configs, spec, controller)
    out = Path(out_dir) if out_dir is not None else default_cache_dir() / key
    manifest = out / "manifest.json"
    if not force and manifest.is_file():
        try:
            if read_json(manifest, what="dataset manifest").get("config_hash") == key:
                return out
        except (json.JSONDecodeError, AttributeError):  # unreadable or not an object: regenerate
            pass
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "quadruped.xml", quadruped_mjcf(spec))
    atomic_write_text(out / "quadruped.urdf", quadruped_urdf(spec))
    names = [c.name for c in configs]
    stats = {}
    for cfg in tqdm(configs, desc="simulating recordings", disable=not progress):
        rec = simulate_recording(cfg, spec, controller=controller)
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
    write_json(manifest, {"config_hash": key, "record_hz": RECORD_HZ, "controller": controller,
                          "recordings": [asdict(c) for c in configs],
                          "train": train, "test": test, "spec": asdict(spec), "stats": stats})
    return out


def load_sim_dataset(folder: str | Path) -> tuple[dict[str, Recording], list[str], list[str]]:
    """(recordings by name, train/val names, test names) of a generated simulation folder."""
    folder = Path(folder)
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        raise FileNotFoundError(f"{folder}: no manifest.json (generate with `morphsym experiment contact --sim`)")
    meta = read_json(manifest, what="dataset manifest")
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
