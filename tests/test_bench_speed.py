"""The speed benchmarks' behaviour (no timing assertions): bench layers --cases emlp, bench contention."""

import json

import pytest

from morphsym.bench import contention
from morphsym.bench.emlp_basis import com_reps
from morphsym.cli.main import main as cli_main
from morphsym.nn.isotypic import choose_basis


def test_bench_layers_emlp_case_json_rows_agree_with_choose_basis(capsys):
    assert cli_main(["bench", "layers", "--cases", "EMLP", "--groups", "k4", "--widths", "8", "--batches", "1,64",
                     "--threads", "1", "--repeats", "1", "--json"]) == 0
    rows = [json.loads(s) for s in capsys.readouterr().out.strip().splitlines()]
    assert [(r["width"], r["batch"]) for r in rows] == [(8, 1), (8, 64)]
    in_rep, out_rep = com_reps("K4")
    for r in rows:
        assert r["case"] == "emlp" and r["threads"] == 1 and r["group"] == "K4"
        assert set(r["train_s"]) == {"mlp", "orbit", "isotypic"} and set(r["eval_s"]) == set(r["train_s"])
        assert r["auto"] == choose_basis(in_rep, r["width"] // 4, out_rep, batch=r["batch"], threads=1)
        assert set(r) == {"case", "group", "width", "batch", "threads", "train_s", "eval_s", "train_ratio",
                          "eval_ratio", "auto", "fastest_train", "auto_cost", "loadavg"}  # keys: the contract
        assert r["fastest_train"] in ("orbit", "isotypic") and set(r["train_ratio"]) == {"orbit", "isotypic"}


@pytest.mark.parametrize("argv,msg", [
    (["--cases", "perm,bogus"], "--cases"),
    (["--cases", "emlp", "--widths", "8,x"], "--widths"),
    (["--cases", "emlp", "--batches", "0"], "--batches"),
    (["--cases", "emlp", "--threads", "-1"], "--threads"),
])
def test_bench_layers_bad_lists_are_named_errors(argv, msg, capsys):
    try:
        rc = cli_main(["bench", "layers", *argv])
    except SystemExit as exc:
        rc = exc.code
    captured = capsys.readouterr()
    assert rc == 2 and msg in captured.err + captured.out


@pytest.mark.parametrize("kw,msg", [
    ({"models": ["mlp", "cnn"]}, "unknown model"),
    ({"policies": ["lazy"]}, "unknown policy"),
    ({"threads": [0]}, "--threads"),
    ({"load": -1}, "--load"),
    ({"block_seconds": 0}, "--block-seconds"),
])
def test_contention_bad_arguments(kw, msg):
    with pytest.raises(ValueError, match=msg):
        contention.run_contention_benchmark(**kw)


def test_busy_loops_start_and_stop():
    procs = contention.busy_loops(2)
    try:
        assert all(p.poll() is None for p in procs)
    finally:
        contention.stop(procs)
    assert all(p.returncode is not None for p in procs)


@pytest.mark.slow  # spawns a worker that imports torch and loads Solo: ~15-25 s on the loaded shared machine
def test_contention_tiny_run_reports_ratios():
    rows = contention.run_contention_benchmark(load=1, threads=[1, "auto"], policies=["passive"],
                                               models=["emlp"], hidden=16, batch=8, repeats=1, block_seconds=0.02)
    assert [(r["load"], r["threads"]) for r in rows] == [(0, 1), (0, "auto"), (1, 1), (1, "auto")]
    for r in rows:
        assert set(r["step_s"]) == {"mlp", "emlp"} and r["ratio_to_mlp"]["emlp"] > 0
        assert r["policy_detail"].startswith("user: OMP_WAIT_POLICY=PASSIVE")
        assert ("loaded_over_unloaded" in r) == (r["load"] > 0)
