"""The C2 reps of the contact data against the robot's stated facts, the paper's supp. table 3 and the lcm sample."""

from pathlib import Path

import numpy as np
import pytest

from morphsym.experiments.contact.symmetry import contact_symmetry, state_bits, state_index

# shared/ lies beside the repository (CI: beside the clone); fall back to the development machine's copy
LCM = next((p for p in (Path(__file__).resolve().parents[2] / "shared/data/umich_contact/lcm_sample",
                        Path("/work/shared/data/umich_contact/lcm_sample")) if p.is_dir()),
           Path("/work/shared/data/umich_contact/lcm_sample"))
# Paper supp. table 3: column g.y for y = 0..15 (legs RF, LF, RH, LH; y = 8 RF + 4 LF + 2 RH + LH)
TABLE3_GY = [0, 2, 1, 3, 8, 10, 9, 11, 4, 6, 5, 7, 12, 14, 13, 15]


def _expected_x_action():
    """The stated facts: legs RF<->LF, RH<->LH; q/qd signs (-1,1,1) per leg; acc (1,-1,1); omega (-1,1,-1);
    p, v (1,-1,1) per foot with the swap."""
    leg_swap = [1, 0, 3, 2]
    perm, signs = [], []
    for _ in ("q", "qd"):
        perm += [3 * leg_swap[k // 3] + k % 3 for k in range(12)]
        signs += [-1, 1, 1] * 4
    perm += [0, 1, 2]
    signs += [1, -1, 1]
    perm += [0, 1, 2]
    signs += [-1, 1, -1]
    for _ in ("p", "v"):
        perm += [3 * leg_swap[k // 3] + k % 3 for k in range(12)]
        signs += [1, -1, 1] * 4
    offsets = [0] * 12 + [12] * 12 + [24] * 3 + [27] * 3 + [30] * 12 + [42] * 12
    return np.array(perm) + np.array(offsets), np.array(signs)


@pytest.fixture(scope="module")
def sym():
    return contact_symmetry("mini_cheetah")


def test_group_is_c2(sym):
    assert len(sym.group) == 2
    assert sym.rep_x.dim == 54 and sym.rep_y.dim == 16 and sym.rep_y.is_permutation


def test_input_rep_matches_stated_facts(sym):
    perm, signs = _expected_x_action()
    x = np.random.default_rng(0).normal(size=54)
    expected = signs * x[perm]
    np.testing.assert_array_equal(sym.rep_x.apply(1, x), expected)
    np.testing.assert_array_equal(sym.rep_x.apply(0, x), x)


def test_label_permutation_is_table3(sym):
    lm = sym.label_map()
    assert lm[0].tolist() == list(range(16))
    assert lm[1].tolist() == TABLE3_GY
    # one-hot consistency: rho_y(g) e_y = e_{g.y}
    for y in range(16):
        e = np.eye(16)[y]
        assert np.argmax(sym.rep_y.apply(1, e)) == TABLE3_GY[y]
    # and it is the leg swap on the bits: g.c = (LF, RF, LH, RH)
    bits = state_bits(np.arange(16))
    assert state_index(bits[:, [1, 0, 3, 2]]).tolist() == TABLE3_GY


def test_legs_come_from_the_identified_robot(sym):
    # the identified Mini-Cheetah's sagittal element swaps RF<->LF and RH<->LH in the data's leg order
    assert sym.rep_legs.perms[1].tolist() == [1, 0, 3, 2]
    assert sym.source.startswith("robot=morphsym.robots")
    with pytest.raises(ValueError, match="cannot find a unique joint named FR_hip"):
        contact_symmetry("ur5")  # a C2 arm (at its coplanar reference configuration) without the data's legs


@pytest.mark.skipif(not (LCM / "test_lcm.npy").is_file(), reason="lcm sample not available")
def test_signs_on_real_lcm_sample(sym):
    """The robot stands/trots nearly symmetrically: the mirrored window's posture matches the original's.

    Time means of q (joint posture) and p (feet positions) are reflection-invariant within a few cm / 0.1 rad;
    a wrong sign on abduction, hip or knee or on a foot coordinate breaks this by far more.
    """
    x = np.load(LCM / "test_lcm.npy")
    xm = sym.rep_x.apply(1, x)
    q, p = slice(0, 12), slice(30, 42)
    assert np.abs(xm[:, q].mean(0) - x[:, q].mean(0)).max() < 0.15
    assert np.abs(xm[:, p].mean(0) - x[:, p].mean(0)).max() < 0.03
    # gravity (imu_acc z) is unchanged, the mirrored right feet are on the right (y < 0)
    np.testing.assert_allclose(xm[:, 26], x[:, 26])
    assert np.all(xm[:, [31, 37]] < 0) and np.all(xm[:, [34, 40]] > 0)
    # an action with the hip sign flipped would not be a symmetry of this posture
    wrong = xm.copy()
    wrong[:, 1:12:3] *= -1
    assert np.abs(wrong[:, q].mean(0) - x[:, q].mean(0)).max() > 1.0
    # labels transform with the table: the trot pair (LF, RH) = 6 maps to (RF, LH) = 9
    c = np.load(LCM / "test_label_lcm.npy")
    y = state_index(c)
    assert set(np.unique(y)) <= set(range(16))
    assert sym.label_map()[1][6] == 9


def test_sim_model_identified_as_mirror_symmetric(tmp_path):
    from morphsym.experiments.contact.sim import sim_symmetry

    s = sim_symmetry(tmp_path)
    perm, signs = _expected_x_action()
    x = np.random.default_rng(1).normal(size=54)
    np.testing.assert_array_equal(s.rep_x.apply(1, x), signs * x[perm])
    assert s.label_map()[1].tolist() == TABLE3_GY
