"""Shared fixtures: a Solo12 whose K4 symmetry is written by hand (independent of identification).

Light-core mode (``MORPHSYM_LIGHT_CORE=1``, the CI venv without the extras): only test files that carry the
``light`` marker are collected, so files importing Pinocchio, MuJoCo or matplotlib at module level are not imported.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

LIGHT_CORE = os.environ.get("MORPHSYM_LIGHT_CORE") == "1"


def pytest_ignore_collect(collection_path: Path, config):
    """In light-core mode, skip test modules with no ``light`` marker (they may import the extras at import)."""
    if not LIGHT_CORE or collection_path.suffix != ".py" or not collection_path.name.startswith("test_"):
        return None
    return "mark.light" not in collection_path.read_text(encoding="utf-8")


@pytest.fixture(scope="session")
def hand_made_solo():
    """Solo12 with its K4 symmetry written by hand (sagittal g_s: y -> -y, transversal g_t: x -> -x)."""
    import pinocchio as pin

    from morphsym.groups import from_generators
    from morphsym.reps import Rep, signed_perm
    from morphsym.robots.library import resolve
    from morphsym.robots.symmetry import RobotSymmetry

    urdf = resolve("solo")[1]  # example-robot-data's Solo12, found by the library's own lookup
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    G = from_generators([np.diag([1.0, -1, 1]), np.diag([-1.0, 1, 1])], names=["g_s", "g_t"], name="K4")
    rep_e3 = Rep(G, matrices=G.realization)
    rep_q = signed_perm(G, {"g_s": (np.array([3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8]), np.array([-1, 1, 1] * 4)),
                            "g_t": (np.array([6, 7, 8, 9, 10, 11, 0, 1, 2, 3, 4, 5]), np.array([1, -1, -1] * 4))})
    names = [model.names[j] for j in range(2, model.njoints)]
    sym = RobotSymmetry("solo", G, names, rep_q, rep_q, rep_e3, np.zeros(12))
    return SimpleNamespace(name="solo", model=model, urdf_path=urdf, symmetry=sym, floating_base=True)
