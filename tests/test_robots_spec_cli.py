"""Symmetry spec files and the `morphsym identify` / `morphsym robots` commands."""

import json
import re

import numpy as np
import pytest
import yaml

from morphsym.cli.main import main
from morphsym.robots import SymmetryError, identify, load_robot
from morphsym.robots.spec import SpecError, load_spec, save_spec


@pytest.fixture(scope="module")
def solo_sym():
    return identify("solo")


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_spec_round_trip(solo_sym, tmp_path, suffix):
    path = save_spec(solo_sym, tmp_path / f"solo{suffix}", robot_ref="solo")
    loaded = load_spec(path)
    assert loaded.group.name == "K4" and loaded.group.names == solo_sym.group.names
    np.testing.assert_array_equal(loaded.rep_TqQ.perms, solo_sym.rep_TqQ.perms)
    np.testing.assert_array_equal(loaded.rep_TqQ.signs, solo_sym.rep_TqQ.signs)
    np.testing.assert_allclose(loaded.rep_E3.matrices(), solo_sym.rep_E3.matrices())
    assert np.array_equal(loaded.group.table, solo_sym.group.table)


def _edit(path, fn):
    d = yaml.safe_load(path.read_text())
    fn(d)
    path.write_text(yaml.safe_dump(d))
    return path


def test_wrong_sign_is_rejected_naming_element_and_joints(solo_sym, tmp_path):
    p = save_spec(solo_sym.subgroup(["g_s"]), tmp_path / "c2.yaml", robot_ref="solo")

    def flip(d):
        for i in (2, 5):  # FL_KFE and FR_KFE (kept a valid C2 action)
            d["elements"][1]["joint_signs"][i] *= -1
    _edit(p, flip)
    with pytest.raises(SymmetryError) as info:
        load_spec(p)
    lines = str(info.value).splitlines()  # a one-line summary, then one clause per line
    assert "'g_s'" in lines[0] and "FL_KFE" not in lines[0]
    assert [ln.strip() for ln in lines[1:]] == [f"element 'g_s': joint {j} has sign -1 but the kinematic tree gives +1"
                                                for j in ("FL_KFE", "FR_KFE")]


def test_wrong_permutation_is_rejected(solo_sym, tmp_path):
    p = save_spec(solo_sym.subgroup(["g_s"]), tmp_path / "c2p.yaml", robot_ref="solo")

    def swap(d):  # pair the hip joints FL <-> HR and FR <-> HL instead of FL <-> FR, HL <-> HR (a valid involution)
        perm = d["elements"][1]["joint_perm"]
        perm[0], perm[9], perm[3], perm[6] = 9, 0, 6, 3
    _edit(p, swap)
    with pytest.raises(SymmetryError, match=r"'g_s'.*FL_HAA takes HR_HAA"):
        load_spec(p)


def test_malformed_specs(solo_sym, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: solo\nelements: [unclosed\n")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(bad)
    p = save_spec(solo_sym, tmp_path / "s.yaml", robot_ref="solo")
    _edit(p, lambda d: d["elements"].pop())
    with pytest.raises(SpecError, match="do not form a group|order"):
        load_spec(p)
    p2 = save_spec(solo_sym, tmp_path / "s2.yaml", robot_ref="solo")
    _edit(p2, lambda d: d["elements"][1]["joint_perm"].pop())
    with pytest.raises(SpecError, match="12 entries"):
        load_spec(p2)
    with pytest.raises(FileNotFoundError):
        load_spec(tmp_path / "nope.yaml")
    with pytest.raises(SpecError, match="joints do not match"):
        load_spec(save_spec(solo_sym, tmp_path / "s3.yaml", robot_ref="solo"), load_robot("a1"))


def test_cli_json_contract(capsys):
    assert main(["identify", "solo", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["robot", "joints", "group", "order", "elements", "residuals", "tolerances",
                         "rejected_candidates", "floating_base", "q0", "reference", "element_residuals", "approximate",
                         "up_axis"]
    assert out["floating_base"] is True and out["q0"] == [0.0] * 12 and out["reference"] == "zero"
    assert out["approximate"] == [] and set(out["tolerances"]) >= {"match", "exactness", "include_approximate"}
    # per element, in the order of "elements"; their max is "residuals"
    assert all(len(v) == 4 for v in out["element_residuals"].values())
    assert {k: max(v) for k, v in out["element_residuals"].items()} == out["residuals"]
    assert out["tolerances"]["threshold"] == 0.2 and out["tolerances"]["samples"] == 16
    assert {c["name"] for c in out["rejected_candidates"]} >= {"g_h", "g_r90"}  # not in K4, each with a reason
    assert all(c["reason"] for c in out["rejected_candidates"])
    assert out["group"] == "K4" and out["order"] == 4 and len(out["elements"]) == 4
    assert set(out["elements"][0]) == {"name", "joint_perm", "joint_signs", "base_matrix"}
    assert set(out["residuals"]) == {"centroidal_momentum", "mass_matrix"}
    # meaning: (g.q)[i] = joint_signs[i] * q[joint_perm[i]]
    sym = identify("solo")
    q = np.arange(1.0, 13.0)
    for e in out["elements"]:
        np.testing.assert_allclose(np.array(e["joint_signs"]) * q[e["joint_perm"]], sym.act_q(e["name"], q))


def test_cli_summary_save_and_spec(tmp_path, capsys):
    spec = tmp_path / "solo.yaml"
    assert main(["identify", "solo", "--save", str(spec)]) == 0
    text = capsys.readouterr().out
    assert "group K4" in text and "Cayley table" in text and "FR_HAA -> FL_HAA (-1)" in text
    assert "residuals" in text and spec.exists()
    assert main(["identify", "solo", "--spec", str(spec), "--json", "--subgroup", "g_s"]) == 0
    assert json.loads(capsys.readouterr().out)["order"] == 2
    assert main(["identify", "solo", "--spec", str(spec)]) == 0  # the text output says what --spec did
    assert f"verified the spec {spec} on the dynamics: every element's residual within the threshold 0.2" \
        in capsys.readouterr().out
    assert main(["identify", "atlas", "--symmetrize", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["residuals"]
    assert res["mass_matrix"] < 1e-9 and res["centroidal_momentum"] < 1e-9


@pytest.mark.parametrize("args, message", [
    (["identify", "/nonexistent/robot.urdf"], "not found"),
    (["identify", "nosuchbot"], "unknown robot"),
    (["identify", "solo", "--subgroup", "g_x"], "no element named 'g_x'"),
    # a missing spec of either format: it was reported as a missing "MorphoSymm robot config"
    (["identify", "solo", "--spec", "/nonexistent/solo.yaml"], "symmetry spec not found: /nonexistent/solo.yaml"),
])
def test_cli_bad_input_one_line(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error:") and message in err and "Traceback" not in err


def test_cli_malformed_urdf_and_wrong_spec(tmp_path, capsys, solo_sym):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='b'><joint name='j' type='revolute'><parent link='x'/></joint></robot>")
    assert main(["identify", str(bad)]) == 2
    assert "broken.urdf" in capsys.readouterr().err
    p = save_spec(solo_sym.subgroup(["g_s"]), tmp_path / "w.yaml", robot_ref="solo")
    _edit(p, lambda d: d["elements"][1]["joint_signs"].__setitem__(0, 1) or
          d["elements"][1]["joint_signs"].__setitem__(3, 1))
    assert main(["identify", "solo", "--spec", str(p)]) == 2
    err = capsys.readouterr().err
    assert "'g_s'" in err and "FL_HAA" in err


def test_cli_robots_lists_library(capsys):
    assert main(["robots", "--no-identify", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = {r["name"] for r in rows}
    assert {"solo", "atlas", "trifinger", "mini_cheetah"} <= names
    assert all("error" not in r for r in rows)


def test_cli_q0_offset(tmp_path, capsys):
    from morphsym.robots import synthetic

    urdf = synthetic.write(synthetic.biped(knee_offset=0.3), tmp_path / "offset.urdf")
    assert main(["identify", str(urdf), "--no-q0-search", "--require-symmetry"]) == 1
    out, err = capsys.readouterr()
    assert "group C1" in out and "no morphological symmetry found" in out
    assert "matches the kinematic tree at the mid-range configuration: try `--q0 " in out
    assert "no morphological symmetry found" in err and "--require-symmetry" in err
    assert main(["identify", str(urdf)]) == 0  # the reference-configuration search finds it
    assert "reference configuration: mid-range (--q0 " in capsys.readouterr().out
    assert main(["identify", str(urdf), "--q0", "0,0,0,0,0,0.3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["group"] == "C2" and out["q0"] == [0, 0, 0, 0, 0, 0.3] and out["reference"] == "given"  # echoed
    assert main(["identify", str(urdf), "--q0", "0,1"]) == 2
    assert "q0 must have" in capsys.readouterr().err


def test_cli_json_carries_the_searched_q0_and_the_base(capsys):
    """The action is affine about q0: `identify ur5 --json` gives the searched q0 the text prints as --q0."""
    assert main(["identify", "ur5"]) == 0
    text = capsys.readouterr().out
    printed = re.search(r"reference configuration: coplanar g_s \(--q0 ([^)]*)\)", text).group(1)
    assert main(["identify", "ur5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == "coplanar g_s" and out["floating_base"] is False
    np.testing.assert_allclose(out["q0"], [float(x) for x in printed.split(",")], atol=1e-5)
    sym = identify("ur5")
    np.testing.assert_array_equal(out["q0"], sym.q0)


def test_json_output_is_a_spec_and_its_base_is_checked(tmp_path, capsys):
    """`identify --json` output loads as a spec (new keys informative); a spec of the other base is refused."""
    from morphsym.robots import synthetic

    urdf = synthetic.write(synthetic.biped(), tmp_path / "biped.urdf")
    assert main(["identify", str(urdf), "--json"]) == 0
    spec = tmp_path / "biped.json"
    spec.write_text(capsys.readouterr().out)
    assert main(["identify", str(urdf), "--spec", str(spec)]) == 0
    capsys.readouterr()
    assert main(["identify", str(urdf), "--spec", str(spec), "--fixed-base"]) == 2
    err = capsys.readouterr().err
    assert "floating_base: true but synthetic_biped is loaded with a fixed base" in err and "--floating-base" in err
    # a saved spec of a fixed-base identification loads its robot with a fixed base again
    fixed = identify(load_robot(urdf, floating_base=False))
    p = save_spec(fixed, tmp_path / "fixed.yaml")
    assert yaml.safe_load(p.read_text())["floating_base"] is False
    assert load_spec(p).floating_base is False


def test_wrong_base_matrix_is_rejected(tmp_path):
    p = save_spec(identify("atlas"), tmp_path / "atlas.yaml", robot_ref="atlas")
    _edit(p, lambda d: d["elements"][1].__setitem__("base_matrix", [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(SymmetryError) as info:
        load_spec(p)
    lines = str(info.value).splitlines()
    assert "'g_s'" in lines[0] and "not a symmetry of atlas" in lines[0]
    assert any(ln.strip().startswith("element 'g_s': failing joints: ") for ln in lines[1:])
    assert any("no kinematic-tree symmetry" in ln for ln in lines[1:])


def test_cli_bench_identify_prints_times(capsys):
    assert main(["bench", "identify", "bolt", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    # the figures are printed; whether the target is met is the benchmark's report, never a unit-test assertion
    assert "bolt" in out and "C2" in out and re.search(r"slowest load \+ identify: [0-9.]+ s \(target < 5 s: ", out)


def test_spec_of_a_urdf_path_loads_back(tmp_path, capsys):
    from morphsym.robots import synthetic

    urdf = synthetic.write(synthetic.quadruped(), tmp_path / "q.urdf")
    spec = tmp_path / "q.yaml"
    assert main(["identify", str(urdf), "--save", str(spec)]) == 0
    capsys.readouterr()
    assert yaml.safe_load(spec.read_text())["robot"] == "q.urdf"  # relative to the spec's folder
    assert load_spec(spec).group.name == "K4"
    moved = tmp_path / "elsewhere"  # spec and URDF moved together: still found
    moved.mkdir()
    urdf.rename(moved / "q.urdf")
    spec.rename(moved / "q.yaml")
    assert load_spec(moved / "q.yaml").group.name == "K4"
    sub = tmp_path / "specs"
    assert main(["identify", str(moved / "q.urdf"), "--save", str(sub / "q.json")]) == 0
    assert json.loads((sub / "q.json").read_text())["robot"] == "../elsewhere/q.urdf"
    assert load_spec(sub / "q.json").group.name == "K4"


def test_spec_of_a_bundled_urdf_stores_the_bundled_name(tmp_path, capsys):
    """A bundled robot's URDF given by path is saved as the bundled name, not a path into the installation."""
    from morphsym.robots.library import resolve

    spec = tmp_path / "s.yaml"
    assert main(["identify", str(resolve("solo")[1]), "--save", str(spec)]) == 0
    assert yaml.safe_load(spec.read_text())["robot"] == "solo"
    assert main(["identify", "trifinger", "--save", str(spec)]) == 0
    assert yaml.safe_load(spec.read_text())["robot"] == "trifinger"


def test_cli_limits_rejection_points_to_ignore_limits(tmp_path, capsys):
    """A URDF whose only asymmetry is one joint limit: the error names the way out, which then finds C2."""
    from morphsym.robots import synthetic

    text = synthetic.biped()
    head, sep, tail = text.rpartition('upper="2.4"')  # the right knee's limit (the right leg is written last)
    assert sep, "the synthetic biped's knee limit changed; update this test"
    urdf = synthetic.write(head + 'upper="1.2"' + tail, tmp_path / "limits.urdf")
    assert main(["identify", str(urdf)]) == 0
    out = capsys.readouterr().out
    assert "group C1" in out and "joint limits" in out and "--ignore-limits" in out
    assert main(["identify", str(urdf), "--ignore-limits", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["group"] == "C2"
