"""Result folders shared by processes: two sweeps into one ``--out`` at the same time lose no run and mix no
settings; a summary no run file backs is never replaced; run files keep loading under their older names."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from morphsym.io import claim_folder, folder_lock, live_claims

ROOT = Path(__file__).resolve().parents[1]

# a child process: the toy CoM sweep of test_experiment_com_files (data cached by the parent), started at a barrier
CHILD = textwrap.dedent("""
    import json, sys, time
    from pathlib import Path
    from morphsym.experiments.com.sweep import run_sweep, sweep_configs
    from morphsym.experiments.com.train import RunConfig
    cache, out, model, epochs, barrier, me = sys.argv[1:7]
    base = RunConfig(robot="toy", group="K4", samples=300, symmetrize="none", model_hash="toy-analytic-v1",
                     hidden=8, max_epochs=int(epochs), patience=2, cache_dir=cache)
    cfgs = sweep_configs(base, [model], [8], [1.0], [0, 1])
    Path(barrier, me).touch()
    while len(list(Path(barrier).iterdir())) < 2:  # both processes read the folder at about the same time
        time.sleep(0.01)
    try:
        run_sweep(cfgs, out, progress=False, plot=True)
    except ValueError as exc:
        print(f"refused: {exc}", file=sys.stderr)
        sys.exit(2)
""")


def _cache(tmp_path) -> Path:
    from test_experiment_com import TOY, _toy

    from morphsym.experiments.com import dataset as cds

    cds.load_dataset(cds.DatasetSpec("toy", "K4", 300, seed=0, symmetrize="none", model_hash=TOY), tmp_path / "cache",
                     progress=False, robot=_toy())
    return tmp_path / "cache"


def _race(tmp_path, *jobs) -> list[subprocess.CompletedProcess]:
    """Run the CHILD sweeps ``(model, epochs)`` into one folder at the same time."""
    cache, out, barrier = _cache(tmp_path), tmp_path / "out", tmp_path / "barrier"
    barrier.mkdir()
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(cache), str(out), model, str(epochs), str(barrier),
                               str(i)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i, (model, epochs) in enumerate(jobs)]
    return [subprocess.CompletedProcess(p.args, p.wait(timeout=300), *p.communicate()) for p in procs]


def _csv_models(path) -> list[str]:
    with open(path) as fh:
        return sorted(r["model"] for r in csv.DictReader(fh))


@pytest.mark.slow  # two Python processes importing torch, 2 tiny runs each: 15-50 s on 2 busy cores
def test_two_sweeps_with_other_models_into_one_folder_keep_every_run_in_the_summary(tmp_path):
    done = _race(tmp_path, ("mlp", 2), ("emlp", 2))
    assert [p.returncode for p in done] == [0, 0], [p.stderr[-2000:] for p in done]
    out = tmp_path / "out"
    assert len(list((out / "runs").glob("*.json"))) == 4
    assert _csv_models(out / "results.csv") == ["emlp"] * 2 + ["mlp"] * 2  # the last finisher's summary: all
    assert (out / "sample_efficiency.png").stat().st_size > 0
    assert not list((out / "runs").glob(".claim-*"))  # both claims released


@pytest.mark.slow  # as above: 15-30 s
def test_two_sweeps_of_different_settings_into_one_empty_folder_one_is_refused(tmp_path):
    done = _race(tmp_path, ("mlp", 2), ("mlp", 3))  # max_epochs differs: another setting
    codes = sorted(p.returncode for p in done)
    assert codes == [0, 2], [p.stderr[-2000:] for p in done]
    refused = next(p for p in done if p.returncode == 2).stderr
    assert "another setting" in refused and "max_epochs" in refused
    runs = [json.loads(p.read_text()) for p in (tmp_path / "out" / "runs").glob("*.json")]
    assert len(runs) == 2 and len({r["config"]["max_epochs"] for r in runs}) == 1  # one setting, none overwritten


def test_run_ids_carry_the_setting_and_older_names_still_load(tmp_path):
    from dataclasses import replace

    from test_experiment_com_files import _toy_sweep

    from morphsym.experiments.com.sweep import run_sweep
    from morphsym.experiments.com.train import legacy_run_id, run_id

    cfgs = _toy_sweep(tmp_path, ["mlp"])
    assert run_id(cfgs[0]) != run_id(replace(cfgs[0], lr=0.01)) and run_id(cfgs[0]).startswith(legacy_run_id(cfgs[0]))
    out = tmp_path / "out"
    run_sweep(cfgs, out, progress=False, plot=False)
    for p in (out / "runs").glob("*.json"):  # as an older morphsym named them
        p.rename(p.with_name(p.stem.rsplit("-", 1)[0] + ".json"))
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    rows = run_sweep(cfgs, out, progress=False, plot=False)  # nothing re-run, nothing renamed
    assert len(rows) == 2 and {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")} == stamp
    assert _csv_models(out / "results.csv") == ["mlp", "mlp"]


# ------------------------------------------------------------------ a summary no run file backs
def test_com_refuses_to_replace_a_results_csv_no_run_file_backs(tmp_path):
    from test_experiment_com_files import _toy_sweep

    from morphsym.experiments.com.sweep import run_sweep

    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("tool,score\nother,1\n")
    with pytest.raises(ValueError, match=r"results\.csv exists but no run file in .*runs backs it"):
        run_sweep(_toy_sweep(tmp_path, ["mlp"]), out, progress=False)
    assert (out / "results.csv").read_text() == "tool,score\nother,1\n" and not (out / "runs").exists()


def test_contact_refuses_to_replace_a_results_csv_no_run_file_backs(tmp_path, capsys):
    from morphsym.cli.main import main

    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("tool,score\nother,1\n")
    rc = main(["experiment", "contact", "--sim", "--quick", "--data-dir", str(tmp_path / "sim"), "--out", str(out),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "results.csv exists but no run file" in err and "Traceback" not in err
    assert (out / "results.csv").read_text() == "tool,score\nother,1\n" and not (tmp_path / "sim").exists()


# ------------------------------------------------------------------ the lock and the claims themselves
HOLD = textwrap.dedent("""
    import sys, time
    from morphsym.io import claim_folder, folder_lock
    with folder_lock(sys.argv[1]):
        claim = claim_folder(sys.argv[1], {"pid": 1, "settings": [{"x": 1}]})
    print("ready", flush=True)
    if sys.argv[2] == "hold":
        time.sleep(60)
""")


@pytest.mark.light
def test_claims_live_with_their_process_and_the_lock_excludes_other_processes(tmp_path):
    import fcntl

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", HOLD, str(tmp_path), "exit"], env=env, check=True, capture_output=True)
    assert len(list(tmp_path.glob(".claim-*"))) == 1
    with folder_lock(tmp_path):
        assert live_claims(tmp_path) == []  # its process is gone: the stale claim is dropped
    assert not list(tmp_path.glob(".claim-*"))
    child = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path), "hold"], env=env, stdout=subprocess.PIPE,
                             text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        with folder_lock(tmp_path):
            assert live_claims(tmp_path) == [{"pid": 1, "settings": [{"x": 1}]}]
            fd = os.open(tmp_path / ".morphsym.lock", os.O_RDWR)
            try:  # while this process holds the lock, another open file description cannot take it
                with pytest.raises(BlockingIOError):
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            finally:
                os.close(fd)
    finally:
        child.kill()
        child.wait()
    with folder_lock(tmp_path):
        assert live_claims(tmp_path) == []
    mine = claim_folder(tmp_path, {"a": 1})
    assert live_claims(tmp_path, exclude=mine) == [] and live_claims(tmp_path) == [{"a": 1}]
    mine.release()
