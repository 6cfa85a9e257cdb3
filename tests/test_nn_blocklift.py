"""Block-lifted train path of EquivariantLinear (morphsym.nn.blocklift): equal to the expanded-weight product.

The reference is y = x W^T + b with W = ext[index] expanded from the orbit basis (the gather path), checked
equivariant here with the dense rho matrices; values and gradients (x, coefficients, bias) are compared in
float64, where only summation order differs.
"""

import numpy as np
import pytest
import torch
from test_nn_helpers import all_groups, equivariance_errors, random_signed_rep, sign_characters, sign_rep

import morphsym.nn.linear as lin_mod
from morphsym import groups, reps
from morphsym.bench.layers import vector_rep
from morphsym.nn import EquivariantLinear
from morphsym.nn.blocklift import block_lift_plan

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = all_groups()


def _reference_and_block(layer, x, monkeypatch):
    """((y, dx, dc, db) by W = ext[index] and F.linear, the same by the block path) for one random cotangent."""
    params = [layer.coefficients, layer.bias_coefficients]
    W, b = layer._expand_weight(), layer._expand_bias()
    y_ref = torch.nn.functional.linear(x, W, b)
    cot = torch.randn_like(y_ref)
    ref = (y_ref.detach(), *torch.autograd.grad(y_ref, [x] + params, cot))
    monkeypatch.setattr(layer, "_train_path", lambda rows: "block")  # small layers would gather
    y = layer(x)
    out = (y.detach(), *torch.autograd.grad(y, [x] + params, cot))
    return ref, out, W.detach()


def _assert_same(ref, out):
    for a, b in zip(ref, out):
        assert a.shape == b.shape
        scale = float(a.abs().max()) if a.numel() else 1.0
        assert torch.allclose(a, b, rtol=0, atol=1e-11 * max(1.0, scale))


def _check_weight_equivariant(W, in_rep, out_rep):
    Wn = W.double().numpy()
    for g in range(len(in_rep.group)):
        assert np.abs(out_rep.matrix(g) @ Wn @ in_rep.matrix(g).T - Wn).max() < 1e-12


@pytest.mark.parametrize("name", list(GROUPS))
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_block_path_equals_expanded_weight(name, seed, monkeypatch):
    """Random (conjugated) small blocks, copied: representatives off block row 0, signs, zeros, repeats."""
    monkeypatch.setattr(lin_mod, "LIFT_MIN_ENTRIES", 0)
    G = GROUPS[name]
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    tried = 0
    for _ in range(6):
        bi, bo = random_signed_rep(G, rng), random_signed_rep(G, rng)
        in_rep, out_rep = bi * int(rng.integers(2, 5)), bo * int(rng.integers(1, 4))
        layer = EquivariantLinear(in_rep, out_rep).double()
        if layer._block is None:  # the bijective lift applies, or a block has no equivariant map
            continue
        tried += 1
        with torch.no_grad():
            layer.bias_coefficients.normal_()
        x = torch.randn(3, 2, in_rep.dim, dtype=torch.float64, requires_grad=True)
        ref, out, W = _reference_and_block(layer, x, monkeypatch)
        _check_weight_equivariant(W, in_rep, out_rep)
        _assert_same(ref, out)
    assert tried > 0


def _swap_negate(G):
    """C2 on R^2 by (x, y) -> (-y, -x): Hom to the trivial rep is w = (a, -a), one orbit twice in a row."""
    return reps.Rep(G, perms=np.array([[0, 1], [1, 0]]), signs=np.array([[1, 1], [-1, -1]], dtype=np.int8))


def test_block_path_layouts(monkeypatch):
    """Each plan feature at least once: several slabs, rows no slab meets, padded gathers, x columns read
    several times, slabs of several orbits, signs, an orbit repeated within a row."""
    monkeypatch.setattr(lin_mod, "LIFT_MIN_ENTRIES", 0)
    _, V = vector_rep("D4")
    _, P = vector_rep("D4", pseudo=True)
    C2 = groups.cyclic(2)
    K4 = groups.klein4()
    sn = _swap_negate(C2)
    cases = {
        "D4 vector": (V * 5, V * 4),
        "D4 vector -> pseudo-vector": (V * 4, P * 3),  # z -> z is forced to zero: row 2 meets no orbit
        "K4 regular -> trivial": (reps.regular(K4) * 3, reps.trivial(K4) * 4),  # one orbit 4 times in a row
        "C2 swap-negate -> trivial": (sn * 3, reps.trivial(C2) * 2),  # repeated orbit with both signs
        # (a a a a b): one row, two orbits (q = 2), the second padded to the first's 4 repeats
        "K4 regular + trivial -> trivial": (reps.direct_sum(reps.regular(K4), reps.trivial(K4)) * 3,
                                            reps.trivial(K4) * 2),
        # (a, -a, b): each x column feeds three Z entries, in two slabs
        "C2 trivial -> swap-negate + trivial": (reps.trivial(C2) * 3, reps.direct_sum(sn, reps.trivial(C2)) * 2),
    }
    seen = set()
    for label, (in_rep, out_rep) in cases.items():
        plan = block_lift_plan(in_rep, out_rep)
        assert plan is not None, label
        used = np.concatenate([s.cols[s.cols < plan.d_in] for s in plan.slabs])
        features = {"slabs": len(plan.slabs) > 1, "rows": not plan.rows_cover, "pad": plan.pad,
                    "shared": np.bincount(used).max() > 1, "q": any(s.q > 1 for s in plan.slabs),
                    "signs": any(s.sign is not None for s in plan.slabs),
                    "repeats": any(s.cols.shape[0] > 1 for s in plan.slabs)}
        seen |= {k for k, v in features.items() if v}
        layer = EquivariantLinear(in_rep, out_rep).double()
        assert layer._block is not None, label
        with torch.no_grad():
            layer.bias_coefficients.normal_()
        x = torch.randn(4, in_rep.dim, dtype=torch.float64, requires_grad=True)
        ref, out, W = _reference_and_block(layer, x, monkeypatch)
        _check_weight_equivariant(W, in_rep, out_rep)
        _assert_same(ref, out)
        # first layer of a network: no gradient for the input
        xc = x.detach()
        g_ref = torch.autograd.grad(torch.nn.functional.linear(xc, layer._expand_weight(), layer._expand_bias())
                                    .pow(2).sum(), layer.coefficients)[0]
        g_blk = torch.autograd.grad(layer(xc).pow(2).sum(), layer.coefficients)[0]
        assert torch.allclose(g_ref, g_blk, rtol=0, atol=1e-11 * max(1.0, float(g_ref.abs().max())))
    assert seen == {"slabs", "rows", "pad", "shared", "q", "signs", "repeats"}


@pytest.mark.parametrize("pseudo", [False, True])
def test_d4_vector_layer_trains_on_block_path(pseudo):
    """The bench's D4 case (smaller): block path at batch 1, 256 and 4096; float32 equivariance, counts, grads."""
    G, V = vector_rep("D4", pseudo)
    R = V * 100  # 300 x 300: above LIFT_MIN_ENTRIES
    torch.manual_seed(0)
    layer = EquivariantLinear(R, R)
    assert layer.schur is None and layer._lift is None and layer._block is not None
    assert all(layer._train_path(n) == "block" for n in (1, 256, 4096))
    assert layer.num_params == reps.hom_dim(R, R) == 2 * 100 * 100
    assert layer._block.macs_per_row * 3 == R.dim * R.dim  # a third of the dense product
    with torch.no_grad():
        layer.bias_coefficients.normal_()
    x = torch.randn(8, R.dim)
    assert max(equivariance_errors(layer, R, R, x)) < 1e-5  # train mode: the block path
    xg = x.clone().requires_grad_(True)
    y = layer(xg)
    y_ref = torch.nn.functional.linear(xg, layer._expand_weight(), layer._expand_bias())
    assert torch.allclose(y, y_ref, atol=1e-5)
    g = torch.autograd.grad(y.square().sum(), [xg, layer.coefficients])
    g_ref = torch.autograd.grad(y_ref.square().sum(), [xg, layer.coefficients])
    for a, b in zip(g, g_ref):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-4)
    layer.eval()
    with torch.no_grad():  # eval keeps the cached expanded weight
        assert torch.allclose(layer(x), y_ref.detach(), atol=1e-5)
    names = {n for n, _ in layer.named_buffers()}
    assert "block_cols0" in names and not any(n.startswith("block_") for n in layer.state_dict())
    plan_bytes = sum(b.numel() * b.element_size() for n, b in layer.named_buffers() if n.startswith("block_"))
    assert layer.stored_bytes() >= layer.basis_index.numel() * 4 + plan_bytes > layer.basis_index.numel() * 4


def test_block_plan_absent_where_the_lift_or_nothing_applies():
    G = groups.klein4()
    R = reps.regular(G)
    assert EquivariantLinear(R * 128, R * 128)._block is None  # bijective blocks: the lift
    assert block_lift_plan(R, R) is None  # one copy each: the untiled basis
    chi = sign_characters(G)[-1]
    assert block_lift_plan(reps.trivial(G) * 4, sign_rep(G, chi) * 4) is None  # every entry forced to zero


def test_block_path_cost_model():
    """Block where it saves multiply-adds and gathers about the input once; gather where it reads x many times."""
    G = groups.klein4()
    R = reps.regular(G)
    chars = sign_characters(G)
    assert EquivariantLinear(R * 512, reps.trivial(G) * 256)._train_path(256) == "block"  # 1/4 of the MACs
    six = reps.direct_sum(*(sign_rep(G, chars[i % len(chars)]) for i in range(6)))  # 6 different 1-d blocks, k_out 1
    wide = EquivariantLinear(R * 4096, six)  # like a wide EMLP's output layer
    plan = wide._block
    assert plan is not None and plan.gathered_per_row == 6 * R.dim * 4096  # each output row reads all of x
    assert all(wide._train_path(n) == "gather" for n in (1, 256, 4096))
    assert wide._train_path(0) == "gather"
