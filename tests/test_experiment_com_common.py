"""Tests of the shared experiment utilities (morphsym.experiments.common)."""

import numpy as np
import pytest
import torch

from morphsym.experiments import common
from morphsym.groups import cyclic, klein4
from morphsym.reps import RepError, dense, regular, signed_perm


def _k4_rep():
    G = klein4()
    # 6 coords: a swaps (0,1) with a sign flip, flips 4; b swaps (2,3), flips 5
    a = ([1, 0, 2, 3, 4, 5], [-1, -1, 1, 1, -1, 1])
    b = ([0, 1, 3, 2, 4, 5], [1, 1, 1, 1, 1, -1])
    return signed_perm(G, {"a": a, "b": b})


def _c4_dense():
    G = cyclic(4)
    c, s = np.cos(np.pi / 2 + 0.3), np.sin(np.pi / 2 + 0.3)
    r90 = np.array([[0.0, -1.0], [1.0, 0.0]])
    # a 2-d rotation block (dense after a change of basis) plus the regular rep
    q = np.array([[c, -s], [s, c]])
    rot = q @ r90 @ q.T
    reg = regular(G).matrix(1)
    m = np.zeros((6, 6))
    m[:2, :2], m[2:, 2:] = rot, reg
    return dense(G, {"r": m})


@pytest.mark.parametrize("make_rep", [_k4_rep, _c4_dense])
def test_standardizer_commutes_with_the_group(make_rep):
    rep = make_rep()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, rep.dim)) * rng.uniform(0.5, 5, rep.dim) + rng.normal(size=rep.dim) * 3
    st = common.EquivariantStandardizer(rep).fit(x)
    for g in range(len(rep.group)):
        lhs = st.transform(rep.apply(g, x))
        rhs = rep.apply(g, st.transform(x))
        np.testing.assert_allclose(lhs, rhs, atol=1e-10)
        np.testing.assert_allclose(rep.apply(g, st.mean), st.mean, atol=1e-12)
    z = st.transform(x)
    assert np.all(np.abs(z.std(axis=0)) < 3) and np.abs(z).mean() > 0.1
    np.testing.assert_allclose(st.inverse_transform(z), x, atol=1e-10)
    # a plain per-column z-score does NOT commute (sanity check that the test can fail)
    mu, sd = x.mean(0), x.std(0)
    bad = np.max(np.abs((rep.apply(1, x) - mu) / sd - rep.apply(1, (x - mu) / sd)))
    assert bad > 1e-3


def test_standardizer_torch_and_blocks():
    rep = _k4_rep()
    blocks = common.coordinate_blocks(rep)
    assert blocks[0] == blocks[1] and blocks[2] == blocks[3] and len(set(blocks.tolist())) == 4
    x = torch.randn(64, rep.dim, dtype=torch.float64) * 4 + 1
    st = common.EquivariantStandardizer(rep).fit(x)
    z = st.transform(x)
    assert isinstance(z, torch.Tensor) and z.dtype == torch.float64
    # sign-flipped coordinates (0, 1) and 4, 5 have zero invariant mean
    assert st.mean[4] == 0 and st.mean[5] == 0 and st.mean[0] == pytest.approx(-st.mean[1])
    again = common.EquivariantStandardizer.from_dict(rep, st.to_dict())
    torch.testing.assert_close(again.transform(x), z)
    with pytest.raises(RepError):
        common.EquivariantStandardizer(rep).fit(np.zeros((3, 5)))
    with pytest.raises(ValueError):
        common.EquivariantStandardizer(rep).transform(x)


@pytest.mark.parametrize("make_rep", [_k4_rep, _c4_dense])
def test_act_orbit_and_augment_match_rep_apply(make_rep):
    rep = make_rep()
    x = torch.randn(10, rep.dim, dtype=torch.float64)
    orb = common.orbit(rep, x)
    for g in range(len(rep.group)):
        np.testing.assert_allclose(orb[g].numpy(), rep.apply(g, x.numpy()), atol=1e-12)
    gs = torch.arange(10) % len(rep.group)
    per = common.act(rep, gs, x)
    for i in range(10):
        np.testing.assert_allclose(per[i].numpy(), rep.apply(int(gs[i]), x[i].numpy()), atol=1e-12)
    # axis-1 features with a trailing time axis
    xt = torch.randn(5, rep.dim, 7, dtype=torch.float64)
    out = common.act(rep, 1, xt)
    np.testing.assert_allclose(out[:, :, 3].numpy(), rep.apply(1, xt[:, :, 3].numpy()), atol=1e-12)
    aug = common.RandomGroupAugment(rep, rep)
    xa, ya = aug(x, x.clone(), torch.Generator().manual_seed(0))
    torch.testing.assert_close(xa, ya)  # same g applied to input and target
    assert not torch.allclose(xa, x)


def test_train_early_stopping_deterministic_and_equivariance_error():
    rep = _k4_rep()
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(400, rep.dim, generator=gen)
    w = torch.randn(rep.dim, rep.dim, generator=gen)
    y = torch.tanh(x @ w)

    def run():
        g = common.seed_everything(3)
        model = torch.nn.Sequential(torch.nn.Linear(rep.dim, 16), torch.nn.ReLU(), torch.nn.Linear(16, rep.dim))
        cfg = common.TrainConfig(lr=1e-2, batch_size=64, max_epochs=30, patience=5)
        logged = []
        res = common.train(model, (x[:300], y[:300]), (x[300:], y[300:]), torch.nn.functional.mse_loss, cfg,
                           generator=g, on_epoch=logged.append)
        return model, res, logged

    m1, r1, log1 = run()
    m2, r2, _ = run()
    assert [h["val_loss"] for h in r1.history] == [h["val_loss"] for h in r2.history]
    assert r1.history[-1]["train_loss"] < r1.history[0]["train_loss"]
    assert len(log1) == r1.epochs and 1 <= r1.best_epoch <= r1.epochs
    best_val = common.evaluate(m1, x[300:], y[300:], torch.nn.functional.mse_loss)
    assert best_val == pytest.approx(r1.best_val_loss, rel=1e-5)
    # an unconstrained MLP is not equivariant; a rho-commuting map is
    assert common.equivariance_error(m1, x[300:], rep, rep) > 1e-3
    assert common.equivariance_error(torch.nn.Identity(), x[300:], rep, rep) < 1e-6
    assert common.parameter_count(m1) == 6 * 16 + 16 + 16 * 6 + 6


def test_bad_inputs_raise(tmp_path):
    with pytest.raises(ValueError):
        common.TrainConfig(batch_size=0)
    with pytest.raises(ValueError):
        common.choose_device("nonsense-device")
    assert common.choose_device("cpu").type == "cpu"
    with pytest.raises(FileNotFoundError):
        common.read_run_jsons(tmp_path / "missing")
    common.write_run_json(tmp_path / "r" / "a.json", {"model": "mlp", "x": 1}, [{"epoch": 1}])
    rows = common.read_run_jsons(tmp_path / "r")
    assert rows == [{"model": "mlp", "x": 1}]
    p = common.write_results_csv(tmp_path / "r.csv", rows + [{"model": "emlp", "y": 2}], ["model", "x"])
    assert p.read_text().splitlines()[0] == "model,x,y"
