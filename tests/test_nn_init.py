"""The paper's initialization (supp. D.2): gamma is the second moment it is defined as, and the rule keeps it.

gamma_sigma is defined by supp. eq. 15, E[sigma(z)^2] = gamma Var(z), at z ~ N(0, 1). The expected values are
computed here from the torch modules the models use (``ACTIVATIONS``), by quadrature (scipy) and, for the
smooth ones, by Gauss-Hermite (numpy): nothing is read from ``morphsym.nn.init``'s table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import quad

from morphsym.groups import klein4
from morphsym.nn import EMLP, GAMMA, MLP, InitError, gamma
from morphsym.nn.models import ACTIVATIONS
from morphsym.reps import regular


def _second_moment_quad(module: torch.nn.Module) -> float:
    """E[sigma(z)^2] for z ~ N(0, 1), adaptive quadrature on each side of the kink at 0."""

    def integrand(z: float) -> float:
        return float(module(torch.tensor([z], dtype=torch.float64))[0]) ** 2 * math.exp(-z * z / 2)

    total = sum(quad(integrand, a, b, epsabs=1e-12, epsrel=1e-12, limit=200)[0]
                for a, b in ((-math.inf, 0.0), (0.0, math.inf)))
    return total / math.sqrt(2 * math.pi)


def _second_moment_hermite(module: torch.nn.Module, nodes: int = 120) -> float:
    """E[sigma(z)^2] by probabilists' Gauss-Hermite: exact to ~1e-9 for the smooth activations."""
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    y = module(torch.as_tensor(z, dtype=torch.float64)).numpy()
    return float(w @ y**2 / math.sqrt(2 * math.pi))


@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_gamma_is_the_second_moment_of_the_activation_models_use(name):
    module = ACTIVATIONS[name]().double()
    assert gamma(name) == pytest.approx(_second_moment_quad(module), rel=1e-6, abs=1e-9), name
    if name in ("tanh", "sigmoid", "gelu", "silu", "selu", "identity", "linear"):
        # a second, unrelated rule where it converges (smooth, or selu whose kink term is tiny)
        assert gamma(name) == pytest.approx(_second_moment_hermite(module), rel=1e-3), name
    assert gamma(name.upper()) == gamma(name)


def test_every_activation_has_a_gamma_and_unknown_names_are_refused():
    # the models fall back to gamma = 1 ("linear") for an activation missing from the table: none may be missing
    assert set(ACTIVATIONS) == set(GAMMA)
    with pytest.raises(InitError, match="unknown nonlinearity 'swish-ish'"):
        gamma("swish-ish")


def test_closed_forms():
    # relu: half of E[z^2]; leaky: plus a^2 of the other half; selu: its self-normalizing fixed point
    assert gamma("relu") == 0.5 and gamma("leaky_relu") == pytest.approx((1 + 0.01**2) / 2, rel=1e-12)
    assert gamma("selu") == pytest.approx(1.0, abs=1e-6) and gamma("linear") == gamma("identity") == 1.0


def _pre_activation_second_moments(model: torch.nn.Module, x: torch.Tensor) -> np.ndarray:
    """E[z_l^2] (mean over batch and units) of each hidden layer's pre-activation z_l = W_l y_{l-1} + b_l."""
    seen: list[torch.Tensor] = []
    hooks = [lin.register_forward_hook(lambda _m, _i, out: seen.append(out.detach().pow(2).mean()))
             for lin in model.layers[:-1]]
    try:
        with torch.no_grad():
            model(x)
    finally:
        for h in hooks:
            h.remove()
    return torch.stack(seen).numpy()


@pytest.mark.parametrize("activation", ["relu", "leaky_relu", "selu", "elu", "tanh", "sigmoid", "gelu", "silu"])
def test_forward_rule_keeps_the_pre_activation_variance_at_one(activation):
    """N(0, 1) input through 6 hidden layers (128 wide): E[z_l^2] stays 1 in expectation over c (supp. eq. 16).

    Averaged over 6 draws of the coefficients. The gammas this replaced (elu 1, sigmoid 1, gelu 1/2, silu 1/2)
    let it fall to 0.16, 0.19, 0.28 and 0.08 by the sixth layer; the EMLP shares each coefficient between
    |G| = 4 entries, so its average wanders more than the MLP's (hence the wider band).
    """
    G = klein4()
    torch.manual_seed(0)
    models = {"MLP": (MLP(32, 4, 128, 6, activation), (0.75, 1.35)),
              "EMLP": (EMLP(regular(G) * 8, regular(G), 32, 6, activation), (0.5, 2.0))}
    for name, (model, (lo, hi)) in models.items():
        draws = []
        for _ in range(6):
            model.reset_parameters()  # fan_in: Var(c) = m / (lambda_B gamma)
            draws.append(_pre_activation_second_moments(model, torch.randn(512, 32)))
        per_layer = np.mean(draws, axis=0)
        assert per_layer.shape == (6,)
        assert np.all((per_layer > lo) & (per_layer < hi)), (name, activation, np.round(per_layer, 3))
