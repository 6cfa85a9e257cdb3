"""Any orthogonal rep through the drop-in layers: rotation (vector) and pseudo-vector actions
of C3, D3, D4 and TriFinger's identified actions, in EquivariantLinear, EquivariantConv1d, EMLP, make_emlp and
build_model. Expected values: hom_dim from characters, and equivariance checked with the reps' own matrices."""

import numpy as np
import pytest
import torch

import morphsym.observables  # noqa: F401  (installs Robot.observation, used below)
from morphsym import groups, reps
from morphsym.nn import EMLP, EquivariantConv1d, EquivariantLinear, build_model, make_emlp


def _rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def vector_rep(name: str, pseudo: bool = False):
    """The 3-D action of C_n (rotation about z) or D_n (plus the mirror y -> -y); pseudo: times det."""
    n = int(name[1:])
    G = groups.cyclic(n) if name[0] == "C" else groups.dihedral(n)
    images = {"r": _rot(2 * np.pi / n)}
    if name[0] == "D":
        images["s"] = np.diag([1.0, -1.0, 1.0]) * (-1.0 if pseudo else 1.0)
    return G, reps.dense(G, images)


def _act(rep, g, x):
    return torch.as_tensor(rep.apply(g, x.detach().double().numpy()), dtype=torch.float32)


@torch.no_grad()
def rel_equiv_error(f, in_rep, out_rep, x):
    y = f(x)
    errs = [float((f(_act(in_rep, g, x)) - _act(out_rep, g, y)).abs().max()) for g in range(len(in_rep.group))]
    return max(errs) / max(float(y.abs().max()), 1e-12)


CASES = [("C3", False), ("D3", False), ("D3", True), ("D4", False), ("D4", True)]


@pytest.mark.parametrize("name,pseudo", CASES)
def test_linear_and_conv_on_vector_reps(name, pseudo):
    G, V = vector_rep(name, pseudo)
    assert not V.is_signed_perm or name == "D4"  # D4's 90-degree rotation is a signed permutation
    a, b = V * 20, V * 7 + reps.regular(G) * 3
    lin = EquivariantLinear(a, b)
    assert lin.num_params == reps.hom_dim(a, b)
    with torch.no_grad():
        lin.bias_coefficients.normal_()
    x = torch.randn(6, a.dim)
    assert rel_equiv_error(lin, a, b, x) < 1e-5
    lin.eval()
    assert rel_equiv_error(lin, a, b, x) < 1e-5
    conv = EquivariantConv1d(a, b, 3, padding=1)
    assert conv.num_params == reps.hom_dim(a, b)
    xc = torch.randn(2, a.dim, 5)
    f = lambda z: conv(z.reshape(-1, 5, a.dim).transpose(1, 2)).transpose(1, 2).reshape(z.shape[0], -1)  # noqa: E731
    xs = xc.transpose(1, 2).reshape(2, -1)  # time-major flattening so the rep acts per time step
    big_in, big_out = reps.copies(a, 5), reps.copies(b, 5)
    assert rel_equiv_error(f, big_in, big_out, xs) < 1e-5


@pytest.mark.parametrize("name,pseudo", CASES)
@pytest.mark.parametrize("basis", ["orbit", "isotypic", "auto"])
def test_emlp_on_vector_reps(name, pseudo, basis):
    G, V = vector_rep(name, pseudo)
    a, b = V * 4, V * 2
    net = make_emlp(a, b, 8, 2, "relu", basis=basis)
    x = torch.randn(5, a.dim)
    assert rel_equiv_error(net, a, b, x) < 1e-5
    m = build_model("emlp", a, b, hidden=8 * len(G), num_layers=2, basis=basis)
    assert sum(p.numel() for p in m.parameters()) == sum(p.numel() for p in net.parameters())


def test_c3_2100_layer_trains_and_counts():
    G, V = vector_rep("C3")
    R = V * 700
    lin = EquivariantLinear(R, R)
    # trivial (T = 1) + E (complex type, T = 2): (1 + 2) k^2
    assert lin.num_params == reps.hom_dim(R, R) == 3 * 700 * 700
    x = torch.randn(4, R.dim)
    with torch.enable_grad():
        lin(x).square().sum().backward()
    assert rel_equiv_error(lin, R, R, x) < 1e-5
    assert lin.coefficients.grad is not None and torch.isfinite(lin.coefficients.grad).all()


def test_trifinger_identified_actions():
    from morphsym.robots import load_robot

    rob = load_robot("trifinger")
    rin = rob.observation(["q_js", "v_js"]).rep
    rout = rob.observation(["com_momentum"]).rep
    assert not rout.is_signed_perm
    for model in (build_model("emlp", rin, rout, hidden=24, num_layers=2),
                  EMLP(rin, rout, 4, 1), make_emlp(rin, rout, 8, 1, basis="isotypic")):
        assert rel_equiv_error(model, rin, rout, torch.randn(7, rin.dim)) < 1e-5
