"""Loading and identification of the bundled robot library."""

import numpy as np
import pytest

from morphsym.robots import NoSymmetryError, Robot, bundled_names, identify, load_robot

EXPECTED = {"solo": "K4", "bolt": "C2", "a1": "C2", "go1": "C2", "go2": "C2", "anymal_b": "K4", "anymal_c": "K4",
            "hyq": "K4", "talos": "C2", "g1": "C2", "icub": "C2", "atlas": "C2", "baxter": "C2",
            "trifinger": "C3", "mini_cheetah": "C2", "b1": "C2"}


def test_library_lists_at_least_the_required_robots():
    assert set(EXPECTED) | {"ur5"} <= set(bundled_names())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_expected_group(name):
    sym = identify(name)
    assert sym.group.name == EXPECTED[name]
    res = max(max(v) for v in sym.residuals.values())
    assert res <= sym.threshold
    for g in sym.group:  # every element is a signed permutation consistent with its base matrix
        R = sym.base_matrix(g)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.allclose(R[:, 2], [0, 0, 1])  # gravity direction preserved


def test_solo_k4_matches_the_paper():
    sym = load_robot("solo").symmetry
    names = sym.joint_names
    gs = sym.group.index("g_s")
    perm, signs = sym.rep_TqQ.perms[gs], sym.rep_TqQ.signs[gs]
    assert names[perm[names.index("FL_HAA")]] == "FR_HAA" and signs[names.index("FL_HAA")] == -1
    assert names[perm[names.index("HL_KFE")]] == "HR_KFE" and signs[names.index("HL_KFE")] == 1
    assert sym.limb_names == ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
    gt = sym.group.index("g_t")
    assert sym.limb_names[sym.rep_limbs.perms[gt][0]] == "HL_FOOT"
    c2 = identify("solo", subgroup=["g_s"])
    assert c2.group.name == "C2" and c2.group.names == ["e", "g_s"]


def test_atlas_left_right_and_mini_cheetah_limits():
    atlas = identify("atlas")
    pairs = dict(zip(atlas.joint_names, np.array(atlas.joint_names)[atlas.rep_TqQ.perms[1]]))
    assert pairs["l_leg_kny"] == "r_leg_kny" and pairs["back_bkz"] == "back_bkz"
    mc = identify("mini_cheetah")
    reasons = {c["name"]: c["reason"] for c in mc.candidates}
    assert "limits" in reasons["g_t"]  # front/back thigh limits are not mirror images in this URDF


def test_no_symmetry_is_a_clear_error():
    with pytest.raises(NoSymmetryError, match="ur5: no morphological symmetry"):
        identify("ur5", search_q0=False)
    assert identify("ur5", allow_trivial=True, search_q0=False).group.order == 1


def test_robot_helpers_within_limits():
    r = load_robot("a1")
    assert isinstance(r, Robot) and r.floating_base and r.model.nq == 19
    q = r.random_q_js(50, 0)
    lo, hi = r.position_limits
    assert q.shape == (50, 12) and np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    v = r.random_v_js(50, 0)
    assert np.all(np.abs(v) <= r.velocity_limits)
    np.testing.assert_allclose(r.neutral_q(), 0.0)
    h = r.centroidal_momentum(q[:5], v[:5])
    assert h.shape == (5, 6)
    # zero joint velocity and zero base velocity: no momentum
    np.testing.assert_allclose(r.centroidal_momentum(q[:2], np.zeros((2, 12))), 0.0, atol=1e-12)
    # base velocity adds m * v to the linear momentum
    base_q = np.r_[0, 0, 0, 0, 0, 0, 1.0]
    base_v = np.r_[1.0, 0, 0, 0, 0, 0]
    hb = r.centroidal_momentum(q[0], np.zeros(12), base=(base_q, base_v))
    mass = sum(Y.mass for Y in r.model.inertias)
    np.testing.assert_allclose(hb[:3], [mass, 0, 0], rtol=1e-9)


def test_trifinger_is_fixed_base_without_meshes():
    r = load_robot("trifinger")
    assert not r.floating_base and len(r.joint_names) == 9
    assert r.urdf_path.exists() and "mesh" not in r.urdf_path.read_text()


def test_bad_inputs(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_robot(tmp_path / "missing.urdf")
    with pytest.raises(ValueError, match="unknown robot 'nosuchbot'"):
        load_robot("nosuchbot")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match="cannot parse URDF"):
        load_robot(bad)
    notxml = tmp_path / "junk.urdf"
    notxml.write_text("hello")
    with pytest.raises(ValueError, match="not a URDF"):
        load_robot(notxml)


def test_a_file_of_another_format_and_an_unknown_name_say_urdf_or_mjcf(tmp_path):
    """Both formats load by path, so both refusals name both (an SDF file, a misspelled bundled name)."""
    sdf = tmp_path / "robot.sdf"
    sdf.write_text('<sdf version="1.6"><model name="x"/></sdf>')
    with pytest.raises(ValueError, match=r"not a URDF .* nor an MJCF"):
        load_robot(sdf)
    with pytest.raises(ValueError, match=r"unknown robot 'sollo'.*URDF or MJCF file"):
        load_robot("sollo")


def test_threshold_and_closure_consistency():
    """A generator is only added when every element of the closure stays under the threshold."""
    full = identify("hyq")
    res = {g: max(full.residuals[k][full.group.index(g)] for k in full.residuals) for g in ("g_s", "g_t", "g_r")}
    assert max(res.values()) < full.threshold
    with pytest.raises(NoSymmetryError, match="threshold"):
        identify("hyq", threshold=min(res.values()) / 2)
    if res["g_r"] > max(res["g_s"], res["g_t"]):
        mid = identify("hyq", threshold=(max(res["g_s"], res["g_t"]) + res["g_r"]) / 2)
        assert mid.group.order == 2
        assert any("closure" in c["reason"] for c in mid.candidates)


def test_joint_limits_reject_front_back_reflection_of_a1():
    """A1's knees all bend backwards: the front/back mirror keeps the dynamics but leaves the joint limits."""
    assert identify("a1").group.name == "C2"
    loose = identify("a1", check_limits=False)
    assert loose.group.name == "K4" and max(max(v) for v in loose.residuals.values()) < loose.threshold


def test_generated_trifinger_matches_the_packaged_one(tmp_path):
    from morphsym.robots.library import DATA_DIR, build_trifinger_urdf

    text = build_trifinger_urdf(tmp_path / "tri.urdf")
    assert (tmp_path / "tri.urdf").read_text() == text == (DATA_DIR / "trifinger" / "trifinger.urdf").read_text()
    assert identify(load_robot(tmp_path / "tri.urdf", floating_base=False)).group.name == "C3"


# The robots the reference implementation (morpho-symm 0.1.10) configures beyond the ones above, with its group.
# Bundled here: those example-robot-data ships as URDF (b1, ur3, ur10). Not bundled (docs/robots.md says why):
# aliengo, iiwa, ergocub, upkie (no model offline), cassie (SDF with closed loops only).
REFERENCE_EXTRA = {"aliengo": "C2", "b1": "C2", "cassie": "C2", "ergocub": "C2", "iiwa": "C2", "upkie": "C2",
                   "ur3": "C2", "ur10": "C2"}
NOT_BUNDLED = {"aliengo", "cassie", "ergocub", "iiwa", "upkie"}


def test_reference_extra_robots_bundled_or_listed():
    from pathlib import Path

    names = set(bundled_names())
    assert set(REFERENCE_EXTRA) - NOT_BUNDLED <= names and not (NOT_BUNDLED & names)
    text = (Path(__file__).resolve().parents[1] / "docs" / "robots.md").read_text()
    for name in NOT_BUNDLED:  # each one listed with its reason
        assert f"| {name} |" in text


def test_b1_is_c2_and_k4_without_joint_limits():
    """B1 (a larger A1): the front/back mirror keeps the dynamics but not the thigh limits, as on A1."""
    sym = identify("b1")
    assert sym.group.name == "C2" and sym.floating_base and len(sym.joint_names) == 12
    assert "limits" in {c["name"]: c["reason"] for c in sym.candidates}["g_t"]
    assert identify("b1", check_limits=False).group.name == "K4"


@pytest.mark.parametrize("name", ["ur3", "ur10"])
def test_ur3_ur10_have_no_symmetry_at_the_zero_configuration(name):
    """The reference's C2 for UR arms is about its q_zero; at q = 0 the arm is not mirror-symmetric, and the
    reference-configuration search finds the C2 at a coplanar configuration (verified on the dynamics)."""
    r = load_robot(name)
    assert not r.floating_base and len(r.joint_names) == 6
    with pytest.raises(NoSymmetryError, match=f"{name}: no morphological symmetry"):
        identify(name, search_q0=False)
    sym = identify(name)
    assert sym.group.name == REFERENCE_EXTRA[name] and sym.reference.startswith("coplanar")
    assert max(max(v) for v in sym.residuals.values()) < 1e-6
