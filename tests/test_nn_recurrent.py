"""EquivariantGRU / EquivariantLSTM: whole-sequence equivariance against dense rho(g), torch parity, counts, errors."""

import numpy as np
import pytest
import torch
from test_nn_helpers import all_groups, random_signed_rep

from morphsym import groups, reps
from morphsym.nn import EquivariantGRU, EquivariantLSTM, EquivariantShapeError, RecurrentError

pytestmark = pytest.mark.light

GROUPS = all_groups()
STEPS = 100


def _dense(rep, g):
    """rho(g) as a dense float32 matrix (the oracle: no signed-permutation shortcut)."""
    return torch.as_tensor(rep.matrices()[g], dtype=torch.float32)


def _sequence_errors(model, in_rep, out_rep, x, state):
    """max_g max |f(g.x_1..T, g.h_0) - g.f(x_1..T, h_0)| over outputs and final states, relative to max |f|."""
    hid = model.hidden_rep
    lstm = isinstance(state, tuple)
    with torch.no_grad():
        y, s = model(x, state)
        errs = []
        for g in range(len(in_rep.group)):
            Mi, Mh, Mo = _dense(in_rep, g), _dense(hid, g), _dense(out_rep, g)
            gs = tuple(t @ Mh.T for t in state) if lstm else state @ Mh.T
            y2, s2 = model(x @ Mi.T, gs)
            e = float((y2 - y @ Mo.T).abs().max()) / max(float(y.abs().max()), 1e-12)
            for a, b in zip(s2 if lstm else (s2,), s if lstm else (s,)):
                e = max(e, float((a - b @ Mh.T).abs().max()) / max(float(b.abs().max()), 1e-12))
            errs.append(e)
    return errs


@pytest.mark.parametrize("name", ["C2", "K4", "D4"])
@pytest.mark.parametrize("cls", [EquivariantGRU, EquivariantLSTM])
def test_sequence_equivariant_100_steps(name, cls):
    G = GROUPS[name]
    rng = np.random.default_rng(3)
    torch.manual_seed(3)
    in_rep = random_signed_rep(G, rng) + reps.regular(G)
    out_rep = random_signed_rep(G, rng)
    H = 4 * len(G)
    model = cls(in_rep, H, num_layers=2, batch_first=True, out_rep=out_rep)
    x = torch.randn(3, STEPS, in_rep.dim)
    h0 = torch.randn(2, 3, H)
    state = (h0, torch.randn(2, 3, H)) if cls is EquivariantLSTM else h0
    y, _ = model(x, state)
    assert y.shape == (3, STEPS, out_rep.dim)
    assert max(_sequence_errors(model, in_rep, out_rep, x, state)) < 1e-5


@pytest.mark.parametrize("cls", [torch.nn.GRU, torch.nn.LSTM])
def test_plain_rnn_fails_the_same_test(cls):
    G = groups.klein4()
    R = reps.regular(G)
    torch.manual_seed(0)
    ref = cls(R.dim * 2, 16, num_layers=2, batch_first=True)
    ref.hidden_rep = R * 4
    x = torch.randn(3, STEPS, R.dim * 2)
    h0 = torch.randn(2, 3, 16)
    state = (h0, torch.randn(2, 3, 16)) if cls is torch.nn.LSTM else h0
    assert max(_sequence_errors(ref, R * 2, R * 4, x, state)) > 1e-2


@pytest.mark.parametrize("cls,ref_cls", [(EquivariantGRU, torch.nn.GRU), (EquivariantLSTM, torch.nn.LSTM)])
def test_matches_torch_rnn_with_assigned_weights_and_param_ratio(cls, ref_cls):
    G = groups.dihedral(4)
    R = reps.regular(G)
    model = cls(R * 3, R * 2, num_layers=2)
    ref = ref_cls(R.dim * 3, R.dim * 2, num_layers=2)
    assert ref.hidden_size == model.hidden_size == 16
    with torch.no_grad():
        for w, name in zip(model.flat_weights(), ref._flat_weights_names):
            getattr(ref, name).copy_(w)
    x, h0 = torch.randn(7, 5, 24), torch.randn(2, 5, 16)
    state = (h0, torch.randn(2, 5, 16)) if cls is EquivariantLSTM else h0
    y, s = model(x, state)
    y_ref, s_ref = ref(x, state)
    torch.testing.assert_close(y, y_ref, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(s, s_ref, atol=1e-6, rtol=1e-5)
    for lin in (*model.ih, *model.hh):  # biases on the invariant subspace: one value per regular copy of the gates
        assert lin.bias_coefficients.numel() == lin.out_features // len(G)
    dense = sum(p.numel() for p in ref.parameters())
    assert model.num_params * len(G) == dense  # regular copies in and out: exactly 1/|G|
    assert y.sum().backward() is None and all(p.grad is not None for p in model.parameters())


def test_unbatched_default_state_and_eval_cache():
    G = groups.klein4()
    R = reps.regular(G)
    model = EquivariantGRU(R, 8, out_rep=reps.trivial(G, 2))
    x = torch.randn(6, 4)
    y, h = model(x)
    assert y.shape == (6, 2) and h.shape == (1, 8)
    yb, hb = model(x.unsqueeze(1), torch.zeros(1, 1, 8))
    torch.testing.assert_close(yb.squeeze(1), y)
    model.eval()
    with torch.no_grad():
        y_eval, _ = model(x)
        y_eval2, _ = model(x)  # cached expanded weights
    torch.testing.assert_close(y_eval, y)
    torch.testing.assert_close(y_eval2, y)
    with torch.no_grad():  # an in-place update of the coefficients refreshes the cache
        model.hh[0].coefficients.add_(1.0)
        y_new, _ = model(x)
    assert not torch.allclose(y_new, y)
    lstm = EquivariantLSTM(R, 8)
    out, (h_n, c_n) = lstm(x)
    assert out.shape == (6, 8) and h_n.shape == c_n.shape == (1, 8)


def test_bad_inputs():
    G = groups.klein4()
    R = reps.regular(G)
    with pytest.raises(RecurrentError, match="not a multiple of"):
        EquivariantGRU(R, 10)
    signed = reps.tensor(R, reps.Rep(G, perms=np.zeros((4, 1), np.int64), signs=np.array([[1], [-1], [1], [-1]])))
    with pytest.raises(RecurrentError, match="permutation rep"):
        EquivariantGRU(R, signed)
    with pytest.raises(RecurrentError, match="different|rep of"):
        EquivariantGRU(R, reps.regular(groups.cyclic(2)))
    with pytest.raises(ValueError, match="num_layers"):
        EquivariantGRU(R, 8, num_layers=0)
    with pytest.raises(RecurrentError, match="in_rep"):
        EquivariantGRU(4, 8)
    gru = EquivariantGRU(R, 8, num_layers=2)
    with pytest.raises(RecurrentError, match=r"h0 must have shape \(2, 3, 8\)"):
        gru(torch.randn(5, 3, 4), torch.zeros(1, 3, 8))
    with pytest.raises(RecurrentError, match="dtype"):
        gru(torch.randn(5, 3, 4), torch.zeros(2, 3, 8, dtype=torch.float64))
    with pytest.raises(EquivariantShapeError, match="last dimension 4"):
        gru(torch.randn(5, 3, 5))
    with pytest.raises(EquivariantShapeError, match=r"\(time, batch, 4\)"):
        gru(torch.randn(2, 5, 3, 4))
    with pytest.raises(RecurrentError, match="pair"):
        EquivariantLSTM(R, 8)(torch.randn(5, 3, 4), torch.zeros(1, 3, 8))


def test_eval_cache_follows_dtype_and_assigned_parameters():
    G = groups.cyclic(2)
    R = reps.regular(G)
    torch.manual_seed(4)
    model = EquivariantGRU(R * 2, 6, out_rep=R).eval()
    x = torch.randn(5, 2, 4)
    with torch.no_grad():
        y32, _ = model(x)
        model.double()  # a cache of float32 weights would raise on the float64 input
        y64, _ = model(x.double())
    torch.testing.assert_close(y64.float(), y32, atol=1e-6, rtol=1e-5)
    model.float()
    with torch.no_grad():
        model(x)  # fills the cache
    state = model.state_dict()
    params = dict(model.named_parameters())
    for k, p in params.items():  # fresh tensors with the same version counters as the parameters they replace
        t = p.detach().clone()
        if k == "readout.coefficients":
            t.add_(1.0)
        while t._version < p._version:
            t.add_(0.0)
        state[k] = t
    model.load_state_dict(state, assign=True)  # new Parameter objects: the cache must not serve the old ones
    with torch.no_grad():
        y_new, _ = model(x)
    assert not torch.allclose(y_new, y32)
    model.train()
    y, _ = model(x)
    y.sum().backward()
    assert model.readout.coefficients.grad is not None and model.ih[0].coefficients.grad is not None


def test_non_permutation_input_and_output_reps():
    """A rotation rep (not a signed permutation) in and out goes through the isotypic basis, still exact."""
    G = groups.cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    V = reps.dense(G, {G.names[1]: np.array([[c, -s], [s, c]])})
    torch.manual_seed(6)
    model = EquivariantLSTM(V * 2, 6, out_rep=V)
    x = torch.randn(30, 2, 4)
    state = (torch.randn(1, 2, 6), torch.randn(1, 2, 6))
    assert max(_sequence_errors(model, V * 2, V, x, state)) < 1e-5
    model(x, state)[0].sum().backward()
    assert model.ih[0].coefficients.grad.abs().sum() > 0


def test_cudnn_compaction_warning_is_silenced_and_others_are_not():
    import warnings

    from morphsym.nn.recurrent import _quiet_cudnn_compaction

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with _quiet_cudnn_compaction():
            warnings.warn("RNN module weights are not part of single contiguous chunk of memory.", UserWarning,
                          stacklevel=1)
            warnings.warn("another warning", UserWarning, stacklevel=1)
    assert [str(w.message) for w in seen] == ["another warning"]
