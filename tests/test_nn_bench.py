"""The layer benchmark's bookkeeping (no timing assertions) and its CLI wiring."""

import json

import pytest
import torch

from morphsym import groups
from morphsym.bench.layers import LayerSpec, bench_layer, main, rep_of_dim
from morphsym.cli.main import main as cli_main
from morphsym.reps import hom_dim


def test_rep_of_dim_and_row_fields():
    G = groups.klein4()
    rep = rep_of_dim(G, 54)
    assert rep.dim == 54 and rep.group is G
    row = bench_layer(G, LayerSpec("linear", 54, 16), timing=False)
    # expected values from characters and the storage formats, not from the benchmark's own arithmetic
    r = hom_dim(rep, rep_of_dim(G, 16))
    assert row["params"] == r < row["dense_params"] == 54 * 16
    assert 4 * 54 * 16 <= row["stored_bytes"] < 6 * 54 * 16  # one int32 index per weight entry (+ the bias's)
    assert row["dense_rhoW_bytes"] == len(G) * (54 * 16) ** 2 * 4  # |G| float32 (mn x mn) matrices
    assert row["dense_B_bytes"] == 54 * 16 * r * 4  # a float32 (mn x r) basis
    conv = bench_layer(G, LayerSpec("conv", 8, 12, 3, 10), batch=2, repeats=1)
    assert conv["params"] == 3 * hom_dim(rep_of_dim(G, 8), rep_of_dim(G, 12))  # one map per tap
    assert conv["train_ratio"] > 0 and conv["eval_ratio"] > 0


def test_script_json(capsys):
    assert main(["--quick", "--json", "--groups", "C2", "--repeats", "1", "--batch", "4", "--no-timing",
                 "--cases", "perm"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 3 and {r["group"] for r in rows} == {"C2"}
    assert all(r["bytes_per_entry"] < 6 for r in rows)


def test_nonperm_case_rows(capsys):
    assert main(["--quick", "--json", "--no-timing", "--cases", "nonperm"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert {(r["group"], r["rep"]) for r in rows} == {("C3", "vector"), ("D3", "vector"), ("D3", "pseudovector"),
                                                      ("D4", "vector"), ("D4", "pseudovector")}
    for r in rows:
        assert r["params"] == r["hom_dim"] and r["equiv_err"] < 1e-5
        assert r["path"] == ("orbit" if r["group"] == "D4" else "isotypic")  # D4's actions are signed perms


def test_cli_bad_group_and_isotypic_flag(capsys):
    assert cli_main(["bench", "layers", "--groups", "Q8", "--no-timing"]) == 2
    assert "unknown group 'Q8'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["bench", "layers", "--help"])
    assert "--isotypic" in capsys.readouterr().out


TRAIN_PATHS_KEYS = {"group", "n", "m", "batch", "reps", "chosen", "fastest", "chosen_is_fastest", "seconds",
                    "ratio_to_linear"}


def test_train_paths_benchmark_times_paths_that_compute_the_layer():
    """The JSON keys are the contract; every timed path is the dense map (checked here independently, and by the
    benchmark itself, which refuses to time a path that disagrees); the reported choice is the layer's own."""
    import morphsym.nn.linear as lin_mod
    from morphsym.bench.train_paths import bench_paths
    from morphsym.nn import EquivariantLinear
    from morphsym.reps import regular

    r = bench_paths("C2", 256, 256, 32, repeats=1)
    assert set(r) == TRAIN_PATHS_KEYS and (r["group"], r["n"], r["m"], r["batch"]) == ("C2", 256, 256, 32)
    R = regular(groups.cyclic(2))
    layer = EquivariantLinear(R * 128, R * 128)
    paths = ["gather", "lift"] + (["out_lift"] if layer._out_lift is not None else [])
    assert set(r["seconds"]) == set(paths) | {"dense"} and set(r["ratio_to_linear"]) == set(paths)
    assert r["chosen"] == layer._train_path(32) and r["fastest"] in paths
    x = torch.randn(32, 256, dtype=torch.float64)
    w = layer.weight.detach().double()
    b = layer.bias.detach().double()
    layer.double()
    for p in paths:  # float64: y = x W^T + b and dL/dx = 1 W for L = sum(y), whichever path computes them
        layer._train_path = lambda rows, p=p: p
        xi = x.clone().requires_grad_(True)
        y = layer(xi)
        y.sum().backward()
        assert torch.allclose(y, x @ w.T + b, atol=1e-9), p
        assert torch.allclose(xi.grad, torch.ones(32, 256, dtype=torch.float64) @ w, atol=1e-9), p
    del layer._train_path

    real = lin_mod._LiftedLinear.apply
    with pytest.MonkeyPatch.context() as mp:  # a lift path that is off by a factor: the benchmark refuses it
        mp.setattr(lin_mod._LiftedLinear, "apply", lambda *a: 2 * real(*a))
        with pytest.raises(RuntimeError, match="training path 'lift' disagrees"):
            bench_paths("C2", 256, 256, 32, repeats=1)


def test_train_paths_benchmark_times_the_block_lift():
    """Layers the lift does not cover (D4 on 3-D vectors, K4 regular -> trivial) time the gather and the block
    lift side by side; a block path that is off by a factor is refused before anything is timed."""
    import morphsym.nn.blocklift as block_mod
    from morphsym.bench.layers import vector_rep
    from morphsym.bench.train_paths import CASES, QUICK_CASES, bench_paths
    from morphsym.nn import EquivariantLinear

    assert any(c[-1] == "vector" for c in CASES) and any(c[-1] == "vector" for c in QUICK_CASES)
    _, V = vector_rep("D4")
    layer = EquivariantLinear(V * 100, V * 100)
    assert layer._lift is None and layer._block is not None
    for case in [("D4", 300, 300, 16, "vector"), ("K4", 2048, 64, 16, "regular->trivial")]:
        r = bench_paths(*case, repeats=1)
        assert set(r) == TRAIN_PATHS_KEYS and r["reps"] == case[-1]
        assert set(r["seconds"]) == {"gather", "block", "dense"} and set(r["ratio_to_linear"]) == {"gather", "block"}
    assert r["chosen"] == EquivariantLinear(*_k4_regular_to_trivial(2048, 64))._train_path(16)
    real = block_mod._BlockLiftedLinear.apply
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(block_mod._BlockLiftedLinear, "apply", lambda *a: 2 * real(*a))
        with pytest.raises(RuntimeError, match="training path 'block' disagrees"):
            bench_paths("D4", 300, 300, 16, "vector", repeats=1)


def _k4_regular_to_trivial(n, m):
    from morphsym.reps import regular, trivial

    G = groups.klein4()
    return regular(G) * (n // 4), trivial(G, m)


def test_train_paths_benchmark_bad_input():
    from morphsym.bench.train_paths import bench_paths, main

    with pytest.raises(ValueError, match="unknown group"):
        bench_paths("D4", 256, 256, 8)
    with pytest.raises(ValueError, match="multiples of"):
        bench_paths("K4", 258, 256, 8)
    with pytest.raises(ValueError, match="no lift path"):
        bench_paths("C2", 64, 64, 8)
    with pytest.raises(ValueError, match="unknown reps"):
        bench_paths("C2", 256, 256, 8, "pseudo")
    with pytest.raises(ValueError, match="multiples of 3"):
        bench_paths("D4", 301, 300, 8, "vector")
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])


def test_gru_and_conv2d_cases_rows(capsys):
    """Rows of --cases gru,conv2d: regular-copy layers hold exactly 1/|G| of the plain modules' parameters."""
    assert main(["--quick", "--json", "--no-timing", "--groups", "K4,D4", "--cases", "GRU,conv2d"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    layers = {(r["group"], r["layer"]) for r in rows}
    assert layers == {(g, name) for g in ("K4", "D4") for name in ("gru", "policy b1")} | {
        ("K4", "conv2d 17x11"), ("K4", "encoder 17x11"), ("D4", "conv2d 17x17"), ("D4", "encoder 17x17")}
    for r in rows:
        n = 4 if r["group"] == "K4" else 8
        if r["layer"] == "policy b1":  # the 12-action readout has trivial copies besides regular ones
            assert r["dense_params"] / n <= r["params"] < 1.1 * r["dense_params"] / n, r
        else:
            assert r["params"] * n == r["dense_params"], r
        assert "train_ratio" not in r and "eval_ratio" not in r


def test_conv2d_case_timing_and_groups_without_a_grid_action(capsys):
    from morphsym.bench.rnn_conv2d import bench_conv2d

    row = bench_conv2d(groups.cyclic(2), 2, 4, batch=2, repeats=1)
    assert row["train_ratio"] > 0 and row["eval_ratio"] > 0 and row["layer"] == "conv2d 17x11"
    assert cli_main(["bench", "layers", "--cases", "conv2d", "--groups", "C3", "--no-timing"]) == 2
    assert "grid actions for C2, K4 and D4" in capsys.readouterr().err
