"""Every URDF that example-robot-data ships either identifies or fails with a one-line, named error."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from morphsym.robots import NoSymmetryError, identify, load_robot
from morphsym.robots.library import BUNDLED, resolve
from morphsym.robots.robot import URDFError


def _erd_root() -> Path:
    """example-robot-data's ``robots`` folder, found by the library's own lookup (Solo12's path minus its relpath)."""
    entry, path = resolve("solo")
    return path.parents[len(Path(entry.relpath).parts) - 1]


ERD = _erd_root()
URDFS = sorted(ERD.rglob("*.urdf"))

#: Outcome counts of the sweep over every shipped URDF (example-robot-data 4.x). Pinned here, in one place:
#: a change to identification (e.g. a reference-configuration search) or to how "no symmetry" is reported
#: updates these four numbers and nothing else. History: 32 C2 / 6 K4 / 28 none / 3 unreadable; URDF validation
#: moved romeo_laas_small to "unreadable" (base inertia not positive semi-definite); the reference-configuration
#: search turned 11 "no symmetry" arms into 10 C2 and 1 K4; the tree-commuting joint matcher
#: (coincident joints told apart by their subtrees) turned tiago_dual into C2 (checked by hand: all 101 joints on
#: their left/right name partner, head yaw and caster swivels -1, residual 1.9e-3); <mimic> relations restrict
#: the group to the elements that preserve them, which turned pr2 into "no symmetry" (its grippers' parallel-root
#: joints mimic the finger with multiplier -1 on the right and +1 on the left, and the mirror maps one gripper's right
#: joints onto the other's left ones, so it breaks the relation); matching hinges by their axis lines (free origins)
#: turned so101 (shoulder_lift 18 mm off the mid-plane along its axis; C2 at mid-range, every joint onto itself,
#: residual 1.4e-2) and tiago_pro (each arm's second joint 74 mm apart from its mirror image along its axis; arms,
#: grippers and wheels on their partners, residual 2.2e-3) into C2.
SWEEP_COUNTS = {"C2": 44, "K4": 7, "no symmetry": 14, "unreadable": 4}

#: groups expected of well-known models (relative path -> group name)
EXPECTED = {
    "solo_description/robots/solo12.urdf": "K4",
    "anymal_b_simple_description/robots/anymal.urdf": "K4",
    "hyq_description/robots/hyq_no_sensors.urdf": "K4",
    "a1_description/urdf/a1.urdf": "C2",  # K4 is broken by the thigh limits (not front/back mirrored)
    "talos_data/robots/talos_reduced.urdf": "C2",
    "g1_description/urdf/g1_29dof_rev_1_0.urdf": "C2",
    "panda_description/urdf/panda.urdf": None,  # no symmetry
    # found by the reference-configuration search, each verified on the dynamics there:
    "ur_description/urdf/ur5_robot.urdf": "C2",  # coplanar: all joint origins in one vertical plane
    "ur_description/urdf/ur10_robot.urdf": "C2",
    "kinova_description/robots/kinova.urdf": "K4",  # mid-range: the arm straight up (residuals < 0.01)
    "so_arm_description/urdf/so100.urdf": "C2",  # mid-range (residual 2e-3)
    "anymal_b_simple_description/robots/anymal-kinova.urdf": "C2",  # the arm upright at mid-range
    # both wheel suspensions start at one point of the mid-plane (same axis, 10 kg each), like the dog's scapulae;
    # each hand holds three identical coincident motor joints (paired order-preserving)
    "tiago_description/robots/tiago_dual.urdf": "C2",
    # a hinge is its axis line: origins slid along the axis (shoulder_lift 18 mm off the plane; arm_*_2 74 mm)
    "so_arm_description/urdf/so101.urdf": "C2",
    "tiago_pro_description/robots/tiago_pro.urdf": "C2",
}
#: the files refused (relative path -> part of the one-line message); every other file must load
REFUSED = {
    "hector_description/robots/quadrotor_base.urdf": "no movable joints",
    "iris_description/robots/iris_simple.urdf": "no movable joints",
    "ur_description/urdf/ur3.urdf": "no <link> elements",  # a xacro wrapper without links
    # its 5 kg floating base has principal moments [-0.021, 0.052, 0.099] kg m^2 (6 % of the robot's inertia)
    "romeo_description/urdf/romeo_laas_small.urdf": "link 'body': an inertia that is not positive semi-definite",
}


def _outcome(path: Path) -> str | None:
    """The identified group's name, or None for a clean 'no symmetry'; other URDF problems raise URDFError."""
    try:
        return identify(load_robot(path), n_samples=4).group.name
    except NoSymmetryError as exc:
        msg = str(exc)
        assert "\n" not in msg and "no morphological symmetry found" in msg
        return None


def test_every_shipped_urdf_identifies_or_fails_cleanly():
    outcomes, errors = {}, {}
    for path in URDFS:
        rel = path.relative_to(ERD).as_posix()
        try:
            outcomes[rel] = _outcome(path)
        except URDFError as exc:  # e.g. a file without a robot name, or without movable joints
            assert "\n" not in str(exc).strip() and str(exc)
            errors[rel] = str(exc)
    assert sorted(errors) == sorted(REFUSED), errors
    for rel, msg in errors.items():
        assert REFUSED[rel] in msg, msg
    counts = Counter("no symmetry" if g is None else g for g in outcomes.values())
    counts["unreadable"] = len(errors)
    assert dict(counts) == SWEEP_COUNTS, f"sweep outcomes changed: {dict(counts)}; unreadable: {sorted(errors)}"
    for rel, group in EXPECTED.items():
        assert rel in outcomes, f"{rel}: {errors.get(rel, 'not shipped')}"
        assert outcomes[rel] == group, f"{rel}: identified {outcomes[rel]}, expected {group}"


def test_every_bundled_example_robot_data_entry_is_in_the_sweep():
    """The library's bundled names point into the folder the sweep walks (one lookup, not two)."""
    shipped = {p.relative_to(ERD).as_posix() for p in URDFS}
    assert {e.relpath for e in BUNDLED.values() if e.source == "erd"} <= shipped
