"""Red-team sweep of the bad-input classes over every CLI command and the main APIs (new cases found after the fixes).

Each test is one class of bad input; each failed on the code before this change (noted per test). CLI cases assert
the exit status, the first line of the message (never a traceback) and that nothing was written.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from morphsym import groups, reps
from morphsym.cli.main import main


def _cli(argv, capsys) -> tuple[int, str]:
    """(exit status, first stderr line starting with 'morphsym'), argparse's exit included."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse: usage + one error line
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("morphsym")]
    return rc, lines[-1] if lines else ""


# --- a flag value that is falsy (0) was silently replaced by the default ------------------------------------
# before: `experiment com --quick --samples 0` trained on 100,000 samples (`samples or default`), `contact
# --max-train-windows 0` used 600, `bench layers --batch 0 --repeats 0` printed timings at batch 64 / 3 repeats.
@pytest.mark.parametrize("argv,flag", [
    (["experiment", "com", "--quick", "--samples", "0"], "--samples"),
    (["experiment", "contact", "--sim", "--quick", "--max-train-windows", "0"], "--max-train-windows"),
    (["experiment", "contact", "--sim", "--quick", "--max-eval-windows", "-1"], "--max-eval-windows"),
    (["experiment", "contact", "--sim", "--quick", "--patience", "0"], "--patience"),
    (["bench", "layers", "--quick", "--batch", "0"], "--batch"),
    (["bench", "layers", "--quick", "--repeats", "0"], "--repeats"),
])
def test_zero_is_refused_not_replaced_by_the_default(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, line = _cli(argv + ["--out", tmp_path / "out"] if argv[0] == "experiment" else argv, capsys)
    assert rc == 2 and flag in line and (">= 1" in line or "must be" in line), line
    assert list(tmp_path.iterdir()) == []  # nothing generated, trained or written


# --- numbers checked when the command line is parsed, before minutes of simulation or training -----------------
# before: `com --lr inf` trained to test_mse nan (exit 0); `contact --lr-ecnn inf` was accepted; `--sim-duration
# nan` said "cannot convert float NaN to integer", 0 "features must be (N, 54), got (0,)", 1e12 simulated
# forever; `--data-seed -1` said numpy's "expected non-negative integer"; `contact --epochs 0` only failed after
# the simulation had run.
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
    (["experiment", "contact", "--sim", "--epochs", "0"], "--epochs"),
    (["experiment", "contact", "--sim", "--fractions", "2"], "--fractions"),
    (["show", "solo", "--dpi", "0"], "--dpi"),
])
def test_bad_numbers_fail_at_parse_time(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    extra = ["--out", tmp_path / "out"] + (["--data-dir", tmp_path / "sim"] if "contact" in argv else [])
    rc, line = _cli(argv + extra, capsys)
    assert rc == 2 and f"argument {flag}" in line, line
    assert list(tmp_path.iterdir()) == []


def test_unknown_contact_model_fails_before_the_simulation(capsys, tmp_path):
    # before: the simulation ran (minutes) and only then "unknown models ['cnnx']"
    rc, line = _cli(["experiment", "contact", "--sim", "--data-dir", tmp_path / "sim", "--models", "cnn,cnnx",
                     "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "unknown ['cnnx']" in line
    assert not (tmp_path / "sim").exists() and not (tmp_path / "out").exists()


# --- sizes that cannot fit: refused with the figure before anything is allocated ------------------------------
# before: `bench augment --n 1e11` a raw RuntimeError traceback (can't allocate 21.6 TB); `com --hidden 1e8`
# and `init --width 1e8` / `--layers 1e8` ran until killed; EMLP(R, R, 10**9, 2) took 16 GB in 30 s (it built
# a Python list of 10^9 reps in `copies` before any size check).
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
    rc, line = _cli(argv + out + cache, capsys)
    assert rc == 2 and line.startswith((f"morphsym: error: {flag}", "morphsym: error: bench augment --n")), line
    assert "needs about" in line and "8.6 GB is available" in line
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_huge_rep_copies_are_refused_before_building(monkeypatch):
    from morphsym.memory import MemoryLimitError

    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1G")
    R = reps.regular(groups.klein4())
    with pytest.raises(MemoryLimitError, match=r"1,000,000,000 copies of a dim-4 rep .* needs about 432\.0 GB"):
        reps.copies(R, 10**9)
    with pytest.raises(ValueError, match="needs about"):  # through the model: before 10^9 copies are listed
        from morphsym.nn import EMLP

        EMLP(R * 2, R * 2, 10**9, 2)
    with pytest.raises(MemoryLimitError):
        reps.trivial(groups.klein4(), 10**9)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "not-a-size")
    with pytest.raises(MemoryLimitError, match="MORPHSYM_AVAILABLE_MEMORY='not-a-size'"):
        reps.copies(R, 10**7)


def test_copies_counts_are_integers_never_truncated():
    # before: copies(R, 2.5) gave 2 copies, copies(R, True) one copy, copies(R, "3") three
    R = reps.regular(groups.klein4())
    for bad in (2.5, True, "3", float("nan"), None):
        with pytest.raises(reps.RepError, match="number of copies must be an integer"):
            reps.copies(R, bad)
    with pytest.raises(reps.RepError, match=">= 1"):
        R * 0
    # the vectorized construction equals the direct sum, entry by entry
    want = reps.direct_sum(R, R, R)
    got = R * 3.0
    assert np.array_equal(got.perms, want.perms) and np.array_equal(got.signs, want.signs)
    assert np.array_equal(got.matrices(), want.matrices())


# --- show --config: every value real and finite, the file read as a bounded regular file ------------------------
@pytest.fixture(scope="module")
def solo():
    from morphsym.robots import load_robot

    robot = load_robot("solo")
    robot.symmetry  # noqa: B018 - identify once
    return robot


@pytest.mark.parametrize("content,match", [
    ({"q": [math.inf] + [0.0] * 11}, "'q' in .* holds 1 non-finite value"),
    ({"q": [0.0] * 12, "v": [1e400] + [0.0] * 11}, "'v' in .* holds 1 non-finite value"),  # before: accepted
    ({"q": [True, False] + [0.0] * 10}, "'q' in .* must hold real numbers, got a boolean"),  # before: accepted
    ({"q": "abc"}, "'q' in .* must hold real numbers, got strings"),  # before: "could not convert string..."
    ({"q": None}, "'q' in .* must hold real numbers, got objects"),
])
def test_show_configuration_values_are_checked(solo, tmp_path, content, match):
    from morphsym.viz.show import ConfigError, resolve_configuration

    path = tmp_path / "config.json"
    path.write_text(json.dumps(content).replace("Infinity", "1e400"))
    with pytest.raises(ConfigError, match=match):
        resolve_configuration(solo, str(path))


def test_show_configuration_npz_complex_and_nan(solo, tmp_path):
    from morphsym.viz.show import ConfigError, resolve_configuration

    np.savez(tmp_path / "c.npz", q=np.ones(12) * 1j)  # before: the imaginary part was silently dropped
    with pytest.raises(ConfigError, match="got complex numbers"):
        resolve_configuration(solo, str(tmp_path / "c.npz"))
    np.savez(tmp_path / "n.npz", q=np.zeros(12), v=np.full(18, np.inf))  # before: drawn with NaN arrows
    with pytest.raises(ConfigError, match="'v' in .* holds 18 non-finite"):
        resolve_configuration(solo, str(tmp_path / "n.npz"))
    np.savez(tmp_path / "ok.npz", q=np.full(12, 0.1))
    q, v = resolve_configuration(solo, str(tmp_path / "ok.npz"))
    assert np.allclose(q[7:], 0.1) and np.all(np.isfinite(v))


# --- figures: a resolution that is not positive or too large -------------------------------------------------
def test_figure_resolution_is_bounded_before_rendering(tmp_path):
    # before: `show --dpi 100000` died in matplotlib with a raw MemoryError (std::bad_alloc) traceback
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from morphsym.io import FigureSizeError, save_figure

    fig = plt.figure(figsize=(4, 3))
    try:
        with pytest.raises(FigureSizeError, match=r"400000 x 300000 pixel figure at dpi 100000 is too large"):
            save_figure(fig, tmp_path / "f.png", dpi=100000)
        for bad in (0, -1, float("nan"), float("inf")):
            with pytest.raises(FigureSizeError, match="dpi must be a finite number > 0"):
                save_figure(fig, tmp_path / "f.png", dpi=bad)
        assert list(tmp_path.iterdir()) == []
        save_figure(fig, tmp_path / "f.png", dpi=50)
        assert (tmp_path / "f.png").stat().st_size > 0
    finally:
        plt.close(fig)


def test_show_huge_dpi_is_one_line(capsys, tmp_path):
    rc, line = _cli(["show", "solo", "--dpi", "100000", "--out", tmp_path / "o.png"], capsys)
    assert rc == 2 and "too large" in line and "use a smaller dpi" in line
    assert not (tmp_path / "o.png").exists()


# --- an empty list is not the trivial subgroup --------------------------------------------------------------
def test_identify_empty_subgroup_is_refused(capsys):
    # before: `identify solo --subgroup ,` printed group C1 with exit 0 (an empty generator list)
    rc, line = _cli(["identify", "solo", "--subgroup", ",", "--samples", "2"], capsys)
    assert rc == 2 and line.startswith("morphsym: error: --subgroup names no element")


# --- a repeated item is one run, not another seed ---------------------------------------------------------------
def test_repeated_rl_method_is_one_method(monkeypatch, tmp_path, capsys):
    # before: `experiment rl --methods plain,plain` ran seed 0 twice and reported it as 2 seeds (+- 0)
    import morphsym.rl.experiment as rl_experiment

    seen = {}

    def fake_run(methods, seeds, budget, out, **kw):
        seen["methods"] = list(methods)
        return []

    monkeypatch.setattr(rl_experiment, "run_experiment", fake_run)
    monkeypatch.setattr(rl_experiment, "summarize", lambda rows: "")
    assert main(["experiment", "rl", "--quick", "--methods", "plain,PLAIN,aug", "--out", str(tmp_path)]) == 0
    assert seen["methods"] == ["plain", "aug"]


# --- state dicts and model files: NaN never loads, and no file is written that cannot be read back -------------
def test_non_finite_state_dict_is_refused_before_copying():
    from morphsym.nn import EquivariantLinear
    from morphsym.nn.fingerprint import StateDictValueError

    R = reps.regular(groups.klein4()) * 2
    layer, other = EquivariantLinear(R, R), EquivariantLinear(R, R)
    before = {k: v.clone() for k, v in layer.state_dict().items()}
    sd = {k: v.clone() for k, v in other.state_dict().items()}
    sd["coefficients"][0] = float("nan")  # before: "All keys matched successfully", NaN outputs
    with pytest.raises(StateDictValueError, match="'coefficients' holds 1 non-finite value"):
        layer.load_state_dict(sd)
    assert all(torch.equal(before[k], v) for k, v in layer.state_dict().items())


def test_save_model_refuses_non_finite_parameters(tmp_path):
    # before: save_model wrote the file and load_model then refused it ("has non-finite values")
    from morphsym.nn import EMLP
    from morphsym.nn.export import ExportError, load_model, save_model

    R = reps.regular(groups.klein4()) * 2
    model = EMLP(R, R, 2, 1)
    with torch.no_grad():
        next(model.parameters()).fill_(float("inf"))
    with pytest.raises(ExportError, match="non-finite values"):
        save_model(model, tmp_path / "m.pt")
    assert list(tmp_path.iterdir()) == []
    good = EMLP(R, R, 2, 1)
    save_model(good, tmp_path / "m.pt")
    x = torch.randn(3, R.dim)
    assert torch.allclose(load_model(tmp_path / "m.pt")(x), good.eval()(x))


# --- `--ray ADDRESS`: a malformed or unreachable address hung in ray.init's retries (minutes) ----------------------
# before: `experiment com --ray bogus:1` logged "Failed to connect to GCS at address bogus:1" for minutes after the
# dataset was built; `--ray http://x:1` or `--ray x:0` went to ray.init as well.
@pytest.mark.parametrize("address", ["bogus", "http://x:1", "x:0", "x:99999", "", "host:port", "a b:1", "ray://x"])
def test_malformed_ray_address_fails_at_parse_time(address, capsys, tmp_path, monkeypatch):
    import subprocess

    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("Ray was probed"))
    rc, line = _cli(["experiment", "com", "--quick", "--ray", address, "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "argument --ray: not a Ray address" in line and "HOST:PORT" in line, line
    assert list(tmp_path.iterdir()) == []


def test_unreachable_ray_address_is_one_line_before_any_work(capsys, tmp_path, monkeypatch):
    import socket
    import subprocess

    with socket.socket() as s:  # a port nothing listens on (bound, then closed)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("Ray was started for a closed port"))
    for address in (f"127.0.0.1:{port}", f"ray://localhost:{port}"):
        rc, line = _cli(["experiment", "com", "--quick", "--ray", address, "--out", tmp_path / "out"], capsys)
        assert rc == 2 and line == f"morphsym: error: cannot connect to Ray at {address}: Connection refused", line
    assert list(tmp_path.iterdir()) == []


def test_ray_probe_failure_and_timeout_are_one_line(monkeypatch):
    import subprocess

    from morphsym.experiments import ray_address as ra

    def fails(*a, **k):
        return subprocess.CompletedProcess(a, 1, "", "Traceback (most recent call last):\n  File x\n"
                                                     "ConnectionError: Failed to connect to Ray cluster at auto\n")

    monkeypatch.setattr(subprocess, "run", fails)
    with pytest.raises(ra.RayConnectError, match=r"^cannot connect to Ray at auto: Failed to connect to Ray cluster"):
        ra.check_ray_reachable("auto")

    def hangs(*a, **k):
        raise subprocess.TimeoutExpired(a, k["timeout"])

    monkeypatch.setattr(subprocess, "run", hangs)
    with pytest.raises(ra.RayConnectError, match=r"^cannot connect to Ray at auto: no Ray cluster answered within 3 s"):
        ra.check_ray_reachable("auto", probe_timeout=3)
    assert ra.ray_address(" LOCAL ") == "local" and ra.ray_address("ray://[::1]:10001") == "ray://[::1]:10001"


# --- run configs: every numeric field checked on construction, before any simulation or training ------------------
# before: ContactRunConfig(patience=0 / lr={'cnn': inf} / max_train_windows=2.5 / seeds=[]) was accepted (training
# then stopped after one epoch, diverged, or ran nothing), max_eval_windows=-1 failed inside np.linspace, and the CLI
# built the config only after the simulation; TrainConfig took lr=inf, weight_decay=nan and patience=2.5 (as 2).
@pytest.mark.parametrize("field,value", [
    ("patience", 0), ("patience", 2.5), ("patience", True), ("epochs", 0), ("epochs", -1), ("batch_size", 0),
    ("eval_batch_size", 0), ("max_train_windows", 0), ("max_train_windows", 2.5), ("max_eval_windows", -1),
    ("lr", {"cnn": math.inf, "cnn-aug": 1e-4, "ecnn": 1e-5}), ("lr", {"cnn": math.nan, "cnn-aug": 1, "ecnn": 1}),
    ("lr", {"cnn": 0.0, "cnn-aug": 1e-4, "ecnn": 1e-5}), ("lr", {"cnn": "fast", "cnn-aug": 1e-4, "ecnn": 1e-5}),
    ("lr", {"cnn-aug": 1e-4, "ecnn": 1e-5}), ("lr", 1e-3),
    ("seeds", []), ("seeds", [-1]), ("seeds", [0, 0]), ("seeds", "0"), ("seeds", [1.5]),
    ("fractions", []), ("fractions", [math.nan]), ("fractions", [0.0]), ("fractions", [1.5]), ("fractions", [1, 1]),
    ("models", []), ("models", "cnn"),
])
def test_contact_run_config_refuses_each_bad_field(field, value):
    from morphsym.experiments.contact.train import ContactRunConfig

    name = field.replace("models", "model")
    with pytest.raises(ValueError, match=rf"^(lr\['cnn'\]|lr has no|{name})") as info:
        ContactRunConfig(**{field: value})
    assert "\n" not in str(info.value)


def test_contact_run_config_keeps_good_values():
    from morphsym.experiments.contact.train import ContactRunConfig

    cfg = ContactRunConfig(models=["ecnn"], seeds=range(2), fractions=(0.5, 1), lr={"ecnn": np.float32(1e-3)},
                           max_train_windows=np.int64(100), max_eval_windows=None)
    assert cfg.seeds == [0, 1] and cfg.fractions == [0.5, 1.0] and cfg.max_train_windows == 100
    assert cfg.lr == {"ecnn": pytest.approx(1e-3)} and isinstance(cfg.lr["ecnn"], float)


@pytest.mark.parametrize("field,value", [("lr", math.inf), ("lr", -1.0), ("patience", 2.5), ("max_epochs", 0),
                                         ("weight_decay", math.nan), ("weight_decay", -1.0), ("min_delta", math.inf),
                                         ("batch_size", "64")])
def test_train_config_refuses_each_bad_field(field, value):
    from morphsym.experiments.common import TrainConfig

    with pytest.raises(ValueError, match=rf"^{field}"):
        TrainConfig(**{field: value})


def test_contact_lr_table_with_a_bad_rate_fails_before_the_simulation(capsys, tmp_path):
    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,val_loss,chosen\necnn,inf,0.5,1\n")
    rc, line = _cli(["experiment", "contact", "--sim", "--quick", "--lr-from", table, "--data-dir",
                     tmp_path / "sim", "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "morphsym: error:" in line and ("inf" in line or "finite" in line), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lr_search.csv"]  # nothing simulated


# --- library entry points: a falsy value (0, []) is refused, never replaced by the default --------------------------
# before: bench.layers.run(Namespace(batch=0, repeats=0)) timed at batch 64 / 3 repeats (`args.batch or 64`), its
# emlp case ran the default widths for widths=[], memory_table([]) built the paper's whole table, InitStudyConfig took
# width=0 / draws=0 / seed=-1, and mini_cheetah_torques.run_study(fractions=[]) read the recording and trained nothing
# (fraction=0 trained on one frame).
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
    rc, line = _cli(argv, capsys)
    assert rc == 2 and f"argument {flag}" in line, line


@pytest.mark.parametrize("field,value", [("width", 0), ("layers", -1), ("batch", 1), ("seed", -1), ("draws", 0),
                                         ("max_points", 0), ("layers", 2.0)])
def test_init_study_config_refuses_each_bad_field(field, value):
    from morphsym.experiments.init_study import InitStudyConfig

    with pytest.raises(ValueError, match=rf"^{field} must be an integer >= "):
        InitStudyConfig(**{field: value})


def test_memory_table_and_torque_study_refuse_empty_or_bad_settings(tmp_path, monkeypatch):
    from morphsym.experiments import mini_cheetah_torques as mct
    from morphsym.experiments.memory_table import memory_table

    with pytest.raises(ValueError, match="layers is empty"):
        memory_table([])
    monkeypatch.setattr(mct, "torque_regression_data", lambda path: pytest.fail("the recording was read"))
    for kw, msg in (({"fractions": []}, "fractions must be a non-empty"), ({"fractions": [0.0]}, "fractions must be"),
                    ({"fractions": [math.nan]}, "fractions must be"), ({"seeds": [-1]}, "seeds must be"),
                    ({"models": ["cnn"]}, "unknown model"), ({"max_epochs": 0}, "max_epochs"),
                    ({"patience": 1.5}, "patience"), ({"hidden": 0}, "hidden")):
        with pytest.raises(ValueError, match=msg):
            mct.run_study(tmp_path / "out", **kw)
    assert list(tmp_path.iterdir()) == []


# --- the hostile-input sweep of every command (second pass) ------------------------------------------
# before, each of these either hung, printed a traceback or failed only after minutes of work:
# `memory-table --kernel-size 100000000`: torch's DefaultCPUAllocator RuntimeError traceback (the layer memory check
# ignored the kernel taps); `bench contention --hidden 100000000` and `experiment rl --hidden 100000000` allocated
# until killed; `experiment com --jobs 100000` spawned a pool of 100000 processes; `--samples 10**12` died in NumPy's
# MemoryError traceback; a file at `--out` / `--cache` / `--data-dir` failed only after the dataset, the simulation or
# the training ran; `show --seed -1` said NumPy's "expected non-negative integer"; `view --host bogus.invalid` waited
# forever; `experiment init --width 6` failed after the folder was made and the study had started.
def test_huge_conv_kernel_is_refused_before_allocating(monkeypatch, capsys):
    from morphsym.nn.memory import LayerMemoryError

    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    R = reps.regular(groups.cyclic(2)) * 27
    with pytest.raises(LayerMemoryError, match=r"EquivariantConv1d 54 -> 54 \(C2\) needs about 2\.[0-9] TB"):
        from morphsym.nn import EquivariantConv1d

        EquivariantConv1d(R, R, 100_000_000)
    rc, line = _cli(["memory-table", "--kernel-size", "100000000", "--no-progress"], capsys)
    assert rc == 2 and line.startswith("morphsym: error: EquivariantConv1d 54 -> 64 (C2) needs about"), line


@pytest.mark.parametrize("argv,expect", [
    (["bench", "contention", "--hidden", "100000000", "--load", "0", "--threads", "1"], "--hidden 100000000 (2 hidden"),
    (["experiment", "com", "--quick", "--jobs", "100000"], "--jobs 100000 is more than 4 worker processes per CPU"),
    (["experiment", "com", "--quick", "--samples", str(10 ** 12)], "--samples 1,000,000,000,000 needs about 96.0 TB"),
    (["experiment", "init", "--quick", "--width", "6"], "--width must be a multiple of |G| = 4"),
])
def test_sizes_that_cannot_run_fail_before_any_work(argv, expect, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    extra = ["--out", tmp_path / "out"] if argv[0] == "experiment" else []
    rc, line = _cli(argv + extra, capsys)
    assert rc == 2 and line.startswith(f"morphsym: error: {expect}"), line
    assert list(tmp_path.iterdir()) == []


def test_rl_width_and_out_are_checked_before_training(capsys, tmp_path, monkeypatch):
    pytest.importorskip("rsl_rl")
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    rc, line = _cli(["experiment", "rl", "--quick", "--hidden", "100000000", "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "--hidden 100000000 (2 hidden layers) needs about" in line, line
    (tmp_path / "file").write_text("x")
    rc, line = _cli(["experiment", "rl", "--quick", "--out", tmp_path / "file"], capsys)
    assert rc == 2 and line == f"morphsym: error: --out {tmp_path / 'file'} exists and is not a directory", line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize("argv,flag", [
    (["experiment", "contact", "--sim", "--quick", "--data-dir", "{tmp}/sim", "--out", "{file}"], "--out"),
    (["experiment", "contact", "--sim", "--quick", "--data-dir", "{file}", "--out", "{tmp}/out"], "--data-dir"),
    (["experiment", "com", "--quick", "--cache", "{file}", "--out", "{tmp}/out"], "--cache"),
    (["experiment", "com", "--quick", "--cache", "{tmp}/cache", "--out", "{file}"], "--out"),
])
def test_a_file_where_a_folder_goes_fails_before_any_work(argv, flag, capsys, tmp_path):
    file = tmp_path / "file"
    file.write_text("x")
    rc, line = _cli([a.format(tmp=tmp_path, file=file) for a in argv], capsys)
    assert rc == 2 and line == f"morphsym: error: {flag} {file} exists and is not a directory", line
    assert not (tmp_path / "sim").exists() and not (tmp_path / "cache").exists() or flag == "--out"
    assert not any(p.is_file() for p in tmp_path.rglob("*") if p != file)  # nothing simulated, generated or trained


def test_negative_seed_is_refused_at_parse_time(capsys, tmp_path):
    for argv in (["show", "solo", "--out", tmp_path / "o.png"], ["bench", "augment"], ["experiment", "init", "--out",
                                                                                      tmp_path / "i"]):
        rc, line = _cli(argv + ["--seed", "-1"], capsys)
        assert rc == 2 and "argument --seed: must be >= 0, got -1" in line, line
    assert list(tmp_path.iterdir()) == []


def test_view_host_that_cannot_be_served_is_one_line(capsys):
    pytest.importorskip("viser")
    rc, line = _cli(["view", "solo", "--host", "bogus.invalid", "--port", "8099"], capsys)
    assert rc == 2 and line.startswith("morphsym: error: --host bogus.invalid: cannot resolve it"), line


def test_an_unforeseen_memory_error_is_one_line(capsys, monkeypatch):
    import morphsym.experiments.memory_table as mt

    def boom(**kw):
        raise MemoryError("Unable to allocate 87.3 TiB")

    monkeypatch.setattr(mt, "memory_table", boom)
    rc, line = _cli(["memory-table", "--no-progress"], capsys)
    assert rc == 2 and line == "morphsym: error: out of memory: Unable to allocate 87.3 TiB", line


def test_run_sweep_from_python_probes_the_ray_address_instead_of_hanging(tmp_path):
    """The CLI probed --ray, but run_sweep(ray_address=...) called ray.init directly, which retries for minutes."""
    import socket

    from morphsym.experiments.com.sweep import run_sweep, sweep_configs
    from morphsym.experiments.com.train import RunConfig
    from morphsym.experiments.ray_address import RayConnectError

    with socket.socket() as s:  # a port nobody listens on: bind, read it, close
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfgs = sweep_configs(RunConfig(robot="solo", samples=40, hidden=8, max_epochs=1, patience=1,
                                   cache_dir=str(tmp_path / "cache")), ["mlp"], [8], [1.0], [0])
    with pytest.raises(RayConnectError, match=f"cannot connect to Ray at 127.0.0.1:{port}: "):
        run_sweep(cfgs, tmp_path / "out", ray_address=f"127.0.0.1:{port}", progress=False, plot=False)
    with pytest.raises(ValueError, match="not a Ray address: 'bogus'"):
        run_sweep(cfgs, tmp_path / "out2", ray_address="bogus", progress=False, plot=False)
