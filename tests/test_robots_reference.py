"""Reference configurations: the q0 search (zero, mid-range, coplanar) and kinetic-only elements."""

import numpy as np
import pytest

from morphsym.robots import identify, load_robot, verify
from morphsym.robots.identification import reference_configurations, reference_geometry


def test_ur5_c2_found_by_the_reference_configuration_search():
    """The reference implementation configures the UR5 as C2 about q_zero = (pi/2, -pi/2, 0, -pi/2, 0, 0): every
    joint origin in one vertical plane. The search finds such a configuration without a hand-given q0."""
    sym = identify("ur5")
    assert sym.group.name == "C2" and sym.reference.startswith("coplanar")
    robot = load_robot("ur5")

    geo = reference_geometry(robot, sym.q0)
    R = sym.base_matrix(sym.group.names[1])
    np.testing.assert_allclose(geo.pos @ R.T, geo.pos, atol=1e-3)  # the arm lies in the mirror plane
    assert max(max(v) for v in sym.residuals.values()) < 1e-9  # verified on the dynamics
    ref = identify("ur5", q0=np.array([np.pi / 2, -np.pi / 2, 0, -np.pi / 2, 0, 0]))
    assert ref.group.name == "C2" and ref.reference == "given"


def test_reference_candidates_are_distinct_and_start_at_zero():
    refs = reference_configurations(load_robot("ur5"))
    assert refs[0][0] == "zero" and not refs[0][1].any()
    assert len({tuple(np.round(q, 9)) for _, q in refs}) == len(refs)
    lo, hi = load_robot("ur5").position_limits
    assert all(np.all((q >= lo - 1e-9) & (q <= hi + 1e-9)) for _, q in refs)  # within the joint limits


def test_solo_frontal_element_is_kinetic_only_and_builds_the_order_8_group():
    """The reference implementation's DH2 "frontal" element (identity permutation, all signs -1) is the mirror
    z -> -z: a kinetic-energy symmetry with the legs horizontal (front legs forward, hind legs backward, so that
    g_s and g_t act the same about that configuration), broken by gravity."""
    sym = identify("solo")
    assert sym.group.name == "K4" and sym.reference == "zero"  # the default group is unchanged
    (gh,) = [k for k in sym.kinetic_only if k["name"] == "g_h"]
    assert gh["reference"] == "coplanar g_h" and max(gh["residuals"].values()) <= sym.threshold
    names = sym.joint_names
    q = np.array(gh["q0"])
    assert q[names.index("FL_HFE")] == pytest.approx(np.pi / 2)
    assert q[names.index("HL_HFE")] == pytest.approx(-np.pi / 2)
    full = identify("solo", include_kinetic=True)
    assert len(full.group) == 8 and {"g_h", "g_s", "g_t", "g_r", "g_i"} <= set(full.group.names)
    np.testing.assert_allclose(full.q0, q)
    a = full.group.index("g_h")
    assert np.array_equal(full.rep_TqQ.perms[a], np.arange(12)) and np.all(full.rep_TqQ.signs[a] == -1)
    for g in ("g_s", "g_t"):  # the same linear action as in the default group, about an invariant q0
        np.testing.assert_allclose(full.act_q(g, full.q0), full.q0, atol=1e-12)
    v = verify("solo", full, n=8)
    assert v.ok and v.max_residuals["mass_matrix"] < sym.threshold


def test_mini_cheetah_vertical_flip_is_kinetic_only():
    sym = identify("mini_cheetah")
    assert sym.group.name == "C2"
    kin = {k["name"]: k for k in sym.kinetic_only}
    assert "g_h" in kin and max(kin["g_h"]["residuals"].values()) < 1e-9
    full = identify("mini_cheetah", include_kinetic=True)
    assert len(full.group) == 4 and "g_h" in full.group.names and not all(
        np.allclose(full.base_matrix(g)[:, 2], [0, 0, 1]) for g in full.group)


def test_cli_kinetic_flag_and_kinetic_report(capsys):
    import json

    from morphsym.cli.main import main

    assert main(["identify", "solo"]) == 0
    out = capsys.readouterr().out
    assert "g_h (residual" in out and "at the coplanar g_h configuration --q0 " in out and "--kinetic builds" in out
    assert main(["identify", "solo", "--kinetic", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["order"] == 8
