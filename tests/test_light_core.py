"""The light core: a saved symmetry loads without the robot, and is all that layouts, augmentation, equivariant
models and export need; a missing extra is one line naming it.

``tests/data/anymal_c.json`` is what ``morphsym identify anymal_c --save anymal_c.json`` writes
(test_the_shipped_symmetry_file_is_what_identify_saves checks it is current where ``[robots]`` is installed).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import morphsym
from morphsym.extras import MissingExtraError, needs_extras, require_extra
from morphsym.robots.spec import SpecError, load_symmetry

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

DATA = Path(__file__).parent / "data"
ANYMAL = DATA / "anymal_c.json"
HAS_ROBOTS = importlib.util.find_spec("pinocchio") is not None and importlib.util.find_spec("scipy") is not None


def test_load_symmetry_reads_the_saved_file_without_the_robot():
    sym = morphsym.load_symmetry(ANYMAL)
    assert morphsym.load_symmetry is load_symmetry
    assert sym.group.name == "K4" and len(sym.group) == 4 and sym.floating_base
    assert sym.joint_names[:3] == ["LF_HAA", "LF_HFE", "LF_KFE"] and sym.rep_Q.dim == 12
    assert sym.limb_names == ["LF_FOOT", "LH_FOOT", "RF_FOOT", "RH_FOOT"]
    g_s = sym.group.element("g_s")
    assert sym.limb_names[int(sym.rep_limbs.perms[g_s.index][0])] == "RF_FOOT"  # left front <-> right front
    np.testing.assert_array_equal(sym.base_matrix(g_s), np.diag([1.0, -1.0, 1.0]))


def test_a_saved_symmetry_drives_layouts_augmentation_models_and_export(tmp_path):
    from morphsym.nn.export import export_torchscript
    from morphsym.rl import EquivariantActor, action_layout, is_equivariant, obs_layout, symmetry_augmentation

    sym = load_symmetry(ANYMAL)
    act = action_layout(sym, "joint_targets", scale=0.25)
    obs = obs_layout(sym, ["base_lin_vel", "base_ang_vel", "projected_gravity", "velocity_command", "joint_pos",
                           "joint_vel", "last_actions", "foot_contacts"], action=act)
    aug = symmetry_augmentation(sym, obs, act)
    o, a = torch.randn(5, obs.dim), torch.randn(5, act.dim)
    o_aug, a_aug = aug(obs=o, actions=a)
    assert o_aug.shape == (20, obs.dim) and a_aug.shape == (20, act.dim)
    torch.testing.assert_close(o_aug[:5], o)
    torch.manual_seed(0)
    actor = EquivariantActor(obs, act, [64, 64])
    assert max(is_equivariant(actor, obs, act).max_error.values()) < 1e-5
    err = export_torchscript(actor.net, tmp_path / "actor.pt")  # the EMLP inside the actor
    assert err is not None and err < 1e-5


def test_yaml_and_json_saves_load_alike(tmp_path):
    import yaml

    data = json.loads(ANYMAL.read_text())
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(data))
    a, b = load_symmetry(ANYMAL), load_symmetry(tmp_path / "a.yaml")
    np.testing.assert_array_equal(a.rep_TqQ.perms, b.rep_TqQ.perms)
    np.testing.assert_array_equal(a.rep_TqQ.signs, b.rep_TqQ.signs)


def _write(tmp_path, data) -> Path:
    p = tmp_path / "s.json"
    p.write_text(json.dumps(data))
    return p


@pytest.mark.parametrize("change,needle", [
    (lambda d: d.pop("model"), "no 'model' section"),
    (lambda d: d["model"].update(floating_base="yes"), "model.floating_base"),
    (lambda d: d["model"].update(continuous_joints=["nope"]), "model.continuous_joints"),
    (lambda d: d["model"].update(limbs=[["LF_FOOT", "nope"]]), "model.limbs[0]"),
    (lambda d: d["model"].update(limbs=[["LF_FOOT"]]), "model.limbs[0]"),
    (lambda d: d["model"].update(extra=1), "extra"),
    (lambda d: d.update(joints=d["joints"][:-1] + [d["joints"][0]]), "more than once"),
    (lambda d: d["elements"][1].update(joint_perm=[0] * 12), "not a permutation"),
])
def test_a_bad_symmetry_file_is_refused_naming_the_field(tmp_path, change, needle):
    data = json.loads(ANYMAL.read_text())
    change(data)
    with pytest.raises(SpecError, match=None) as info:
        load_symmetry(_write(tmp_path, data))
    assert needle in str(info.value)


def test_a_morphosymm_config_needs_its_robot(tmp_path):
    p = tmp_path / "solo.yaml"
    p.write_text("name: solo\npermutation_Q_js: [[0, 1]]\nreflection_Q_js: [[1, 1]]\ngroup_label: C2\n")
    with pytest.raises(SpecError, match="load_spec"):
        load_symmetry(p)


def test_a_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pinocchio", None)  # `import pinocchio` raises ModuleNotFoundError
    with pytest.raises(MissingExtraError, match=r"pip install 'morphsym\[robots\]'"):
        require_extra("pinocchio", "identification")

    @needs_extras(extra="rl")
    def env():
        import pinocchio  # noqa: F401

    with pytest.raises(MissingExtraError, match=r"env\(\) needs pinocchio.*morphsym\[rl\]"):
        env()


def test_an_unrelated_missing_module_is_not_called_an_extra(monkeypatch):
    @needs_extras
    def f():
        import morphsym_no_such_module  # noqa: F401

    with pytest.raises(ModuleNotFoundError) as info:
        f()
    assert not isinstance(info.value, MissingExtraError)


def test_a_command_that_needs_a_missing_extra_is_one_line_with_exit_2(monkeypatch):
    from morphsym.cli.main import main

    for mod in ("pinocchio", "example_robot_data"):
        monkeypatch.setitem(sys.modules, mod, None)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["identify", "solo"])
    lines = err.getvalue().strip().splitlines()
    assert rc == 2 and len(lines) == 1, err.getvalue()
    assert lines[0].startswith("morphsym: error: ") and "pip install 'morphsym[robots]'" in lines[0]


@pytest.mark.skipif(not HAS_ROBOTS, reason="needs the [robots] extra (identification)")
def test_the_shipped_symmetry_file_is_what_identify_saves(tmp_path):
    """identify --save writes the model section; load_symmetry of it equals the identified symmetry."""
    from morphsym.cli.main import main
    from morphsym.robots import load_robot

    out = tmp_path / "anymal_c.json"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["identify", "anymal_c", "--save", str(out), "--no-progress"]) == 0
    fresh, shipped = json.loads(out.read_text()), json.loads(ANYMAL.read_text())
    for key in ("joints", "group", "elements", "q0", "model", "spec_version"):
        assert fresh[key] == shipped[key], key
    ref, sym = load_robot("anymal_c").symmetry, load_symmetry(out)
    for rep in ("rep_Q", "rep_TqQ"):
        np.testing.assert_array_equal(getattr(ref, rep).perms, getattr(sym, rep).perms)
        np.testing.assert_array_equal(getattr(ref, rep).signs, getattr(sym, rep).signs)
    np.testing.assert_array_equal(ref.rep_limbs.perms, sym.rep_limbs.perms)
    np.testing.assert_allclose(ref.rep_E3.matrices(), sym.rep_E3.matrices())
    assert ref.limb_names == sym.limb_names and ref.floating_base == sym.floating_base


def test_the_light_core_modules_import_no_extra():
    """groups, reps, irreps, nn, observables, rl and the symmetry-file loader import none of the extras' modules
    (beyond what torch itself imports when they are installed: torch.hub takes tqdm)."""
    import subprocess

    from morphsym.extras import EXTRA_OF

    extras = sorted(EXTRA_OF)
    code = ("import sys, json, torch, numpy, yaml; before = set(sys.modules); "
            "import morphsym.groups, morphsym.reps, morphsym.irreps, morphsym.nn, morphsym.nn.export, "
            "morphsym.observables, morphsym.rl, morphsym.robots.spec; "
            f"new = {{m.split('.')[0] for m in set(sys.modules) - before}}; "
            f"print(json.dumps(sorted(new & set({extras!r}))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert json.loads(out.stdout) == []


def test_a_missing_extra_line_reads_as_a_sentence(monkeypatch):
    """A message with its own subject ("the bundled robots need ...", "load_robot() needs ...") follows the
    command after a colon; "this needs X" becomes "`morphsym CMD` needs X"."""
    from morphsym.cli.main import main

    for mod in ("pinocchio", "example_robot_data"):
        monkeypatch.setitem(sys.modules, mod, None)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["identify", "solo", "--no-progress"]) == 2
    line = err.getvalue().strip()
    assert line.startswith("morphsym: error: `morphsym identify`: ") and re.search(r" needs? ", line), line


def test_the_morphosymm_config_message_gives_a_command_that_runs(tmp_path):
    """The suggested command names the robot: `morphsym identify` requires it."""
    p = tmp_path / "solo.yaml"
    p.write_text("name: solo\npermutation_Q_js: [[0, 1]]\nreflection_Q_js: [[1, 1]]\ngroup_label: C2\n")
    with pytest.raises(SpecError, match=r"`morphsym identify ROBOT --spec FILE --save NEW`"):
        load_symmetry(p)


def test_a_height_scan_without_its_grid_names_the_gridpatterncfg_keys():
    """isaaclab_layouts takes the grid as size / resolution; the refusal names those keys, not the layout's."""
    from morphsym.rl.isaaclab import isaaclab_layouts

    sym = morphsym.load_symmetry(ANYMAL)
    with pytest.raises(ValueError, match=r"'height_scan'.*'size': \(lx, ly\), 'resolution': d"):
        isaaclab_layouts(sym, {"policy": [("height_scan", 187)]}, sym.joint_names)


def test_tracing_an_actor_gives_no_tracer_warning(tmp_path):
    """The actor's input check runs once on the example while tracing (export_torchscript), without warnings."""
    import warnings

    from morphsym.nn.export import export_torchscript
    from morphsym.rl import EquivariantActor, action_layout, obs_layout

    sym = morphsym.load_symmetry(ANYMAL)
    act = action_layout(sym, "joint_targets")
    obs = obs_layout(sym, ["base_ang_vel", "joint_pos"], action=act)
    actor = EquivariantActor(obs, act, [16]).eval()
    with warnings.catch_warnings():
        warnings.simplefilter("error", torch.jit.TracerWarning)
        assert export_torchscript(actor, tmp_path / "actor.ts") < 1e-6


def test_an_isaac_lab_term_name_in_obs_layout_points_at_the_adapter():
    """obs_layout takes the layout's term names; Isaac Lab's ('velocity_commands') are the adapter's to read."""
    from morphsym.rl import action_layout, obs_layout

    sym = morphsym.load_symmetry(ANYMAL)
    with pytest.raises(ValueError, match=r"unknown observation term 'velocity_commands'.*isaaclab_layouts"):
        obs_layout(sym, ["velocity_commands"], action=action_layout(sym))


def test_a_lazy_symmetry_function_of_a_loaded_symmetry_prints_in_one_short_line():
    """repr names the robot and group, not every rep, residual and limb of the RobotSymmetry."""
    from morphsym.rl.isaaclab import rsl_symmetry_cfg

    text = repr(rsl_symmetry_cfg(morphsym.load_symmetry(ANYMAL))["data_augmentation_func"])
    assert "RobotSymmetry(anymal_c, K4)" in text and "unbound" in text and "residuals" not in text, text
