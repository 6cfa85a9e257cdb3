"""Bad input to the RL layouts, the mirror loss and ``experiment rl``."""

from __future__ import annotations

import pytest
import torch
from bad_input_checks import cli_or_usage

from morphsym import groups, reps
from morphsym.cli.main import main


# ------------------------------------------------------------------ RL symmetry pieces
def _regular_layout(G, kind):
    from morphsym.observables.spec import Field
    from morphsym.rl.layout import Layout

    return Layout([Field("x", reps.regular(G))], G, None, kind)


def test_mirror_loss_and_equivariance_check_refuse_layouts_of_different_groups():
    """K4 and C4 both have 4 elements: element index 3 is 'ab' in one and 'r^3' in the other, so mirror_loss and
    is_equivariant refuse an observation and an action layout of the two groups."""
    from morphsym.rl.augmentation import is_equivariant, mirror_loss
    from morphsym.rl.layout import LayoutError

    obs, act = _regular_layout(groups.klein4(), "observation"), _regular_layout(groups.cyclic(4), "action")
    policy = torch.nn.Linear(4, 4)
    with pytest.raises(LayoutError, match="layouts of different groups"):
        mirror_loss(policy, torch.randn(3, 4), obs, act)
    with pytest.raises(LayoutError, match="layouts of different groups"):
        is_equivariant(policy, obs, act)


def test_mirror_loss_refuses_policies_of_the_wrong_output_shape_and_empty_batches():
    """A policy output of another shape (pooled over the batch: (1, na)) and an empty batch are refused, never a NaN
    loss."""
    from morphsym.rl.augmentation import is_equivariant, mirror_loss
    from morphsym.rl.layout import LayoutError

    G = groups.klein4()
    obs, act = _regular_layout(G, "observation"), _regular_layout(G, "action")
    policy = torch.nn.Linear(4, 4)
    with pytest.raises(LayoutError, match=r"the policy returned shape \(1, 4\) for 12 stacked observations"):
        mirror_loss(lambda x: policy(x).mean(0, keepdim=True), torch.randn(3, 4), obs, act)
    with pytest.raises(LayoutError, match="at least one observation"):
        mirror_loss(policy, torch.randn(0, 4), obs, act)
    with pytest.raises(LayoutError, match="n .random observations. must be an integer >= 1"):
        is_equivariant(policy, obs, act, n=0)
    # a G-equivariant policy has zero mirror loss: a regular-rep EMLP (each output a function of its orbit)
    from morphsym.nn import EMLP

    emlp = EMLP(reps.regular(G), reps.regular(G), 2, 1)
    assert float(mirror_loss(emlp, torch.randn(5, 4), obs, act)) < 1e-10
    assert is_equivariant(emlp, obs, act).ok


def test_action_layout_size_check_does_not_truncate():
    """size=12.5 and the string '12' fail the size check of a 12-joint action (no int() truncation)."""
    from morphsym.observables.examples import solo_like_symmetry
    from morphsym.rl.layout import LayoutError, action_layout

    sym = solo_like_symmetry()
    assert action_layout(sym, size=12).dim == 12
    for size in (12.5, "12", True):
        with pytest.raises(LayoutError, match="has size 12 for robot"):
            action_layout(sym, size=size)


# --- a repeated item is one run, not another seed ---------------------------------------------------------------
def test_repeated_rl_method_is_one_method(monkeypatch, tmp_path, capsys):
    import morphsym.rl.experiment as rl_experiment

    seen = {}

    def fake_run(methods, seeds, budget, out, **kw):
        seen["methods"] = list(methods)
        return []

    monkeypatch.setattr(rl_experiment, "run_experiment", fake_run)
    monkeypatch.setattr(rl_experiment, "summarize", lambda rows: "")
    assert main(["experiment", "rl", "--quick", "--methods", "plain,PLAIN,aug", "--out", str(tmp_path)]) == 0
    assert seen["methods"] == ["plain", "aug"]


def test_rl_width_and_out_are_checked_before_training(capsys, tmp_path, monkeypatch):
    pytest.importorskip("rsl_rl")
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    rc, line = cli_or_usage(["experiment", "rl", "--quick", "--hidden", "100000000", "--out", tmp_path / "out"], capsys)
    assert rc == 2 and "--hidden 100000000 (2 hidden layers) needs about" in line, line
    (tmp_path / "file").write_text("x")
    rc, line = cli_or_usage(["experiment", "rl", "--quick", "--out", tmp_path / "file"], capsys)
    assert rc == 2 and line == f"morphsym: error: --out {tmp_path / 'file'} exists and is not a directory", line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
