"""Stand and stop/start bouts and the speed variation of the balance controller's recordings (the joystick of a real
recording): the schedule's shape, and a simulated recording that stands with four feet down, starts and stops."""

from dataclasses import replace

import numpy as np

import morphsym.experiments.contact.sim as sim
from morphsym.experiments.contact import bouts
from morphsym.experiments.contact.bouts import GaitSchedule


def test_the_schedule_starts_standing_ramps_and_stays_in_range():
    s = GaitSchedule(seed=3, duration=30.0)
    t = np.arange(-1.0, 30.0, 0.002)
    a = np.array([s.amplitude(x) for x in t])
    k = np.array([s.speed(x) for x in t])
    t0, t1 = s.bouts[0]
    assert bouts.STAND_BOUT[0] <= t0 <= bouts.STAND_BOUT[1]  # the recording starts standing
    assert np.all(a[t <= t0] == 0) and np.all((a >= 0) & (a <= 1))
    assert np.all(a[(t > t0 + bouts.RAMP) & (t < t1 - bouts.RAMP)] == 1)
    assert len(s.bouts) >= 3  # stops and starts within 30 s
    for (_, stop), (start, _) in zip(s.bouts, s.bouts[1:]):  # a stand between two bouts
        assert bouts.STAND_BOUT[0] <= start - stop <= bouts.STAND_BOUT[1]
        assert np.all(a[(t >= stop) & (t <= start)] == 0)
    for lo, hi in s.bouts:
        assert bouts.GAIT_BOUT[0] <= hi - lo <= bouts.GAIT_BOUT[1]
    # a smooth ramp: the raised cosine moves at most pi / (2 RAMP) per second
    assert np.max(np.abs(np.diff(a))) <= np.pi / (2 * bouts.RAMP) * 0.002 + 1e-12
    assert np.all(np.abs(k - 1) <= bouts.SPEED_VARIATION + 1e-12) and np.ptp(k) > 0.2 * bouts.SPEED_VARIATION
    again = GaitSchedule(seed=3, duration=30.0)  # drawn from the seed only (the mirror world shares it)
    assert again.bouts == s.bouts and again.speed(7.3) == s.speed(7.3)


def test_a_balanced_recording_stands_on_four_feet_then_walks_and_stops():
    """A trot under the balance controller: standing samples (the schedule's amplitude 0) are state 15 (four
    static contacts) with the joints still; the gait bout holds the trot's diagonal states; the stop stands again."""
    cfg = sim.SimRecordingConfig("t", "trot", friction=0.9, frequency=2.2, stride=0.1, seed=5, duration=8.5)
    s = GaitSchedule(cfg.seed, cfg.duration)
    assert len(s.bouts) == 1  # the recording ends in the stand after its first bout
    (t0, t1), = s.bouts
    assert t1 + 1.0 < cfg.duration
    rec = sim.simulate_recording(cfg, controller="balance")
    t = np.arange(len(rec)) / sim.RECORD_HZ
    y = rec.labels
    first, after_stop = t < t0, t > t1 + 0.3
    assert np.all(y[first] == 15) and np.mean(y[after_stop] == 15) > 0.95
    qd = rec.features[:, 12:24]
    assert np.abs(qd[first]).std() < 0.2  # the joints still (qd noise 0.05 rad/s)
    gait = (t > t0 + 1.0) & (t < t1 - 1.0)
    assert np.mean(np.isin(y[gait], (6, 9))) > 0.6 and np.mean(y[gait] == 15) < 0.2
    assert rec.meta["falls"] == 0
    standing = np.array([s.amplitude(x) for x in t]) <= 0  # (the sample's command is 2 ms older: a sample or two)
    assert abs(rec.meta["standing"] - standing.mean()) < 3 / len(t)


def test_the_joint_pd_recordings_keep_running_their_gait():
    """The joint-PD controller's data (the earlier default) is not scheduled: no stand after its start."""
    cfg = sim.SimRecordingConfig("t", "trot", friction=0.9, frequency=2.2, stride=0.1, seed=5, duration=3.0)
    rec = sim.simulate_recording(cfg, controller="joint_pd")
    assert rec.meta["standing"] == 0.0
    assert np.mean(rec.labels[: sim.RECORD_HZ] == 15) < 0.2
    balanced = sim.simulate_recording(replace(cfg, duration=1.0), controller="balance")
    assert balanced.meta["standing"] == 1.0  # the schedule's first stand is at least a second long
    in_air = sim.simulate_recording(replace(cfg, duration=1.0, air=True), controller="balance")
    assert in_air.meta["standing"] == 1.0 and np.all(in_air.labels == 0)  # legs held still, touching nothing
    assert np.abs(in_air.features[:, 12:24]).std() < 0.2
