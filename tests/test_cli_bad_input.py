"""Bad numbers, sizes, seeds, devices and paths across the CLI commands: each fails at parse time or before any
work with exit status 2 and one ``morphsym: error: ...`` line (never a traceback), writing nothing."""

from __future__ import annotations

import pytest
from bad_input_checks import cli, cli_or_usage


def test_bench_on_the_meta_device_is_one_line(capsys):
    from morphsym.cli.main import main

    assert main(["bench", "layers", "--device", "meta", "--quick", "--no-timing", "--groups", "C2"]) == 2
    out, err = capsys.readouterr()
    assert err.startswith("morphsym: error: ") and "holds no data" in err and "Traceback" not in err


# --- a falsy flag value (0) is refused, never replaced by the default ----------------------------------------
@pytest.mark.parametrize("argv,flag", [
    (["experiment", "com", "--quick", "--dataset-size", "0"], "--dataset-size"),
    (["experiment", "contact", "--sim", "--quick", "--max-train-windows", "0"], "--max-train-windows"),
    (["experiment", "contact", "--sim", "--quick", "--max-eval-windows", "-1"], "--max-eval-windows"),
    (["experiment", "contact", "--sim", "--quick", "--patience", "0"], "--patience"),
    (["bench", "layers", "--quick", "--batch", "0"], "--batch"),
    (["bench", "layers", "--quick", "--repeats", "0"], "--repeats"),
])
def test_zero_is_refused_not_replaced_by_the_default(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, line = cli_or_usage(argv + ["--out", tmp_path / "out"] if argv[0] == "experiment" else argv, capsys)
    assert rc == 2 and flag in line and (">= 1" in line or "must be" in line), line
    assert list(tmp_path.iterdir()) == []  # nothing generated, trained or written


# --- numbers checked when the command line is parsed, before minutes of simulation or training -----------------
@pytest.mark.parametrize("argv,flag", [
    (["experiment", "com", "--quick", "--lr", "inf"], "--lr"),
    (["experiment", "com", "--quick", "--lr", "nan"], "--lr"),
    (["experiment", "com", "--quick", "--data-seed", "-1"], "--data-seed"),
    (["experiment", "com", "--quick", "--fractions", "0.5,nan"], "--fractions"),
    (["experiment", "contact", "--sim", "--lr-ecnn", "inf"], "--lr-ecnn"),
    (["experiment", "contact", "--sim", "--lr-cnn", "nan"], "--lr-cnn"),
    (["experiment", "contact", "--sim", "--sim-duration", "nan"], "--sim-duration"),
    (["experiment", "contact", "--sim", "--sim-duration", "0"], "--sim-duration"),
    (["experiment", "contact", "--sim", "--sim-duration", "1e12"], "--sim-duration"),
    (["experiment", "contact", "--sim", "--max-epochs", "0"], "--max-epochs"),
    (["experiment", "contact", "--sim", "--fractions", "2"], "--fractions"),
    (["show", "solo", "--dpi", "0"], "--dpi"),
])
def test_bad_numbers_fail_at_parse_time(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    extra = ["--out", tmp_path / "out"] + (["--data-dir", tmp_path / "sim"] if "contact" in argv else [])
    rc, line = cli_or_usage(argv + extra, capsys)
    assert rc == 2 and f"argument {flag}" in line, line
    assert list(tmp_path.iterdir()) == []


# --- sizes that cannot fit: refused with the figure before anything is allocated ------------------------------
@pytest.mark.parametrize("argv,flag", [
    (["bench", "augment", "--n", "100000000000"], "bench augment --n"),
    (["experiment", "init", "--quick", "--width", "100000000"], "--width"),
    (["experiment", "init", "--quick", "--layers", "100000000"], "--width"),
    (["experiment", "com", "--quick", "--hidden", "100000000"], "--hidden"),
])
def test_sizes_that_do_not_fit_are_refused_with_the_figure(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    out = ["--out", tmp_path / "out"] if argv[0] == "experiment" else []
    cache = ["--cache", tmp_path / "cache"] if "com" in argv else []
    rc, line = cli_or_usage(argv + out + cache, capsys)
    assert rc == 2 and line.startswith((f"morphsym: error: {flag}", "morphsym: error: bench augment --n")), line
    assert "needs about" in line and "8.6 GB is available" in line
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


# --- library entry points: a falsy value (0, []) is refused, never replaced by the default --------------------------
def _bench_args(**kw):
    import argparse

    base = dict(quick=True, batch=None, repeats=None, threads=None, device="cpu", groups=["C2"], cases=["perm"],
                json=True, no_timing=True, no_progress=True, widths=None, batches=None)
    return argparse.Namespace(**{**base, **kw})


@pytest.mark.parametrize("kw,flag", [({"batch": 0}, "--batch"), ({"repeats": 0}, "--repeats"),
                                     ({"batch": 2.5}, "--batch"), ({"repeats": True}, "--repeats"),
                                     ({"cases": ["emlp"], "widths": []}, "--widths"),
                                     ({"cases": ["emlp"], "batches": []}, "--batches"),
                                     ({"cases": ["emlp"], "repeats": 0}, "--repeats")])
def test_bench_layers_run_refuses_falsy_values(kw, flag, capsys):
    from morphsym.bench.layers import run

    with pytest.raises(ValueError, match=rf"^{flag} (must be an integer >= 1|takes comma-separated positive)"):
        run(_bench_args(**kw))
    assert capsys.readouterr().out == ""  # nothing timed


@pytest.mark.parametrize("argv,flag", [
    (["bench", "augment", "--n", "0"], "--n"), (["bench", "augment", "--dim", "-3"], "--dim"),
    (["bench", "augment", "--repeats", "0"], "--repeats"), (["bench", "contention", "--load", "-1"], "--load"),
    (["bench", "contention", "--hidden", "0"], "--hidden"), (["bench", "contention", "--block-seconds", "nan"],
                                                             "--block-seconds"),
    (["bench", "layers", "--isotypic", "--repeats", "0"], "--repeats"),
    (["bench", "layers", "--isotypic", "--threads", "0"], "--threads"),
])
def test_bench_numbers_fail_at_parse_time(argv, flag, capsys):
    rc, line = cli_or_usage(argv, capsys)
    assert rc == 2 and f"argument {flag}" in line, line


@pytest.mark.parametrize("argv,expect", [
    (["bench", "contention", "--hidden", "100000000", "--load", "0", "--threads", "1"], "--hidden 100000000 (2 hidden"),
    (["experiment", "com", "--quick", "--jobs", "100000"], "--jobs 100000 is more than 4 worker processes per CPU"),
    (["experiment", "com", "--quick", "--dataset-size", str(10 ** 12)],
     "--dataset-size 1,000,000,000,000 needs about 96.0 TB"),
    (["experiment", "init", "--quick", "--width", "6"], "--width must be a multiple of |G| = 4"),
])
def test_sizes_that_cannot_run_fail_before_any_work(argv, expect, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    extra = ["--out", tmp_path / "out"] if argv[0] == "experiment" else []
    rc, line = cli_or_usage(argv + extra, capsys)
    assert rc == 2 and line.startswith(f"morphsym: error: {expect}"), line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv,flag", [
    (["experiment", "contact", "--sim", "--quick", "--data-dir", "{tmp}/sim", "--out", "{file}"], "--out"),
    (["experiment", "contact", "--sim", "--quick", "--data-dir", "{file}", "--out", "{tmp}/out"], "--data-dir"),
    (["experiment", "com", "--quick", "--cache", "{file}", "--out", "{tmp}/out"], "--cache"),
    (["experiment", "com", "--quick", "--cache", "{tmp}/cache", "--out", "{file}"], "--out"),
])
def test_a_file_where_a_folder_goes_fails_before_any_work(argv, flag, capsys, tmp_path):
    file = tmp_path / "file"
    file.write_text("x")
    rc, line = cli_or_usage([a.format(tmp=tmp_path, file=file) for a in argv], capsys)
    assert rc == 2 and line == f"morphsym: error: {flag} {file} exists and is not a directory", line
    assert not (tmp_path / "sim").exists() and not (tmp_path / "cache").exists() or flag == "--out"
    assert not any(p.is_file() for p in tmp_path.rglob("*") if p != file)  # nothing simulated, generated or trained


def test_negative_seed_is_refused_at_parse_time(capsys, tmp_path):
    for argv in (["show", "solo", "--out", tmp_path / "o.png"], ["bench", "augment"], ["experiment", "init", "--out",
                                                                                      tmp_path / "i"]):
        rc, line = cli_or_usage(argv + ["--seed", "-1"], capsys)
        assert rc == 2 and "argument --seed: must be >= 0, got -1" in line, line
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ --device: checked before any work
@pytest.mark.parametrize("device", ["xla", "vulkan", "privateuseone"])
def test_device_without_a_backend_is_refused_before_any_work(tmp_path, capsys, device):
    rc, line = cli(capsys, "experiment", "com", "--quick", "--device", device, "--out", tmp_path / "out",
                   "--cache", tmp_path / "cache", "--no-progress")
    assert rc == 2 and line.startswith(f"morphsym: error: device '{device}' cannot hold a tensor here")
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()
