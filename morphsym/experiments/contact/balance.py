"""A stance balance controller for the simulated quadruped: body wrench -> stance-foot forces -> ``tau = J^T F``.

A virtual-model controller in the spirit of the real robot's. In the *heading frame* (the trunk's x axis
projected on the ground, the lateral axis, the vertical), PD laws on height, roll and pitch give the body
wrench ``(F_z, M_x, M_y)`` (plus the feed-forward weight ``m g / sigma``, ``sigma`` the fraction of the gait
cycle with a foot on the ground); a turn adds the centripetal force ``F_y = m v omega``. :func:`stance_forces`
splits this over the stance feet: the fore-aft reaction of each foot is a Cartesian PD on the gait's stance
sweep, the lateral one a load-proportional share ``f_y = (F_y / F_z) g``, both held in the friction box
``|f_t| <= MU_EST g`` (a saturated foot's ``f_x = +-MU_EST g``), and the vertical forces ``g`` realise ``F_z``
and the moments, the tangential forces' own included, by least squares (:func:`distribute_vertical_forces`),

    min_g ||W (A g - b)||^2 + reg ||g - g_0||^2,  A = [1; r_y - r_z c_y; -r_x + r_z c_x] per foot,
    b = [F_z; M_x; M_y - sum_(unsaturated) r_z f_x],   c_y = F_y / F_z,  c_x = +-MU_EST where saturated, else 0,

with ``0 <= g <= G_MAX`` (feet that would pull are dropped and the rest re-solved). The legs produce the forces
by ``tau = J^T F`` (hip and knee; ``F = -f`` the leg's push on the ground) and an abduction torque ``r_z f_y``
(``r_z < 0``: the foot below the joint) on top of the abduction's PD. A turning stance foot also sweeps
sideways, as a foot fixed on the ground does under a trunk yawing at ``omega`` (:func:`lateral_sweep`).
Swinging feet follow a Cartesian PD whose clearance is measured in the world frame from the foot's last
foothold (kept within :data:`MAX_STEP` of the other feet), so the trunk's pitch does not lower them.
Everything is computed per leg from quantities that the left/right mirror maps onto each other (the mirror
negates ``r_y``, ``M_x``, ``F_y`` and ``omega``), so the controller is mirror-equivariant.
"""

from __future__ import annotations

import numpy as np

from .quadruped import LEG_PREFIX, QuadrupedSpec, cartesian_gains, leg_fk
from .symmetry import LEG_NAMES

__all__ = ["support_fraction", "distribute_vertical_forces", "stance_forces", "lateral_sweep", "turn_rate",
           "BalanceController", "BALANCE_GAINS"]

#: PD gains: height (1/s^2, 1/s; per unit mass), roll and pitch (N m / rad, N m s / rad)
BALANCE_GAINS = {"kz": 150.0, "dz": 15.0, "k_roll": 50.0, "d_roll": 3.0, "k_pitch": 60.0, "d_pitch": 5.0}
#: stance legs undo this fraction of the trunk roll at the abduction
STANCE_ROLL = 0.5
#: friction coefficient the controller assumes (it does not know the floor's)
MU_EST = 0.6
#: lateral foot placement per lateral speed (s): a swinging foot lands ``LATERAL_STEP * v_y`` to the side
LATERAL_STEP = 0.1
#: fore-aft foot placement per speed error (s)
FORE_AFT_STEP = 0.03
#: weight of the moment rows against the force row in the vertical-force split (1/m); measured on the default
#: set (20 s recordings): 5 gave the gallop a front/hind touch ratio of 0.83, 10 gave 1.13, 7 gives 0.87-1.03
#: on every recording
MOMENT_WEIGHT = 7.0
#: largest height difference (m) between footholds that the swing clearance follows
MAX_STEP = 0.04
#: largest vertical force a stance foot is asked for (N)
G_MAX = 160.0


def support_fraction(offsets, duty: float, samples: int = 1000) -> float:
    """Fraction of the gait cycle in which at least one leg is planned in stance (phase mod 1 < duty)."""
    phase = (np.arange(samples)[:, None] / samples + np.asarray(offsets)[None, :]) % 1.0
    return float(np.mean((phase < duty).any(axis=1)))


def distribute_vertical_forces(r: np.ndarray, stance: np.ndarray, wrench: np.ndarray, reg: float = 1e-3,
                               moment_weight: float | None = None, arms: np.ndarray | None = None) -> np.ndarray:
    """(4,) vertical ground forces of the stance feet realising ``wrench = (F_z, M_x, M_y)`` in least squares.

    ``r``: (4, 3) feet relative to the centre of mass; ``stance``: (4,) bool. Rows of the system:
    ``sum g = F_z``, ``sum a_x g = M_x``, ``sum a_y g = M_y`` with the moment arms ``(a_x, a_y) = (r_y, -r_x)``
    of a vertical force (or ``arms``, (4, 2), when tangential forces proportional to ``g`` add theirs); the
    moment rows are weighted by ``moment_weight`` per metre, so a wrench that the stance feet cannot realise
    (e.g. a pitch moment from a front pair) is traded off, and a small ridge ``reg`` towards the even share keeps
    the solve well posed. A foot cannot pull: feet with ``g < 0`` are dropped and the rest solved again (an
    active-set non-negative least squares), then ``g <= G_MAX``; swinging feet get 0.
    """
    g = np.zeros(len(stance))
    idx = np.flatnonzero(stance)
    arms = np.stack([r[:, 1], -r[:, 0]], axis=1) if arms is None else np.asarray(arms, dtype=np.float64)
    moment_weight = MOMENT_WEIGHT if moment_weight is None else moment_weight
    w = np.array([1.0, moment_weight, moment_weight])
    while idx.size:
        A = np.stack([np.ones(idx.size), arms[idx, 0], arms[idx, 1]]) * w[:, None]
        lhs = A.T @ A + reg * np.eye(idx.size)
        rhs = A.T @ (w * wrench) + reg * np.full(idx.size, wrench[0] / idx.size)
        sol = np.linalg.solve(lhs, rhs)
        if np.all(sol >= 0):
            g[idx] = np.minimum(sol, G_MAX)
            break
        idx = idx[sol > 0]  # a foot cannot pull: re-solve without the feet that would
    return g


def stance_forces(r: np.ndarray, stance: np.ndarray, wrench: np.ndarray, f_x: np.ndarray, f_lat: float,
                  mu: float = MU_EST, iterations: int = 4) -> np.ndarray:
    """(4, 3) ground reaction forces ``(f_x, f_y, g)`` on the stance feet for the body wrench
    ``wrench = (F_z, M_x, M_y)`` (about the centre of mass), the fore-aft reactions ``f_x`` wanted per foot and a
    total lateral reaction ``f_lat``.

    The lateral force is shared in proportion to the loads, ``f_y = c_y g`` with ``c_y = f_lat / F_z`` (clipped
    to ``+-mu``); a fore-aft force is ``f_x`` or, where that leaves the friction box, ``+-mu g``. Both are then
    linear in ``g`` and their moments about the centre of mass (``(r x f)_x = r_y g - r_z f_y``,
    ``(r x f)_y = r_z f_x - r_x g``) go into the rows of :func:`distribute_vertical_forces`: arms
    ``(r_y - r_z c_y, -r_x + r_z c_x)`` with ``c_x = +-mu`` for a saturated foot, and ``b_y = M_y - r_z f_x``
    for the others. The saturated set is updated from the solution (``iterations`` rounds at most). Where the
    stance feet can realise it, ``sum f = (sum f_x, f_lat, F_z)`` and ``sum r x f = (M_x, M_y, .)``; always
    ``|f_x|, |f_y| <= mu g``. Swinging feet get 0.
    """
    stance = np.asarray(stance, dtype=bool)
    wrench = np.asarray(wrench, dtype=np.float64)
    f_x = np.where(stance, np.asarray(f_x, dtype=np.float64), 0.0)
    c_y = float(np.clip(f_lat / max(wrench[0], 1e-9), -mu, mu))
    g = distribute_vertical_forces(r, stance, wrench)
    saturated = None
    for _ in range(iterations):
        now = stance & (np.abs(f_x) > mu * g)
        if saturated is not None and np.array_equal(now, saturated):
            break
        saturated = now
        c_x = np.where(saturated, np.sign(f_x) * mu, 0.0)
        arms = np.stack([r[:, 1] - r[:, 2] * c_y, -r[:, 0] + r[:, 2] * c_x], axis=1)
        b = wrench - np.array([0.0, 0.0, np.sum(np.where(stance & ~saturated, r[:, 2] * f_x, 0.0))])
        g = distribute_vertical_forces(r, stance, b, arms=arms)
    out = np.zeros((len(stance), 3))
    out[:, 0] = np.clip(f_x, -mu * g, mu * g)
    out[:, 1] = c_y * g
    out[:, 2] = g
    return out


def turn_rate(spec: QuadrupedSpec, speed: float, turn: float) -> float:
    """Yaw rate (rad/s) of the turning strides: a stance foot at lateral offset ``y_k`` sweeps at
    ``v (1 - turn side_k) = v - omega y_k`` (``v`` the sweep speed), so ``omega = v turn / |y_k|`` with
    ``|y_k| = hip_y + abd_len``."""
    return float(speed) * float(turn) / (spec.hip_y + spec.abd_len)


def lateral_sweep(phase: np.ndarray, duty: float, frequency: float, omega: float, x_hips: np.ndarray) -> np.ndarray:
    """Lateral foot offsets (m, trunk frame) of a turn. A stance foot fixed on the ground while the trunk yaws at
    ``omega`` moves at ``dy/dt = -omega x_k`` in the trunk frame (``x_k`` its hip's fore-aft position): over the
    stance (``s = phase / duty``, duration ``T = duty / frequency``) ``y = A_k (1/2 - s)`` with
    ``A_k = omega x_k T``; the swing (``s`` its progress) returns it on ``y = -A_k cos(pi s) / 2``."""
    phase = np.asarray(phase, dtype=np.float64)
    stance = phase < duty
    s = np.where(stance, phase / duty, (phase - duty) / max(1.0 - duty, 1e-9))
    amp = omega * np.asarray(x_hips, dtype=np.float64) * duty / frequency
    return np.where(stance, amp * (0.5 - s), -0.5 * amp * np.cos(np.pi * s))


def _attitude(quat) -> tuple[float, float]:
    """Roll and pitch (Z-Y-X Euler angles) of a unit quaternion ``(w, x, y, z)``."""
    w, qx, qy, qz = quat
    roll = np.arctan2(2 * (w * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2 * (w * qy - qz * qx), -1, 1))
    return float(roll), float(pitch)


class BalanceController:
    """Leg torques of the balance controller for one simulated recording (MuJoCo model of :mod:`.quadruped`).

    ``height``: the nominal hip height; ``sigma``: :func:`support_fraction` of the gait; ``speed`` and ``omega``:
    the commanded forward speed (the stance sweep's) and yaw rate; ``swing_lift``: the swing's clearance (m);
    ``free``: False for a trunk held in the air (every foot then follows the gait's path by a Cartesian PD).
    The state is each foot's last foothold height (the swing clearance is measured from it) and which feet were
    in stance at the previous step.
    """

    def __init__(self, model, spec: QuadrupedSpec, *, height: float, sigma: float, speed: float, omega: float,
                 kp: float, kd: float, swing_lift: float, free: bool):
        self.spec, self.height, self.sigma, self.speed, self.omega = spec, height, sigma, speed, omega
        self.kp, self.kd, self.swing_lift, self.free = kp, kd, swing_lift, free
        joints = [model.joint(f"{LEG_PREFIX[leg]}_{j}_joint").id for leg in LEG_NAMES for j in ("hip", "thigh", "calf")]
        self.qadr = np.array([model.jnt_qposadr[i] for i in joints])
        self.dadr = np.array([model.jnt_dofadr[i] for i in joints])
        self.trunk = model.body("trunk").id
        self.thigh = np.array([model.body(f"{LEG_PREFIX[leg]}_thigh").id for leg in LEG_NAMES])
        self.foot = np.array([model.site(f"{LEG_PREFIX[leg]}_foot").id for leg in LEG_NAMES])
        self.sides = np.array([spec.side(leg) for leg in LEG_NAMES])
        self.k_foot, self.d_foot = cartesian_gains(spec, kp, kd, height)
        self.mass = float(model.body_subtreemass[self.trunk])
        self.ground = np.full(4, spec.foot_radius)  # per foot: the height of its last foothold (foot centre)
        self.was_stance = np.ones(4, bool)

    def torques(self, data, x, y, z, stance, swing_s, blend, wobble) -> np.ndarray:
        """(12,) joint torques. ``x, y, z``: the gait's foot targets (hip-pitch frame; ``y`` the lateral sweep);
        ``stance``: (4,) planned stance; ``swing_s``: swing progress in [0, 1]; ``blend``: 0 -> 1 while starting
        (the stand's full support); ``wobble``: the recording's slow perturbations (fore-aft, height, abduction)."""
        spec, gains, kp, kd = self.spec, BALANCE_GAINS, self.kp, self.kd
        q, qd = data.qpos[self.qadr].reshape(4, 3), data.qvel[self.dadr].reshape(4, 3)
        fx, fz, jac = leg_fk(spec, q[:, 1], q[:, 2])
        vel = np.einsum("kij,kj->ki", jac, qd[:, 1:])
        abd = 0.03 * wobble[2] * self.sides
        tau = np.empty((4, 3))
        k_foot, d_foot = self.k_foot, self.d_foot
        if not self.free:  # trunk held in the air: every foot follows the gait's stance line / swing arc
            tau[:, 0] = kp * (abd - q[:, 0]) - kd * qd[:, 0]
            force = np.stack([k_foot[0] * (x - fx) - d_foot[0] * vel[:, 0],
                              k_foot[1] * (z - fz) - d_foot[1] * vel[:, 1]], axis=1)
            tau[:, 1:] = np.einsum("kji,kj->ki", jac, force)
            return tau.reshape(-1)
        R = data.xmat[self.trunk].reshape(3, 3)
        feet = data.site_xpos[self.foot]
        lifted = self.was_stance & ~stance
        if lifted.any():  # a foothold within MAX_STEP of the feet still on the ground (a foot that lifts off in
            # the air, e.g. on a pitched trunk, would otherwise raise its next swing, and the next)
            support_z = feet[stance, 2].mean() if stance.any() else self.ground.mean()
            self.ground[lifted] = np.clip(feet[lifted, 2], support_z - MAX_STEP, support_z + MAX_STEP)
        self.was_stance = np.array(stance, dtype=bool)
        roll, pitch = _attitude(data.qpos[3:7])
        wx, wy = data.qvel[3], data.qvel[4]  # body-frame angular velocity of the free joint
        v_lat = (R.T @ data.qvel[0:3])[1]
        # abduction: a stance foot follows the turn's lateral sweep, undoing part of the trunk roll; a swinging one
        # lands vertical in the world, stepped sideways into the lateral velocity (Raibert's foot placement)
        leg_len = max(self.height, 0.1)
        abd_des = np.where(stance, abd - STANCE_ROLL * roll, abd - roll + LATERAL_STEP * v_lat / leg_len) + y / leg_len
        tau[:, 0] = kp * (abd_des - q[:, 0]) - kd * qd[:, 0]
        # the wrench, in the heading frame (trunk x on the ground, lateral, vertical); feet relative to the CoM in it
        heading = np.array([R[0, 0], R[1, 0], 0.0])
        heading /= max(np.linalg.norm(heading), 1e-9)
        frame = np.stack([heading, [-heading[1], heading[0], 0.0], [0.0, 0.0, 1.0]], axis=1)
        r = (feet - data.subtree_com[self.trunk]) @ frame
        height = data.xpos[self.trunk][2] - (feet[stance, 2].mean() if stance.any() else spec.foot_radius)
        support = self.sigma if blend >= 1 else 1.0
        f_z = self.mass * (9.81 / support + gains["kz"] * (self.height + 0.01 * wobble[1] - height)
                           - gains["dz"] * data.qvel[2])
        m_x = -gains["k_roll"] * roll - gains["d_roll"] * wx
        m_y = -gains["k_pitch"] * pitch - gains["d_pitch"] * wy
        f_lat = self.mass * (self.speed * self.omega)  # the centripetal force m v omega
        # stance reactions: fore-aft from a Cartesian PD on the sweep (the leg's force on the foot is minus it)
        f_x = -(k_foot[0] * (x - fx) - d_foot[0] * vel[:, 0])
        f = stance_forces(r, stance, np.array([max(f_z, 0.0), m_x, m_y]), f_x, f_lat)
        g = f[:, 2]
        stance_force = np.stack([-f[:, 0] - g * R[2, 0], -g * R[2, 2]], axis=1)  # the leg's: -(f_x, 0) + R^T (0, 0, -g)
        if blend < 1:  # standing: a vertical spring to the stand pose as well, so a foot still in the air after a stop
            # is put down (a force alone extends it; the bound then stood on its front feet and fell at its restart)
            stance_force[:, 1] += k_foot[1] * (z - fz) - d_foot[1] * vel[:, 1]
        tau[:, 0] += np.where(stance, fz * f[:, 1], 0.0)  # the abduction's share: (r x (-f_y e_y))_x = r_z f_y
        # swing: the gait's fore-aft target (plus Raibert's step into the speed error) and a clearance above the last
        # foothold, both in the heading frame (horizontal, vertical), converted to the leg's frame
        speed_error = heading @ data.qvel[0:3] - self.speed
        x_world = x + FORE_AFT_STEP * speed_error
        dz_world = (self.ground + self.swing_lift * np.sin(np.pi * swing_s) - 0.01 * swing_s
                    - data.xpos[self.thigh][:, 2])
        target = x_world[:, None] * heading + dz_world[:, None] * np.array([0.0, 0.0, 1.0])
        x_leg, z_leg = target @ R[:, 0], target @ R[:, 2]
        z_leg = np.clip(z_leg, -0.95 * (spec.thigh_len + spec.calf_len), -0.1)
        swing_force = np.stack([k_foot[0] * (x_leg - fx) - d_foot[0] * vel[:, 0],
                                k_foot[1] * (z_leg - fz) - d_foot[1] * vel[:, 1]], axis=1)
        force = np.where(stance[:, None], stance_force, swing_force)
        tau[:, 1:] = np.einsum("kji,kj->ki", jac, force)
        return tau.reshape(-1)
