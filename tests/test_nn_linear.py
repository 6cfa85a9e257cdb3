"""EquivariantLinear: equivariance, parameter counts, storage, state_dict, eval cache, errors, gradients."""

import numpy as np
import pytest
import torch
from test_nn_helpers import (
    act,
    all_groups,
    conjugate,
    equivariance_errors,
    random_signed_rep,
    sign_characters,
    sign_rep,
)

from morphsym import groups, reps
from morphsym.nn import BasisError, EquivariantLinear, EquivariantShapeError
from morphsym.nn.basis import DENSE_FALLBACK_MAX_ENTRIES, dense_hom_basis, orbit_basis

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = all_groups()


@pytest.mark.parametrize("name", list(GROUPS))
def test_regular_copies_equivariant_and_counted(name):
    G = GROUPS[name]
    torch.manual_seed(0)
    R = reps.regular(G)
    in_rep, out_rep = R * 3 + reps.trivial(G), R * 2
    layer = EquivariantLinear(in_rep, out_rep)
    with torch.no_grad():
        layer.bias_coefficients.normal_()
    x = torch.randn(7, in_rep.dim)
    assert max(equivariance_errors(layer, in_rep, out_rep, x)) < 1e-5
    assert layer.num_params == reps.hom_dim(in_rep, out_rep)
    assert layer.num_params < in_rep.dim * out_rep.dim


@pytest.mark.parametrize("name", list(GROUPS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_signed_reps(name, seed):
    G = GROUPS[name]
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    in_rep, out_rep = random_signed_rep(G, rng), random_signed_rep(G, rng)
    layer = EquivariantLinear(in_rep, out_rep)
    with torch.no_grad():
        layer.coefficients.normal_()
        layer.bias_coefficients.normal_()
    x = torch.randn(5, in_rep.dim)
    assert max(equivariance_errors(layer, in_rep, out_rep, x)) < 1e-5  # also when Hom_G = 0 (W = 0 exactly)
    assert (layer.weight.abs().sum() > 0) == (reps.hom_dim(in_rep, out_rep) > 0)
    assert layer.num_params == reps.hom_dim(in_rep, out_rep)
    # the bias is invariant
    b = layer.bias
    for g in range(len(G)):
        assert torch.allclose(act(out_rep, g, b), b, atol=1e-6)


def test_forced_zero_orbits():
    G = groups.klein4()
    chi = [c for c in sign_characters(G) if c.min() < 0][0]
    rng = np.random.default_rng(3)
    in_rep = conjugate(reps.trivial(G, 3) + sign_rep(G, chi) * 2, rng)
    out_rep = reps.trivial(G, 2) + sign_rep(G, chi)
    ob = orbit_basis(in_rep, out_rep)
    # Hom(trivial, sign) and Hom(sign, trivial) entries are forced to zero: 2*2 + 1*3 zeros out of 15
    assert ob.num_params == reps.hom_dim(in_rep, out_rep) == 2 * 3 + 1 * 2
    assert ob.num_nonzero == ob.num_params
    layer = EquivariantLinear(in_rep, out_rep)
    with torch.no_grad():
        layer.coefficients.normal_()
    W = layer.weight.detach().numpy()
    assert np.count_nonzero(W) == ob.num_nonzero
    x = torch.randn(4, in_rep.dim)
    assert max(equivariance_errors(layer, in_rep, out_rep, x)) < 1e-5
    # no bias component on the sign coordinate
    assert layer.num_bias_params == 2


def test_fixed_point_formula_only_for_unsigned():
    G = groups.klein4()
    R = reps.regular(G)
    for a, b in [(R * 2, R * 3), (R + reps.trivial(G), R), (reps.trivial(G, 2), R * 2)]:
        assert EquivariantLinear(a, b).num_params == reps.fixed_point_count(a, b) == reps.hom_dim(a, b)
    chi = [c for c in sign_characters(G) if c.min() < 0][0]
    signed = sign_rep(G, chi) + R
    layer = EquivariantLinear(signed, reps.trivial(G) + R)
    assert layer.num_params == reps.hom_dim(signed, reps.trivial(G) + R)
    assert reps.fixed_point_count(signed, reps.trivial(G) + R) != layer.num_params


def test_storage_is_one_int32_per_entry():
    G = groups.klein4()
    R = reps.regular(G)
    layer = EquivariantLinear(R * 16, R * 8)
    assert layer.basis_index.dtype == torch.int32
    assert layer.basis_index.numel() == 32 * 64
    assert layer.stored_bytes() / (32 * 64) < 6
    assert layer.lambda_B == 32 * 64  # free orbits: every entry is +-c_k
    names = [n for n, _ in layer.named_buffers()]
    assert "basis_index" in names and not any(t.dim() == 2 and t.is_floating_point() for t in layer.buffers())


def test_state_dict_only_coefficients_and_load_in_both_modes():
    G = groups.dihedral(4)
    R = reps.regular(G)
    a, b = EquivariantLinear(R * 2, R), EquivariantLinear(R * 2, R)
    with torch.no_grad():
        a.bias_coefficients.normal_()
    sd = a.state_dict()
    assert set(sd) == {"coefficients", "bias_coefficients", "_extra_state"}  # + the group/rep fingerprint
    x = torch.randn(3, 16)
    for mode in (True, False):
        b.train(mode)
        with torch.no_grad():
            b(x)  # populate any cache
        b.load_state_dict(sd)
        with torch.no_grad():
            assert torch.allclose(b(x), a(x))


def test_eval_cache_invalidation():
    G = groups.cyclic(3)
    R = reps.regular(G)
    layer = EquivariantLinear(R * 2, R * 2).eval()
    other = EquivariantLinear(R * 2, R * 2)
    x = torch.randn(4, 6)
    with torch.no_grad():
        y0 = layer(x)
        assert layer.weight is layer.weight  # cached in eval
        layer.load_state_dict(other.state_dict())  # load in eval mode: no stale weight
        assert torch.allclose(layer(x), other(x))
        assert not torch.allclose(layer(x), y0)
    # an optimizer step in eval mode is seen by the next no-grad forward
    opt = torch.optim.SGD(layer.parameters(), lr=0.1)
    with torch.no_grad():
        before = layer(x).clone()
    layer(x).pow(2).sum().backward()
    assert layer.coefficients.grad is not None and layer.coefficients.grad.abs().sum() > 0
    opt.step()
    with torch.no_grad():
        after = layer(x)
    assert not torch.allclose(before, after)
    layer.train()
    assert layer._cache is None
    assert torch.allclose(layer(x).detach(), after)


def test_eval_cache_tracks_edits_exactly():
    G = groups.cyclic(3)
    R = reps.regular(G)
    layer = EquivariantLinear(R * 2, R * 2).eval()
    x = torch.randn(4, 6)
    with torch.no_grad():
        y0 = layer(x)
        layer.coefficients.mul_(2.0)
        y1 = layer(x)
    assert torch.allclose(y1, 2 * y0, atol=1e-5)  # bias is zero at init


def test_rotation_c3_isotypic_path():
    """A 120-degree rotation is not a signed permutation: the layer goes through the Schur blocks."""
    G = groups.cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    rot = reps.dense(G, {G.generators[0]: np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])})
    assert not rot.is_signed_perm
    in_rep = rot + reps.regular(G)
    out_rep = rot * 2
    layer = EquivariantLinear(in_rep, out_rep)
    assert layer.schur is not None and layer.basis_index is None and layer.basis_matrix is None
    assert layer.num_params == reps.hom_dim(in_rep, out_rep)
    with torch.no_grad():
        layer.bias_coefficients.normal_()
    x = torch.randn(5, in_rep.dim)
    assert max(equivariance_errors(layer, in_rep, out_rep, x)) < 1e-5
    assert layer.num_bias_params == 2  # the two z axes
    # the expanded weight spans exactly the nullspace basis of the dense constraint (independent computation)
    B = dense_hom_basis(in_rep, out_rep)
    assert B.shape[1] == layer.num_params
    W = layer.weight.detach().double().numpy().reshape(-1)
    assert np.linalg.norm(W - B @ (B.T @ W)) < 1e-6 * np.linalg.norm(W)
    y_train = layer(x)
    layer.eval()
    assert torch.allclose(layer(x), y_train, atol=1e-5)  # eval (cached dense W) = train (block products)
    big = rot * 30  # 8100 entries: beyond the old dense fallback
    lay = EquivariantLinear(big, big)
    assert lay.num_params == reps.hom_dim(big, big)
    assert max(equivariance_errors(lay, big, big, torch.randn(3, 90))) < 1e-5
    with pytest.raises(BasisError, match=f"8100.*{DENSE_FALLBACK_MAX_ENTRIES}.*EquivariantLinear"):
        dense_hom_basis(big, big)


def test_bad_inputs():
    R2, R3 = reps.regular(groups.cyclic(2)), reps.regular(groups.cyclic(3))
    with pytest.raises(BasisError, match="different groups"):
        EquivariantLinear(R2, R3)
    EquivariantLinear(R2, reps.regular(groups.cyclic(2)))  # equal groups (same table and names) combine
    with pytest.raises(BasisError, match="Rep"):
        EquivariantLinear(4, R2)
    layer = EquivariantLinear(R2 * 3, R2)
    with pytest.raises(EquivariantShapeError, match="in_rep.dim = 6.*\\(2, 5\\)"):
        layer(torch.randn(2, 5))
    assert isinstance(EquivariantShapeError("x"), ValueError)


def test_gradcheck_float64():
    G = groups.klein4()
    rng = np.random.default_rng(5)
    in_rep, out_rep = random_signed_rep(G, rng), reps.regular(G) * 2
    layer = EquivariantLinear(in_rep, out_rep).double()
    x = torch.randn(3, in_rep.dim, dtype=torch.float64)

    def f(c, b):
        return torch.func.functional_call(layer, {"coefficients": c, "bias_coefficients": b}, (x,))

    c = layer.coefficients.detach().clone().requires_grad_()
    b = torch.randn(layer.num_bias_params, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(f, (c, b))


def test_matches_dense_projection_gradient():
    """The coefficient gradient equals sum over each orbit of +-dL/dW."""
    G = groups.dihedral(4)
    R = reps.regular(G)
    layer = EquivariantLinear(R, R * 2)
    x = torch.randn(6, 8)
    w = layer.weight
    w.retain_grad()
    torch.nn.functional.linear(x, w).pow(2).sum().backward()
    W = w.detach().numpy().ravel()
    c = layer.coefficients.detach().numpy()
    gw = w.grad.numpy().ravel()
    expect = np.zeros(layer.num_params)
    for k in range(layer.num_params):  # entries equal to +c_k or -c_k (coefficients are distinct)
        expect[k] = gw[np.isclose(W, c[k])].sum() - gw[np.isclose(W, -c[k])].sum()
    assert np.allclose(layer.coefficients.grad.numpy(), expect, atol=1e-5)


def test_threaded_index_add_matches_serial():
    from morphsym.nn.linear import _index_add

    torch.manual_seed(0)
    n, size = 700_000, 1000
    index = torch.randint(0, size, (n,), dtype=torch.int32)
    src = torch.randn(n, dtype=torch.float64)
    expect = torch.zeros(size, dtype=torch.float64).index_add_(0, index, src)
    got = _index_add(size, index, src)
    if torch.get_num_threads() >= 2:
        assert n // (1 << 18) >= 2  # the threaded path is taken
    assert torch.allclose(got, expect)
    src2 = torch.randn(n, 3, dtype=torch.float64)
    assert torch.allclose(_index_add(size, index, src2), torch.zeros(size, 3, dtype=torch.float64).index_add_(
        0, index, src2))


def test_compact_ext_layouts():
    G = groups.klein4()
    R = reps.regular(G)
    perm = orbit_basis(R * 2, R)
    assert not perm.has_negative and not perm.has_zero and perm.index.max() < perm.num_params
    chi = [c for c in sign_characters(G) if c.min() < 0][0]
    zero = orbit_basis(reps.trivial(G) + sign_rep(G, chi), reps.trivial(G))
    assert zero.has_zero and not zero.has_negative and zero.index.max() == zero.num_params
    signed = orbit_basis(reps.tensor(R, sign_rep(G, chi)), R)
    assert signed.has_negative and signed.index.max() < 2 * signed.num_params


@pytest.mark.parametrize("name", ["C2", "K4", "D4", "C3"])
def test_lifted_products_match_gather_path(name, monkeypatch):
    import morphsym.nn.linear as lin_mod

    monkeypatch.setattr(lin_mod, "LIFT_MIN_ENTRIES", 0)
    G = GROUPS[name]
    R = reps.regular(G)
    chi = sign_characters(G)[-1]
    signed = reps.tensor(R, sign_rep(G, chi))
    for in_rep, out_rep, has_out in [(R * 3, R * 2, True), (signed * 2, signed * 3, True),
                                     (reps.tensor(R, R), R, False)]:
        layer = EquivariantLinear(in_rep, out_rep)
        assert layer._lift is not None and (layer._out_lift is not None) == has_out
        with torch.no_grad():
            layer.bias_coefficients.normal_()
        x = torch.randn(2, 3, in_rep.dim, requires_grad=True)
        outs = []
        for path in ["gather", "lift"] + (["out_lift"] if has_out else []):
            monkeypatch.setattr(layer, "_train_path", lambda rows, p=path: p)
            y = layer(x)
            grads = torch.autograd.grad(y.pow(2).sum(), [x, layer.coefficients, layer.bias_coefficients])
            outs.append((y.detach(), *grads))
            assert max(equivariance_errors(layer, in_rep, out_rep, x.detach()[0])) < 1e-5
        for other in outs[1:]:
            for a, b in zip(outs[0], other):
                assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)
    assert EquivariantLinear(R * 2, reps.trivial(G))._lift is None  # not bijective: gather path


def test_train_path_cost_model():
    G = groups.klein4()
    R = reps.regular(G)
    layer = EquivariantLinear(R * 512, R * 512)
    assert layer._train_path(256) == "lift"  # N n d_out = 2M values vs 4M for the gather
    assert EquivariantLinear(R * 512, R * 128)._train_path(256) == "gather"  # 1M values vs 2M for the lift
    assert EquivariantLinear(R * 128, R * 512)._train_path(256) == "lift"  # 0.5M vs 1M
    assert EquivariantLinear(R * 256, R * 256)._train_path(256) == "lift"  # a tie goes to the lift
    assert EquivariantLinear(R * 512, R * 8)._train_path(256) == "gather"  # narrow output
    assert layer._train_path(4096) == "gather"
    assert layer._train_path(0) == "gather"


def test_empty_batch_and_leading_dims_in_train_mode():
    G = groups.klein4()
    R = reps.regular(G)
    layer = EquivariantLinear(R * 64, R * 64)  # 65536 entries: the lifted product is available
    assert layer._lift is not None
    assert layer(torch.randn(0, 256)).shape == (0, 256)
    x = torch.randn(2, 3, 256)
    assert layer(x).shape == (2, 3, 256)
    with torch.no_grad():
        assert torch.allclose(layer(x), torch.nn.functional.linear(x, layer.weight, layer.bias), atol=1e-5)


@pytest.mark.parametrize("has_negative,has_zero", [(False, False), (True, False), (False, True), (True, True)])
def test_custom_gather_matches_native(has_negative, has_zero):
    from morphsym.nn.linear import _SignedGather

    torch.manual_seed(1)
    r, n = 5000, 600_000
    size = r * (1 + has_negative) + has_zero
    index = torch.randint(0, size, (n,), dtype=torch.int32)
    c = torch.randn(r, 2, dtype=torch.float64, requires_grad=True)
    g = torch.randn(n, 2, dtype=torch.float64)
    got = _SignedGather.apply(c, index, has_negative, has_zero)
    (gc,) = torch.autograd.grad(got, c, g)
    parts = [c] + ([-c] if has_negative else []) + ([torch.zeros(1, 2, dtype=c.dtype)] if has_zero else [])
    ref = torch.cat(parts)[index.long()]
    (gr,) = torch.autograd.grad(ref, c, g)
    assert torch.equal(got, ref)
    assert torch.allclose(gc, gr)


def test_eval_mode_with_gradients_and_checkpoint_roundtrip(tmp_path):
    G = groups.klein4()
    R = reps.regular(G)
    layer = EquivariantLinear(R * 4, R * 2).eval()
    x = torch.randn(3, 16)
    for _ in range(2):  # no stale graph is reused between backward passes in eval mode
        layer.zero_grad()
        layer(x).pow(2).sum().backward()
        assert layer.coefficients.grad.abs().sum() > 0
    path = tmp_path / "layer.pt"
    torch.save(layer.state_dict(), path)
    other = EquivariantLinear(R * 4, R * 2)
    other.load_state_dict(torch.load(path, weights_only=True))
    with torch.no_grad():
        assert torch.allclose(other(x), layer(x))
