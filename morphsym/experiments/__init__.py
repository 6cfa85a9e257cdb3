"""Experiments reproducing the paper: CoM momentum regression (``com``), contact detection (``contact``).

Shared training utilities (seeding, device choice, equivariance-preserving standardization, group actions
on torch batches, an early-stopping train loop, result files) live in :mod:`morphsym.experiments.common`.
"""
