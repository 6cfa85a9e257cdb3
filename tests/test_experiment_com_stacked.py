"""Seeds of one CoM setting trained as one stacked model: the same runs as one at a time (same subsets,
initialization and shuffling), to float32 round-off, and settings the stack cannot share are refused."""

import numpy as np
import pytest
import torch

from morphsym.experiments import common
from morphsym.experiments.com import dataset as cds
from morphsym.experiments.com.train import RunConfig, prepare_run, run_one, run_stacked
from morphsym.experiments.stacked import StackError, train_stacked


def _cfg(tmp_path, **kw):
    base = dict(robot="solo", group="K4", samples=600, symmetrize="model", cache_dir=str(tmp_path / "cache"),
                hidden=16, max_epochs=6, patience=2, fraction=0.5, device="cpu")
    return RunConfig(**{**base, **kw})


@pytest.mark.parametrize("model, aug", [("mlp", "random"), ("mlp-aug", "batch"), ("mlp-aug", "random"),
                                        ("emlp", "random")])
def test_stacked_runs_match_one_at_a_time(tmp_path, model, aug):
    cfgs = [_cfg(tmp_path, model=model, aug=aug, seed=s) for s in (0, 1, 2)]
    ds = cds.load_dataset(cfgs[0].dataset_spec, cfgs[0].cache_dir, progress=False)
    alone = [run_one(c, dataset=ds) for c in cfgs]
    stacked = run_stacked(cfgs, dataset=ds, out_dir=tmp_path / "runs")
    for a, b in zip(alone, stacked):
        assert b["stacked_runs"] == 3 and b["seed"] == a["seed"] and b["n_train"] == a["n_train"]
        assert (b["epochs"], b["best_epoch"], b["stopped"]) == (a["epochs"], a["best_epoch"], a["stopped"])
        np.testing.assert_allclose([b["test_mse"], b["val_mse"]], [a["test_mse"], a["val_mse"]], rtol=1e-4)
    assert len(list((tmp_path / "runs").glob("*.json"))) == 3
    # the seeds differ from each other (their own subsets and initializations), so the match above is per seed
    assert len({round(r["test_mse"], 6) for r in stacked}) == 3


def test_a_run_that_stops_early_keeps_its_best_weights():
    """Run 0 learns a linear map (to its cap); run 1 fits noise and stops by patience: each ends with the weights
    of its own best epoch, and run 1's stop does not end run 0."""
    torch.manual_seed(0)
    models = [torch.nn.Linear(3, 2) for _ in range(2)]
    x, xv = torch.randn(64, 3), torch.randn(64, 3)
    train = [(x, x[:, :2] * 2.0), (x, torch.randn(64, 2))]
    val = [(xv, xv[:, :2] * 2.0), (xv, torch.randn(64, 2))]
    gens = [torch.Generator().manual_seed(s) for s in (0, 1)]
    cfg = common.TrainConfig(lr=5e-2, batch_size=16, max_epochs=40, patience=3)
    res = train_stacked(models, train, val, cfg, gens, [None, None])
    assert res[0].stopped == "cap" and res[0].epochs == 40
    assert res[1].stopped == "patience" and res[1].epochs == res[1].best_epoch + 3 < 40
    with torch.no_grad():
        for r, m, (xb, yb) in zip(res, models, val):
            assert float(torch.mean((m(xb) - yb) ** 2)) == pytest.approx(r.best_val_loss, rel=1e-5)
            assert len(r.history) == r.epochs


def test_settings_the_stack_cannot_share_are_refused(tmp_path):
    a, b = _cfg(tmp_path, seed=0), _cfg(tmp_path, seed=1)
    with pytest.raises(StackError, match="every setting but the seed"):
        run_stacked([a, _cfg(tmp_path, seed=1, hidden=32)])
    with pytest.raises(StackError, match="distinct seeds"):
        run_stacked([a, a])
    with pytest.raises(StackError, match="cannot be stacked"):
        run_stacked([_cfg(tmp_path, model="rpp", seed=0), _cfg(tmp_path, model="rpp", seed=1)])
    with pytest.raises(StackError, match="no runs"):
        run_stacked([])
    ds = cds.load_dataset(a.dataset_spec, a.cache_dir, progress=False)
    runs = [prepare_run(c, ds, torch.device("cpu")) for c in (a, b)]
    plateau = common.TrainConfig(lr=1e-3, max_epochs=2, lr_schedule="plateau")
    with pytest.raises(StackError, match="lr_schedule must be 'constant'"):
        train_stacked([r.model for r in runs], [r.train for r in runs], [r.val for r in runs], plateau,
                      [r.gen for r in runs], [None, None])
    with pytest.raises(StackError, match="one architecture"):
        train_stacked([torch.nn.Linear(3, 2), torch.nn.Linear(3, 4)], [(torch.zeros(4, 3), torch.zeros(4, 2))] * 2,
                      [(torch.zeros(4, 3), torch.zeros(4, 2))] * 2, common.TrainConfig(), [None, None], [None, None])
    with pytest.raises(StackError, match="training sets of one size"):
        train_stacked([torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)],
                      [(torch.zeros(4, 3), torch.zeros(4, 2)), (torch.zeros(5, 3), torch.zeros(5, 2))],
                      [(torch.zeros(4, 3), torch.zeros(4, 2))] * 2, common.TrainConfig(), [None, None], [None, None])


def test_sweep_with_stack_seeds_matches_the_plain_sweep_and_resumes(tmp_path, capsys):
    from morphsym.cli.main import main
    from morphsym.experiments.com.sweep import run_sweep, sweep_configs

    base = _cfg(tmp_path, max_epochs=3)
    cfgs = sweep_configs(base, ["mlp", "emlp", "rpp"], [16], [0.5], [0, 1])
    plain = run_sweep(cfgs, tmp_path / "plain", progress=False, plot=False)
    stacked = run_sweep(cfgs, tmp_path / "stacked", progress=False, plot=False, stack_seeds=True)
    for a, b in zip(plain, stacked):
        assert (a["model"], a["seed"], a["best_epoch"]) == (b["model"], b["seed"], b["best_epoch"])
        assert b["test_mse"] == pytest.approx(a["test_mse"], rel=1e-4)
        assert b.get("stacked_runs") == (None if a["model"] == "rpp" else 2)
    again = run_sweep(cfgs, tmp_path / "stacked", progress=False, plot=False, stack_seeds=True)  # all reused
    assert [r["test_mse"] for r in again] == [r["test_mse"] for r in stacked]
    with pytest.raises(ValueError, match="--stack-seeds trains in one process"):
        run_sweep(cfgs, tmp_path / "x", jobs=2, stack_seeds=True)
    assert main(["experiment", "com", "--stack-seeds", "--jobs", "2", "--out", str(tmp_path / "y")]) == 2
    assert "--stack-seeds trains in one process" in capsys.readouterr().err
