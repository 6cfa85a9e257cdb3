"""torch.jit.trace of equivariant models: the default trace check passes and the traced (and saved) module
computes what the eager model computes, for other batch sizes too."""

from __future__ import annotations

import io
import warnings

import pytest
import torch

from morphsym.experiments.contact.models import ContactECNN
from morphsym.groups import dihedral, klein4
from morphsym.irreps import real_irreps
from morphsym.nn import (
    RPPMLP,
    EquivariantBatchNorm,
    EquivariantConv1d,
    EquivariantLinear,
    InvariantMLP,
    build_model,
    make_emlp,
)
from morphsym.reps import copies, regular


def _trace_and_reload(model: torch.nn.Module, example: torch.Tensor) -> tuple[torch.jit.ScriptModule, list[str]]:
    """torch.jit.trace with its default check_trace=True (re-traces under no_grad and compares the graphs),
    then a torch.jit.save / load round trip; returns the reloaded module and the TracerWarnings."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traced = torch.jit.trace(model, example)
        buf = io.BytesIO()
        torch.jit.save(traced, buf)
        loaded = torch.jit.load(io.BytesIO(buf.getvalue()))
    tracer_warnings = [str(w.message) for w in caught if issubclass(w.category, torch.jit.TracerWarning)]
    return loaded, tracer_warnings


def _check_same_function(model, example, fresh, tol=1e-5):
    loaded, tracer_warnings = _trace_and_reload(model, example)
    assert tracer_warnings == []
    for x in (example, fresh):
        want = model(x).detach()
        got = loaded(x).detach()
        assert got.shape == want.shape and got.dtype == torch.float32
        assert float((got - want).abs().max()) <= tol * max(1.0, float(want.abs().max()))


G = klein4()
REP = regular(G) * 3


@pytest.mark.parametrize("basis", ["orbit", "isotypic"])
@pytest.mark.parametrize("hidden_copies", [4, 192])  # 16 wide; 768 wide (lift plan, threaded gather sizes)
@pytest.mark.parametrize("grad", [True, False])
def test_trace_emlp_in_eval_mode(basis, hidden_copies, grad):
    torch.manual_seed(0)
    model = make_emlp(REP, REP, hidden_copies, 1 if hidden_copies > 16 else 2, basis=basis).eval()
    with torch.set_grad_enabled(grad):
        _check_same_function(model, torch.randn(5, REP.dim), torch.randn(9, REP.dim))


def test_trace_emlp_from_build_model_and_after_eager_calls():
    """An eval model whose weight cache is already filled traces the same (the cache stays out of the trace)."""
    torch.manual_seed(1)
    model = build_model("emlp", REP, regular(G), 32, 2).eval()
    with torch.no_grad():
        model(torch.randn(3, REP.dim))  # fills the eval-mode cache
    _check_same_function(model, torch.randn(4, REP.dim), torch.randn(1, REP.dim))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        traced = torch.jit.trace(model, torch.randn(4, REP.dim))
    with torch.no_grad():
        model.layers[0].coefficients.add_(1.0)  # the trace shares the parameters: no weight frozen in it
        x = torch.randn(6, REP.dim)
        assert torch.allclose(traced(x), model(x), atol=1e-5)


def test_trace_non_signed_perm_layers_and_convolutions():
    """Schur-basis layers (a 2-d irrep of D3) and equivariant convolutions, including the contact E-CNN."""
    torch.manual_seed(2)
    two = [ir for ir in real_irreps(dihedral(3)) if ir.dim == 2][0].as_rep()
    rep = copies(two, 3)
    _check_same_function(EquivariantLinear(rep, rep).eval(), torch.randn(5, 6), torch.randn(7, 6))
    _check_same_function(make_emlp(rep, rep, 3, 2, basis="orbit").eval(), torch.randn(5, 6), torch.randn(7, 6))
    conv = EquivariantConv1d(REP, REP, 3, padding=1).eval()
    _check_same_function(conv, torch.randn(5, 12, 10), torch.randn(2, 12, 17))
    rep_x = regular(G) * 2
    ecnn = ContactECNN(rep_x, rep_x, 8, channels=(8, 8, 8, 8), fc=(8, 8)).eval()
    _check_same_function(ecnn, torch.randn(5, 8, 8), torch.randn(3, 8, 8))


def test_trace_other_models_in_eval_mode():
    """Invariant heads, RPP networks and the equivariant batch norm (running statistics of a few train batches)
    trace with a dynamic batch size too (the batch norm's change of basis once baked the example's)."""
    torch.manual_seed(3)
    bn = EquivariantBatchNorm(REP)
    for _ in range(3):
        bn(torch.randn(16, REP.dim) * 2 + 1)
    for model in (bn.eval(), InvariantMLP(REP, 2, 4, 2).eval(), RPPMLP(REP, REP, 4, 2).eval()):
        _check_same_function(model, torch.randn(5, REP.dim), torch.randn(11, REP.dim))
    seq = EquivariantBatchNorm(REP).eval()
    _check_same_function(seq, torch.randn(5, REP.dim, 7), torch.randn(2, REP.dim, 3))
