"""Every MJCF locomotion model that gymnasium and dm_control ship identifies to its pinned group (reasons in
docs/mjcf.md), on the model MuJoCo compiles; every other model they ship loads or fails with one named line."""

from __future__ import annotations

import warnings
from pathlib import Path

import dm_control
import gymnasium
import pytest

from morphsym.robots import NoSymmetryError, identify, load_robot
from morphsym.robots.robot import URDFError

GYM = Path(gymnasium.__file__).resolve().parent / "envs" / "mujoco" / "assets"
DMC = Path(dm_control.__file__).resolve().parent
WALKERS = "locomotion/walkers/assets"

#: locomotion model -> (group, floating_base, max dynamics residual bound); floating_base=True where the
#: package attaches the walker to an arena with a free joint at run time (dm_control's composer)
EXPECTED = {
    "gym:ant.xml": ("D4", None, 1e-9),
    "gym:half_cheetah.xml": ("C2", None, 1e-9),  # planar: g_s acts trivially on the joints
    "gym:hopper.xml": ("C2", None, 1e-9),
    "gym:humanoid.xml": ("C2", None, 1e-3),
    "gym:humanoidstandup.xml": ("C2", None, 1e-3),
    "gym:swimmer.xml": ("C2", None, 1e-9),
    "gym:walker2d.xml": ("C2", None, 1e-9),  # legs coincident in the plane: g_s trivial on the joints
    "gym:walker2d_v5.xml": ("C2", None, 1e-9),
    "dmc:suite/cheetah.xml": ("C2", None, 1e-9),
    "dmc:suite/dog.xml": ("C2", None, 1e-4),  # scapula joints of both sides coincide on the sagittal plane
    "dmc:suite/fish.xml": ("C2", None, 1e-9),
    "dmc:suite/hopper.xml": ("C2", None, 1e-9),
    "dmc:suite/humanoid.xml": ("C2", None, 1e-9),
    "dmc:suite/humanoid_CMU.xml": (None, None, None),  # g_t matches but both wrists have the range [-180, 0]
    # D4 with approximate=True: the torso inertia is not square (Ixx 1.53, Iyy 1.76 kg m^2), so the 90 deg rotations
    # and the diagonal mirrors have residual 1.7e-3 against 5e-16 for the axis mirrors: approximate elements
    "dmc:suite/quadruped.xml": ("K4", None, 1e-9),
    "dmc:suite/walker.xml": ("C2", None, 1e-9),  # legs offset in y: g_s swaps them
    "dmc:swimmer6": ("C2", None, 1e-9),  # suite.swimmer.get_model_and_assets(6)
    "dmc:third_party/ant/ant.xml": ("D4", True, 1e-9),
    # left/right is the x axis of these walkers' frame (g_t); the clavicle joints coincide on the mid-plane
    f"dmc:{WALKERS}/humanoid_CMU_V2019.xml": ("C2", True, 2e-2),
    f"dmc:{WALKERS}/humanoid_CMU_V2020.xml": ("C2", True, 2e-2),
    f"dmc:{WALKERS}/rodent.xml": ("C2", True, 1e-3),
    f"dmc:{WALKERS}/dog_v2/dog.xml": ("C2", True, 1e-4),
    f"dmc:{WALKERS}/fruitfly_v2/fruitfly.xml": (None, True, None),
    f"dmc:{WALKERS}/jumping_ball/jumping_ball_with_head.xml": ("C2", True, 1e-5),
    # C2 at zero; the reference-configuration search finds K4 at mid-range (kick joint at the middle of its
    # range, so the front/back mirror g_t joins; residuals 7e-4 / 4e-4 from the camera pitch's 3 mrad offset)
    "dmc:locomotion/soccer/assets/boxhead/boxhead.xml": ("K4", True, 1e-3),
}


def _path(key: str, tmp_path: Path) -> Path:
    src, rel = key.split(":", 1)
    if key == "dmc:swimmer6":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # dm_control.suite probes for a display (GLFW) on import
            from dm_control.suite import swimmer

        xml, assets = swimmer.get_model_and_assets(6)
        for name, data in assets.items():
            (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / name).write_bytes(data)
        (tmp_path / "swimmer6.xml").write_bytes(xml if isinstance(xml, bytes) else xml.encode())
        return tmp_path / "swimmer6.xml"
    return (GYM if src == "gym" else DMC) / rel


def identify_mjcf(path: Path, floating_base=None):
    """(robot, group name or None, max residual or None)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MuJoCo's deprecation notes, left-out props (dm_control's balls)
        robot = load_robot(path, floating_base=floating_base)
    try:
        sym = identify(robot, n_samples=4)
    except NoSymmetryError as exc:
        assert "\n" not in str(exc) and "no morphological symmetry found" in str(exc)
        return robot, None, None
    return robot, sym.group.name, max(max(v) for v in sym.residuals.values())


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_locomotion_model_group(key, tmp_path):
    group, floating, bound = EXPECTED[key]
    path = _path(key, tmp_path)
    robot, got, residual = identify_mjcf(path, floating)
    assert robot.mjcf_residual < 1e-12  # Pinocchio's mass matrix is MuJoCo's
    assert got == group, f"{key}: {got}"
    if bound is not None:
        assert residual <= bound


def test_every_other_shipped_model_loads_or_fails_cleanly():
    loco = {_path(k, Path("/nonexistent")).resolve() for k in EXPECTED if k != "dmc:swimmer6"}
    others = sorted(p for p in [*GYM.glob("*.xml"), *(DMC / "suite").glob("*.xml")] if p.resolve() not in loco)
    assert len(others) >= 15
    outcomes = {}
    for p in others:
        try:
            outcomes[p.name] = identify_mjcf(p)[1]
        except URDFError as exc:  # e.g. lqr.xml (no movable joints), ball_in_cup (two equal trees)
            assert "\n" not in str(exc) and str(exc)
            outcomes[p.name] = "error"
    assert sum(v != "error" for v in outcomes.values()) >= len(others) // 2, outcomes
