"""Entry points and public exports that no other test calls directly: CLI flags and small public functions.

Expected values come from outside the function under test: pyproject.toml, the library table, characters,
numerical integration, Pinocchio.
"""

from __future__ import annotations

import csv
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import torch

from morphsym.cli.main import main
from morphsym.robots import load_robot
from morphsym.robots.library import BUNDLED, resolve

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ CLI
def test_version_is_the_packages(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip() == f"morphsym {version}"


@pytest.mark.parametrize("port", ["-1", "65536", "70000"])
def test_view_refuses_a_port_out_of_range(port, capsys):
    assert main(["view", "solo", "--port", port]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error: --port must be in 0..65535") and "Traceback" not in err


def test_robots_lists_the_library(capsys):
    assert main(["robots", "--no-identify", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(BUNDLED)
    for r in rows:
        assert Path(r["urdf"]) == resolve(r["name"])[1] and r["base"] == (
            "floating" if BUNDLED[r["name"]].floating_base else "fixed")
        assert r["joints"] == len(load_robot(r["name"]).joint_names)
    assert main(["robots", "--no-identify"]) == 0
    text = capsys.readouterr().out
    assert all(name in text for name in BUNDLED)


@pytest.mark.slow  # identifies all 16 bundled robots: about 15 s
def test_robots_reports_each_identified_group(capsys):
    assert main(["robots", "--json"]) == 0
    groups = {r["name"]: (r.get("group"), r.get("order")) for r in json.loads(capsys.readouterr().out)}
    assert groups["solo"] == ("K4", 4) and groups["bolt"] == ("C2", 2) and groups["trifinger"] == ("C3", 3)
    assert groups["mini_cheetah"] == ("C2", 2)


def test_memory_table_text_and_kernel_size(capsys):
    assert main(["memory-table", "--json", "--kernel-size", "5"]) == 0
    k5 = json.loads(capsys.readouterr().out)
    assert main(["memory-table", "--json"]) == 0
    k3 = json.loads(capsys.readouterr().out)
    assert k5["kernel_size"] == 5 and k3["kernel_size"] == 3
    for a, b in zip(k3["rows"], k5["rows"]):
        if a["kind"] == "conv1d":  # per-tap coefficients unchanged, trainable weights scale with the taps
            assert a["r"] == b["r"] and b["parameter_bytes"] > a["parameter_bytes"]
        else:
            assert {k: v for k, v in a.items() if "seconds" not in k} == {
                k: v for k, v in b.items() if "seconds" not in k}
    assert main(["memory-table"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["layer", "n", "m", "r"]
    assert len([ln for ln in lines if ln.startswith(("conv1d", "linear"))]) == len(k3["rows"])
    assert main(["memory-table", "--kernel-size", "0"]) == 2
    assert "--kernel-size must be >= 1" in capsys.readouterr().err


def test_identify_threshold_and_samples(capsys):
    assert main(["identify", "bolt", "--samples", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["group"] == "C2"
    residual = max(max(v) for v in load_robot("bolt").symmetry.residuals.values())
    assert residual > 1e-9  # the real URDF is not exactly symmetric ...
    # ... so under a threshold below its residual only the identity is left (a result, not an error)
    assert main(["identify", "bolt", "--threshold", f"{residual / 10:.3g}", "--json"]) == 0
    tight = json.loads(capsys.readouterr().out)
    assert (tight["group"], tight["order"]) == ("C1", 1)
    assert main(["identify", "bolt", "--threshold", f"{residual * 10:.3g}", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["group"] == "C2"


def _com_rows(out: Path) -> list[dict]:
    with open(out / "results.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow  # two spawned worker processes import torch: about 25 s
def test_experiment_com_urdf_path_orbit_symmetrization_and_jobs(tmp_path):
    urdf = resolve("solo")[1]  # a URDF path, not a bundled name
    out = tmp_path / "out"
    rc = main(["experiment", "com", "--robot", str(urdf), "--symmetrize", "orbit", "--jobs", "2", "--quick",
               "--dataset-size", "200", "--models", "mlp,emlp", "--hidden", "8", "--fractions", "1.0", "--seeds", "1",
               "--max-epochs", "1", "--out", str(out), "--cache", str(tmp_path / "cache"), "--no-progress"])
    assert rc == 0
    rows = _com_rows(out)
    assert [r["model"] for r in rows] == ["mlp", "emlp"] and {r["symmetrize"] for r in rows} == {"orbit"}
    assert {r["group"] for r in rows} == {"K4"} and all(math.isfinite(float(r["test_mse"])) for r in rows)


@pytest.mark.slow  # starts a local Ray instance: about 30 s
def test_experiment_com_on_ray(tmp_path):
    out = tmp_path / "out"
    rc = main(["experiment", "com", "--robot", "solo", "--ray", "local", "--quick", "--dataset-size", "200",
               "--models", "emlp", "--hidden", "8", "--fractions", "1.0", "--seeds", "1", "--max-epochs", "1",
               "--out", str(out), "--cache", str(tmp_path / "cache"), "--no-progress"])
    assert rc == 0 and [r["model"] for r in _com_rows(out)] == ["emlp"]


# ------------------------------------------------------------------ public exports
def test_register_model_adds_a_builder_found_by_name():
    from morphsym.groups import klein4
    from morphsym.nn.models import MODEL_REGISTRY, build_model, register_model
    from morphsym.reps import regular

    calls = []

    def builder(in_rep, out_rep, hidden, num_layers, activation, **kw):
        calls.append((in_rep.dim, out_rep.dim, hidden, num_layers, activation, kw))
        return torch.nn.Linear(in_rep.dim, out_rep.dim)

    register_model("My-Model", builder)
    try:
        R = regular(klein4())
        model = build_model("my-model", R, R * 2, 16, 1, "tanh", extra=1)  # names are case-insensitive
        assert isinstance(model, torch.nn.Linear) and calls == [(4, 8, 16, 1, "tanh", {"extra": 1})]
    finally:
        MODEL_REGISTRY.pop("my-model")
    with pytest.raises(ValueError, match="my-model"):
        build_model("my-model", R, R, 16, 1)


def test_random_elements_are_uniform_seeded_and_on_the_device():
    from morphsym.groups import dihedral
    from morphsym.observables import random_elements

    G = dihedral(4)
    a = random_elements(G, 80_000, 3)
    assert a.dtype == np.int64 and a.shape == (80_000,) and np.array_equal(a, random_elements(G, 80_000, 3))
    counts = np.bincount(a, minlength=len(G))
    assert len(counts) == len(G) and np.all(np.abs(counts / 10_000 - 1) < 0.05)  # 8 equally likely elements
    t = random_elements(G, (5, 3), torch.Generator().manual_seed(0))
    assert isinstance(t, torch.Tensor) and t.shape == (5, 3) and int(t.min()) >= 0 and int(t.max()) < len(G)
    assert torch.equal(t, random_elements(G, (5, 3), torch.Generator().manual_seed(0)))
    assert random_elements(G, 4, device="cpu").device.type == "cpu"


def test_field_rep_is_the_fields_block_of_an_observation():
    import morphsym.observables as obs

    sym = load_robot("solo").symmetry
    spec = obs.observation(sym, ["q_js", "base_ang_vel", "feet_pos"])
    o = 0
    for name in ("q_js", "base_ang_vel", "feet_pos"):
        rep = obs.field_rep(sym, name)
        for g in range(len(sym.group)):
            np.testing.assert_array_equal(spec.rep.matrix(g)[o:o + rep.dim, o:o + rep.dim], rep.matrix(g))
        o += rep.dim
    R = sym.rep_E3.matrices()
    pseudo = obs.field_rep(sym, "base_ang_vel").matrices()  # det(R) R, from the E3 rep alone
    np.testing.assert_array_equal(pseudo, np.linalg.det(R)[:, None, None] * R)


def test_transform_momentum_matches_pinocchio_on_the_symmetrized_solo():
    from morphsym.robots import symmetrize
    from morphsym.viz.orbit import orbit_configurations, transform_momentum

    robot = load_robot("solo")
    exact = symmetrize(robot, robot.symmetry)  # exactly K4-symmetric inertias
    model, data = exact.model, exact.model.createData()
    rng = np.random.default_rng(0)
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    v = rng.normal(size=model.nv)
    pin.computeCentroidalMomentum(model, data, q, v)
    l0, k0 = data.hg.linear.copy(), data.hg.angular.copy()
    for c in orbit_configurations(model, robot.symmetry, q, v):
        pin.computeCentroidalMomentum(model, data, c.q, c.v)
        lin, ang = transform_momentum(robot.symmetry.base_matrix(c.element), l0, k0)
        np.testing.assert_allclose(lin, data.hg.linear, atol=1e-9)
        np.testing.assert_allclose(ang, data.hg.angular, atol=1e-9)


def test_the_tours_emlp_parameter_count_is_the_character_formula():
    """README tour: EMLP(x, y, hidden_copies=32, num_layers=2) on Solo. Its parameter count from characters alone:
    per layer a -> b, dim Hom_G(a, b) weights plus dim Hom_G(trivial, b) invariant bias entries."""
    import morphsym.observables as obs
    from morphsym.nn import EMLP
    from morphsym.reps import hom_dim, regular, trivial

    sym = load_robot("solo").symmetry
    x, y = obs.observation(sym, ["q_js", "v_js"]).rep, obs.observation(sym, ["com_momentum"]).rep
    G = x.group
    chain = [x] + [regular(G) * 32] * 2 + [y]
    expected = sum(hom_dim(a, b) + hom_dim(trivial(G), b) for a, b in zip(chain, chain[1:]))
    assert sum(p.numel() for p in EMLP(x, y, hidden_copies=32, num_layers=2).parameters()) == expected
    assert expected < 20_486 / 3  # the MLP of the same widths has 20,486
