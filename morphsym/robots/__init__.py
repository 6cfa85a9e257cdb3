"""Robots: loading URDFs through Pinocchio, identifying their DMS group, verifying symmetries."""

from .symmetry import RobotSymmetry

__all__ = ["RobotSymmetry"]
