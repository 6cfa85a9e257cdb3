"""Stand and stop/start bouts, and the speed variation of a recording (the balance controller's recordings).

A real recording is driven by a person with a joystick: the robot stands with four feet down at the start and
between gait bouts, starts and stops, and its speed changes within a bout. :class:`GaitSchedule` gives, at a
recorded time ``t``, the gait's amplitude ``a(t)`` in [0, 1] (0: standing; the stride and the swing clearance are
scaled by it, so a start is stepping in place that grows into the gait, and a stop the reverse) and the speed
factor ``k(t)``, a smooth random variation of the speed that the simulator shares between the cadence and the
stride (each times ``sqrt(k)``, as an animal or a legged robot steps both faster and longer when it speeds up):

    a(t) = sum over gait bouts [t0, t1] of  ramp(t - t0) ramp(t1 - t),  ramp(s) = (1 - cos(pi clip(s / RAMP, 0, 1))) / 2
    k(t) = 1 + SPEED_VARIATION sum_i c_i sin(2 pi f_i t + phi_i),   sum_i |c_i| = 1

The bouts (a stand of :data:`STAND_BOUT` seconds, then gait bouts of :data:`GAIT_BOUT` seconds separated by
stands) and the speed's sinusoids are drawn from the recording's seed only, so the mirror world has the same
schedule (the schedule is a scalar for all legs: mirror-invariant).
"""

from __future__ import annotations

import numpy as np

__all__ = ["GaitSchedule", "STAND_BOUT", "GAIT_BOUT", "RAMP", "SPEED_VARIATION"]

#: seconds standing (four feet down, or the legs still in the air) at the start and between gait bouts (uniform)
STAND_BOUT = (1.0, 2.0)
#: seconds of gait between two stands (uniform)
GAIT_BOUT = (5.0, 9.0)
#: seconds from standing to the full gait at a start (and back at a stop)
RAMP = 1.0
#: largest relative change of the speed within a gait bout
SPEED_VARIATION = 0.3
#: the speed's variation: this many sinusoids with frequencies (Hz) drawn uniformly in SPEED_HZ
SPEED_TERMS = 3
SPEED_HZ = (0.05, 0.3)


class GaitSchedule:
    """Amplitude and speed factor of a recording's gait over ``duration`` seconds, drawn from ``seed``.

    The same schedule serves a trunk held in the air: its "stand" is the legs held still at the standing pose.
    """

    def __init__(self, seed: int, duration: float):
        rng = np.random.default_rng([int(seed), 29])
        bouts, t = [], float(rng.uniform(*STAND_BOUT))
        while t < duration:
            length = float(rng.uniform(*GAIT_BOUT))
            bouts.append((t, t + length))
            t += length + float(rng.uniform(*STAND_BOUT))
        self.bouts = tuple(bouts)
        c = rng.uniform(-1.0, 1.0, SPEED_TERMS)
        self.speed_coef = c / np.sum(np.abs(c))
        self.speed_hz = rng.uniform(*SPEED_HZ, SPEED_TERMS)
        self.speed_phase = rng.uniform(0.0, 2 * np.pi, SPEED_TERMS)

    def amplitude(self, t: float) -> float:
        """``a(t)``: 0 standing, 1 the full gait, a raised-cosine ramp of :data:`RAMP` seconds at a start and a stop."""
        for t0, t1 in self.bouts:
            if t0 < t < t1:
                return _ramp(t - t0) * _ramp(t1 - t)
        return 0.0

    def speed(self, t: float) -> float:
        """``k(t)``: the speed's factor, within ``1 +- SPEED_VARIATION``."""
        return float(1.0 + SPEED_VARIATION * np.sum(self.speed_coef * np.sin(2 * np.pi * self.speed_hz * t
                                                                              + self.speed_phase)))


def _ramp(s: float) -> float:
    return float(0.5 - 0.5 * np.cos(np.pi * min(1.0, max(0.0, s / RAMP))))
