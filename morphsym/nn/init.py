"""The paper's initialization of equivariant layers (supp. D.2).

With W = sum_k c_k B[:, :, k] (W of shape (m, n), m outputs, n inputs) and lambda_B = sum B^2, keeping the
activation variance constant (forward rule) needs Var(c) = m / (lambda_B gamma), keeping the gradient
variance constant (backward rule) needs Var(c) = n / (lambda_B gamma). For an unconstrained layer
(lambda_B = m n) these are Kaiming's 1 / (n gamma) and 1 / (m gamma).

gamma_sigma is defined by supp. eq. 15, E[sigma(z)^2] = gamma Var(z) for the pre-activation z feeding the
nonlinearity; it is evaluated at z ~ N(0, 1), the unit pre-activation variance the forward rule keeps, so
gamma = E[sigma(z)^2] for z ~ N(0, 1) and Var(z) = 1 is a fixed point of the rule layer after layer (wide
layers: z is Gaussian). It is exact for every pre-activation variance for the positively homogeneous relu,
leaky_relu and linear; for selu, N(0, 1) is its self-normalizing fixed point (gamma = 1, as the paper cites from
Klambauer et al., 2017). The values below are the integrals for torch's modules with their default parameters
(``morphsym.nn.models.ACTIVATIONS``: ELU alpha = 1, LeakyReLU slope 0.01, exact-erf GELU), by adaptive
quadrature on each side of 0 to 1e-12; tests/test_nn_init.py recomputes every one.

============ ====================================
nonlinearity gamma = E[sigma(z)^2], z ~ N(0, 1)
============ ====================================
relu         1/2
leaky_relu   (1 + a^2) / 2 with a = 0.01
selu         1
elu          0.644945417
linear       1
identity     1
sigmoid      0.293379036
tanh         0.394294490
gelu         0.425221483
silu         0.355775520
============ ====================================

Before these were computed, elu and sigmoid had 1, gelu and silu 1/2 and tanh 1/(5/3)^2 (torch's gain), none
of them the second moment: with ELU, gamma = 1 shrank Var(z) to about 0.65 per layer at the start.
"""

from __future__ import annotations

import math

import torch

__all__ = ["InitError", "GAMMA", "gamma", "equivariant_std", "init_coefficients"]


class InitError(ValueError):
    """Raised for an unknown initialization mode or nonlinearity."""


#: gamma = E[sigma(z)^2] for z ~ N(0, 1) (supp. eq. 15 at unit pre-activation variance; see the module table)
GAMMA: dict[str, float] = {
    "relu": 0.5,
    "leaky_relu": (1.0 + 0.01**2) / 2.0,
    "selu": 1.0,
    "elu": 0.644945417493,
    "linear": 1.0,
    "identity": 1.0,
    "sigmoid": 0.293379035858,
    "tanh": 0.394294490398,
    "gelu": 0.425221482570,
    "silu": 0.355775519817,
}

MODES = ("fan_in", "fan_out")


def gamma(nonlinearity: str) -> float:
    """gamma of supp. eq. 15: E[sigma(z)^2] for z ~ N(0, 1), case-insensitive name (see the module table)."""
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
