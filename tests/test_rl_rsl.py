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
    assert 5 <= major < 7  # tested with 5.0.0, 5.5.2 and 6.1.0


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


# ---------------------------------------------------------------- the rsl_rl 6.x model contract


def _model(env, obs_set="actor", output_dim=12, **kw):
    kw.setdefault("hidden_dims", [16, 16])
    kw.setdefault("act_layout", env.act_layout)
    with contextlib.redirect_stdout(io.StringIO()):
        return EquivariantMLPModel(env.get_observations(), {"actor": ["policy"], "critic": ["critic"]}, obs_set,
                                   output_dim, obs_layouts=env.obs_layouts, **kw)


def test_takes_every_mlpmodel_keyword():
    import inspect

    from rsl_rl.models import MLPModel

    theirs = [p for p in inspect.signature(MLPModel.__init__).parameters if p != "self"]
    ours = inspect.signature(EquivariantMLPModel.__init__).parameters
    assert all(p in ours for p in theirs)
    for p in theirs:
        if inspect.signature(MLPModel.__init__).parameters[p].default is not inspect.Parameter.empty:
            assert ours[p].default == inspect.signature(MLPModel.__init__).parameters[p].default, p


@pytest.mark.parametrize("group, hidden_dims, activation", [
    ("C2", [-1, 16], "mish"),          # -1: the input dim (48); rsl_rl-only activation names
    ("K4", [32, 16, 8], "lrelu"),      # one width per layer
    ("K4", [16], "crelu"),
])
def test_keywords_keep_their_meaning(group, hidden_dims, activation):
    from rsl_rl.utils import resolve_nn_activation

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=4, group=group), seed=0)
    torch.manual_seed(0)
    actor = _model(env, hidden_dims=hidden_dims, activation=activation, network_cfg=None,
                   distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.5, "std_type": "log"})
    critic = _model(env, "critic", 1, hidden_dims=hidden_dims, activation=activation, network_cfg=None)
    widths = [lin.out_features for lin in actor.mlp.net.layers[:-1]]
    assert widths == [48 if h == -1 else h for h in hidden_dims]
    acts = [m for m in actor.mlp.net.net if not hasattr(m, "coefficients")]
    assert acts and all(type(m) is type(resolve_nn_activation(activation)) for m in acts)
    assert torch.allclose(actor.distribution.log_std_param.exp(), torch.tensor(0.5))
    x = env.get_observations()["policy"] + 0.3 * torch.randn(4, 48)
    xc = env.get_observations()["critic"] + 0.3 * torch.randn(4, 52)
    lay_c = env.obs_layouts["critic"]
    assert max(is_equivariant(lambda o: actor({"policy": o}), env.obs_layouts["policy"], env.act_layout,
                              x).max_error.values()) < 1e-5
    assert max(is_equivariant(lambda o: critic({"critic": o}), lay_c, value_layout(lay_c.group),
                              xc).max_error.values()) < 1e-5


@pytest.mark.parametrize("kw, msg", [
    ({"network_cfg": {"class_name": "MLP", "hidden_dims": [16]}}, "network_cfg"),
    ({"activation": "softmax"}, "activation 'softmax'"),
    ({"hidden_dims": [16, 15]}, "hidden widths [15]"),
    ({"distribution_cfg": {"class_name": "HeteroscedasticGaussianDistribution"}},
     "'HeteroscedasticGaussianDistribution'"),
    ({"distribution_cfg": {"class_name": "GaussianDistribution", "orbits": list(range(12))}}, "split an orbit"),
])
def test_keywords_that_break_equivariance_are_refused(kw, msg):
    from morphsym.rl import LayoutError

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2), seed=0)
    with pytest.raises(LayoutError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        _model(env, **kw)


def test_critic_and_actor_arguments_are_checked():
    from morphsym.rl import LayoutError

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2), seed=0)
    with pytest.raises(LayoutError, match="critic outputs one value"):
        _model(env, "critic", 1, distribution_cfg={"class_name": "GaussianDistribution"})
    with pytest.raises(LayoutError, match="needs act_layout"):
        _model(env, act_layout=None)
    with pytest.raises(LayoutError, match="neither the action dim 12 nor 1"):
        _model(env, output_dim=11)


def test_coarser_std_tying_is_accepted():
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2), seed=0)
    actor = _model(env, distribution_cfg={"class_name": "GaussianDistribution", "orbits": [0] * 12})
    assert actor.distribution.std_param.shape == (1,)


def _orbit_error(norm, lay, x):
    """max_g |z(g.x) - rho(g) z(x)|."""
    z = norm(x)
    return max(float((norm(lay.apply(g, x)) - _linear_act(lay, g, z)).abs().max()) for g in range(len(lay.group)))


def _linear_act(lay, g, z):
    perm = torch.as_tensor(lay.rep.perms[g])
    sign = torch.as_tensor(lay.rep.signs[g], dtype=z.dtype)
    return sign * z[..., perm]


@pytest.mark.parametrize("group", ["C2", "K4"])
def test_equivariant_normalization(group):
    from rsl_rl.modules import EmpiricalNormalization

    from morphsym.observables import EquivariantStandardizer
    from morphsym.rl.rsl import EquivariantNormalization

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2, group=group), seed=0)
    lay = env.obs_layouts["critic"]
    g = torch.Generator().manual_seed(0)
    scale = torch.rand(lay.dim, generator=g) * 3
    x1 = 2.0 + scale * torch.randn(64, lay.dim, generator=g)
    x2 = -1.0 + scale * torch.randn(32, lay.dim, generator=g)
    norm = EquivariantNormalization(lay)
    assert set(norm.state_dict()) == set(EmpiricalNormalization(lay.dim).state_dict())
    assert _orbit_error(norm, lay, x1) < 1e-5  # before any update: mu = the fixed point nearest 0, s = 1
    norm.eval()
    norm.update(x1)
    assert int(norm.count) == 0  # eval mode: no update, as rsl_rl's
    norm.train()
    norm.update(x1)
    norm.update(x2)
    assert int(norm.count) == 96
    fit = EquivariantStandardizer(lay.spec).fit(torch.cat([x1, x2]))  # the running merge = one fit on all data
    torch.testing.assert_close(norm._mean[0].double(), torch.as_tensor(fit.mean), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(norm._std[0].double(), torch.as_tensor(fit.scale), atol=1e-5, rtol=1e-5)
    assert float(norm._std.min()) > 0.05 and float(norm._std.max()) > 1.0  # non-trivial statistics
    x = x2 + torch.randn(32, lay.dim, generator=g)
    assert _orbit_error(norm, lay, x) < 1e-5
    torch.testing.assert_close(norm(x), (x - norm._mean) / (norm._std + 1e-2))  # rsl_rl's eps
    # a per-coordinate normalizer on the same data is not equivariant (the reason for this class)
    plain = EmpiricalNormalization(lay.dim).train()
    plain.update(torch.cat([x1, x2]))
    assert _orbit_error(plain, lay, x) > 1e-2
    capped = EquivariantNormalization(lay, until=64).train()
    capped.update(x1)
    capped.update(x2)
    assert int(capped.count) == 64  # until: learns until the count reaches it


def _runner(env, iterations):
    from rsl_rl.runners import OnPolicyRunner

    from morphsym.rl.rsl import equivariant_model_cfgs

    cfg = build_train_cfg("equivariant", env, Budget(steps_per_env=8, hidden=16))
    cfg["actor"], cfg["critic"] = equivariant_model_cfgs(env.obs_layouts, env.act_layout, [16, 16],
                                                         obs_normalization=True)
    cfg.update({"save_interval": 100, "logger": "tensorboard", "run_name": "", "experiment_name": "t"})
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(env, cfg, log_dir=None, device="cpu")
        if iterations:
            runner.learn(iterations)
    return runner


def _export_errors(policy, env, x):
    """(max |f(x) - model(x)|, max_g |f(g.o) - g.f(o)|) for the model itself."""
    lay, act = env.obs_layouts["policy"], env.act_layout
    with torch.no_grad():
        want = policy({"policy": x})

    @torch.no_grad()
    def errors(f):
        eq = max(float((f(lay.apply(g, x)) - act.apply(g, f(x))).abs().max()) for g in range(1, len(lay.group)))
        return float((f(x) - want).abs().max()), eq
    return errors


@pytest.mark.parametrize("group", ["C2", "K4"])
def test_runner_trains_saves_loads_and_exports_to_jit(group, tmp_path):
    """rsl_rl's OnPolicyRunner: obs normalization on, 2 iterations, save/load, export_policy_to_jit."""
    torch.manual_seed(0)
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=8, group=group), seed=0)
    runner = _runner(env, 2)
    policy = runner.alg.get_policy().eval()
    assert int(policy.obs_normalizer.count) == 2 * 8 * 8 and float(policy.obs_normalizer._std.min()) < 0.5
    runner.save(str(tmp_path / "model.pt"))
    fresh = _runner(QuadrupedVelocityEnv(EnvConfig(num_envs=8, group=group), seed=1), 0)
    fresh.load(str(tmp_path / "model.pt"))
    for k, v in policy.obs_normalizer.state_dict().items():
        assert torch.equal(fresh.alg.get_policy().obs_normalizer.state_dict()[k], v), k
    runner.export_policy_to_jit(str(tmp_path))
    jit = torch.jit.load(str(tmp_path / "policy.pt"))
    x = env.get_observations()["policy"].repeat(4, 1) + 0.5 * torch.randn(32, 48)
    diff, eq = _export_errors(policy, env, x)(jit)
    assert diff < 1e-5 and eq < 1e-5
    jit.reset()


def test_runner_exports_to_onnx(tmp_path):
    import onnxruntime as ort

    torch.manual_seed(0)
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=8, group="K4"), seed=0)
    runner = _runner(env, 2)
    policy = runner.alg.get_policy().eval()
    with contextlib.redirect_stdout(io.StringIO()):
        runner.export_policy_to_onnx(str(tmp_path))
    sess = ort.InferenceSession(str(tmp_path / "policy.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["obs"] and [o.name for o in sess.get_outputs()] == ["actions"]

    def onnx(o):
        return torch.cat([torch.as_tensor(sess.run(None, {"obs": o[i:i + 1].numpy()})[0]) for i in range(len(o))])

    x = env.get_observations()["policy"].repeat(4, 1) + 0.5 * torch.randn(32, 48)
    diff, eq = _export_errors(policy, env, x)(onnx)
    assert diff < 1e-5 and eq < 1e-5


def test_export_refuses_a_copy_that_differs(monkeypatch):
    """The export modules are checked against the model's own forward (a divergence raises, never exports)."""
    from morphsym.nn.export import ExportError
    from morphsym.rl import rsl

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2, group="K4"), seed=0)  # K4 moves the default pose: offsets
    actor = _model(env, distribution_cfg={"class_name": "GaussianDistribution"})
    assert actor.as_jit() is not None
    monkeypatch.setattr(rsl._DenseHead, "forward", lambda self, x: self.net(x))  # drops the offset
    with pytest.raises(ExportError, match="differs from the model"):
        actor.as_jit()


def test_the_rsl_model_checks_the_simulators_joint_order():
    """EquivariantMLPModel(joint_order=...) accepts layouts built in that order and refuses others, naming it."""
    from morphsym.rl import LayoutError
    from morphsym.rl.rsl import equivariant_model_cfgs

    env = QuadrupedVelocityEnv(EnvConfig(num_envs=2), seed=0)
    sym = env.symmetry
    order = list(reversed(sym.joint_names))
    with pytest.raises(LayoutError, match="built with joint_order"):
        _model(env, joint_order=order)  # the env's layouts are in the model's order
    assert isinstance(_model(env, joint_order=list(sym.joint_names)), EquivariantMLPModel)
    actor_cfg, critic_cfg = equivariant_model_cfgs(env.obs_layouts, env.act_layout, joint_order=order)
    assert actor_cfg["joint_order"] == order and critic_cfg["joint_order"] == order
