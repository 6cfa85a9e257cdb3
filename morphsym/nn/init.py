"""The paper's initialization of equivariant layers (supp. D.2).

With W = sum_k c_k B[:, :, k] (W of shape (m, n), m outputs, n inputs) and lambda_B = sum B^2, keeping the
activation variance constant (forward rule) needs Var(c) = m / (lambda_B gamma), keeping the gradient
variance constant (backward rule) needs Var(c) = n / (lambda_B gamma). For an unconstrained layer
(lambda_B = m n) these are Kaiming's 1 / (n gamma) and 1 / (m gamma).

gamma (E[sigma(z)^2] / Var(z) for the nonlinearity that follows):

=========== ===============
nonlinearity gamma
=========== ===============
relu         1/2
leaky_relu   (1 + a^2) / 2 with a = 0.01
selu         1
elu          1
linear       1
identity     1
sigmoid      1
tanh         1 / (5/3)^2
gelu         1/2
silu         1/2
=========== ===============
"""

from __future__ import annotations

import math

import torch

__all__ = ["InitError", "GAMMA", "gamma", "equivariant_std", "init_coefficients"]


class InitError(ValueError):
    """Raised for an unknown initialization mode or nonlinearity."""


GAMMA: dict[str, float] = {
    "relu": 0.5,
    "leaky_relu": (1.0 + 0.01**2) / 2.0,
    "selu": 1.0,
    "elu": 1.0,
    "linear": 1.0,
    "identity": 1.0,
    "sigmoid": 1.0,
    "tanh": 1.0 / (5.0 / 3.0) ** 2,
    "gelu": 0.5,
    "silu": 0.5,
}

MODES = ("fan_in", "fan_out")


def gamma(nonlinearity: str) -> float:
    """The nonlinearity scalar gamma of supp. eq. 15 (see the module table)."""
    try:
        return GAMMA[str(nonlinearity).lower()]
    except KeyError:
        raise InitError(f"unknown nonlinearity {nonlinearity!r}; known: {sorted(GAMMA)}") from None


def equivariant_std(out_dim: int, in_dim: int, lambda_B: float, mode: str = "fan_in",
                    nonlinearity: str = "relu") -> float:
    """std of the coefficients: sqrt(m / (lambda_B gamma)) for fan_in, sqrt(n / (lambda_B gamma)) for fan_out."""
    if mode not in MODES:
        raise InitError(f"unknown init mode {mode!r}; use one of {MODES}")
    if lambda_B <= 0:
        return 0.0
    size = out_dim if mode == "fan_in" else in_dim
    return math.sqrt(size / (lambda_B * gamma(nonlinearity)))


@torch.no_grad()
def init_coefficients(coefficients: torch.Tensor, std: float) -> torch.Tensor:
    """Fill ``coefficients`` in place from N(0, std^2)."""
    if not math.isfinite(std) or std < 0:
        raise InitError(f"init std must be a finite non-negative number, got {std}")
    return coefficients.normal_(0.0, std)
