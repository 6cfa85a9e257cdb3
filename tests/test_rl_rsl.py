"""rsl_rl integration: the generated symmetry function and the equivariant actor-critic inside rsl_rl's PPO."""

from __future__ import annotations

import contextlib
import csv
import io
import json

import numpy as np
import pytest
import rsl_rl  # noqa: F401  (CI installs the rl extra; a missing rsl_rl is an error, not a skip)
import torch

from morphsym.rl import EnvConfig, QuadrupedVelocityEnv, is_equivariant, value_layout
from morphsym.rl.rsl import EquivariantMLPModel, OrbitGaussianDistribution, rsl_rl_version
from morphsym.rl.train import Budget, build_train_cfg


def _alg(method, env, budget):
    from rsl_rl.algorithms import PPO

    with contextlib.redirect_stdout(io.StringIO()):
        return PPO.construct_algorithm(env.get_observations(), env, build_train_cfg(method, env, budget), "cpu")


def test_version_is_supported():
    major = int(rsl_rl_version().split(".")[0])
    assert 5 <= major < 7


@pytest.mark.parametrize("group", ["C2", "K4"])
def test_equivariant_model_inside_ppo(group):
    torch.manual_seed(0)
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=6, group=group), seed=0)
    alg = _alg("equivariant", env, Budget(hidden=16, layers=2))
    assert isinstance(alg.actor, EquivariantMLPModel) and isinstance(alg.actor.distribution, OrbitGaussianDistribution)
    obs = env.get_observations()
    lay_a, lay_c = env.obs_layouts["policy"], env.obs_layouts["critic"]
    x = obs["policy"] + 0.3 * torch.randn_like(obs["policy"])
    xc = obs["critic"] + 0.3 * torch.randn_like(obs["critic"])

    def actor(o):
        return alg.actor({"policy": o})

    def critic(o):
        return alg.critic({"critic": o})

    assert max(is_equivariant(actor, lay_a, env.act_layout, x).max_error.values()) < 1e-5
    assert max(is_equivariant(critic, lay_c, value_layout(lay_c.group), xc).max_error.values()) < 1e-5
    # the whole Gaussian is equivariant: log pi(g.a | g.o) = log pi(a | o) (std tied on coordinate orbits)
    alg.actor.distribution.std_param.data = torch.rand(alg.actor.distribution.std_param.shape) + 0.5
    a = torch.randn(6, 12)
    alg.actor({"policy": x}, stochastic_output=True)
    lp = alg.actor.get_output_log_prob(a)
    for g in range(1, len(lay_a.group)):
        xg = torch.as_tensor(lay_a.apply(g, x.numpy()), dtype=torch.float32)
        ag = torch.as_tensor(env.act_layout.apply(g, a.numpy()), dtype=torch.float32)
        alg.actor({"policy": xg}, stochastic_output=True)
        torch.testing.assert_close(alg.actor.get_output_log_prob(ag), lp, atol=1e-4, rtol=1e-5)
    # parameter counts: the equivariant actor has fewer free parameters than the MLP of the same width
    plain = _alg("plain", env, Budget(hidden=16, layers=2))
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(alg.actor) < count(plain.actor)


def test_on_policy_runner_calls_the_augmentation():
    """rsl_rl's own runner drives one iteration with use_data_augmentation and use_mirror_loss."""
    from rsl_rl.runners import OnPolicyRunner

    from morphsym.rl.augmentation import SymmetryAugmentation

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=4), seed=0)
    cfg = build_train_cfg("aug", env, Budget(steps_per_env=8, hidden=16))
    cfg["algorithm"]["symmetry_cfg"]["use_mirror_loss"] = True
    cfg["algorithm"]["symmetry_cfg"]["mirror_loss_coeff"] = 0.5
    calls = []
    func = cfg["algorithm"]["symmetry_cfg"]["data_augmentation_func"]
    assert isinstance(func, SymmetryAugmentation)

    def spy(env=None, obs=None, actions=None):
        calls.append((obs is None, actions is None, None if obs is None else obs.batch_size[0]))
        return func(env=env, obs=obs, actions=actions)

    cfg["algorithm"]["symmetry_cfg"]["data_augmentation_func"] = spy
    cfg.update({"save_interval": 100, "logger": "tensorboard", "run_name": "", "experiment_name": "t"})
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(env, cfg, log_dir=None, device="cpu")
        runner.learn(1)
    assert (False, False, 8) in calls  # augment_batch: obs and actions of a mini-batch of 32 / 4
    assert (True, False, None) in calls  # the mirror loss mirrors the action means only


@pytest.mark.slow
def test_cli_quick_end_to_end(tmp_path, capsys):
    from morphsym.cli.main import main

    out = tmp_path / "rl"
    assert main(["experiment", "rl", "--quick", "--no-progress", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["method"] for r in rows] == ["plain", "aug", "mirror", "equivariant"]
    eq = next(r for r in rows if r["method"] == "equivariant")
    assert float(eq["symmetry_index"]) < 1e-5  # exact equivariance of the learned policy
    assert all(float(r["symmetry_index"]) > 1e-3 for r in rows if r["method"] != "equivariant")
    for r in rows:
        assert np.isfinite(float(r["return"])) and 0 < float(r["episode_length"]) <= 50
    for f in ("curves.png", "gait_plain.png", "gait_equivariant.png"):
        assert (out / f).stat().st_size > 1000
    state = torch.load(out / "runs" / "equivariant_s0_actor.pt", weights_only=True)
    assert any("coefficients" in k for k in state)
    (plain,) = (out / "runs").glob("plain_s0-*.json")  # <method>_s<seed>-<budget hash>
    rec = json.loads(plain.read_text())
    mtime = plain.stat().st_mtime_ns
    assert main(["experiment", "rl", "--quick", "--no-progress", "--no-plots", "--methods", "plain",
                 "--out", str(out)]) == 0  # resumes: the finished run is reused, not retrained
    assert plain.stat().st_mtime_ns == mtime and rec["row"]["method"] == "plain"
    # the summary is rebuilt from every run file of the budget, not only this call's
    assert [r["method"] for r in csv.DictReader((out / "results.csv").open())] == ["plain", "aug", "mirror",
                                                                                   "equivariant"]


@pytest.mark.parametrize("argv, msg", [
    (["--methods", "plain,sac"], "unknown ['sac']"),
    (["--group", "D3"], "--group must be C2 or K4"),
    (["--group", "k4", "--hidden", "6"], "multiple of |G| = 4"),
    (["--iterations", "0"], "--iterations must be a positive integer"),
    (["--mirror-coeff", "nan"], "--mirror-coeff must be finite"),
])
def test_cli_bad_flags(argv, msg, capsys, tmp_path):
    from morphsym.cli.main import main

    assert main(["experiment", "rl", "--quick", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error:") and msg in err
