"""Benchmarks that print measured figures and ratios (``morphsym bench ...``)."""
