"""rsl_rl recurrent policies: EquivariantRNNModel (rollout equivariance with carried state and resets, runner,
JIT / ONNX export), the sequence mirror loss, the blind task and the recurrent experiment methods."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
import rsl_rl  # noqa: F401  (CI installs the rl extra)
import torch

from morphsym.rl import EnvConfig, LayoutError, QuadrupedVelocityEnv
from morphsym.rl.rsl_recurrent import EquivariantRNNModel, attach_recurrent_mirror_loss, equivariant_rnn_model_cfgs
from morphsym.rl.train import Budget, budget_dict, build_train_cfg, evaluate_policy, train_run

OBS_GROUPS = {"actor": ["policy"], "critic": ["critic"]}


def _model(env, obs_set="actor", rnn_type="gru", normalization=True, **kw):
    actor = obs_set == "actor"
    args = dict(hidden_dims=[16], rnn_type=rnn_type, rnn_hidden_dim=16, obs_normalization=normalization,
                obs_layouts=env.obs_layouts, act_layout=env.act_layout)
    if actor:
        args["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": 0.5}
    args.update(kw)
    model = EquivariantRNNModel(env.get_observations(), OBS_GROUPS, obs_set, env.num_actions if actor else 1, **args)
    if normalization:  # statistics away from the initial ones (a mean off the offset, unequal variances)
        lay = env.obs_layouts["policy" if actor else "critic"]
        gen = torch.Generator().manual_seed(1)
        x = torch.as_tensor(lay.offset, dtype=torch.float32) + 2 * torch.rand(64, lay.dim, generator=gen) - 0.3
        grp = "policy" if actor else "critic"
        from tensordict import TensorDict

        model.update_normalization(TensorDict({grp: x}, batch_size=[64]))
    return model.eval()


def _sequence(lay, T=7, B=3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.as_tensor(lay.offset, dtype=torch.float32) + torch.randn(T, B, lay.dim, generator=gen)


@torch.no_grad()
def _rollout(model, group, seq, dones):
    """Step-by-step outputs with rsl_rl's rollout calls: model(obs_t), then model.reset(dones_t)."""
    model.reset()
    out = []
    for t in range(len(seq)):
        out.append(model({group: seq[t]}))
        model.reset(dones[t])
    model.reset()
    return torch.stack(out)


@pytest.mark.parametrize("rnn_type,group,normalization", [("gru", "K4", True), ("lstm", "K4", False),
                                                           ("gru", "C2", False), ("lstm", "C2", True)])
def test_rollout_is_equivariant_with_carried_state_and_resets(rnn_type, group, normalization):
    """pi(g.o_1..t) = g.pi(o_1..t) over a 7-step rollout with a reset of env 1 after step 3; the critic invariant."""
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=3, group=group), seed=0)
    actor = _model(env, "actor", rnn_type, normalization)
    critic = _model(env, "critic", rnn_type, normalization)
    lay, act, lay_c = env.obs_layouts["policy"], env.act_layout, env.obs_layouts["critic"]
    dones = torch.zeros(7, 3, dtype=torch.bool)
    dones[3, 1] = True
    seq, seq_c = _sequence(lay), _sequence(lay_c, seed=1)
    y, v = _rollout(actor, "policy", seq, dones), _rollout(critic, "critic", seq_c, dones)
    assert y.abs().max() > 1e-2  # not a trivial zero policy
    for g in range(1, len(lay.group)):
        yg = _rollout(actor, "policy", lay.apply(g, seq), dones)
        assert float((yg - act.apply(g, y)).abs().max()) < 1e-5
        vg = _rollout(critic, "critic", lay_c.apply(g, seq_c), dones)
        assert float((vg - v).abs().max()) < 1e-5
    # the state is carried (outputs depend on the history) and reset on done (env 1 restarts after step 3)
    fresh = _rollout(actor, "policy", seq[4:], dones[4:])
    assert float((fresh[:, 1] - y[4:, 1]).abs().max()) < 1e-6
    assert float((fresh[:, 0] - y[4:, 0]).abs().max()) > 1e-4
    no_reset = _rollout(actor, "policy", seq, torch.zeros_like(dones))
    assert float((no_reset[4:, 1] - y[4:, 1]).abs().max()) > 1e-4


def test_model_keeps_the_rsl_rl_recurrent_interface():
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=3), seed=0)
    actor = _model(env)
    assert actor.is_recurrent and actor.get_hidden_state() is None
    actor({"policy": env.get_observations()["policy"]})
    h = actor.get_hidden_state()
    assert h.shape == (1, 3, 16) and h.abs().max() > 0
    actor.detach_hidden_state()
    actor.reset(torch.tensor([False, True, False]))
    assert float(actor.get_hidden_state()[:, 1].abs().max()) == 0 and float(h[:, 0].abs().max()) > 0


@pytest.mark.parametrize("bad,match", [
    ({"rnn_type": "rnn"}, "rnn_type must be 'gru' or 'lstm'"),
    ({"rnn_hidden_dim": 15}, "not a multiple of"),
    ({"network_cfg": {"class_name": "MLP"}}, "not G-equivariant"),
    ({"activation": "softmax"}, "not one of rsl_rl's pointwise activations"),
    ({"act_layout": None}, "needs act_layout"),
    ({"hidden_dims": [15]}, "multiples of"),
    ({"distribution_cfg": {"class_name": "BetaDistribution"}}, "cannot resolve|GaussianDistribution policies only"),
])
def test_bad_model_configs_are_refused(bad, match):
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2), seed=0)
    with pytest.raises(ValueError, match=match):
        _model(env, normalization=False, **bad)


def test_the_simulators_joint_order_is_checked():
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2), seed=0)
    with pytest.raises(LayoutError, match="built with joint_order"):
        _model(env, joint_order=list(reversed(env.symmetry.joint_names)))
    assert isinstance(_model(env, joint_order=list(env.symmetry.joint_names)), EquivariantRNNModel)


def _runner(env, rnn_type="gru", iterations=2):
    from rsl_rl.runners import OnPolicyRunner

    cfg = build_train_cfg("plain", env, Budget(steps_per_env=8, hidden=16))
    cfg["actor"], cfg["critic"] = equivariant_rnn_model_cfgs(env.obs_layouts, env.act_layout, [16], rnn_type, 16,
                                                             obs_normalization=True)
    cfg.update({"save_interval": 100, "logger": "tensorboard", "run_name": "", "experiment_name": "t"})
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(env, cfg, log_dir=None, device="cpu")
        runner.learn(iterations)
    return runner


@pytest.mark.parametrize("rnn_type", ["gru", "lstm"])
def test_runner_trains_and_exports_jit_and_onnx_equal_to_the_model(rnn_type, tmp_path):
    """OnPolicyRunner: 2 iterations; export_policy_to_jit / _onnx step through a 6-step sequence with a reset, equal
    to the model (and so equivariant) to 1e-5."""
    import onnxruntime as ort

    torch.manual_seed(0)
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=8, group="K4"), seed=0)
    runner = _runner(env, rnn_type)
    policy = runner.alg.get_policy().eval()
    assert isinstance(policy, EquivariantRNNModel) and int(policy.obs_normalizer.count) == 2 * 8 * 8
    runner.export_policy_to_jit(str(tmp_path))
    with contextlib.redirect_stdout(io.StringIO()):
        runner.export_policy_to_onnx(str(tmp_path))
    lay = env.obs_layouts["policy"]
    seq = _sequence(lay, T=6, B=1, seed=3)
    with torch.no_grad():
        want = torch.cat([policy.sequence_output(seq[:3]), policy.sequence_output(seq[3:])])  # reset after step 3
    jit = torch.jit.load(str(tmp_path / "policy.pt"))
    got = []
    for t in range(6):
        got.append(jit(seq[t]))
        if t == 2:
            jit.reset()
    assert float((torch.stack(got) - want).abs().max()) < 1e-5
    sess = ort.InferenceSession(str(tmp_path / "policy.onnx"), providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    assert names == (["obs", "h_in", "c_in"] if rnn_type == "lstm" else ["obs", "h_in"])
    zero = [np.zeros((1, 1, 16), np.float32) for _ in names[1:]]
    state, got = list(zero), []
    for t in range(6):
        y, *state = sess.run(None, {"obs": seq[t].numpy(), **dict(zip(names[1:], state))})
        got.append(torch.as_tensor(y))
        if t == 2:
            state = list(zero)
    assert float((torch.stack(got) - want).abs().max()) < 1e-5


def test_export_refuses_a_copy_that_differs(monkeypatch):
    from morphsym.nn.export import ExportError
    from morphsym.rl import rsl_recurrent

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2, group="K4"), seed=0)  # K4 moves the default pose: offsets
    actor = _model(env)
    assert actor.as_jit() is not None and actor.as_onnx() is not None
    monkeypatch.setattr(rsl_recurrent._ExportBase, "head", lambda self, h: self.mlp(h))  # drops the offset
    with pytest.raises(ExportError, match="differs from the model"):
        actor.as_jit()
    with pytest.raises(ExportError, match="differs from the model"):
        actor.as_onnx()


def _alg(method, env, budget):
    from rsl_rl.algorithms import PPO

    with contextlib.redirect_stdout(io.StringIO()):
        return PPO.construct_algorithm(env.get_observations(), env, build_train_cfg(method, env, budget), "cpu")


def test_rsl_rl_refuses_symmetry_cfg_for_recurrent_models():
    """What rsl_rl 6.1 does (why gru-mirror installs its own loss): any symmetry_cfg with a recurrent model."""
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=4), seed=0)
    budget = Budget(steps_per_env=8, hidden=16)
    cfg = build_train_cfg("mirror", env, budget)
    cfg["actor"] = build_train_cfg("gru", env, budget)["actor"]
    from rsl_rl.algorithms import PPO

    with pytest.raises(ValueError, match="not supported for recurrent"), contextlib.redirect_stdout(io.StringIO()):
        PPO.construct_algorithm(env.get_observations(), env, cfg, "cpu")


def _mirror_loss_of(method):
    """PPO.update's symmetry loss after one rollout of ``method`` with the recurrent mirror loss attached."""
    torch.manual_seed(0)
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=4), seed=0)
    alg = _alg(method, env, Budget(steps_per_env=8, hidden=16))
    attach_recurrent_mirror_loss(alg, env.obs_layouts, env.act_layout, 0.0)  # logged, no effect on training
    alg.train_mode()
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(8):
            obs, rew, dones, extras = env.step(alg.act(obs))
            alg.process_env_step(obs, rew, dones, extras)
        alg.compute_returns(obs)
    losses, _ = alg.update()
    return losses["symmetry"]


def test_recurrent_mirror_loss_is_zero_exactly_for_the_equivariant_gru():
    assert _mirror_loss_of("equivariant-gru") < 1e-10
    assert _mirror_loss_of("gru") > 1e-4


def test_recurrent_mirror_loss_is_refused_where_it_does_not_apply():
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=4), seed=0)
    budget = Budget(steps_per_env=8, hidden=16)
    with pytest.raises(LayoutError, match="for recurrent actors"):
        attach_recurrent_mirror_loss(_alg("plain", env, budget), env.obs_layouts, env.act_layout)
    alg = _alg("gru", env, budget)
    with pytest.raises(LayoutError, match="mirror_loss_coeff"):
        attach_recurrent_mirror_loss(alg, env.obs_layouts, env.act_layout, float("nan"))
    attach_recurrent_mirror_loss(alg, env.obs_layouts, env.act_layout)
    with pytest.raises(LayoutError, match="already has a symmetry"):
        attach_recurrent_mirror_loss(alg, env.obs_layouts, env.act_layout)


def test_blind_task_drops_base_lin_vel_from_the_policy_only():
    full = QuadrupedVelocityEnv(EnvConfig(num_envs=3), seed=4)
    blind = QuadrupedVelocityEnv(EnvConfig(num_envs=3, blind=True), seed=4)
    ob, of = blind.get_observations(), full.get_observations()
    assert ob["policy"].shape == (3, 45) and ob["critic"].shape == (3, 52)
    assert torch.equal(ob["policy"], of["policy"][:, 3:]) and torch.equal(ob["critic"], of["critic"])
    assert blind.obs_layouts["policy"].terms == full.obs_layouts["policy"].terms[1:]
    assert "base_lin_vel" in blind.obs_layouts["critic"].terms
    with pytest.raises(LayoutError, match="blind must be True or False"):
        EnvConfig(blind="yes").validate()


def test_blind_budget_keeps_earlier_run_files_hash():
    """blind=False leaves the run-file budget key as before the option existed (earlier runs still resume)."""
    assert "blind" not in budget_dict(Budget()) and budget_dict(Budget(blind=True))["blind"] is True
    with pytest.raises(LayoutError, match="blind"):
        Budget(blind=1).validate()


@pytest.mark.parametrize("method", ["gru", "gru-mirror", "equivariant-gru"])
def test_recurrent_methods_train_and_evaluate(method):
    """One iteration on the blind task; the sequence symmetry index is ~0 only for the equivariant GRU."""
    budget = Budget(iterations=1, num_envs=8, steps_per_env=8, hidden=16, eval_envs=4, eval_steps=20, blind=True)
    res = train_run(method, 0, budget)
    ev = evaluate_policy(res["alg"], budget, 0)
    assert np.isfinite(ev["return"]) and 0 < ev["episode_length"] <= 20
    if method == "equivariant-gru":
        assert ev["symmetry_index"] < 1e-5
    else:
        assert ev["symmetry_index"] > 1e-3
    if method == "gru-mirror":
        assert res["curve"][-1]["loss_symmetry"] > 0


def test_cli_blind_recurrent_methods(tmp_path, capsys):
    """`experiment rl --blind --methods gru,equivariant-gru`: the flag reaches the budget (run files) and the env."""
    import csv
    import json

    from morphsym.cli.main import main

    out = tmp_path / "rl"
    assert main(["experiment", "rl", "--quick", "--blind", "--methods", "gru,equivariant-gru", "--no-plots",
                 "--no-progress", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["method"] for r in rows] == ["gru", "equivariant-gru"]
    assert float(rows[1]["symmetry_index"]) < 1e-5 < float(rows[0]["symmetry_index"])
    (run,) = (out / "runs").glob("gru_s0-*.json")
    assert json.loads(run.read_text())["budget"]["blind"] is True
    state = torch.load(out / "runs" / "equivariant-gru_s0_actor.pt", weights_only=True)
    assert state["rnn.rnn.ih.0.coefficients"].shape[-1] > 0  # the equivariant GRU's own parameters
    assert "equivariant-gru" in capsys.readouterr().out
