"""The planner (morphsym.nn.planner) and the paths it picks between: the same numbers whichever path runs.

Every path of an IsotypicEMLP (block products, dense maps expanded from the blocks, the eval-mode fold) is
checked in float64 against the dense product of the layers' own weights (``dense_weight``), values and
gradients; the fold cache against parameter changes; the choice against the documented cases.
"""

import ast
import inspect

import numpy as np
import pytest
import torch

from morphsym.groups import cyclic, dihedral, klein4
from morphsym.nn import EMLP, planner
from morphsym.nn.isotypic import IsotypicEMLP, IsotypicLinear
from morphsym.nn.models import ModelError
from morphsym.reps import dense, regular, trivial

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


def _rotations():
    C3 = cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    return dense(C3, {C3.names[1]: np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])})


V = _rotations()
CASES = {
    "K4": (regular(klein4()) * 6, trivial(klein4(), 3), 8),
    "C2": (regular(cyclic(2)) * 5, regular(cyclic(2)), 6),
    "D4": (regular(dihedral(4)) * 3, regular(dihedral(4)), 5),
    "C3-vec": (V * 4, V * 2, 6),  # no signed permutation: the Schur basis on the edges
}


def _dense_reference(model, x):
    """The network from each layer's float64 dense_weight (the dense product)."""
    h = x
    for k, lin in enumerate(model.linears):
        W, b = lin.dense_weight()
        h = h @ W.T + (0 if b is None else b)
        if k < len(model.linears) - 1:
            h = torch.nn.functional.elu(h)
    return h


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("layers", [0, 1, 2])
def test_every_path_computes_the_dense_product(case, layers):
    in_rep, out_rep, k = CASES[case]
    torch.manual_seed(0)
    model = IsotypicEMLP(in_rep, out_rep, k, layers, "elu").double()
    for lin in model.linears:
        if lin.bias is not None:
            torch.nn.init.normal_(lin.bias)
    x = torch.randn(7, in_rep.dim, dtype=torch.float64)
    want = _dense_reference(model, x)
    grads = {}
    for path in ("blocks", "dense"):
        model.path = path
        model.train()
        model.zero_grad()
        y = model(x)
        torch.testing.assert_close(y, want, atol=1e-12, rtol=1e-12)
        y.square().sum().backward()
        grads[path] = [p.grad.clone() for p in model.parameters()]
        model.eval()
        with torch.no_grad():
            torch.testing.assert_close(model(x), want, atol=1e-12, rtol=1e-12)
    for a, b in zip(grads["blocks"], grads["dense"]):
        torch.testing.assert_close(a, b, atol=1e-11, rtol=1e-11)


@pytest.mark.parametrize("case", ["K4", "C3-vec"])
def test_eval_mode_with_gradients_differentiates_through_the_fold(case):
    in_rep, out_rep, k = CASES[case]
    torch.manual_seed(1)
    model = IsotypicEMLP(in_rep, out_rep, k, 2, "elu", path="dense").double()
    x = torch.randn(5, in_rep.dim, dtype=torch.float64, requires_grad=True)
    model(x).square().sum().backward()
    want = [p.grad.clone() for p in model.parameters()] + [x.grad.clone()]
    model.zero_grad()
    x.grad = None
    model.eval()
    model(x).square().sum().backward()
    for a, b in zip(want, [p.grad for p in model.parameters()] + [x.grad]):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-12)


def test_fold_is_cached_and_follows_parameter_changes():
    in_rep, out_rep, k = CASES["K4"]
    torch.manual_seed(2)
    model = IsotypicEMLP(in_rep, out_rep, k, 2, "elu", path="dense").double().eval()
    x = torch.randn(4, in_rep.dim, dtype=torch.float64)
    with torch.no_grad():
        y0 = model(x)
        assert model.folded() is model.folded()  # one fold while nothing changes
        first = model.folded()
        model.linears[1].blocks.add_(0.5)  # an in-place optimizer-like update: version counter moves
        y1 = model(x)
    assert model.folded() is not first
    torch.testing.assert_close(y1, _dense_reference(model, x), atol=1e-12, rtol=1e-12)
    assert not torch.allclose(y0, y1)
    state = {k2: v.clone() for k2, v in model.state_dict().items()}
    with torch.no_grad():
        model.linears[0].block_0.zero_() if hasattr(model.linears[0], "block_0") else None
    model.load_state_dict(state)
    with torch.no_grad():
        torch.testing.assert_close(model(x), y1, atol=1e-12, rtol=1e-12)
    model.train()
    assert model._fold is None  # train() drops the fold


@pytest.mark.parametrize("orbit", [False, True])
def test_a_fold_built_in_inference_mode_is_not_used_by_autograd(orbit):
    in_rep, out_rep, k = CASES["K4"]
    model = (EMLP(in_rep, out_rep, k, 2, "elu") if orbit else IsotypicEMLP(in_rep, out_rep, k, 2, "elu", path="dense"))
    model.eval().requires_grad_(False)  # frozen weights: the fold serves calls with gradients to the input too
    x = torch.randn(3, in_rep.dim)
    with torch.inference_mode():
        want = model(x).clone()
    xg = x.clone().requires_grad_(True)
    y = model(xg)  # eval mode with gradients to the input: the inference-mode fold would fail in backward
    y.sum().backward()
    torch.testing.assert_close(y.detach(), want)
    assert xg.grad is not None


def test_orbit_emlp_eval_fold_matches_its_layers():
    torch.manual_seed(3)
    in_rep, out_rep, k = CASES["K4"]
    model = EMLP(in_rep, out_rep, k, 2, "elu").double()
    x = torch.randn(6, in_rep.dim, dtype=torch.float64)
    want = model.net(x).detach()
    model.eval()
    with torch.no_grad():
        torch.testing.assert_close(model(x), want, atol=1e-12, rtol=1e-12)
        model.layers[1].coefficients.mul_(2.0)
        torch.testing.assert_close(model(x), model.net(x), atol=1e-12, rtol=1e-12)


@pytest.mark.parametrize("case", ["K4", "C2", "D4"])
def test_orbit_emlp_eval_runs_the_block_path_exactly_where_planned(case, monkeypatch):
    """An eval-mode orbit EMLP projects its folded weights onto the blocks (a group convolution's U blocks,
    A = S^-1 B; the edges by load_dense) and runs the block path where the planner prefers it: same numbers."""
    import morphsym.nn.isotypic as iso

    in_rep, out_rep, k = CASES[case]
    torch.manual_seed(4)
    model = EMLP(in_rep, out_rep, k, 2, "elu").double()
    for lin in model.linears:
        if lin.bias_coefficients is not None:
            torch.nn.init.normal_(lin.bias_coefficients)
    keys = set(model.state_dict())
    model.eval()
    monkeypatch.setattr(iso, "emlp_path", lambda *a, **kw: "blocks")
    x = torch.randn(6, in_rep.dim, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), model.net(x), atol=1e-12, rtol=1e-12)
        assert "_iso_shadow" in model.__dict__
        model.layers[1].coefficients.mul_(-0.5)  # a new fold: the blocks are projected again
        torch.testing.assert_close(model(x), model.net(x), atol=1e-12, rtol=1e-12)
    assert set(model.state_dict()) == keys  # the projection is a cache, not state


def test_unknown_path_is_refused():
    in_rep, out_rep, k = CASES["K4"]
    with pytest.raises(ModelError, match="path"):
        IsotypicEMLP(in_rep, out_rep, k, 1, path="fast")
    model = IsotypicEMLP(in_rep, out_rep, k, 1)
    with pytest.raises(ModelError, match="path"):
        model.path = "orbit"


def test_the_planner_reads_no_machine_state():
    """The cost model's inputs are shapes, group, mode, dtype, device, threads: it imports nothing that reads
    the load (morphsym.workers), and its answers do not change with the thread count."""
    tree = ast.parse(inspect.getsource(planner))
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    names |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    names |= {a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
    names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    for word in ("workers", "machine_load", "adaptive_threads", "adaptive_enabled", "runnable_now", "getloadavg",
                 "get_num_threads", "open"):
        assert word not in names
    G = klein4()
    for training in (True, False):
        for rows in (1, 64, 256, 4096):
            paths = {planner.emlp_path(G, 24, 512, 6, 2, rows, training, threads=t) for t in (1, 2, 16)}
            assert len(paths) == 1


@pytest.mark.parametrize("training,width,layers,rows,expected", [
    (True, 512, 2, 256, "blocks"),    # the paper's hc 512 train step
    (True, 2048, 2, 256, "blocks"),
    (False, 256, 3, 4096, "blocks"),  # an RL rollout
    (False, 256, 3, 1, "dense"),      # a control loop: the folded dense weights
    (False, 128, 2, 1, "dense"),
])
def test_documented_paths(training, width, layers, rows, expected):
    G = klein4()
    assert planner.emlp_path(G, 24, width, 6, layers, rows, training) == expected
    model = IsotypicEMLP(regular(G) * 6, trivial(G, 6), width // 4, layers, "elu")
    assert model.chosen_path_for(rows, training=training) == expected


def test_model_asks_the_planner_per_call():
    in_rep, out_rep, _ = CASES["K4"]
    model = IsotypicEMLP(in_rep, out_rep, 64, 2, "elu")
    for rows in (1, 300):
        for training in (True, False):
            want = planner.emlp_path(in_rep.group, in_rep.dim, 256, out_rep.dim, 2, rows, training)
            assert model.chosen_path_for(rows, training=training) == want
    model.eval()
    with torch.no_grad():
        assert model.chosen_path(1) == "dense"


def test_unexpandable_layers_keep_the_block_path(monkeypatch):
    import morphsym.nn.isotypic as iso

    monkeypatch.setattr(iso, "EXPAND_MAX_ENTRIES", 0)
    in_rep, out_rep, k = CASES["D4"]
    model = IsotypicEMLP(in_rep, out_rep, k, 1).double().eval()
    assert not model.linears[0].expandable and model.chosen_path(1) == "blocks"
    x = torch.randn(3, in_rep.dim, dtype=torch.float64)
    with torch.no_grad():
        y = model(x)
    assert y.shape == (3, out_rep.dim)
    with pytest.raises(ValueError, match="expansion"):
        model.linears[0].expanded_weight()


def test_expanded_weight_equals_dense_weight_for_every_layout():
    for in_rep, out_rep in ((regular(klein4()) * 4, regular(klein4()) * 3),
                            (regular(dihedral(4)) * 2, regular(dihedral(4))),
                            (V * 2, regular(cyclic(3)) * 4), (regular(cyclic(3)) * 4, V), (V, V)):
        lin = IsotypicLinear(in_rep, out_rep).double()
        if lin.bias is not None:
            torch.nn.init.normal_(lin.bias)
        W, b = lin.expanded_weight()
        W0, b0 = lin.dense_weight()
        torch.testing.assert_close(W, W0, atol=1e-13, rtol=0)
        if b0 is not None:
            torch.testing.assert_close(b, b0, atol=1e-13, rtol=0)


def test_training_is_bit_identical_at_one_and_two_threads():
    """The planner's choice does not follow the thread count, and each path's kernels sum in a fixed order."""
    in_rep, out_rep, _ = CASES["K4"]

    def run(threads):
        torch.set_num_threads(threads)
        torch.manual_seed(0)
        model = IsotypicEMLP(in_rep, out_rep, 32, 2, "elu")
        opt = torch.optim.Adam(model.parameters(), 1e-2)
        x, y = torch.randn(64, in_rep.dim), torch.randn(64, out_rep.dim)
        for path in ("blocks", "dense", "auto"):
            model.path = path
            opt.zero_grad()
            torch.nn.functional.mse_loss(model(x), y).backward()
            opt.step()
        return [p.detach().clone() for p in model.parameters()]

    before = torch.get_num_threads()
    try:
        ref = run(1)
        for a, b in zip(ref, run(2)):
            assert torch.equal(a, b)
    finally:
        torch.set_num_threads(before)
