"""Hand-built quadruped symmetries (no URDF needed) for examples, benchmarks and tests.

Both have 4 legs x (hip abduction/adduction, hip flexion, knee) joints, leg-major. A sagittal reflection
(x, y, z) -> (x, -y, z) swaps left and right legs and flips the sign of the abduction joints; a transversal
reflection (x, y, z) -> (-x, y, z) swaps front and hind legs and flips the flexion and knee joints.
"""

from __future__ import annotations

import numpy as np

from ..groups import cyclic, klein4
from ..reps import signed_perm
from ..robots.symmetry import RobotSymmetry

__all__ = ["mini_cheetah_like_symmetry", "solo_like_symmetry"]

_SAGITTAL_SIGNS = (-1, 1, 1)
_TRANSVERSAL_SIGNS = (1, -1, -1)


def _leg_action(leg_perm, joint_signs, n_per_leg=3):
    perm = np.concatenate([np.arange(n_per_leg) + n_per_leg * p for p in leg_perm])
    return perm, np.tile(joint_signs, len(leg_perm))


def mini_cheetah_like_symmetry(q0=None) -> RobotSymmetry:
    """C2 sagittal symmetry with legs RF, LF, RH, LH (the contact experiment's order, supp. E.4)."""
    G = cyclic(2)
    s = G.elements[1]
    legs = ["RF", "LF", "RH", "LH"]
    swap = [1, 0, 3, 2]
    rep_Q = signed_perm(G, {s: _leg_action(swap, _SAGITTAL_SIGNS)}, name="Q_J")
    rep_T = signed_perm(G, {s: _leg_action(swap, _SAGITTAL_SIGNS)}, name="TqQ_J")
    rep_E3 = signed_perm(G, {s: (np.arange(3), np.array([1, -1, 1]))}, name="E3")
    rep_limbs = signed_perm(G, {s: np.array(swap)}, name="limbs")
    joints = [f"{leg}_{j}" for leg in legs for j in ("hip", "thigh", "calf")]
    return RobotSymmetry("mini_cheetah_like", G, joints, rep_Q, rep_T, rep_E3,
                         np.zeros(12) if q0 is None else q0, True, [f"{leg}_foot" for leg in legs], rep_limbs)


def solo_like_symmetry(q0=None) -> RobotSymmetry:
    """K4 = {e, a (sagittal), b (transversal), ab (180 deg about z)} with legs LF, RF, LH, RH."""
    G = klein4()
    a, b = G.element("a"), G.element("b")
    legs = ["LF", "RF", "LH", "RH"]
    lr, fh = [1, 0, 3, 2], [2, 3, 0, 1]
    imgs_q = {a: _leg_action(lr, _SAGITTAL_SIGNS), b: _leg_action(fh, _TRANSVERSAL_SIGNS)}
    rep_Q = signed_perm(G, imgs_q, name="Q_J")
    rep_T = signed_perm(G, imgs_q, name="TqQ_J")
    rep_E3 = signed_perm(G, {a: (np.arange(3), np.array([1, -1, 1])), b: (np.arange(3), np.array([-1, 1, 1]))},
                         name="E3")
    rep_limbs = signed_perm(G, {a: np.array(lr), b: np.array(fh)}, name="limbs")
    joints = [f"{leg}_{j}" for leg in legs for j in ("HAA", "HFE", "KFE")]
    return RobotSymmetry("solo_like", G, joints, rep_Q, rep_T, rep_E3,
                         np.zeros(12) if q0 is None else q0, True, [f"{leg}_FOOT" for leg in legs], rep_limbs)
