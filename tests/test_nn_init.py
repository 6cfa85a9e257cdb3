"""The paper's initialization (supp. D.2): the gamma table is what morphsym.nn.init documents, and the rule keeps
the pre-activation variance at 1 when gamma is supp. eq. 15's E[sigma(z)^2] (z ~ N(0, 1)).

Expected values are computed here from the torch modules the models use (``ACTIVATIONS``), by quadrature (scipy)
and, for the smooth ones, Gauss-Hermite (numpy); the conventional entries from torch's ``calculate_gain``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import quad

from morphsym.groups import klein4
from morphsym.nn import EMLP, GAMMA, MLP, InitError, gamma
from morphsym.nn.init import SECOND_MOMENT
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


#: the entries of GAMMA that are the second moment (the rest are the conventions of the module table)
EXACT = ("relu", "leaky_relu", "selu", "linear", "identity")


@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_second_moment_table_is_the_integral_for_the_activation_models_use(name):
    module = ACTIVATIONS[name]().double()
    assert SECOND_MOMENT[name] == pytest.approx(_second_moment_quad(module), rel=1e-6, abs=1e-9), name
    if name in ("tanh", "sigmoid", "gelu", "silu", "selu", "identity", "linear"):
        # a second, unrelated rule where it converges (smooth, or selu whose kink term is tiny)
        assert SECOND_MOMENT[name] == pytest.approx(_second_moment_hermite(module), rel=1e-3), name


def test_gamma_is_the_second_moment_where_documented_and_the_stated_convention_elsewhere():
    for name in EXACT:
        assert gamma(name) == pytest.approx(_second_moment_quad(ACTIVATIONS[name]().double()), rel=1e-6), name
    # conventions: torch's gains (gamma = 1 / gain^2) for tanh and sigmoid, selu's 1 for elu, relu's 1/2 for
    # gelu and silu; each differs from the second moment by more than 10 %
    assert gamma("tanh") == pytest.approx(1 / torch.nn.init.calculate_gain("tanh") ** 2, rel=1e-12)
    assert gamma("sigmoid") == pytest.approx(1 / torch.nn.init.calculate_gain("sigmoid") ** 2, rel=1e-12)
    assert gamma("elu") == gamma("selu") and gamma("gelu") == gamma("silu") == gamma("relu")
    for name in set(GAMMA) - set(EXACT):
        assert abs(gamma(name) / SECOND_MOMENT[name] - 1) > 0.08, name
    assert all(gamma(name.upper()) == gamma(name) for name in GAMMA)


def test_every_activation_has_a_gamma_and_unknown_names_are_refused():
    # the models fall back to gamma = 1 ("linear") for an activation missing from the table: none may be missing
    assert set(ACTIVATIONS) == set(GAMMA) == set(SECOND_MOMENT)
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


def _per_layer(make, draws: int = 6) -> np.ndarray:
    torch.manual_seed(0)
    model = make()
    out = []
    for _ in range(draws):
        model.reset_parameters()  # fan_in: Var(c) = m / (lambda_B gamma)
        out.append(_pre_activation_second_moments(model, torch.randn(512, 32)))
    return np.mean(out, axis=0)


@pytest.mark.parametrize("activation", ["relu", "leaky_relu", "selu", "elu", "tanh", "sigmoid", "gelu", "silu"])
def test_forward_rule_with_the_second_moment_keeps_the_pre_activation_variance_at_one(activation, monkeypatch):
    """N(0, 1) input through 6 hidden layers (128 wide): E[z_l^2] stays 1 in expectation over c (supp. eq. 16)
    when gamma = E[sigma(z)^2]. Averaged over 6 draws of the coefficients; the EMLP shares each coefficient
    between |G| = 4 entries, so its average wanders more than the MLP's (hence the wider band)."""
    monkeypatch.setitem(GAMMA, activation, SECOND_MOMENT[activation])  # the default for the EXACT ones
    G = klein4()
    for name, make, (lo, hi) in (("MLP", lambda: MLP(32, 4, 128, 6, activation), (0.75, 1.35)),
                                 ("EMLP", lambda: EMLP(regular(G) * 8, regular(G), 32, 6, activation), (0.5, 2.0))):
        per_layer = _per_layer(make)
        assert per_layer.shape == (6,)
        assert np.all((per_layer > lo) & (per_layer < hi)), (name, activation, np.round(per_layer, 3))


def test_the_conventional_elu_gamma_lets_the_variance_fall_as_documented():
    """The module docstring's warning, pinned: with GAMMA["elu"] = 1 the sixth layer's E[z^2] is far below 1."""
    per_layer = _per_layer(lambda: MLP(32, 4, 128, 6, "elu"))
    assert per_layer[0] == pytest.approx(1.0, abs=0.1) and per_layer[-1] < 0.3 and np.all(np.diff(per_layer) < 0)
