"""Approximate elements: accepted under the threshold but far worse than the others, kept out of G by
default and listed in ``RobotSymmetry.approximate`` (``approximate=True`` / ``--approximate`` puts them in)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from morphsym.cli.main import main
from morphsym.robots import identify
from morphsym.robots import synthetic as syn
from morphsym.robots.spec import load_spec, save_spec
from morphsym.robots.verification import APPROXIMATE_RATIO, EXACT_RESIDUAL, approximate_mask


@pytest.fixture(scope="module")
def wheeled(tmp_path_factory):
    """The two-wheeled biped with its base CoM 11.5 mm behind the hip line, g_s broken at CAD-rounding size."""
    return syn.write(syn.wheeled_biped(asymmetry=2e-6), tmp_path_factory.mktemp("w") / "wheeled.urdf")


def _worst(res: dict) -> float:
    return max(res.values())


@pytest.mark.parametrize("residuals, approximate", [
    ([0.0, 1e-16, 4e-14, 3e-14], []),  # CAD-symmetric: every element at rounding level
    ([0.0, 2.3e-2], []),  # a humanoid's only element: nothing to stand off from, exact under the threshold
    ([0.0, 1.8e-6, 1.3e-2, 1.3e-2], [2, 3]),  # the wheeled biped: g_t, g_r 7000 x g_s
    ([0.0, 3.5e-4, 2.1e-2, 2.1e-2], []),  # ANYmal-C: 60 x
    ([0.0, 8.9e-5, 8.9e-3, 8.9e-3], []),  # Kinova: 100 x
    ([0.0, 2.4e-4, 2.4e-4, 1.7e-15], []),  # Solo8: 1e11 x, but under the floor
    # Solo with its kinetic-only flip at the coplanar configuration (order 8): g_rx180 = g_s g_h cancels their
    # common asymmetry (3e-15), g_t and the rest 22 x g_s: no gap above the floor
    ([0.0, 1.8e-4, 1.8e-4, 4.1e-3, 2.6e-15, 4.0e-3, 4.0e-3, 4.1e-3], []),
    ([0.0, 1e-16, 1e-8, 1e-4, 1e-2], []),  # no gap of 1000 anywhere above the floor
    ([0.0, 0.0, 2e-3], [2]),  # an exact 0 below the gap
    ([0.0, 5e-16, 1.7e-3, 1.7e-3, 5e-16, float("nan")], [2, 3]),  # dm_control's quadruped (D4 part); NaN: unknown
])
def test_rule_on_measured_residual_patterns(residuals, approximate):
    assert np.flatnonzero(approximate_mask(residuals)).tolist() == approximate
    assert APPROXIMATE_RATIO == 1000 and EXACT_RESIDUAL == 1e-3


def test_wheeled_biped_is_c2_with_an_approximate_front_back_mirror(wheeled):
    """Was K4 (g_s 1e-6, g_t 1.5e-2 under the threshold 0.2 alike); the reference configuration says C2."""
    sym = identify(wheeled)
    assert sym.group.name == "C2" and sym.group.names == ["e", "g_s"]
    assert 1e-7 < _worst({k: v[1] for k, v in sym.residuals.items()}) < 1e-5
    approx = {a["name"]: a for a in sym.approximate}
    assert set(approx) == {"g_t", "g_r"}
    for a in approx.values():
        assert not a["in_group"] and a["relative_to"] == "g_s" and a["ratio"] > APPROXIMATE_RATIO
        assert 5e-3 < _worst(a["residuals"]) < 0.2  # accepted by the threshold, far from exact
    reasons = {c["name"]: c["reason"] for c in sym.candidates}
    assert reasons["g_t"].startswith("approximate") and "--approximate" in reasons["g_t"]
    full = sym.approximate_symmetry
    assert full.group.name == "K4" and all(a["in_group"] for a in full.approximate)
    # the listed action is the one the full group holds
    a = full.group.index("g_t")
    assert approx["g_t"]["joint_perm"] == full.rep_TqQ.perms[a].tolist()
    assert approx["g_t"]["joint_signs"] == full.rep_TqQ.signs[a].tolist()


def test_approximate_true_puts_them_into_the_group(wheeled):
    sym = identify(wheeled, approximate=True)
    assert sym.group.name == "K4" and sym.approximate_symmetry is None
    assert {a["name"] for a in sym.approximate if a["in_group"]} == {"g_t", "g_r"}
    assert sym.subgroup(["g_s"]).approximate[0]["in_group"] is False


def test_exact_robots_list_nothing_approximate(tmp_path):
    sym = identify(syn.write(syn.quadruped(), tmp_path / "q.urdf"))
    assert sym.group.name == "K4" and sym.approximate == [] and sym.approximate_symmetry is None


def test_subgroup_naming_an_approximate_element_says_so(wheeled):
    with pytest.raises(ValueError, match="g_t is an approximate symmetry .*approximate=True"):
        identify(wheeled, subgroup=["g_t"])
    assert identify(wheeled, subgroup=["g_t"], approximate=True).group.names == ["e", "g_t"]


def test_residual_pathway_prior_from_the_approximate_group(wheeled):
    """An RPP model (exact on the full group's equivariant path, a free path under a prior) from the group that
    includes the approximate elements."""
    import torch

    from morphsym.nn import build_model
    from morphsym.observables import observation

    full = identify(wheeled).approximate_symmetry
    rin = observation(full, ["q_js", "v_js"]).rep
    rout = observation(full, ["com_momentum"]).rep
    model = build_model("rpp", rin, rout, hidden=8, num_layers=2)
    assert model.group is full.group and len(full.group) == 4
    assert model(torch.randn(3, rin.dim)).shape == (3, rout.dim)


def test_cli_text_and_json_list_approximate_elements(wheeled, capsys):
    assert main(["identify", str(wheeled)]) == 0
    text = capsys.readouterr().out
    assert "group C2" in text
    assert "approximate symmetries not in G (--approximate builds the group with them): g_t" in text
    assert main(["identify", str(wheeled), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["group"] == "C2" and [a["name"] for a in out["approximate"]] == ["g_t", "g_r"]
    a = out["approximate"][0]
    assert set(a) == {"name", "in_group", "ratio", "relative_to", "residuals", "joint_perm", "joint_signs",
                      "base_matrix"}
    assert a["in_group"] is False and a["ratio"] > 1000 and a["base_matrix"][0][0] == -1.0
    assert out["tolerances"]["exactness"] == {"ratio": 1000.0, "floor": 1e-3}
    assert out["tolerances"]["include_approximate"] is False
    assert main(["identify", str(wheeled), "--json", "--approximate"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["group"] == "K4" and all(a["in_group"] for a in out["approximate"])
    assert out["tolerances"]["include_approximate"] is True


def test_spec_with_approximate_elements_loads_back(wheeled, tmp_path):
    sym = identify(wheeled)
    loaded = load_spec(save_spec(sym, tmp_path / "w.yaml"))
    assert loaded.group.names == ["e", "g_s"]


def test_dm_control_quadruped_rotations_are_approximate():
    """A model in the wild: the legs are D4-symmetric, the torso's inertia is not square (1.53 vs 1.76 kg m^2),
    so the 90 deg rotations and the diagonal mirrors (1.7e-3) are approximate against the axis mirrors (5e-16)."""
    import warnings
    from pathlib import Path

    from morphsym.robots import load_robot

    dm_control = pytest.importorskip("dm_control")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = load_robot(Path(dm_control.__file__).resolve().parent / "suite" / "quadruped.xml")
    sym = identify(robot, n_samples=4)
    assert sym.group.name == "K4" and sym.approximate_symmetry.group.name == "D4"
    assert {a["name"] for a in sym.approximate} == {"g_r90", "g_r270", "g_m45", "g_m135"}
    assert all(1e-3 < max(a["residuals"].values()) < 1e-2 for a in sym.approximate)


def test_exact_group_never_holds_an_approximate_product(tmp_path):
    """Sampled residuals are only nearly subadditive: where the product of two exact elements is the approximate
    one, the exact group keeps one of the factors and not both."""
    from dataclasses import replace

    from morphsym.robots.identification import _set_approximate

    sym = identify(syn.write(syn.quadruped(), tmp_path / "q.urdf"))
    assert sym.group.names == ["e", "g_s", "g_t", "g_r"]
    fake = {"centroidal_momentum": [0.0, 1e-6, 2e-6, 1e-2], "mass_matrix": [0.0, 1e-6, 2e-6, 1e-2]}
    out = _set_approximate(replace(sym, residuals=fake), include=False)
    assert out.group.names == ["e", "g_s"]  # the best element first; g_t would bring g_r = g_s g_t
    assert [a["name"] for a in out.approximate] == ["g_r"]
    assert out.approximate_symmetry.group.name == "K4"
