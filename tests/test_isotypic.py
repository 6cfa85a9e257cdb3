"""IsotypicLinear / IsotypicEMLP: equivariance, equality of function with the orbit-basis layers, init, bench."""

import json

import numpy as np
import pytest
import torch

from morphsym.groups import cyclic, dihedral, direct_product, klein4
from morphsym.nn import EMLP, EquivariantLinear, EquivariantShapeError
from morphsym.nn.isotypic import (
    IsotypicEMLP,
    IsotypicLinear,
    NotEquivariantError,
    choose_basis,
    make_emlp,
)
from morphsym.reps import direct_sum, hom_dim, regular, signed_perm, trivial

GROUPS = {
    "C2": lambda: cyclic(2),
    "K4": klein4,
    "C2^3": lambda: direct_product(klein4(), cyclic(2)),
    "C3": lambda: cyclic(3),
    "D4": lambda: dihedral(4),
}


def _mats(rep):
    return torch.as_tensor(rep.matrices(), dtype=torch.float32)


def _rel_equiv_error(f, in_rep, out_rep, x):
    f = torch.no_grad()(f)
    y = f(x)
    Mi, Mo = _mats(in_rep), _mats(out_rep)
    errs = [(f(x @ Mi[g].T) - y @ Mo[g].T).norm() / y.norm() for g in range(len(in_rep.group))]
    return float(max(errs))


def _signed_rep(G):
    """A signed-permutation rep: the regular rep twisted by a sign character (where G has one besides 1)."""
    from morphsym.irreps import real_irreps

    sign = [ir for ir in real_irreps(G) if ir.dim == 1 and not ir.is_trivial]
    if not sign:
        return None
    reg = regular(G)
    chi = sign[0].character.astype(np.int64)
    return signed_perm(G, {g: (reg.perms[g], np.full(len(G), chi[g])) for g in G.generator_indices})


def _pairs(G):
    reg = regular(G)
    mixed = direct_sum(reg, trivial(G, 2), reg)
    pairs = [(reg * 3, reg * 2), (mixed, reg * 3), (reg * 2, trivial(G, 3)), (mixed, mixed)]
    s = _signed_rep(G)
    if s is not None:
        pairs.append((direct_sum(s, reg), s * 2))
    return pairs


@pytest.mark.parametrize("name", list(GROUPS))
def test_isotypic_linear_equivariant_and_param_count(name):
    torch.manual_seed(0)
    G = GROUPS[name]()
    for a, b in _pairs(G):
        lay = IsotypicLinear(a, b)
        if lay.bias is not None:
            with torch.no_grad():
                lay.bias.normal_()
        ref = EquivariantLinear(a, b)
        assert lay.num_params == hom_dim(a, b) == ref.num_params
        assert lay.num_bias_params == ref.num_bias_params
        assert sum(p.numel() for p in lay.parameters()) == ref.num_params + ref.num_bias_params
        x = torch.randn(6, a.dim)
        assert _rel_equiv_error(lay, a, b, x) < 1e-5


@pytest.mark.parametrize("name", list(GROUPS))
def test_equal_function_with_orbit_layer(name):
    """Orbit coefficients -> dense W -> blocks: the same outputs, and back to the same dense W."""
    torch.manual_seed(1)
    G = GROUPS[name]()
    for a, b in _pairs(G):
        ref = EquivariantLinear(a, b)
        with torch.no_grad():
            ref.coefficients.normal_()
            if ref.bias_coefficients is not None:
                ref.bias_coefficients.normal_()
        iso = IsotypicLinear.from_linear(ref)
        x = torch.randn(5, 3, a.dim)  # leading batch dimensions
        with torch.no_grad():
            y_ref, y_iso = ref(x), iso(x)
        assert y_iso.shape == y_ref.shape
        assert float((y_iso - y_ref).norm() / y_ref.norm()) < 1e-5
        W, bias = iso.dense_weight()
        np.testing.assert_allclose(W.numpy(), ref.weight.detach().double().numpy(), atol=1e-5)


@pytest.mark.parametrize("name", list(GROUPS))
def test_isotypic_emlp_equivariant_and_equal_to_emlp(name):
    torch.manual_seed(2)
    G = GROUPS[name]()
    reg = regular(G)
    in_rep = direct_sum(reg, trivial(G, 1))
    for out_rep in (reg * 2, trivial(G, 2)):
        m = IsotypicEMLP(in_rep, out_rep, hidden_copies=3, num_layers=2, activation="elu")
        x = torch.randn(8, in_rep.dim)
        assert _rel_equiv_error(m, in_rep, out_rep, x) < 1e-5
        ref = EMLP(in_rep, out_rep, 3, 2, "elu")
        for lin in ref.layers:
            with torch.no_grad():
                if lin.bias_coefficients is not None:
                    lin.bias_coefficients.normal_()
        iso = IsotypicEMLP.from_emlp(ref)
        assert iso.num_params == ref.num_params
        with torch.no_grad():
            y = ref(x)
            assert float((iso(x) - y).norm() / y.norm()) < 1e-5


def test_uniform_fast_path_and_state_dict():
    G = klein4()
    rep = regular(G) * 8
    lay = IsotypicLinear(rep, rep)
    assert lay.uniform
    assert set(lay.state_dict()) == {"blocks", "bias", "_extra_state"}  # change-of-basis buffers are not persistent
    assert lay.blocks.shape == (4, 8, 8)
    D4 = regular(dihedral(4)) * 2
    assert not IsotypicLinear(D4, D4).uniform


def test_init_matches_orbit_rule_variance():
    """E ||W||_F^2 = m / gamma (fan_in) or n / gamma (fan_out) under the orbit rule; the isotypic init matches."""
    torch.manual_seed(3)
    G = klein4()
    reg = regular(G)
    cases = [(reg * 32, reg * 16, "fan_in"), (reg * 16, reg * 32, "fan_out"),
             (direct_sum(reg * 4, trivial(G, 3)), reg * 32, "fan_in")]
    for a, b, mode in cases:
        norms_iso, norms_orb = [], []
        for _ in range(8):
            lay = IsotypicLinear(a, b)
            lay.reset_parameters(mode=mode, nonlinearity="relu")
            norms_iso.append(float(lay.dense_weight()[0].pow(2).sum()))
            ref = EquivariantLinear(a, b)
            ref.reset_parameters(mode=mode, nonlinearity="relu")
            norms_orb.append(float(ref.weight.detach().pow(2).sum()))
        expected = (b.dim if mode == "fan_in" else a.dim) / 0.5
        assert abs(np.mean(norms_iso) / expected - 1) < 0.1
        assert abs(np.mean(norms_iso) / np.mean(norms_orb) - 1) < 0.1


def test_bad_input_raises():
    G = klein4()
    reg = regular(G)
    lay = IsotypicLinear(reg * 2, reg)
    with pytest.raises(EquivariantShapeError, match="last dimension"):
        lay(torch.randn(3, 5))
    with pytest.raises(NotEquivariantError, match="not G-equivariant"):
        lay.load_dense(torch.randn(4, 8))
    with pytest.raises(EquivariantShapeError, match="shape"):
        lay.load_dense(torch.randn(8, 4))
    with pytest.raises(ValueError, match="different groups"):
        IsotypicLinear(reg, regular(cyclic(2)))
    with pytest.raises(ValueError, match="basis"):
        make_emlp(reg, reg, 2, 1, basis="fourier")


def test_choose_basis_and_make_emlp():
    """make_emlp(basis="auto") builds the model the planner picks (tests/test_nn_auto_basis.py has the rule)."""
    K4, C3 = klein4(), cyclic(3)
    assert choose_basis(regular(K4), 2, batch=1) == "orbit"  # width 8, batch 1: the block path's kernels do not pay
    assert choose_basis(regular(K4), 512) == "isotypic"
    assert choose_basis(regular(C3), 512) == "isotypic"  # width 1536
    assert isinstance(make_emlp(regular(K4), trivial(K4), 512, 2, basis="auto"), IsotypicEMLP)
    assert isinstance(make_emlp(regular(K4), trivial(K4), 2, 1, basis="auto", batch=1), EMLP)


def test_bench_json_keys(capsys):
    from morphsym.bench.isotypic import main

    assert main(["--json", "--groups", "C2", "K4", "--widths", "16", "--batches", "4", "--repeats", "1"]) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.strip().splitlines()]
    assert [r["group"] for r in lines] == ["C2", "K4"]
    for r in lines:
        assert set(r) == {"group", "width", "batch", "train_ratio", "fwd_ratio"}
        assert r["width"] == 16 and r["batch"] == 4 and r["train_ratio"] > 0 and r["fwd_ratio"] > 0


def test_cli_forwards_to_isotypic_bench(capsys):
    from morphsym.cli.main import main

    rc = main(["bench", "layers", "--isotypic", "--json", "--groups", "C2xC2xC2", "--widths", "16", "--batches", "2",
               "--repeats", "1"])
    assert rc == 0
    rows = [json.loads(s) for s in capsys.readouterr().out.strip().splitlines()]
    assert len(rows) == 1 and rows[0]["group"] == "C2xC2xC2"
    assert main(["bench", "layers", "--isotypic", "--groups", "Q8"]) == 2  # unknown group: one-line error


def test_dense_reps_beyond_the_orbit_layer_guard():
    """A wide non-permutation rep (beyond the old dense fallback's 4096 entries): both layers build it, equal counts."""
    from morphsym.irreps import real_irreps
    from morphsym.reps import Rep, copies

    G = dihedral(4)
    E = [ir for ir in real_irreps(G) if ir.dim == 2][0]
    R, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((2, 2)))
    rot = Rep(G, matrices=np.einsum("ij,gjk,lk->gil", R, E.matrices, R))  # not a signed permutation
    a, b = copies(rot, 40), regular(G) * 8
    lin = EquivariantLinear(a, b)
    assert lin.schur is not None and lin.num_params == hom_dim(a, b)
    assert _rel_equiv_error(lin, a, b, torch.randn(4, a.dim)) < 1e-5
    lay = IsotypicLinear(a, b)
    assert lay.num_params == hom_dim(a, b) == 40 * 8 * 2
    assert _rel_equiv_error(lay, a, b, torch.randn(4, a.dim)) < 1e-5


def test_double_model_is_equivariant_to_float64_precision():
    """Q and the endomorphism bases are re-cast from their float64 source on .double() (they were kept at their
    float32 rounding: equivariance 4e-8 - 1.5e-7 in float64), also after a float16 round trip."""
    from morphsym.nn import make_emlp
    from morphsym.reps import dense

    C3 = cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    V = dense(C3, {C3.names[1]: np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])})
    g = torch.as_tensor(V.matrix(1))
    for moves in (("double",), ("half", "double"), ("to64",)):
        torch.manual_seed(0)
        model = make_emlp(V, V, 2, 1, basis="isotypic")
        for m in moves:
            model = model.to(torch.float64) if m == "to64" else getattr(model, m)()
        x = torch.randn(64, 3, dtype=torch.float64)
        err = (model(x @ g.T) - model(x) @ g.T).abs().max().item()
        assert err < 1e-12, (moves, err)
        for name, buf in model.named_buffers():
            assert buf.dtype == torch.float64, name
