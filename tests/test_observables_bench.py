"""`morphsym bench augment`: the JSON contract, the augmentation it times is M_g x, and it refuses a wrong path."""

import json

import numpy as np
import pytest
import torch

import morphsym.bench.augment as bench_augment
from morphsym.bench.augment import bench_rep, run_augment_benchmark
from morphsym.cli.main import main
from morphsym.observables import augment

RESULT_KEYS = {"gather_s", "matmul_s", "ratio", "baselines", "matmul_baseline", "gather_threads", "gather_1t_s",
               "n", "dim", "group", "device", "repeats", "torch_threads", "bytes"}


def test_bench_augment_json_keys_exactly(capsys):
    assert main(["bench", "augment", "--n", "3000", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"gather_s", "matmul_s", "ratio"}
    assert all(isinstance(v, float) and v > 0 for v in out.values())


def test_bench_result_keys_and_reps():
    res = run_augment_benchmark(n=2000, dim=60, group="k4", repeats=1)
    assert set(res) == RESULT_KEYS
    assert (res["n"], res["dim"], res["group"], res["device"], res["repeats"]) == (2000, 60, "K4", "cpu", 1)
    assert res["bytes"] == 2000 * 60 * 4  # the float32 input
    threads = torch.get_num_threads()
    assert set(res["baselines"]) == {f"{kind}/{nt}t" for kind in ("stacked", "masked") for nt in {threads, 1}}
    assert res["matmul_baseline"] in res["baselines"] and res["gather_threads"] >= 1
    assert bench_rep("c2", 54).is_signed_perm and not bench_rep("c2", 54).is_permutation


@pytest.mark.parametrize("group, dim", [("c2", 54), ("k4", 60)])
def test_the_timed_augmentation_is_the_dense_action(group, dim):
    """The gather path the benchmark times equals rho(g_n) x_n from the rep's dense matrices (float64 einsum)."""
    rep = bench_rep(group, dim)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(500, rep.dim, generator=gen)
    g = torch.randint(0, len(rep.group), (500,), generator=gen)
    mats = np.asarray(rep.matrices(), dtype=np.float64)
    expected = np.einsum("nij,nj->ni", mats[g.numpy()], x.numpy().astype(np.float64))
    np.testing.assert_allclose(augment(x, rep, g).numpy(), expected, atol=1e-6)


def test_a_path_that_disagrees_is_refused_not_timed(monkeypatch):
    real = bench_augment.augment
    monkeypatch.setattr(bench_augment, "augment", lambda x, rep, g: real(x, rep, (g + 1) % len(rep.group)))
    # the gather now applies the wrong element: every dense baseline disagrees with it
    with pytest.raises(RuntimeError, match="disagrees with the gather path"):
        run_augment_benchmark(n=500, dim=54, group="c2", repeats=1)


def test_bench_augment_text_and_bad_flags(capsys):
    assert main(["bench", "augment", "--n", "500", "--repeats", "1"]) == 0
    printed = capsys.readouterr().out
    assert "ratio matmul_s / gather_s" in printed and "gather, single-threaded" in printed
    with pytest.raises(SystemExit) as exit_info:  # refused when the command line is parsed
        main(["bench", "augment", "--n", "0"])
    assert exit_info.value.code == 2
    assert "must be >= 1" in capsys.readouterr().err
    assert main(["bench", "augment", "--n", "10", "--device", "no-such-device"]) == 2
    assert "unknown device 'no-such-device'" in capsys.readouterr().err  # checked before any work
