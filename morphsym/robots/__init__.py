"""Robots: loading URDFs through Pinocchio, identifying their DMS group, verifying symmetries.

The functions ``identify`` and ``verify`` are the package's public names; their modules are
``morphsym.robots.identification`` and ``morphsym.robots.verification`` (a module named like the function it
defines is shadowed by it on the package: ``import morphsym.robots.identify as m`` would give the function).
The old module paths stay importable as aliases of the same module objects, so ``from morphsym.robots.identify
import MATCH_TOL``, ``importlib.import_module`` and ``mock.patch("morphsym.robots.identify.X")`` keep working.
"""

import sys as _sys

from . import identification as _identification
from . import verification as _verification
from .identification import DEFAULT_THRESHOLD, NoSymmetryError, identify
from .library import bundled_names
from .robot import Robot, URDFError, load_robot
from .symmetry import RobotSymmetry
from .verification import SymmetryError, Verification, symmetrize, verify

_sys.modules.setdefault(__name__ + ".identify", _identification)
_sys.modules.setdefault(__name__ + ".verify", _verification)

__all__ = ["RobotSymmetry", "Robot", "load_robot", "identify", "verify", "symmetrize", "Verification",
           "SymmetryError", "NoSymmetryError", "URDFError", "DEFAULT_THRESHOLD", "bundled_names"]
