"""Invariant head (norm pooling) and equivariant batch norm: checked against dense rho matrices on C2, K4, C3, D4."""

import math

import numpy as np
import pytest
import torch

from morphsym import groups, reps
from morphsym.irreps import isotypic_decomposition
from morphsym.nn import EquivariantBatchNorm, InvariantHead, InvariantMLP, IsotypicCoordinates, build_model
from morphsym.nn.models import ModelError

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


def _rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _rep_cases():
    """(name, rep): signed-permutation, copies of the regular rep, and dense (non-permutation) reps."""
    C2, K4, C3, D4 = groups.cyclic(2), groups.klein4(), groups.cyclic(3), groups.dihedral(4)
    c2_sp = reps.signed_perm(C2, {"r": ([1, 0, 2, 3, 4], [1, 1, -1, 1, -1])})
    k4_sp = reps.signed_perm(K4, {"a": ([1, 0, 3, 2], [-1, -1, -1, -1]), "b": ([2, 3, 0, 1], [1, 1, 1, 1])})
    rz = np.eye(3)
    rz[:2, :2] = _rot(2 * math.pi / 3)
    c3_rot = reps.dense(C3, {"r": rz})  # 120-degree rotation of 3-D vectors: not a signed permutation
    P = _rot(0.3)  # the symmetries of a square in a rotated basis: a dense 2-D rep of D4
    d4_plane = reps.dense(D4, {"r": P @ _rot(math.pi / 2) @ P.T, "s": P @ np.diag([1.0, -1.0]) @ P.T})
    return [
        ("C2 signed", c2_sp + reps.regular(C2) * 3),
        ("K4 signed", k4_sp + reps.regular(K4) * 2),
        ("K4 regular copies", reps.regular(K4) * 4),
        ("C3 rotation", c3_rot + reps.regular(C3)),
        ("C3 regular copies", reps.regular(C3) * 3),
        ("D4 plane", d4_plane * 2 + reps.regular(D4)),
        ("D4 regular copies", reps.regular(D4) * 2),
    ]


CASES = _rep_cases()
IDS = [c[0] for c in CASES]


def _mats(rep):
    return torch.as_tensor(rep.matrices(), dtype=torch.float64)


@pytest.mark.parametrize("name,rep", CASES, ids=IDS)
def test_isotypic_coordinates_invert_and_transform_by_the_irreps(name, rep):
    coords = IsotypicCoordinates(rep).double()
    x = torch.randn(7, rep.dim, dtype=torch.float64)
    parts = coords(x)
    torch.testing.assert_close(coords.inverse(parts), x, rtol=0, atol=1e-12)
    M = _mats(rep)
    for g in range(len(rep.group)):
        for (ir, d, _, K), z, zg in zip(coords.slabs, parts, coords(x @ M[g].T)):
            psi = torch.as_tensor(ir.matrices[g], dtype=torch.float64)
            assert z.shape == (7, d, K)
            torch.testing.assert_close(zg, psi @ z, rtol=0, atol=1e-12)  # every copy moves by psi(g)


@pytest.mark.parametrize("name,rep", CASES, ids=IDS)
def test_invariant_head_is_exactly_invariant_and_keeps_the_energy(name, rep):
    head = InvariantHead(rep, eps=0.0).double()
    dec = isotypic_decomposition(rep)
    assert head.num_features == int(dec.multiplicities.sum())  # one feature per irrep copy
    x = torch.randn(11, rep.dim, dtype=torch.float64)
    f = head(x)
    M = _mats(rep)
    for g in range(len(rep.group)):
        torch.testing.assert_close(head(x @ M[g].T), f, rtol=0, atol=1e-12)
    # Parseval: the features are coordinates of an orthogonal basis (trivial) or norms of its blocks
    torch.testing.assert_close((f**2).sum(1), (x**2).sum(1), rtol=1e-12, atol=1e-12)
    assert torch.std(f, dim=0).min() > 0  # not a constant map
    # float32 with a linear output layer: invariant to round-off
    head32 = InvariantHead(rep, out_dim=3)
    x32 = x.float()
    y = head32(x32)
    for g in range(len(rep.group)):
        assert torch.allclose(head32(x32 @ M[g].T.float()), y, atol=1e-5)


def test_invariant_head_on_the_regular_c2_rep_is_sum_and_abs_difference():
    """Independent formula: regular(C2) splits into (x0 + x1)/sqrt2 (trivial) and (x0 - x1)/sqrt2 (sign)."""
    head = InvariantHead(reps.regular(groups.cyclic(2)), eps=0.0).double()
    x = torch.randn(5, 2, dtype=torch.float64)
    f = head(x)
    s = 1 / math.sqrt(2)
    torch.testing.assert_close(f[:, 0].abs(), ((x[:, 0] + x[:, 1]) * s).abs())
    torch.testing.assert_close(f[:, 1], ((x[:, 0] - x[:, 1]) * s).abs())
    assert head.feature_irreps == ["trivial", "A1"]


def test_invariant_mlp_and_registry():
    G = groups.klein4()
    rin = reps.signed_perm(G, {"a": ([1, 0, 3, 2], [-1, -1, -1, -1]), "b": ([2, 3, 0, 1], [1, 1, 1, 1])})
    net = build_model("imlp", rin, reps.trivial(G, 2), hidden=32, num_layers=2, activation="elu")
    assert isinstance(net, InvariantMLP)
    x = torch.randn(9, 4)
    y = net(x)
    assert y.shape == (9, 2)
    for g in range(4):
        assert torch.allclose(net(x @ torch.as_tensor(rin.matrix(g), dtype=torch.float32).T), y, atol=1e-5)
    with pytest.raises(ModelError, match="trivial"):
        build_model("imlp", rin, rin, hidden=32, num_layers=2)
    with pytest.raises(ModelError, match="num_layers"):
        InvariantMLP(rin, 1, 4, 0)
    with pytest.raises(ModelError, match="eps"):
        InvariantHead(rin, eps=-1.0)


# ------------------------------------------------------------------ batch norm
def _dense_reference(rep, x, eps=1e-5):
    """Train-mode statistics from the dense Q: mean on trivial copies, one variance per copy."""
    dec = isotypic_decomposition(rep)
    z = x.double().numpy() @ dec.Q
    out = np.zeros_like(z)
    for ir, k, off in dec.components():
        d = ir.dim
        blk = z[:, off:off + d * k].reshape(-1, d, k)
        mu = blk.mean(0, keepdims=True) if ir.is_trivial else 0.0
        var = ((blk - mu) ** 2).mean(0).sum(0) / d
        out[:, off:off + d * k] = ((blk - mu) / np.sqrt(var + eps)).reshape(-1, d * k)
    return out @ dec.Q.T


@pytest.mark.parametrize("name,rep", CASES, ids=IDS)
def test_batchnorm_commutes_with_the_rep_in_train_and_eval_mode(name, rep):
    torch.manual_seed(0)
    bn = EquivariantBatchNorm(rep).double()
    with torch.no_grad():
        bn.weight.uniform_(0.5, 2.0)
        bn.bias.normal_()
    M = _mats(rep)
    x = torch.randn(32, rep.dim, dtype=torch.float64) * 3 + torch.randn(rep.dim, dtype=torch.float64)
    g_n = torch.randint(len(rep.group), (32,))
    gx = torch.einsum("nij,nj->ni", M[g_n], x)  # a different group element for every sample
    bn.train()
    y, y_g = bn(x), bn(gx)
    torch.testing.assert_close(y_g, torch.einsum("nij,nj->ni", M[g_n], y), rtol=0, atol=1e-10)
    for _ in range(3):
        bn(torch.randn(16, rep.dim, dtype=torch.float64) + 1)
    bn.eval()
    y, y_g = bn(x), bn(gx)
    torch.testing.assert_close(y_g, torch.einsum("nij,nj->ni", M[g_n], y), rtol=0, atol=1e-10)


@pytest.mark.parametrize("name,rep", CASES[::2], ids=IDS[::2])
def test_batchnorm_matches_a_dense_reference_and_tracks_running_stats(name, rep):
    bn = EquivariantBatchNorm(rep, momentum=0.25).double()
    x = torch.randn(40, rep.dim, dtype=torch.float64) * 2 + 0.7
    y = bn(x)
    np.testing.assert_allclose(y.detach().numpy(), _dense_reference(rep, x), atol=1e-10)
    # running statistics after one batch: (1 - m) * init + m * (batch mean / unbiased variance)
    dec = isotypic_decomposition(rep)
    z = x.numpy() @ dec.Q
    means, varis = [], []
    for ir, k, off in dec.components():
        blk = z[:, off:off + ir.dim * k].reshape(-1, ir.dim, k)
        mu = blk.mean(0, keepdims=True) if ir.is_trivial else 0.0
        if ir.is_trivial:
            means.append(blk.mean(0)[0])
        varis.append(((blk - mu) ** 2).mean(0).sum(0) / ir.dim * 40 / 39)
    np.testing.assert_allclose(bn.running_mean.numpy(), 0.25 * np.concatenate(means), atol=1e-12)
    np.testing.assert_allclose(bn.running_var.numpy(), 0.75 + 0.25 * np.concatenate(varis), atol=1e-12)
    bn.eval()  # eval mode uses the running statistics, not the batch's
    ye = bn(x)
    assert not torch.allclose(ye, y, atol=1e-3)
    bn2 = EquivariantBatchNorm(rep, track_running_stats=False).double().eval()  # batch stats in eval too
    torch.testing.assert_close(bn2(x), y)


def test_batchnorm_keeps_the_mean_of_non_trivial_copies_where_plain_batchnorm_breaks_symmetry():
    G = groups.cyclic(2)
    rep = reps.regular(G)  # x = (a, b): trivial (a + b)/sqrt2, sign (a - b)/sqrt2
    x = torch.randn(200, 2, dtype=torch.float64) + torch.tensor([3.0, -1.0], dtype=torch.float64)
    with torch.no_grad():
        y = EquivariantBatchNorm(rep).double()(x)
    s = (y[:, 0] + y[:, 1]) / math.sqrt(2)
    a = (y[:, 0] - y[:, 1]) / math.sqrt(2)
    assert abs(float(s.mean())) < 1e-10 and abs(float((s**2).mean()) - 1) < 1e-3  # trivial: centred, unit
    assert float(a.mean()) > 0.5 and abs(float((a**2).mean()) - 1) < 1e-3  # sign: scaled, not centred
    # per-sample group elements (as in the train-mode test): a per-coordinate BatchNorm1d does not commute
    flip = torch.arange(200) % 2 == 1
    gx = torch.where(flip[:, None], x.flip(1), x)
    plain = torch.nn.BatchNorm1d(2).double()
    with torch.no_grad():
        py, pgy = plain(x), plain(gx)
        assert not torch.allclose(pgy, torch.where(flip[:, None], py.flip(1), py), atol=1e-2)


def test_batchnorm_on_sequences_and_bad_input():
    rep = reps.regular(groups.klein4()) * 2
    bn = EquivariantBatchNorm(rep).double()
    x = torch.randn(4, 8, 5, dtype=torch.float64)
    y = bn(x)
    flat = EquivariantBatchNorm(rep).double()(x.transpose(1, 2).reshape(20, 8))
    torch.testing.assert_close(y, flat.reshape(4, 5, 8).transpose(1, 2))
    with pytest.raises(ValueError, match=r"\(batch, 8\)"):
        bn(torch.randn(4, 7))
    with pytest.raises(ValueError, match="more than one value"):
        bn(torch.randn(1, 8, dtype=torch.float64))
    with pytest.raises(ModelError, match="momentum"):
        EquivariantBatchNorm(rep, momentum=2.0)
    with pytest.raises(ModelError, match="eps"):
        EquivariantBatchNorm(rep, eps=0.0)
    sd = bn.state_dict()
    assert set(sd) == {"weight", "bias", "running_mean", "running_var", "num_batches_tracked"}
    assert sd["weight"].shape == (8,) and sd["bias"].shape == (2,)  # 8 irrep copies, 2 of them trivial
