"""The paper's initialization of equivariant layers (supp. D.2).

With W = sum_k c_k B[:, :, k] (W of shape (m, n), m outputs, n inputs) and lambda_B = sum B^2, keeping the
activation variance constant (forward rule) needs Var(c) = m / (lambda_B gamma), keeping the gradient
variance constant (backward rule) needs Var(c) = n / (lambda_B gamma). For an unconstrained layer
(lambda_B = m n) these are Kaiming's 1 / (n gamma) and 1 / (m gamma).

The paper defines gamma_sigma by supp. eq. 15, E[sigma(z)^2] = gamma Var(z) for the pre-activation z feeding
the nonlinearity (its examples: relu 1/2, selu 1). At unit pre-activation variance this is the second moment
E[sigma(z)^2], z ~ N(0, 1) (``SECOND_MOMENT``: integrals for torch's modules with default parameters, ELU
alpha 1, LeakyReLU slope 0.01, exact-erf GELU; tests/test_nn_init.py recomputes them). ``GAMMA``, the scalar the
init uses, equals it for relu, leaky_relu, selu, linear and identity (exact for every Var(z) for the homogeneous
ones; N(0, 1) is selu's self-normalizing fixed point). For the other five ``GAMMA`` keeps conventional values
that are *not* the second moment, so with them the forward rule does not hold Var(z) at 1 layer after layer:

============ ========================================= ===============================
nonlinearity GAMMA (used by the init)                  SECOND_MOMENT, E[sigma(z)^2]
============ ========================================= ===============================
relu         1/2                                       1/2
leaky_relu   (1 + a^2) / 2 with a = 0.01               (1 + a^2) / 2
selu         1                                         1
linear       1                                         1
identity     1                                         1
tanh         1 / (5/3)^2 = 0.360 (torch's gain 5/3)    0.394294490
sigmoid      1 (torch's gain 1)                        0.293379036
elu          1 (selu's value)                          0.644945417
gelu         1/2 (relu's value)                        0.425221483
silu         1/2 (relu's value)                        0.355775520
============ ========================================= ===============================

Through 6 hidden layers 128 wide (N(0, 1) input) the conventional values let E[z^2] fall to about 0.16 (elu),
0.19 (sigmoid), 0.28 (gelu), 0.08 (silu) and rise to 1.2 (tanh); with ``SECOND_MOMENT`` the MLP stays in
[0.75, 1.35]. They are kept because every committed result used them, and because switching elu (the
experiments' default) to its second moment made the seeded 64-sample learning test worse (tests/test_learning.py,
4 seeds: MLP test MSE 0.43-0.59 -> 0.92-1.31 of the predict-the-mean error, EMLP 0.18-0.20 -> 0.27-0.32): the
larger init of the last layers, not the signal propagation, dominates with so few samples.
"""

from __future__ import annotations

import math

import torch

__all__ = ["InitError", "GAMMA", "SECOND_MOMENT", "gamma", "equivariant_std", "init_coefficients"]


class InitError(ValueError):
    """Raised for an unknown initialization mode or nonlinearity."""


#: the nonlinearities whose init gamma is their second moment E[sigma(z)^2], z ~ N(0, 1) (supp. eq. 15 exactly)
_SECOND_MOMENT_RULE: dict[str, float] = {
    "relu": 0.5,
    "leaky_relu": (1.0 + 0.01**2) / 2.0,
    "selu": 1.0,
    "linear": 1.0,
    "identity": 1.0,
}

#: the scalar the init uses (the module table: the second moment for relu/leaky_relu/selu/linear/identity only)
GAMMA: dict[str, float] = {
    **_SECOND_MOMENT_RULE,
    "elu": 1.0,
    "sigmoid": 1.0,
    "tanh": 1.0 / (5.0 / 3.0) ** 2,
    "gelu": 0.5,
    "silu": 0.5,
}

#: E[sigma(z)^2] for z ~ N(0, 1): supp. eq. 15's gamma at unit pre-activation variance (quadrature, 1e-12)
SECOND_MOMENT: dict[str, float] = {
    **_SECOND_MOMENT_RULE,
    "elu": 0.644945417493,
    "sigmoid": 0.293379035858,
    "tanh": 0.394294490398,
    "gelu": 0.425221482570,
    "silu": 0.355775519817,
}

MODES = ("fan_in", "fan_out")


def gamma(nonlinearity: str) -> float:
    """The init's gamma for a (case-insensitive) nonlinearity name: ``GAMMA`` (see the module table).

    Args:
        nonlinearity: ``"relu"``, ``"elu"``, ``"selu"``, ``"tanh"``, ``"linear"``, ...

    Returns:
        gamma, the factor of Var(c) = m / (lambda_B gamma).

    Example:
        >>> gamma("ReLU"), gamma("linear")
        (0.5, 1.0)
    """
    try:
        return GAMMA[str(nonlinearity).lower()]
    except KeyError:
        raise InitError(f"unknown nonlinearity {nonlinearity!r}; known: {sorted(GAMMA)}") from None


def equivariant_std(out_dim: int, in_dim: int, lambda_B: float, mode: str = "fan_in",
                    nonlinearity: str = "relu") -> float:
    """std of the coefficients: sqrt(m / (lambda_B gamma)) for fan_in, sqrt(n / (lambda_B gamma)) for fan_out.

    Args:
        out_dim: m, the output width.
        in_dim: n, the input width.
        lambda_B: the sum of squared basis entries (``layer.lambda_B``; m n for an unconstrained layer).
        mode: ``"fan_in"`` or ``"fan_out"``.
        nonlinearity: the nonlinearity feeding the layer (its :func:`gamma`).

    Returns:
        The coefficients' standard deviation.

    Example:
        >>> round(equivariant_std(32, 64, 32 * 64, "fan_in", "relu"), 4)     # Kaiming's sqrt(2 / 64)
        0.1768
    """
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
