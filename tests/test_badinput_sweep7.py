"""Red-team sweep 7: the newest public paths (stats, identify's progress and degenerate masses, the contact / CoM
learning-rate tables, results folders, ``radial(odd_leg=)``, tracing and loading equivariant models).

Each test is one class of bad input and failed on the code before this change (the old behaviour is noted per
test). CLI cases assert exit status 2 and a one-line ``morphsym: error: ...`` (never a traceback).
"""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pytest

from morphsym.cli.main import main
from morphsym.stats import mean_sd, sample_sd


def _cli(argv, capsys) -> tuple[int, str]:
    """(exit status, last stderr line starting with 'morphsym'), argparse's exit included."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("morphsym")]
    return rc, lines[-1] if lines else ""


# --- stats: a non-finite run gave an sd of 0 (one NaN) or a RuntimeWarning (inf); finite values near the float
# range overflowed to inf; strings, dicts, booleans and nested lists were averaged; scalars and bad axes raised
# TypeError / IndexError.
@pytest.mark.parametrize("values", [[math.nan], [math.inf], [1.0, math.inf], [2.0, math.nan, 3.0]])
def test_non_finite_value_gives_a_nan_sd_never_zero_or_a_warning(values):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, sd = mean_sd(values)
        assert math.isnan(sd) and math.isnan(sample_sd(values))
    assert not math.isfinite(mean)  # the diverged run shows in the table
    sd_cols = sample_sd(np.array([[1.0, 5.0], [3.0, math.nan]]), axis=0)
    assert sd_cols[0] == pytest.approx(math.sqrt(2.0)) and math.isnan(sd_cols[1])
    assert math.isnan(sample_sd(np.array([[1.0, math.nan]]), axis=0)[1])


def test_finite_values_near_the_float_range_do_not_overflow():
    big = [1e308, 1e308, -1e308]
    exact = [v / 1e308 for v in big]  # the same numbers scaled: mean and sd scale back linearly
    m, s = np.mean(exact), np.std(exact, ddof=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, sd = mean_sd(big)
    assert mean == pytest.approx(m * 1e308) and sd == pytest.approx(s * 1e308)
    assert sample_sd(np.array([[1e308, 1.0], [-1e308, 3.0]]), axis=0) == pytest.approx([math.sqrt(2) * 1e308,
                                                                                        math.sqrt(2)])


@pytest.mark.parametrize("values,match", [
    ("12", "not a str"), ({1.0: 2.0, 3.0: 4.0}, "not a dict"), (["1", "2"], "strings"), ([True, False], "booleans"),
    ([1 + 2j, 3.0], "complex"), ([1.0, None], "object"), (3.0, "not a float"), (np.array(3.0), "0-d"),
    (None, "NoneType"),
])
def test_values_that_are_not_a_sequence_of_real_numbers_are_refused(values, match):
    for fn in (mean_sd, sample_sd):
        with pytest.raises(ValueError, match=match):
            fn(values)


def test_mean_sd_refuses_nested_lists_and_sample_sd_refuses_bad_axes():
    with pytest.raises(ValueError, match=r"flat sequence.*\(2, 2\)"):
        mean_sd([[1.0, 2.0], [3.0, 4.0]])
    for axis, match in ((2, "out of range"), (-3, "out of range"), (1.5, "integer"), (True, "integer")):
        with pytest.raises(ValueError, match=match):
            sample_sd(np.ones((2, 3)), axis=axis)
    np.testing.assert_array_equal(sample_sd(np.ones((2, 3)), axis=-1), np.zeros(2))


def test_a_huge_sized_input_is_refused_before_it_is_copied(monkeypatch):
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1M")
    with pytest.raises(ValueError, match="10,000,000 values needs"):
        mean_sd(range(10_000_000))  # list(range) + the float copy: 240 MB
    assert mean_sd(range(1000)) == pytest.approx((499.5, np.std(np.arange(1000.0), ddof=1)))


# --- radial(n, odd_leg=k): the mirror through the heavy leg's plane maps every leg k + j onto leg k - j (same
# masses, each leg symmetric about its own plane), so the group is C2 as documented. identify gave C1 for
# (6, 2), (5, 2), (3, 1): the ring-angle screening took the arc distance 2 pi - eps (an image just below 2 pi) to
# the sorted neighbour 0 as 2 pi - eps, not eps, and dropped that mirror plane before any dynamics was computed.
def _check_mirror_through_leg(robot, sym, n: int, odd: int) -> None:
    """``sym`` is C2 = {e, the reflection through the vertical plane of leg ``odd``}, derived from the geometry:
    leg k's joint j goes to leg 2 odd - k's; the yaw joints (axis z, a pseudo-vector the mirror flips) change sign,
    the tangential pitch joints do not; and that action leaves the dynamics invariant."""
    from morphsym.robots.verification import dynamics_residuals

    assert len(sym.group) == 2, sym.group  # the rotations are broken by the odd leg
    theta = 2 * math.pi * odd / n
    normal = np.array([-math.sin(theta), math.cos(theta), 0.0])
    R = np.eye(3) - 2 * np.outer(normal, normal)
    names = list(sym.joint_names)
    perm = [names.index(f"leg{(2 * odd - int(nm[3:nm.index('_')])) % n}{nm[nm.index('_'):]}") for nm in names]
    signs = [-1 if nm.endswith("_j0") else 1 for nm in names]
    g = 1 if np.allclose(sym.rep_E3.matrix(1), R, atol=1e-9) else 0
    np.testing.assert_allclose(sym.rep_E3.matrix(g), R, atol=1e-9)
    P = np.zeros((len(names), len(names)))
    P[np.arange(len(names)), perm] = signs  # (rho(g) q)[i] = s_i q[perm[i]]
    np.testing.assert_array_equal(sym.rep_TqQ.matrix(g), P)
    res = dynamics_residuals(robot, R, perm, signs, n=8)
    assert max(res["centroidal_momentum"], res["mass_matrix"]) < 1e-9


@pytest.mark.parametrize("n,odd", [(6, 2), (5, 2), (3, 1), (6, 0), (4, 1)])
def test_radial_with_an_odd_leg_is_the_mirror_through_that_leg(n, odd, tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    robot = load_robot(str(synthetic.write(synthetic.radial(n, odd_leg=odd), tmp_path / "r.urdf")))
    _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), n, odd)


# --- a mirror plane of another class than those first tried (modulo the largest rotation the joint origins allow)
# was tried only when some candidate had been accepted: radial(6) with leg 2's link CoMs moved 5 cm outwards (the
# rotations and the mirrors g_s, g_t fail the CoM match, the mirror through leg 2 holds) gave C1.
@pytest.mark.parametrize("n,odd", [(6, 2), (8, 3)])
def test_the_only_mirror_is_found_when_no_first_candidate_is_accepted(n, odd, tmp_path):
    import xml.etree.ElementTree as ET

    from morphsym.robots import identify, load_robot, synthetic

    root = ET.fromstring(synthetic.radial(n))
    theta = 2 * math.pi * odd / n
    for link in root.iter("link"):
        if link.get("name", "").startswith(f"leg{odd}_"):  # link frames are world-aligned at q = 0
            origin = link.find("inertial/origin")
            x, y, z = map(float, origin.get("xyz").split())
            origin.set("xyz", f"{x + 0.05 * math.cos(theta):.15g} {y + 0.05 * math.sin(theta):.15g} {z:.15g}")
    robot = load_robot(str(synthetic.write(ET.tostring(root, encoding="unicode"), tmp_path / "r.urdf")))
    _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), n, odd)


def _scaled_urdf(text: str, factor: float, edit=None) -> str:
    """The URDF with every mass and inertia times ``factor`` (the same dynamics in other units: relative residuals
    and the group do not change), after ``edit(link)`` on each link."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    for link in root.iter("link"):
        if edit is not None:
            edit(link)
        mass, inertia = link.find("inertial/mass"), link.find("inertial/inertia")
        mass.set("value", repr(float(mass.get("value")) * factor))
        for k, v in inertia.attrib.items():
            inertia.set(k, repr(float(v) * factor))
    return ET.tostring(root, encoding="unicode")


# --- the matching floors were absolute (1e-9 kg, 1e-12 kg m^2): a robot whose masses are all tiny (1e-12 of the
# same robot in kg) had its mass test and its inertia tests switched off, so radial(6, odd_leg=2) came out D6
# (the heavy leg's 8 % residual under the 0.2 threshold) and a quadruped whose trunk inertia breaks both mirrors K4.
def test_all_tiny_masses_give_the_group_of_the_same_robot_in_kg(tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    for factor in (1.0, 1e-12):
        text = _scaled_urdf(synthetic.radial(6, odd_leg=2), factor)
        robot = load_robot(str(synthetic.write(text, tmp_path / f"r{factor:g}.urdf")))
        _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), 6, 2)


def test_tiny_masses_keep_the_base_inertia_test(tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    def tilt_trunk(link):  # diag(0.01, 0.1, 0.105) turned 45 deg about z: only the 180 deg turn about z keeps it
        if link.get("name") == "trunk":
            link.find("inertial/inertia").attrib.update(ixx="0.055", iyy="0.055", ixy="0.045", izz="0.105")

    I = np.array([[0.055, 0.045, 0.0], [0.045, 0.055, 0.0], [0.0, 0.0, 0.105]])
    for factor in (1.0, 1e-12):
        text = _scaled_urdf(synthetic.quadruped(), factor, tilt_trunk)
        sym = identify(load_robot(str(synthetic.write(text, tmp_path / f"q{factor:g}.urdf"))), allow_trivial=True)
        mats = [sym.rep_E3.matrix(g) for g in range(len(sym.group))]
        assert len(mats) == 2 and all(np.allclose(R @ I @ R.T, I) for R in mats), (factor, sym.group)


# --- masses so small that the squared momenta underflow (1e-200 kg in all) made every dynamics residual 0/0 -> 0:
# reversing the joints with flipped signs "verified" with residual 0 and identify accepted whatever matched the tree.
def test_masses_whose_dynamics_underflow_are_refused_at_load(tmp_path, capsys):
    from morphsym.robots import load_robot, synthetic
    from morphsym.robots.robot import URDFError

    path = synthetic.write(_scaled_urdf(synthetic.radial(6, odd_leg=2), 1e-200), tmp_path / "r.urdf")
    with pytest.raises(URDFError, match="weigh 7.43e-200 kg in all"):
        load_robot(str(path))
    rc, line = _cli(["identify", path], capsys)
    assert rc == 2 and line.startswith("morphsym: error:") and "below 1e-100 kg" in line
    load_robot(str(synthetic.write(_scaled_urdf(synthetic.radial(6, odd_leg=2), 1e-90), tmp_path / "ok.urdf")))


# --- `morphsym identify ROBOT --json 2>&-` (stderr closed, as under some daemons): sys.stderr is None, so the
# robot loader's `sys.stderr.flush()` raised AttributeError; the JSON never came and the exit status was 1.
def test_a_closed_stderr_does_not_lose_the_output(tmp_path):
    import os
    import subprocess
    import sys

    from morphsym.robots import synthetic

    path = synthetic.write(synthetic.quadruped(), tmp_path / "q.urdf")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-m", "morphsym", "identify", str(path), "--json"], env=env,
                         stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, timeout=120,
                         preexec_fn=lambda: os.close(2))
    assert out.returncode == 0 and json.loads(out.stdout)["order"] == 4


# --- identify(progress=lambda: ...) (a callable taking no message) raised TypeError from deep inside, after the
# reference screening had run; now a ValueError naming it before any work. Callables of one argument still work.
def test_progress_callable_of_another_arity_is_refused_before_any_work(tmp_path, monkeypatch):
    from morphsym.robots import identification, identify, load_robot, synthetic

    robot = load_robot(str(synthetic.write(synthetic.biped(), tmp_path / "b.urdf")))
    monkeypatch.setattr(identification, "_identify", lambda *a, **k: pytest.fail("work started"))
    for bad in (lambda: None, lambda a, b: None):
        with pytest.raises(ValueError, match="progress must take one argument"):
            identify(robot, progress=bad)
    monkeypatch.undo()
    messages: list[str] = []
    assert len(identify(robot, progress=messages.append).group) == 2 and messages
    assert len(identify(robot, progress=lambda m, *rest, sep=" ": None).group) == 2


# --- learning-rate tables and flags. Before: a rate of 1e300 (in --lr-from, --lr or --lr-range) passed every check
# and torch's Adam step died with "RuntimeError: value cannot be converted to type float without overflow"; a field
# over csv's 128 kB limit raised _csv.Error (no ValueError: a traceback); a CoM table key of another form ("solo")
# raised IndexError in apply_lrs; --lr-cnn with --lr-from / --lr-search was silently replaced by the table's rate.
def test_learning_rates_beyond_any_use_are_refused_everywhere(tmp_path):
    from morphsym.experiments.com.train import RunConfig
    from morphsym.experiments.common import TrainConfig
    from morphsym.experiments.contact.train import ContactRunConfig
    from morphsym.experiments.lr_search import MAX_LR, LrTableError, lr_grid, parse_lr_range, read_lr_table

    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,val_loss,chosen\necnn,1e300,0.5,1\n")
    with pytest.raises(LrTableError, match=r"line 2: lr 1e\+300 must be a finite number > 0 \(at most 1000\)"):
        read_lr_table(table)
    for make in (lambda: lr_grid(3, 1e-3, 1e300), lambda: parse_lr_range("1e-3,1e300"),
                 lambda: RunConfig(lr=1e300), lambda: TrainConfig(lr=1e300),
                 lambda: ContactRunConfig(models=["ecnn"], lr={"ecnn": 1e300})):
        with pytest.raises(ValueError, match="1000"):
            make()
    assert lr_grid(2, 1e-3, MAX_LR)[-1] == MAX_LR and RunConfig(lr=MAX_LR).lr == MAX_LR


def test_a_csv_field_over_the_csv_limit_is_a_table_error(tmp_path):
    from morphsym.experiments.lr_search import LrTableError, read_lr_table

    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,chosen\necnn,0.001,1," + "x" * 200_000 + "\n")
    with pytest.raises(LrTableError, match="line 2: not a CSV"):
        read_lr_table(table)


def test_com_table_keys_of_another_form_are_no_rate_not_an_index_error(tmp_path):
    from morphsym.experiments.com.lr import apply_lrs, lr_key
    from morphsym.experiments.com.train import RunConfig
    from morphsym.experiments.lr_search import LrTableError

    cfg = RunConfig(robot="solo", group="K4", model="mlp", hidden=8)
    for table in ({"solo": 1e-3}, {"cnn": 1e-3, "solo/K4": 2e-3}):
        with pytest.raises(LrTableError, match=f"no rate for {lr_key(cfg)}"):
            apply_lrs([cfg], table)
    (done,) = apply_lrs([cfg], {"solo": 1e-3, "solo/C2/mlp/h64": 2e-3})  # the one rate of solo's mlp
    assert done.lr == 2e-3


@pytest.mark.parametrize("extra,match", [
    (["--lr-cnn", "0.01", "--lr-from", "TABLE"], "--lr-cnn and --lr-from .* both set the rate of cnn"),
    (["--lr-ecnn", "0.01", "--lr-from", "TABLE"], "--lr-ecnn and --lr-from .* both set the rate of ecnn"),
    (["--lr-cnn", "0.01", "--lr-search"], "--lr-cnn fixes the rate of cnn-aug, which --lr-search searches"),
])
def test_an_explicit_contact_rate_is_never_silently_replaced(extra, match, tmp_path, capsys, monkeypatch):
    import morphsym.experiments.contact.sim as sim

    monkeypatch.setattr(sim, "generate_sim_dataset", lambda *a, **k: pytest.fail("the simulation started"))
    table = tmp_path / "lr_search.csv"
    table.write_text("key,lr,val_loss,chosen\ncnn,0.001,0.5,1\necnn,0.002,0.4,1\n")
    argv = ["experiment", "contact", "--sim", "--quick", "--no-progress", "--out", tmp_path / "out"]
    rc, line = _cli(argv + [table if a == "TABLE" else a for a in extra], capsys)
    assert rc == 2 and line.startswith("morphsym: error:") and re.search(match, line), line


# --- results folders: a kept contact run counted as whatever its file name said. A copy of cnn-s0-f1.json saved as
# cnn-s1-f1.json made `--seeds 2` report two seeds that were one (results.csv had seed 0 twice); a confusion
# matrix of shape (1,) was broadcast into every cell of the summed confusion.npz; a metric "abc" or NaN reached
# the tables and plots.
def _contact_run(model="cnn", seed=0, fraction=1.0, **edit):
    from morphsym.experiments.contact.metrics import METRIC_COLUMNS, NUM_STATES

    result = {"model": model, "seed": seed, "fraction": fraction, **{k: 0.5 for k in METRIC_COLUMNS}}
    obj = {"result": result, "setting": {"epochs": 1}, "confusion": np.eye(NUM_STATES, dtype=int).tolist()}
    for k, v in edit.items():
        (obj if k == "confusion" else result)[k] = v
    return obj


@pytest.mark.parametrize("name,edit,match", [
    ("cnn-s1-f1", {}, "its result is run cnn-s0-f1, not cnn-s1-f1"),
    ("cnn-s0-f1", {"confusion": [5]}, r"not 16 x 16 counts >= 0 \(shape \(1,\)\)"),
    ("cnn-s0-f1", {"confusion": (-np.eye(16, dtype=int)).tolist()}, "counts >= 0"),
    ("cnn-s0-f1", {"acc": "abc"}, "its acc is 'abc', not a finite number"),
    ("cnn-s0-f1", {"mean_f1": math.nan}, "its mean_f1 is nan"),
    ("cnn-s0-f1", {"gap_front": True}, "its gap_front is True"),
])
def test_a_kept_contact_run_must_be_the_run_its_file_names(name, edit, match, tmp_path):
    from morphsym.experiments.contact.train import _read_contact_runs

    (tmp_path / "cnn-s0-f1.json").write_text(json.dumps(_contact_run()))
    assert list(_read_contact_runs(tmp_path)) == ["cnn-s0-f1"]
    (tmp_path / f"{name}.json").write_text(json.dumps(_contact_run(**edit)))
    with pytest.raises(ValueError, match=rf"malformed run file .*{name}\.json .*{match}"):
        _read_contact_runs(tmp_path)


# --- a FIFO (or a folder) where a summary file goes was refused (never blocking) only when the summary was first
# written: after the simulation and the first trained run (contact), after the dataset and the first run (CoM).
@pytest.mark.parametrize("name", ["results.csv", "lr_search.csv", "confusion_cnn.png"])
def test_contact_summary_target_that_is_no_file_fails_before_the_simulation(name, tmp_path, capsys, monkeypatch):
    import os

    import morphsym.experiments.contact.sim as sim

    monkeypatch.setattr(sim, "generate_sim_dataset", lambda *a, **k: pytest.fail("the simulation started"))
    (tmp_path / "out").mkdir()
    os.mkfifo(tmp_path / "out" / name)
    rc, line = _cli(["experiment", "contact", "--sim", "--quick", "--no-progress", "--models", "cnn", "--out",
                     tmp_path / "out"], capsys)
    assert rc == 2 and line == (f"morphsym: error: refusing to write {tmp_path / 'out' / name}: it is a FIFO; only a "
                                "regular file is replaced (or a new one created)")


@pytest.mark.parametrize("make", ["fifo", "dir"])
def test_com_summary_target_that_is_no_file_fails_before_the_dataset(make, tmp_path, capsys, monkeypatch):
    import os

    import morphsym.experiments.com.sweep as sweep

    monkeypatch.setattr(sweep, "load_dataset", lambda *a, **k: pytest.fail("the dataset was built"))
    (tmp_path / "out").mkdir()
    if make == "fifo":
        os.mkfifo(tmp_path / "out" / "results.csv")
    else:
        (tmp_path / "out" / "results.csv").mkdir()
    rc, line = _cli(["experiment", "com", "--quick", "--no-progress", "--samples", "300", "--models", "mlp",
                     "--out", tmp_path / "out", "--cache", tmp_path / "cache"], capsys)
    assert rc == 2 and f"refusing to write {tmp_path / 'out' / 'results.csv'}: it is a" in line, line
    with pytest.raises(ValueError, match="it is a"):  # the API refuses as early
        sweep.run_sweep([sweep.RunConfig(samples=300, max_epochs=1)], tmp_path / "out", progress=False)


# --- a kept CoM run whose test_mse is null or a list raised TypeError (a traceback) in the summary table, "abc" an
# error naming no file, `true` was averaged as 1; a missing test_mse named no file either. NaN / inf stay results.
@pytest.mark.parametrize("value,match", [(None, "its test_mse is None, not a number"), ([1.0], r"is \[1.0\]"),
                                         ("abc", "is 'abc'"), (True, "is True"), ("MISSING", "has no 'test_mse'")])
def test_a_kept_com_run_with_a_test_mse_that_is_no_number_names_its_file(value, match, tmp_path):
    from morphsym.experiments.com.sweep import write_summary

    result = {"model": "mlp", "group": "K4", "hidden": 8, "n_train": 10, "fraction": 1.0, "seed": 0,
              "test_mse": value}
    if value == "MISSING":
        del result["test_mse"]
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "solo-K4-mlp-h8-f1-s0.json").write_text(json.dumps({"config": {}, "result": result}))
    with pytest.raises(ValueError, match=rf"malformed run file .*solo-K4-mlp-h8-f1-s0\.json .*{match}"):
        write_summary([], tmp_path / "out", tmp_path / "runs", plot=False)
    for ok in (math.nan, math.inf, 0.5):  # a diverged run is a result
        result["test_mse"] = ok
        (tmp_path / "runs" / "solo-K4-mlp-h8-f1-s0.json").write_text(json.dumps({"config": {}, "result": result}))
        write_summary([], tmp_path / "out", tmp_path / "runs", plot=False)


# --- export with a wrong example: a width, dtype or device other than the model's, a list or an unbatched tensor
# failed inside torch.jit.trace / torch.onnx.export with a RuntimeError (no ValueError: a traceback).
def _export_models():
    import torch

    from morphsym.experiments.contact.models import ContactECNN
    from morphsym.groups import klein4
    from morphsym.nn import EMLP, IsotypicEMLP
    from morphsym.reps import regular

    R = regular(klein4())
    torch.manual_seed(0)
    return {"emlp": (EMLP(R, R, 2, 1), 4, False), "isotypic": (IsotypicEMLP(R, R, 2, 1), 4, False),
            "ecnn": (ContactECNN(R * 2, R, window=8, channels=(4, 4, 8, 8), fc=(8, 4)).eval(), 8, True)}


@pytest.mark.parametrize("kind", ["emlp", "isotypic", "ecnn"])
@pytest.mark.parametrize("case,match", [
    ("wide", "has 5 input features|has 9 input features"), ("f64", "torch.float64 on cpu, the model's parameters "
                                                                   "torch.float32"),
    ("unbatched", "batched torch.Tensor"), ("empty", r"batch >= 1.*got shape \(0,"), ("list", "got list"),
])
def test_export_refuses_an_example_the_model_cannot_take(kind, case, match, tmp_path):
    import torch

    from morphsym.nn.export import ExportError, export_onnx, export_torchscript

    model, dim, conv = _export_models()[kind]
    shape = (2, dim, 8) if conv else (2, dim)
    x = {"wide": torch.randn(*((2, dim + 1, 8) if conv else (2, dim + 1))),
         "f64": torch.randn(*shape, dtype=torch.float64), "unbatched": torch.randn(dim),
         "empty": torch.randn(0, *shape[1:]), "list": torch.randn(*shape).tolist()}[case]
    for export in (export_torchscript, export_onnx):
        with pytest.raises(ExportError, match=match):
            export(model, tmp_path / "m.out", example=x)
        assert not (tmp_path / "m.out").exists()
    assert export_torchscript(model, tmp_path / "ok.pt", example=torch.randn(*shape)) < 1e-5


# --- IsotypicLinear / IsotypicEMLP on an empty batch: "cannot reshape tensor of 0 elements into shape [0, -1]"
# (RuntimeError); EMLP and EquivariantLinear return the empty output.
@pytest.mark.parametrize("group", ["K4", "C3", "D4"])  # real, complex-type and 2-d irreps
def test_isotypic_layers_take_an_empty_batch(group):
    import torch

    from morphsym.groups import cyclic, dihedral, klein4
    from morphsym.nn import IsotypicEMLP
    from morphsym.nn.isotypic import IsotypicLinear
    from morphsym.reps import direct_sum, regular, trivial

    G = {"K4": klein4, "C3": lambda: cyclic(3), "D4": lambda: dihedral(4)}[group]()
    R = regular(G)
    for m in (IsotypicEMLP(direct_sum(R, trivial(G)), R, 2, 1), IsotypicLinear(R, direct_sum(R, R))):
        x = torch.randn(3, m.in_rep.dim)
        for empty in (torch.randn(0, m.in_rep.dim), torch.randn(2, 0, m.in_rep.dim)):
            assert m(empty).shape == empty.shape[:-1] + (m.out_rep.dim,)
        torch.testing.assert_close(m(torch.cat([x, x[:0]])), m(x))


# --- state dict entries an equivariant model cannot take as they are: complex ones lost their imaginary part (a
# warning), bool / integer ones loaded as 0/1 and integers, 1e300 in float64 loaded as inf in float32 (the NaN check
# looked at the float64 values), numpy arrays / lists failed in torch's multi-line RuntimeError, meta tensors in
# "Tensor.item() cannot be called on meta tensors".
@pytest.mark.parametrize("case,match", [
    ("complex", "is torch.complex64; this module's is torch.float32"), ("int", "is torch.int64"),
    ("bool", "is torch.bool"), ("f64_overflow", "non-finite value.* once cast to torch.float32"),
    ("numpy", "is a ndarray, not a tensor"), ("list", "is a list, not a tensor"), ("meta", "is on the meta device"),
])
@pytest.mark.parametrize("kind", ["emlp", "isotypic", "linear"])
def test_state_dict_entries_that_would_load_with_loss_are_refused(kind, case, match):
    import torch

    from morphsym.groups import klein4
    from morphsym.nn import EMLP, EquivariantLinear, IsotypicEMLP
    from morphsym.nn.fingerprint import StateDictValueError
    from morphsym.reps import regular

    R = regular(klein4())
    make = {"emlp": lambda: EMLP(R, R, 2, 1), "isotypic": lambda: IsotypicEMLP(R, R, 2, 1),
            "linear": lambda: EquivariantLinear(R, R)}[kind]
    torch.manual_seed(0)
    sd = make().state_dict()
    key = next(k for k, v in sd.items() if v.is_floating_point())
    v = sd[key]
    bad = {"complex": v.to(torch.complex64) + 1j, "int": (v * 10).to(torch.int64), "bool": v > 0,
           "f64_overflow": torch.full_like(v, 1e300, dtype=torch.float64), "numpy": v.numpy(), "list": v.tolist(),
           "meta": torch.empty_like(v, device="meta")}[case]
    model = make()
    before = {k: t.clone() for k, t in model.state_dict().items()}
    with pytest.raises(StateDictValueError, match=rf"entry {key!r} {match}" if case != "f64_overflow" else match):
        model.load_state_dict({**sd, key: bad})
    assert all(torch.equal(before[k], t) for k, t in model.state_dict().items())  # nothing copied
    model.load_state_dict({**sd, key: v.double()})  # float64 that fits float32 still loads
    torch.testing.assert_close(model.state_dict()[key], v)


# --- the robot size behind the position / CoM tolerances had a floor of 1 mm: in a robot of 50 um (the same URDF
# with its lengths in other units) every joint matched every other, so quadruped(front_back=False) came out K4 (the
# dynamics residual of the false mirror, 2e-5, is dominated by the symmetric linear momentum) and
# radial(6, odd_leg=2) C1.
def _shrunk_urdf(text: str, factor: float) -> str:
    """Every length times ``factor`` (origins; inertias times factor^2): the same robot in other units."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    for el in root.iter("origin"):
        el.set("xyz", " ".join(repr(float(v) * factor) for v in el.get("xyz").split()))
    for el in root.iter("inertia"):
        for k, v in el.attrib.items():
            el.set(k, repr(float(v) * factor ** 2))
    return ET.tostring(root, encoding="unicode")


def test_a_robot_in_small_units_gets_the_group_of_the_same_robot_in_metres(tmp_path):
    from morphsym.robots import identify, load_robot, synthetic

    for factor in (1.0, 1e-4):
        robot = load_robot(str(synthetic.write(_shrunk_urdf(synthetic.quadruped(front_back=False), factor),
                                               tmp_path / f"q{factor:g}.urdf")))
        sym = identify(robot, allow_trivial=True)
        mats = [sym.rep_E3.matrix(g) for g in range(len(sym.group))]  # {e, the sagittal mirror g_s}
        assert len(mats) == 2 and any(np.allclose(M, np.diag([1.0, -1.0, 1.0])) for M in mats), (factor, sym.group)
        text = _shrunk_urdf(synthetic.radial(6, odd_leg=2), factor)
        robot = load_robot(str(synthetic.write(text, tmp_path / f"r{factor:g}.urdf")))
        _check_mirror_through_leg(robot, identify(robot, allow_trivial=True), 6, 2)
