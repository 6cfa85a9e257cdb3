"""`morphsym bench augment`: the JSON contract and the consistency of the timed paths (tiny sizes)."""

import json

import pytest

from morphsym.bench.augment import bench_rep, run_augment_benchmark
from morphsym.cli.main import main


def test_bench_augment_json_keys_exactly(capsys):
    assert main(["bench", "augment", "--n", "3000", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"gather_s", "matmul_s", "ratio"}
    assert out["gather_s"] > 0 and out["matmul_s"] > 0
    assert out["ratio"] == pytest.approx(out["matmul_s"] / out["gather_s"])


def test_bench_figures_and_reps(capsys):
    res = run_augment_benchmark(n=2000, dim=60, group="k4", repeats=1)
    assert res["dim"] == 60 and res["group"] == "K4"
    assert {k.split("/")[0] for k in res["baselines"]} == {"stacked", "masked"} and "masked/1t" in res["baselines"]
    assert res["matmul_s"] == min(res["baselines"].values())
    assert res["gather_1t_s"] > 0 and res["gather_threads"] >= 1  # the gather's single-threaded time, same run
    assert bench_rep("c2", 54).is_signed_perm and not bench_rep("c2", 54).is_permutation
    assert main(["bench", "augment", "--n", "500", "--repeats", "1"]) == 0
    printed = capsys.readouterr().out
    assert "ratio matmul_s / gather_s" in printed and "gather, single-threaded" in printed
    with pytest.raises(SystemExit) as exit_info:  # refused when the command line is parsed
        main(["bench", "augment", "--n", "0"])
    assert exit_info.value.code == 2
    assert "must be >= 1" in capsys.readouterr().err
    assert main(["bench", "augment", "--n", "10", "--device", "no-such-device"]) == 2
    assert "not available" in capsys.readouterr().err
