"""Classes found by probing public functions and the CLI with odd values (each test fails on the code before):
an equivariant width that is not a multiple of |G|, NumPy batches into ``act``, complex joint vectors, a negative
or fractional seed, a threshold given as text, control characters in spec names, a data "folder" that is a file."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from morphsym.groups import klein4
from morphsym.reps import regular


@pytest.mark.light
def test_equivariant_width_must_be_a_multiple_of_the_group_order():
    from morphsym.nn import rpp  # noqa: F401  (registers "rpp")
    from morphsym.nn.models import ModelError, build_model

    R = regular(klein4())
    for name in ("emlp", "rpp"):
        with pytest.raises(ModelError, match=r"hidden width 7 is not a multiple of \|G\| = 4 .* give 4 or 8"):
            build_model(name, R, R, 7, 2)
        assert sum(p.numel() for p in build_model(name, R, R, 8, 1).parameters()) > 0


def test_com_sweep_refuses_the_width_before_any_run(tmp_path):
    from dataclasses import replace

    from test_experiment_com_files import _toy_sweep

    from morphsym.experiments.com.sweep import run_sweep

    cfgs = [replace(c, hidden=7) for c in _toy_sweep(tmp_path, ["mlp", "emlp"])]
    with pytest.raises(ValueError, match=r"--hidden 7 is not a multiple of \|G\| = 4"):
        run_sweep(cfgs, tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "runs").exists()  # the mlp runs of the grid did not train first


@pytest.mark.light
def test_act_refuses_a_numpy_batch_in_one_line():
    from morphsym.observables.equivariance import act, orbit
    from morphsym.reps import RepError

    R = regular(klein4())
    for fn in (lambda x: act(R, 1, x), lambda x: orbit(R, x)):
        with pytest.raises(RepError, match=r"act needs a torch.Tensor batch, got numpy.ndarray"):
            fn(np.zeros((2, 4)))
    assert act(R, 1, torch.eye(4)).shape == (4, 4)


def test_robot_symmetry_refuses_complex_and_non_numeric_joint_vectors(hand_made_solo):
    sym = hand_made_solo.symmetry
    for bad, what in ((np.zeros(12, dtype=complex), "q must be real; got complex"),
                      (np.ones(12, dtype=bool), "q must be an array of real numbers, got dtype bool")):
        with pytest.raises(ValueError, match=what):
            sym.act_q(1, bad)
    with pytest.raises(ValueError, match="v must be real"):
        sym.act_v(1, np.zeros(12, dtype=np.complex64))
    np.testing.assert_allclose(sym.act_q(1, sym.act_q(1, np.arange(12.0))), np.arange(12.0))


@pytest.mark.parametrize("seed, shown", [(-1, "-1"), (1.5, "1.5"), (True, "True"), ("3", "'3'")])
def test_dynamics_samples_refuse_a_seed_that_is_not_an_integer_from_zero(seed, shown):
    from morphsym.robots import load_robot
    from morphsym.robots.verification import sample_states

    with pytest.raises(ValueError, match=rf"^seed must be an integer >= 0, got {shown}$"):
        sample_states(load_robot("bolt"), 2, seed)


def test_threshold_given_as_text_is_refused():
    from morphsym.robots.verification import check_threshold

    with pytest.raises(ValueError, match=r"threshold must be a number, got the string '0.2'"):
        check_threshold("0.2")
    assert check_threshold(0.2) == 0.2


def test_spec_names_with_control_characters_are_refused(tmp_path):
    from morphsym.robots import identify
    from morphsym.robots.spec import SpecError, load_spec, save_spec

    path = save_spec(identify("bolt", n_samples=2), tmp_path / "bolt.yaml")
    text = path.read_text().replace("- name: g_s", '- name: "g\\e]0;PWNED\\a"').replace("[g_s]",
                                                                                       '["g\\e]0;PWNED\\a"]')
    path.write_text(text)
    with pytest.raises(SpecError, match=r"elements\[1\]\.name: must be printable text, got 'g\\x1b\]0;PWNED\\x07'"):
        load_spec(path)


def test_contact_data_folder_that_is_a_file(tmp_path):
    from morphsym.experiments.contact.loader import load_mat_folder

    (tmp_path / "x.yaml").write_text("a: 1\n")
    with pytest.raises(NotADirectoryError, match=r"the data folder .*x\.yaml is a file, not a folder"):
        load_mat_folder(tmp_path / "x.yaml")
