"""Robots: loading URDFs through Pinocchio, identifying their DMS group, verifying symmetries."""

from .identify import DEFAULT_THRESHOLD, NoSymmetryError, identify
from .library import bundled_names
from .robot import Robot, URDFError, load_robot
from .symmetry import RobotSymmetry
from .verify import SymmetryError, Verification, symmetrize, verify

__all__ = ["RobotSymmetry", "Robot", "load_robot", "identify", "verify", "symmetrize", "Verification",
           "SymmetryError", "NoSymmetryError", "URDFError", "DEFAULT_THRESHOLD", "bundled_names"]
