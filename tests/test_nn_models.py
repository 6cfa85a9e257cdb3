"""EMLP / MLP / registry: equivariance (incl. invariant outputs), layout, init, errors."""

import numpy as np
import pytest
import torch
from test_nn_helpers import all_groups, equivariance_errors, random_signed_rep

from morphsym import groups, reps
from morphsym.nn import EMLP, MLP, EquivariantLinear, ModelError, build_model

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = all_groups()


@pytest.mark.parametrize("name", list(GROUPS))
def test_emlp_equivariant_and_invariant(name):
    G = GROUPS[name]
    rng = np.random.default_rng(1)
    torch.manual_seed(1)
    in_rep, out_rep = random_signed_rep(G, rng), random_signed_rep(G, rng)
    for act in ("relu", "tanh"):
        model = EMLP(in_rep, out_rep, hidden_copies=3, num_layers=2, activation=act)
        for lin in model.layers:
            with torch.no_grad():
                lin.bias_coefficients.normal_()
        x = torch.randn(6, in_rep.dim)
        assert max(equivariance_errors(model, in_rep, out_rep, x)) < 1e-5
        # a zero output would make that trivial: it is non-zero whenever the last layer can map anything
        assert (model(x).abs().sum() > 0) == (reps.hom_dim(model.hidden_rep, out_rep) + reps.hom_dim(
            reps.trivial(G), out_rep) > 0)
    inv = EMLP(in_rep, reps.trivial(G), hidden_copies=2, num_layers=3)
    x = torch.randn(6, in_rep.dim)
    errs = equivariance_errors(inv, in_rep, reps.trivial(G), x)
    assert max(errs) < 1e-5
    assert inv(x).shape == (6, 1)


def test_emlp_layout_and_counts():
    G = groups.klein4()
    R = reps.regular(G)
    model = EMLP(R * 2 + reps.trivial(G), R, hidden_copies=4, num_layers=3)
    lins = model.layers
    assert len(lins) == 4 and all(isinstance(lin, EquivariantLinear) for lin in lins)
    assert [lin.out_features for lin in lins] == [16, 16, 16, 4]
    assert model.num_params == sum(lin.num_params + lin.num_bias_params for lin in lins)
    assert sum(isinstance(m, torch.nn.ReLU) for m in model.net) == 3
    assert EMLP(R, R, 1, 0).layers[0].in_features == 4  # num_layers=0: a single map


def test_mlp_layout_and_registry():
    mlp = MLP(10, 3, hidden=32, num_layers=2, activation="tanh")
    assert [lin.out_features for lin in mlp.layers] == [32, 32, 3]
    assert mlp(torch.randn(4, 10)).shape == (4, 3)
    G = groups.klein4()
    R = reps.regular(G)
    m1 = build_model("mlp", R * 2, R, hidden=64, num_layers=2, activation="relu")
    m2 = build_model("emlp", R * 2, R, hidden=64, num_layers=2, activation="relu")
    assert isinstance(m1, MLP) and isinstance(m2, EMLP)
    assert m2.hidden_copies == 16 and m2.hidden_rep.dim == 64
    assert m2.num_params < m1.num_params
    with pytest.raises(ModelError, match="unknown model 'cnn'"):
        build_model("cnn", R, R, 8, 1, "relu")
    with pytest.raises(ModelError, match="smaller than \\|G\\| = 4"):
        build_model("emlp", R, R, 2, 1, "relu")


def test_bad_model_arguments():
    G = groups.cyclic(2)
    R = reps.regular(G)
    with pytest.raises(ModelError, match="isotypic"):
        EMLP(R, R, 2, 1, basis="isotypic")
    with pytest.raises(ModelError, match="unknown activation 'swish2'"):
        EMLP(R, R, 2, 1, activation="swish2")
    with pytest.raises(ValueError, match="hidden_copies"):
        EMLP(R, R, 0, 1)
    with pytest.raises(ModelError, match="num_layers"):
        MLP(3, 3, 8, -1)
    with pytest.raises(ValueError, match="different groups"):
        EMLP(R, reps.regular(groups.cyclic(3)), 2, 1)


@pytest.mark.parametrize("mode", ["fan_in", "fan_out"])
def test_init_rule_std(mode):
    G = groups.klein4()
    R = reps.regular(G)
    torch.manual_seed(0)
    layer = EquivariantLinear(R * 32, R * 16)  # m = 64, n = 128, lambda_B = m n
    layer.reset_parameters(mode=mode, nonlinearity="relu")
    m, n = 64, 128
    expect = np.sqrt((m if mode == "fan_in" else n) / (layer.lambda_B * 0.5))
    assert layer.lambda_B == m * n
    assert abs(float(layer.coefficients.detach().std()) / expect - 1) < 0.1
    layer.reset_parameters(nonlinearity="tanh")
    assert abs(float(layer.coefficients.detach().std()) / np.sqrt(m / (m * n) * (5 / 3) ** 2) - 1) < 0.1
    layer.reset_parameters(std=0.8)
    assert abs(float(layer.coefficients.detach().std()) / 0.8 - 1) < 0.1
    with pytest.raises(ValueError, match="unknown init mode"):
        layer.reset_parameters(mode="fan_avg")
    with pytest.raises(ValueError, match="unknown nonlinearity"):
        layer.reset_parameters(nonlinearity="softsign")


def test_forward_rule_keeps_activation_variance():
    G = groups.klein4()
    R = reps.regular(G)
    torch.manual_seed(0)
    model = EMLP(R * 16, R * 16, hidden_copies=64, num_layers=6, activation="relu")
    x = torch.randn(1024, 64)
    variances = []
    h = x
    with torch.no_grad():
        for mod in model.net:
            h = mod(h)
            if isinstance(mod, EquivariantLinear):
                variances.append(float(h.var()))
    assert max(variances) / min(variances) < 3.0
    model.reset_parameters(std=0.05)
    with torch.no_grad():
        assert float(model(x).var()) < 1e-3 * variances[-1]


def test_build_model_routes_basis_to_isotypic():
    from morphsym.groups import klein4
    from morphsym.nn import EMLP, IsotypicEMLP, ModelError, build_model
    from morphsym.reps import hom_dim, regular

    G = klein4()
    rep = regular(G) * 2
    orbit = build_model("emlp", rep, rep, 64, 2, basis="orbit")
    iso = build_model("emlp", rep, rep, 64, 2, basis="isotypic")
    assert isinstance(orbit, EMLP) and isinstance(iso, IsotypicEMLP)
    n_orbit = sum(p.numel() for p in orbit.parameters())
    assert n_orbit == sum(p.numel() for p in iso.parameters())
    assert orbit.layers[0].num_params == hom_dim(rep, regular(G) * 16)
    with pytest.raises(ModelError, match="make_emlp"):
        EMLP(rep, rep, 4, 2, basis="isotypic")
    with pytest.raises(ModelError, match="unknown basis"):
        build_model("emlp", rep, rep, 64, 2, basis="fourier")
