"""Bad robot and spec input, class by class, through the CLI and the Python API: hostile URDF/MJCF files, malformed
specs, sample counts and thresholds, subgroup selections, degenerate masses and units, radial robots.

CLI cases assert the exit status, the first line of the message (never a traceback) and that no file other
than the requested one changed. Hostile URDFs are text edits of the bundled Solo12 in tmp_path."""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml
from bad_input_checks import cli_or_usage

from morphsym.cli.main import main
from morphsym.robots import identify, load_robot, verify
from morphsym.robots.identification import evaluate_candidates
from morphsym.robots.library import resolve
from morphsym.robots.robot import URDFError
from morphsym.robots.spec import SpecError, load_spec, save_spec
from morphsym.robots.verification import dynamics_residuals

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ helpers
def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_symlink() or not p.is_dir():
            out[str(p.relative_to(folder))] = "special"
    return out


def _cli(args, capsys, folder: Path, requested: tuple[str, ...] = ()):
    """Run the CLI; assert only the ``requested`` files (relative to folder) changed. Returns (rc, out, err)."""
    before = _snapshot(folder)
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    after = _snapshot(folder)
    changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
    assert changed <= set(requested), f"files changed that were not requested: {sorted(changed - set(requested))}"
    assert "Traceback" not in out + err
    return rc, out, err


def _first_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert lines, "no message on stderr"
    return lines[0]


@pytest.fixture(scope="module")
def solo_text() -> str:
    return resolve("solo")[1].read_text()


def _edit_link(text: str, link: str, old: str, new: str) -> str:
    """Replace ``old`` by ``new`` inside the <link name="link"> element only."""
    start = text.index(f'<link name="{link}">')
    end = text.index("</link>", start)
    segment = text[start:end]
    assert old in segment, f"{old!r} not in link {link}"
    return text[:start] + segment.replace(old, new, 1) + text[end:]


def _edit_joint(text: str, joint: str, old: str, new: str) -> str:
    start = text.index(f'<joint name="{joint}"')
    end = text.index("</joint>", start)
    segment = text[start:end]
    assert old in segment, f"{old!r} not in joint {joint}"
    return text[:start] + segment.replace(old, new, 1) + text[end:]


_INERTIA = 'ixx="0.00041107" ixy="0.0" ixz="0.0" iyy="0.00041193" iyz="0.00004671" izz="0.00003024"'


_CYCLE = """
  <link name="A"><inertial><mass value="100"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="B"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="jab" type="revolute"><parent link="A"/><child link="B"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="jba" type="revolute"><parent link="B"/><child link="A"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
"""


def _append(text: str, xml: str) -> str:
    i = text.rindex("</robot>")
    return text[:i] + xml + text[i:]


def _all_massless(text: str) -> str:
    text = re.sub(r'<mass value="[^"]*"', '<mass value="0"', text)
    return re.sub(r"<inertia [^>]*/>", '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>', text)


#: (case id, edit of the Solo12 text, the first line of the error must contain this)
URDF_CASES = [
    ("nan-mass", lambda t: _edit_link(t, "FL_UPPER_LEG", 'mass value="0.14853845"', 'mass value="nan"'),
     "link 'FL_UPPER_LEG' <mass>: value='nan' is not finite"),
    ("inf-inertia", lambda t: _edit_link(t, "base_link", 'ixx="0.00578574"', 'ixx="inf"'),
     "link 'base_link' <inertia>: ixx='inf' is not finite"),
    ("negative-mass", lambda t: _edit_link(t, "FL_UPPER_LEG", 'mass value="0.14853845"', 'mass value="-0.1"'),
     "link 'FL_UPPER_LEG': negative mass -0.1"),
    ("not-positive-definite", lambda t: _edit_link(t, "FL_UPPER_LEG", 'ixx="0.00041107"', 'ixx="-0.01"'),
     "link 'FL_UPPER_LEG': an inertia that is not positive semi-definite"),
    ("triangle-inequality", lambda t: _edit_link(t, "FL_UPPER_LEG", _INERTIA,
                                                 'ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.01"'),
     "link 'FL_UPPER_LEG': an inertia that violates the triangle inequality"),
    ("all-masses-zero", _all_massless, "every moving link has zero mass"),
    ("nan-origin", lambda t: _edit_joint(t, "FL_HFE", 'xyz="0 0.014 0"', 'xyz="0 nan 0"'),
     "joint 'FL_HFE' <origin>: xyz='0 nan 0' is not finite"),
    ("inf-axis", lambda t: _edit_joint(t, "FL_HFE", '<axis xyz="0 1 0"/>', '<axis xyz="0 inf 0"/>'),
     "joint 'FL_HFE' <axis>: xyz='0 inf 0' is not finite"),
    ("zero-axis", lambda t: _edit_joint(t, "FL_HFE", '<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'),
     "joint 'FL_HFE': zero <axis"),
    ("nan-limit", lambda t: _edit_joint(t, "FL_HFE", 'lower="-10"', 'lower="nan"'),
     "joint 'FL_HFE' <limit>: lower='nan' is not finite"),
    ("inverted-limits", lambda t: _edit_joint(t, "FL_HFE", 'lower="-10" upper="10"', 'lower="1" upper="-1"'),
     "joint 'FL_HFE': <limit> lower 1 is above upper -1"),
    ("detached-cycle", lambda t: _append(t, _CYCLE),
     "links 'A', 'B' and joints 'jab', 'jba' are not connected to the root link 'base_link'"),
    ("detached-leg-cycle", lambda t: _edit_joint(t, "FL_HAA", '<parent link="base_link"/>',
                                                 '<parent link="FL_LOWER_LEG"/>'),
     "links 'FL_SHOULDER', 'FL_UPPER_LEG', 'FL_LOWER_LEG', 'FL_FOOT' and joints"),
    ("two-parents", lambda t: _edit_joint(t, "FR_HAA", '<child link="FR_SHOULDER"/>', '<child link="FL_SHOULDER"/>'),
     "link 'FL_SHOULDER' has two parent joints ('FL_HAA' and 'FR_HAA')"),
    ("two-roots", lambda t: _append(t, '<link name="orphan"/>'),
     "2 root links ('base_link', 'orphan')"),
    ("entity-bomb", lambda t: t.replace('<?xml version="1.0" ?>', '<?xml version="1.0" ?>\n<!DOCTYPE r [<!ENTITY a '
                                        '"aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>'),
     "XML entity declarations are not supported"),
]


@pytest.mark.parametrize("case, edit, expected", URDF_CASES, ids=[c[0] for c in URDF_CASES])
def test_hostile_urdf_cli_and_api(case, edit, expected, solo_text, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    urdf = tmp_path / f"{case}.urdf"
    urdf.write_text(edit(solo_text))
    rc, out, err = _cli(["identify", urdf], capsys, tmp_path)
    assert rc == 2 and out == ""
    first = _first_error_line(err)
    assert first.startswith("morphsym: error: ") and expected in first, first
    with pytest.raises(URDFError) as info:
        load_robot(urdf)
    assert expected in str(info.value).splitlines()[0]


def test_every_shipped_and_bundled_urdf_passes_the_checks():
    """The checks are calibrated on real files: all bundled robots load (the example-robot-data sweep is pinned
    in test_robots_erd_sweep.py)."""
    from morphsym.robots.library import BUNDLED

    for name in BUNDLED:
        assert load_robot(name).joint_names


# ------------------------------------------------------------------ unbounded reads
def _unbounded_paths(tmp_path: Path) -> list[tuple[Path, str]]:
    fifo = tmp_path / "x.urdf"
    os.mkfifo(fifo)
    link = tmp_path / "random.urdf"
    link.symlink_to("/dev/urandom")
    big = tmp_path / "big.urdf"
    with open(big, "wb") as fh:  # sparse: no disk used
        fh.truncate(65 * 2 ** 20)
    return [(Path("/dev/zero"), "is a device; only regular files are read"),
            (fifo, "is a FIFO; only regular files are read"),
            (link, "is a device; only regular files are read"),
            (big, "bytes, over the 67108864-byte limit")]


@pytest.mark.skipif(not hasattr(os, "mkfifo") or not os.path.exists("/dev/urandom"), reason="needs POSIX")
def test_unbounded_reads_are_refused_without_reading(tmp_path):
    """/dev/zero, a FIFO named x.urdf, a symlink to /dev/urandom, a 65 MiB file: refused before reading. Run in a
    subprocess with a timeout so that a regression (a read that blocks) fails instead of hanging the suite."""
    for path, expected in _unbounded_paths(tmp_path):
        before = _snapshot(tmp_path)
        proc = subprocess.run([sys.executable, "-m", "morphsym", "identify", str(path)], capture_output=True,
                              text=True, timeout=120, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        first = _first_error_line(proc.stderr)
        assert first.startswith("morphsym: error: ") and expected in first, first
        assert _snapshot(tmp_path) == before
        if path.name != "x.urdf":  # the API too (not on the FIFO: a regression would block this process)
            with pytest.raises(ValueError, match=re.escape(expected)):
                load_robot(path)


# ------------------------------------------------------------------ specs
@pytest.fixture(scope="module")
def solo_c2():
    return identify("solo", n_samples=4).subgroup(["g_s"])


def _spec(tmp_path: Path, sym, edit=None, name="s.yaml") -> Path:
    p = save_spec(sym, tmp_path / name, robot_ref="solo")
    if edit is not None:
        d = yaml.safe_load(p.read_text())
        edit(d)
        p.write_text(yaml.safe_dump(d))
    return p


def _set_perm_entry(d, value):
    d["elements"][1]["joint_perm"][3] = value


#: (case id, edit of a valid solo C2 spec mapping, the first line must contain this)
SPEC_CASES = [
    ("joints-int", lambda d: d.__setitem__("joints", 5), "joints: must be a list, got 5"),
    ("perm-float", lambda d: _set_perm_entry(d, 3.7), "element 'g_s': joint_perm[3]: must be an integer, got 3.7"),
    ("perm-bool", lambda d: _set_perm_entry(d, True), "joint_perm[3]: must be an integer, got the boolean true"),
    ("order-word", lambda d: d.__setitem__("order", "two"), "order: must be an integer, got the string 'two'"),
    ("order-bool", lambda d: d.__setitem__("order", True), "order: must be an integer, got the boolean true"),
    ("q0-string", lambda d: d.__setitem__("q0", "abc"), "q0: must be a list, got the string 'abc'"),
    ("q0-entry-string", lambda d: d["q0"].__setitem__(0, "1e-3"), "q0[0]: must be a number, got the string '1e-3' "
     "(YAML 1.1 reads"),
    ("generators-string", lambda d: d.__setitem__("generators", "g_s"),
     "generators: must be a list, got the string 'g_s'"),
    ("signs-bool", lambda d: d["elements"][1]["joint_signs"].__setitem__(0, False),
     "joint_signs[0]: must be an integer, got the boolean false"),
    ("nan-matrix", lambda d: d["elements"][1]["base_matrix"][0].__setitem__(0, float("nan")),
     "element 'g_s': base_matrix[0][0]: must be finite, got nan"),
    ("matrix-shape", lambda d: d["elements"][1].__setitem__("base_matrix", [[1, 0], [0, 1]]),
     "element 'g_s': base_matrix: needs 3 entries, got 2"),
    ("name-int", lambda d: d["elements"][1].__setitem__("name", 7), "elements[1].name: must be a non-empty string"),
    ("element-not-mapping", lambda d: d["elements"].__setitem__(1, [1, 2]), "elements[1]: must be a mapping"),
    ("unknown-key", lambda d: d.__setitem__("gruop", "C2"), "spec: unknown key 'gruop'"),
    ("element-residuals-short", lambda d: d["element_residuals"].__setitem__("mass_matrix", [0.0]),
     "element_residuals.mass_matrix: needs 2 entries, got 1"),
    ("newer-version", lambda d: d.__setitem__("spec_version", 99), "spec_version: 99 is newer"),
    ("robot-list", lambda d: d.__setitem__("robot", ["solo"]), "robot: must be a non-empty string, got a list"),
]


@pytest.mark.parametrize("case, edit, expected", SPEC_CASES, ids=[c[0] for c in SPEC_CASES])
def test_malformed_spec_fields_cli_and_api(case, edit, expected, solo_c2, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = _spec(tmp_path, solo_c2, edit)
    rc, out, err = _cli(["identify", "solo", "--spec", spec], capsys, tmp_path)
    first = _first_error_line(err)
    assert rc == 2 and first.startswith(f"morphsym: error: {spec}: ") and expected in first, first
    with pytest.raises(SpecError) as info:
        load_spec(spec, "solo")
    assert expected in str(info.value).splitlines()[0]
    with pytest.raises(SpecError) as info:
        load_spec(spec)
    assert expected in str(info.value).splitlines()[0]


_BOMB = "\n".join(["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"] +
                  [f"a{k}: &a{k} [*a{k - 1}, *a{k - 1}, *a{k - 1}, *a{k - 1}, *a{k - 1}, *a{k - 1}, *a{k - 1}, "
                   f"*a{k - 1}, *a{k - 1}, *a{k - 1}]" for k in range(1, 9)] +
                  ["robot: solo", "joints: *a8", "elements: *a8"]) + "\n"


def test_yaml_alias_bomb_fails_fast_in_small_memory(tmp_path, capsys, monkeypatch):
    """10^9 entries from about 1 kB: refused from the composed graph, before anything is expanded."""
    monkeypatch.chdir(tmp_path)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(_BOMB)
    assert len(_BOMB) < 1200
    rc, out, err = _cli(["identify", "solo", "--spec", bomb], capsys, tmp_path)
    first = _first_error_line(err)
    assert rc == 2 and "expands to more than 4000000 nodes through its aliases" in first, first
    assert "alias bomb" in first, first
    tracemalloc.start()
    try:
        with pytest.raises(SpecError, match="alias bomb"):
            load_spec(bomb, "solo")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50 * 2 ** 20, f"peak {peak / 2 ** 20:.0f} MiB"


def test_recursive_alias_and_deep_nesting_are_refused(tmp_path):
    rec = tmp_path / "rec.yaml"
    rec.write_text("robot: solo\njoints: &j [a, *j]\nelements: []\n")
    with pytest.raises(SpecError, match="recursive YAML alias"):
        load_spec(rec, "solo")
    deep = tmp_path / "deep.json"
    deep.write_text('{"robot": "solo", "joints": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(SpecError, match="nested too deeply"):
        load_spec(deep, "solo")


def test_json_spec_with_nan_is_refused(solo_c2, tmp_path):
    p = save_spec(solo_c2, tmp_path / "s.json", robot_ref="solo")
    text = p.read_text()
    p.write_text(text.replace('"q0": [\n    0.0', '"q0": [\n    NaN', 1))
    with pytest.raises(SpecError, match="non-finite number NaN"):
        load_spec(p, "solo")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs POSIX")
def test_spec_files_are_bounded_regular_files(tmp_path):
    fifo = tmp_path / "spec.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="symmetry spec .* is a FIFO"):
        load_spec(fifo, "solo")
    big = tmp_path / "big.yaml"
    with open(big, "wb") as fh:
        fh.truncate(17 * 2 ** 20)
    with pytest.raises(ValueError, match="over the 16777216-byte limit"):
        load_spec(big, "solo")


def test_spec_relative_urdf_must_exist(solo_c2, tmp_path):
    p = _spec(tmp_path, solo_c2, lambda d: d.__setitem__("robot", "gone/solo.urdf"))
    with pytest.raises(FileNotFoundError, match=re.escape(f"{p}: robot: URDF file not found: {tmp_path / 'gone'}")):
        load_spec(p)


# ------------------------------------------------------------------ sample counts and thresholds
@pytest.mark.parametrize("flag, value, expected", [
    ("--samples", "0", "--samples must be between 1 and"),
    ("--samples", "-4", "--samples must be between 1 and"),
    ("--threshold", "nan", "--threshold must be a finite number > 0"),
    ("--threshold", "0", "--threshold must be a finite number > 0"),
])
def test_cli_sample_count_and_threshold(flag, value, expected, tmp_path, capsys, monkeypatch, solo_c2):
    monkeypatch.chdir(tmp_path)
    rc, out, err = _cli(["identify", "solo", flag, value], capsys, tmp_path)
    assert rc == 2 and out == "" and _first_error_line(err).startswith(f"morphsym: error: {expected}")
    spec = _spec(tmp_path, solo_c2)
    rc, out, err = _cli(["identify", "solo", "--spec", spec, flag, value], capsys, tmp_path)
    assert rc == 2 and _first_error_line(err).startswith(f"morphsym: error: {expected}")


@pytest.mark.parametrize("n", [0, -1, True, 2.5])
def test_api_sample_count_at_least_one(n, solo_c2, tmp_path):
    """No API entry may skip the dynamics check (n = 0 would report every residual as 0)."""
    robot = load_robot("solo")
    spec = _spec(tmp_path, solo_c2)
    R, perm, signs = solo_c2.base_matrix("g_s"), solo_c2.rep_TqQ.perms[1], solo_c2.rep_TqQ.signs[1]
    calls = [lambda: identify(robot, n_samples=n), lambda: evaluate_candidates(robot, n_samples=n),
             lambda: verify(robot, solo_c2, n=n), lambda: load_spec(spec, robot, n=n),
             lambda: dynamics_residuals(robot, R, perm, signs, n=n)]
    for call in calls:
        with pytest.raises(ValueError, match="must be"):
            call()


def _scale_link(text: str, link: str, factor: float) -> str:
    """Multiply the mass and the inertia of one link by ``factor``."""
    start = text.index(f'<link name="{link}">')
    end = text.index("</link>", start)
    seg = re.sub(r'<mass value="([^"]*)"', lambda m: f'<mass value="{float(m.group(1)) * factor!r}"', text[start:end])
    seg = re.sub(r'(i[xyz]{2})="([^"]*)"', lambda m: f'{m.group(1)}="{float(m.group(2)) * factor!r}"', seg)
    return text[:start] + seg + text[end:]


def test_mass_perturbed_robot_is_rejected_with_one_sample(solo_text, tmp_path, capsys):
    """Left legs 50 % heavier: the sagittal mirror is rejected by the smallest allowed check (one random state);
    `--samples 0`, which would skip the check, is refused."""
    text = solo_text
    for link in ("FL_UPPER_LEG", "FL_LOWER_LEG", "HL_UPPER_LEG", "HL_LOWER_LEG"):
        text = _scale_link(text, link, 1.5)
    urdf = tmp_path / "heavy.urdf"
    urdf.write_text(text)
    c2 = save_spec(identify("solo").subgroup(["g_s"]), tmp_path / "c2.yaml", robot_ref="solo")
    assert verify(load_robot(urdf), load_spec(c2), n=32).max_residuals["centroidal_momentum"] > 0.2
    for samples, expected in (("1", "('g_s') is not a symmetry of solo"), ("0", "--samples must be between 1")):
        rc, out, err = _cli(["identify", urdf, "--spec", c2, "--samples", samples], capsys, tmp_path)
        assert rc == 2 and expected in _first_error_line(err)


# ------------------------------------------------------------------ results: tolerances, C1
def test_success_reports_tolerances(tmp_path, capsys, monkeypatch):
    from morphsym.robots.identification import MATCH_TOL

    monkeypatch.chdir(tmp_path)
    rc, out, _ = _cli(["identify", "bolt", "--samples", "5", "--threshold", "0.3"], capsys, tmp_path)
    assert rc == 0
    line = [ln for ln in out.splitlines() if ln.startswith("tolerances: ")]
    assert len(line) == 1 and "threshold 0.3" in line[0] and "over 5 random states" in line[0]
    rc, out, _ = _cli(["identify", "bolt", "--samples", "5", "--json", "--ignore-limits"], capsys, tmp_path)
    tol = json.loads(out)["tolerances"]
    assert tol == {"threshold": 0.2, "samples": 5, "check_limits": False, "match": dict(MATCH_TOL),
                   "exactness": {"ratio": 1000.0, "floor": 1e-3}, "include_approximate": False}


def test_no_symmetry_is_a_result(tmp_path, capsys, monkeypatch):
    # Panda: no symmetry at any searched reference configuration (the UR5 is C2 at a coplanar one)
    from morphsym.robots.library import resolve

    entry, solo = resolve("solo")  # example-robot-data (a core dependency), found by the library's own lookup
    erd = solo.parents[len(Path(entry.relpath).parts) - 1]
    panda = str(erd / "panda_description" / "urdf" / "panda.urdf")
    assert Path(panda).is_file(), f"example-robot-data ships no Panda at {panda}"
    monkeypatch.chdir(tmp_path)
    rc, out, err = _cli(["identify", panda], capsys, tmp_path)
    assert rc == 0 and err == ""
    assert "group C1, order 1" in out and "no morphological symmetry found" in out
    api = identify(panda, allow_trivial=True)
    for c in api.candidates:  # every candidate listed with its reason
        assert f"  {c['name']}: {c['reason']}" in out
    rc, out, err = _cli(["identify", panda, "--json"], capsys, tmp_path)
    d = json.loads(out)
    assert rc == 0 and d["group"] == "C1" and d["order"] == 1
    assert [c["name"] for c in d["rejected_candidates"]] == [c["name"] for c in api.candidates]
    rc, out, err = _cli(["identify", panda, "--require-symmetry", "--json"], capsys, tmp_path)
    assert rc == 1 and json.loads(out)["group"] == "C1"
    assert _first_error_line(err) == "morphsym: no morphological symmetry found for panda (--require-symmetry)"
    rc, out, err = _cli(["identify", "solo", "--require-symmetry"], capsys, tmp_path)
    assert rc == 0 and "group K4" in out
    rc, out, err = _cli(["show", panda, "--out", tmp_path / "o.png"], capsys, tmp_path, requested=("o.png",))
    assert rc == 0 and "G = C1 (|G| = 1)" in out and "no morphological symmetry found" in out
    assert (tmp_path / "o.png").stat().st_size > 0
    rc, out, err = _cli(["show", panda, "--out", tmp_path / "o.png", "--require-symmetry"], capsys, tmp_path,
                        requested=("o.png",))
    assert rc == 1
    from morphsym.robots import NoSymmetryError

    with pytest.raises(NoSymmetryError, match="panda: no morphological symmetry found"):  # the API: documented
        load_robot(panda).symmetry  # noqa: B018  (the property raises)


def test_save_writes_only_the_requested_spec(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, _ = _cli(["identify", "solo", "--save", tmp_path / "solo.yaml"], capsys, tmp_path,
                      requested=("solo.yaml",))
    d = yaml.safe_load((tmp_path / "solo.yaml").read_text())
    assert rc == 0 and d["robot"] == "solo" and d["tolerances"]["threshold"] == 0.2
    assert load_spec(tmp_path / "solo.yaml").group.name == "K4"
    np.testing.assert_array_equal(d["q0"], np.zeros(12))


# ------------------------------------------------------------------ empty subgroup selections
# an empty selection is refused, never the full group or the trivial group C1
@pytest.mark.parametrize("selection", [[], ",", "", " , ", [""], ()], ids=["list", "comma", "empty", "blank",
                                                                           "empty-item", "tuple"])
def test_empty_subgroup_selection_is_refused(selection):
    with pytest.raises(ValueError, match=r"^subgroup names no element .*\['e'\] for the trivial subgroup"):
        identify("solo", n_samples=4, subgroup=selection)


def test_subgroup_selection_of_a_symmetry_refuses_empty_and_bad_items():
    sym = identify("solo", n_samples=4)
    with pytest.raises(ValueError, match="names no element"):
        sym.subgroup([])
    with pytest.raises(ValueError, match="must list element names .*NoneType"):
        sym.subgroup(["g_s", None])
    with pytest.raises(ValueError, match="comma-separated string, got int 3"):
        sym.subgroup(3)
    # the trivial subgroup asked for by name, and a repeated / comma-string selection, still work
    assert len(sym.subgroup(["e"]).group) == 1
    assert sym.subgroup("g_s, g_s,").group.names == sym.subgroup(["g_s"]).group.names
    assert len(identify("solo", n_samples=4, subgroup="g_s").group) == 2


def test_cli_empty_subgroup_is_refused(capsys, tmp_path):
    rc, out, err = _cli(["identify", "solo", "--subgroup", " , "], capsys, tmp_path)
    assert rc == 2 and _first_error_line(err).startswith("morphsym: error: --subgroup names no element")


# ------------------------------------------------------------------ joint vectors, dynamics-check settings, names
def test_robot_symmetry_refuses_complex_and_non_numeric_joint_vectors(hand_made_solo):
    sym = hand_made_solo.symmetry
    for bad, what in ((np.zeros(12, dtype=complex), "q must be real; got complex"),
                      (np.ones(12, dtype=bool), "q must be an array of real numbers, got dtype bool")):
        with pytest.raises(ValueError, match=what):
            sym.act_q(1, bad)
    with pytest.raises(ValueError, match="v must be real"):
        sym.act_v(1, np.zeros(12, dtype=np.complex64))
    np.testing.assert_allclose(sym.act_q(1, sym.act_q(1, np.arange(12.0))), np.arange(12.0))


@pytest.mark.parametrize("seed, shown", [(-1, "-1"), (1.5, "1.5"), (True, "True"), ("3", "'3'")])
def test_dynamics_samples_refuse_a_seed_that_is_not_an_integer_from_zero(seed, shown):
    from morphsym.robots import load_robot
    from morphsym.robots.verification import sample_states

    with pytest.raises(ValueError, match=rf"^seed must be an integer >= 0, got {shown}$"):
        sample_states(load_robot("bolt"), 2, seed)


def test_threshold_given_as_text_is_refused():
    from morphsym.robots.verification import check_threshold

    with pytest.raises(ValueError, match=r"threshold must be a number, got the string '0.2'"):
        check_threshold("0.2")
    assert check_threshold(0.2) == 0.2


def test_spec_names_with_control_characters_are_refused(tmp_path):
    from morphsym.robots import identify
    from morphsym.robots.spec import SpecError, load_spec, save_spec

    path = save_spec(identify("bolt", n_samples=2), tmp_path / "bolt.yaml")
    text = path.read_text().replace("- name: g_s", '- name: "g\\e]0;PWNED\\a"').replace("[g_s]",
                                                                                       '["g\\e]0;PWNED\\a"]')
    path.write_text(text)
    with pytest.raises(SpecError, match=r"elements\[1\]\.name: must be printable text, got 'g\\x1b\]0;PWNED\\x07'"):
        load_spec(path)


# ------------------------------------------------------------------ MJCF includes
_MJCF_MAIN = ('<mujoco model="m"><include file="{inc}"/><worldbody><body><joint type="hinge"/><geom size=".1"/>'
              '</body></worldbody></mujoco>')


def test_mjcf_include_errors_name_the_included_file(tmp_path, capsys):
    """A broken or cyclic <include> names the file that is broken and the one that includes it."""
    from morphsym.cli.main import main

    (tmp_path / "notes.xml").write_text("not xml at all")
    (tmp_path / "a.xml").write_text(_MJCF_MAIN.format(inc="notes.xml"))
    (tmp_path / "loop.xml").write_text('<mujoco><include file="loop.xml"/></mujoco>')
    (tmp_path / "b.xml").write_text(_MJCF_MAIN.format(inc="loop.xml"))
    for main_file, expected in (("a.xml", "notes.xml: not well-formed XML"),
                                ("b.xml", "loop.xml: <include> nested more than 16 levels")):
        assert main(["identify", str(tmp_path / main_file)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("morphsym: error: ") and expected in err.splitlines()[0], err


# ------------------------------------------------------------------ huge robots
def _generated_urdf(n: int, star: bool) -> str:
    """n revolute links either all on the base at one point (a star) or in one chain."""
    inertia = '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
    links = [f'<link name="base"><inertial><mass value="1"/>{inertia}</inertial></link>']
    joints = []
    for i in range(n):
        links.append(f'<link name="l{i}"><inertial><origin xyz="0 0 0.05"/><mass value="0.1"/>{inertia}</inertial>'
                     "</link>")
        parent = "base" if star or i == 0 else f"l{i - 1}"
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
                      '<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" '
                      'velocity="1"/></joint>')
    return '<robot name="generated">' + "".join(links) + "".join(joints) + "</robot>"


def test_a_chain_deeper_than_pinocchio_can_parse_is_refused_not_a_crash(tmp_path):
    """A 4,000-link chain is refused with a message, never a crash in Pinocchio's recursive URDF parser."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from morphsym.robots import load_robot
    from morphsym.robots.robot import URDFError
    from morphsym.robots.urdf_check import MAX_TREE_DEPTH

    path = tmp_path / "chain.urdf"
    path.write_text(_generated_urdf(4000, star=False))
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-m", "morphsym", "identify", str(path)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(repo)})
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-500:])
    assert proc.stderr.startswith("morphsym: error: ") and f"more than {MAX_TREE_DEPTH} links deep" in proc.stderr
    short = tmp_path / "short.urdf"
    short.write_text(_generated_urdf(MAX_TREE_DEPTH - 1, star=False))  # base + 999 links: at the limit, loads
    assert len(load_robot(short).joint_names) == MAX_TREE_DEPTH - 1
    path.write_text(_generated_urdf(MAX_TREE_DEPTH, star=False))
    with pytest.raises(URDFError, match="links deep"):
        load_robot(path)


def test_joints_that_all_coincide_are_refused_before_the_quadratic_match(tmp_path, monkeypatch, capsys):
    """n joints at one point give n^2 candidate pairs per action (1,000 joints: minutes; 10,000: over 10 GB), so they
    are refused before the match. The limit is lowered here so that a 30-joint star (900 pairs) shows it."""
    import importlib

    from morphsym.cli.main import main

    matching = importlib.import_module("morphsym.robots.matching")  # the module whose match_joints counts the pairs

    path = tmp_path / "star.urdf"
    path.write_text(_generated_urdf(30, star=True))
    monkeypatch.setattr(matching, "MAX_CANDIDATE_PAIRS", 500)
    assert main(["identify", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error: 900 candidate joint pairs for 30 joints (over the 500 limit)"), err


# --- an empty list is not the trivial subgroup --------------------------------------------------------------
def test_identify_empty_subgroup_is_refused(capsys):
    rc, line = cli_or_usage(["identify", "solo", "--subgroup", ",", "--samples", "2"], capsys)
    assert rc == 2 and line.startswith("morphsym: error: --subgroup names no element")


# --- radial(n, odd_leg=k): the mirror through the heavy leg's plane maps every leg k + j onto leg k - j (same
# masses, each leg symmetric about its own plane), so the group is C2 as documented (the ring-angle screening
# measures the arc distance to the sorted neighbour 0 as eps, not 2 pi - eps).
def _check_mirror_through_leg(robot, sym, n: int, odd: int) -> None:
    """``sym`` is C2 = {e, the reflection through the vertical plane of leg ``odd``}, derived from the geometry:
    leg k's joint j goes to leg 2 odd - k's; the yaw joints (axis z, a pseudo-vector the mirror flips) change sign,
    the tangential pitch joints do not; and that action leaves the dynamics invariant."""
    from morphsym.robots.verification import dynamics_residuals

    assert len(sym.group) == 2, sym.group  # the rotations are broken by the odd leg
    theta = 2 * math.pi * odd / n
    normal = np.array([-math.sin(theta), math.cos(theta), 0.0])
    R = np.eye(3) - 2 * np.outer(normal, normal)
    names = list(sym.joint_names)
    perm = [names.index(f"leg{(2 * odd - int(nm[3:nm.index('_')])) % n}{nm[nm.index('_'):]}") for nm in names]
    signs = [-1 if nm.endswith("_j0") else 1 for nm in names]
    g = 1 if np.allclose(sym.rep_E3.matrix(1), R, atol=1e-9) else 0
    np.testing.assert_allclose(sym.rep_E3.matrix(g), R, atol=1e-9)
    P = np.zeros((len(names), len(names)))
    P[np.arange(len(names)), perm] = signs  # (rho(g) q)[i] = s_i q[perm[i]]
    np.testing.assert_array_equal(sym.rep_TqQ.matrix(g), P)
    res = dynamics_residuals(robot, R, perm, signs, n=8)
    assert max(res["centroidal_momentum"], res["mass_matrix"]) < 1e-9


@pytest.mark.parametrize("n,odd", [(6, 2), (5, 2), (3, 1), (6, 0), (4, 1)])
def test_radial_with_an_odd_leg_is_the_mirror_through_that_leg(n, odd, tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    robot = load_robot(str(synthetic.write(synthetic.radial(n, odd_leg=odd), tmp_path / "r.urdf")))
    _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), n, odd)


# --- a mirror plane of another class than those first tried (modulo the largest rotation the joint origins allow)
# is tried even when no candidate has been accepted: radial(6) with leg 2's link CoMs moved 5 cm outwards (the
# rotations and the mirrors g_s, g_t fail the CoM match, the mirror through leg 2 holds) is C2.
@pytest.mark.parametrize("n,odd", [(6, 2), (8, 3)])
def test_the_only_mirror_is_found_when_no_first_candidate_is_accepted(n, odd, tmp_path):
    import xml.etree.ElementTree as ET

    from morphsym.robots import identify, load_robot, synthetic

    root = ET.fromstring(synthetic.radial(n))
    theta = 2 * math.pi * odd / n
    for link in root.iter("link"):
        if link.get("name", "").startswith(f"leg{odd}_"):  # link frames are world-aligned at q = 0
            origin = link.find("inertial/origin")
            x, y, z = map(float, origin.get("xyz").split())
            origin.set("xyz", f"{x + 0.05 * math.cos(theta):.15g} {y + 0.05 * math.sin(theta):.15g} {z:.15g}")
    robot = load_robot(str(synthetic.write(ET.tostring(root, encoding="unicode"), tmp_path / "r.urdf")))
    _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), n, odd)


def _scaled_urdf(text: str, factor: float, edit=None) -> str:
    """The URDF with every mass and inertia times ``factor`` (the same dynamics in other units: relative residuals
    and the group do not change), after ``edit(link)`` on each link."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    for link in root.iter("link"):
        if edit is not None:
            edit(link)
        mass, inertia = link.find("inertial/mass"), link.find("inertial/inertia")
        mass.set("value", repr(float(mass.get("value")) * factor))
        for k, v in inertia.attrib.items():
            inertia.set(k, repr(float(v) * factor))
    return ET.tostring(root, encoding="unicode")


# --- the matching floors are relative to the robot's masses: a robot whose masses are all tiny (1e-12 of the same
# robot in kg) keeps its mass and inertia tests and gets the group of the robot in kg.
def test_all_tiny_masses_give_the_group_of_the_same_robot_in_kg(tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    for factor in (1.0, 1e-12):
        text = _scaled_urdf(synthetic.radial(6, odd_leg=2), factor)
        robot = load_robot(str(synthetic.write(text, tmp_path / f"r{factor:g}.urdf")))
        _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), 6, 2)


def test_tiny_masses_keep_the_base_inertia_test(tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    def tilt_trunk(link):  # diag(0.01, 0.1, 0.105) turned 45 deg about z: only the 180 deg turn about z keeps it
        if link.get("name") == "trunk":
            link.find("inertial/inertia").attrib.update(ixx="0.055", iyy="0.055", ixy="0.045", izz="0.105")

    I = np.array([[0.055, 0.045, 0.0], [0.045, 0.055, 0.0], [0.0, 0.0, 0.105]])
    for factor in (1.0, 1e-12):
        text = _scaled_urdf(synthetic.quadruped(), factor, tilt_trunk)
        sym = identify(load_robot(str(synthetic.write(text, tmp_path / f"q{factor:g}.urdf"))), allow_trivial=True)
        mats = [sym.rep_E3.matrix(g) for g in range(len(sym.group))]
        assert len(mats) == 2 and all(np.allclose(R @ I @ R.T, I) for R in mats), (factor, sym.group)


# --- masses so small that the squared momenta underflow (1e-200 kg in all) are refused at load, never residuals
# 0/0 -> 0 that verify anything.
def test_masses_whose_dynamics_underflow_are_refused_at_load(tmp_path, capsys):
    from morphsym.robots import load_robot, synthetic
    from morphsym.robots.robot import URDFError

    path = synthetic.write(_scaled_urdf(synthetic.radial(6, odd_leg=2), 1e-200), tmp_path / "r.urdf")
    with pytest.raises(URDFError, match="weigh 7.43e-200 kg in all"):
        load_robot(str(path))
    rc, line = cli_or_usage(["identify", path], capsys)
    assert rc == 2 and line.startswith("morphsym: error:") and "below 1e-100 kg" in line
    load_robot(str(synthetic.write(_scaled_urdf(synthetic.radial(6, odd_leg=2), 1e-90), tmp_path / "ok.urdf")))


# --- `morphsym identify ROBOT --json 2>&-` (stderr closed, as under some daemons: sys.stderr is None) still
# prints the JSON and exits 0.
def test_a_closed_stderr_does_not_lose_the_output(tmp_path):
    import os
    import subprocess
    import sys

    from morphsym.robots import synthetic

    path = synthetic.write(synthetic.quadruped(), tmp_path / "q.urdf")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-m", "morphsym", "identify", str(path), "--json"], env=env,
                         stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, timeout=120,
                         preexec_fn=lambda: os.close(2))
    assert out.returncode == 0 and json.loads(out.stdout)["order"] == 4


# --- identify(progress=lambda: ...) (a callable taking no message) is a ValueError naming it before any work.
# Callables of one argument still work.
def test_progress_callable_of_another_arity_is_refused_before_any_work(tmp_path, monkeypatch):
    from morphsym.robots import identification, identify, load_robot, synthetic

    robot = load_robot(str(synthetic.write(synthetic.biped(), tmp_path / "b.urdf")))
    monkeypatch.setattr(identification, "_identify", lambda *a, **k: pytest.fail("work started"))
    for bad in (lambda: None, lambda a, b: None):
        with pytest.raises(ValueError, match="progress must take one argument"):
            identify(robot, progress=bad)
    monkeypatch.undo()
    messages: list[str] = []
    assert len(identify(robot, progress=messages.append).group) == 2 and messages
    assert len(identify(robot, progress=lambda m, *rest, sep=" ": None).group) == 2


# --- the robot size behind the position / CoM tolerances has no absolute floor: a robot of 50 um (the same URDF
# with its lengths in other units) gets the group of the same robot in metres.
def _shrunk_urdf(text: str, factor: float) -> str:
    """Every length times ``factor`` (origins; inertias times factor^2): the same robot in other units."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    for el in root.iter("origin"):
        el.set("xyz", " ".join(repr(float(v) * factor) for v in el.get("xyz").split()))
    for el in root.iter("inertia"):
        for k, v in el.attrib.items():
            el.set(k, repr(float(v) * factor ** 2))
    return ET.tostring(root, encoding="unicode")


def test_a_robot_in_small_units_gets_the_group_of_the_same_robot_in_metres(tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    for factor in (1.0, 1e-4):
        robot = load_robot(str(synthetic.write(_shrunk_urdf(synthetic.quadruped(front_back=False), factor),
                                               tmp_path / f"q{factor:g}.urdf")))
        sym = identify(robot, allow_trivial=True)
        mats = [sym.rep_E3.matrix(g) for g in range(len(sym.group))]  # {e, the sagittal mirror g_s}
        assert len(mats) == 2 and any(np.allclose(M, np.diag([1.0, -1.0, 1.0])) for M in mats), (factor, sym.group)
        text = _shrunk_urdf(synthetic.radial(6, odd_leg=2), factor)
        robot = load_robot(str(synthetic.write(text, tmp_path / f"r{factor:g}.urdf")))
        _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), 6, 2)
