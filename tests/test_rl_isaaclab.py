"""The Isaac Lab-style adapter: layouts from a plain task description, declared terms and groups, height-scan
orders, rsl_rl's symmetry_cfg (keys, lazy binding to the env, "module:function" sources), describe_env on an
env with Isaac Lab's manager attributes, and rsl_rl's OnPolicyRunner on the bundled MuJoCo task."""

from __future__ import annotations

import contextlib
import inspect
import io
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from test_rl_order import ANYMAL_FEET_ISAAC, ISAAC_ANYMAL, _grid_reflection, _hand_joint_mirror, _swap, _toy_anymal

from morphsym.reps import Rep, trivial
from morphsym.rl import LayoutError
from morphsym.rl.isaaclab import (
    LazySymmetryFunction,
    TaskLayouts,
    describe_env,
    isaaclab_layouts,
    joint_values,
    rsl_symmetry_cfg,
)

#: Isaac Lab's ANYmal-C velocity task: policy group (height scan on its GridPatternCfg(size=(1.6, 1.0),
#: resolution=0.1), x inner) and the critic
POLICY = [("base_lin_vel", 3), ("base_ang_vel", 3), ("projected_gravity", 3), ("velocity_commands", 3),
          ("joint_pos", 12), ("joint_vel", 12), ("actions", 12), ("height_scan", 187)]
DEFAULT_POSE = {".*HAA": 0.0, "LF_HFE": 0.4, "LH_HFE": -0.4, "RF_HFE": 0.4, "RH_HFE": -0.4, "LF_KFE": -0.8,
                "LH_KFE": 0.8, "RF_KFE": -0.8, "RH_KFE": 0.8}
HEIGHT_SCAN = {"size": (1.6, 1.0), "resolution": 0.1, "ordering": "xy"}
BASE = {  # (g.x) for the base terms under each element, R = diag(+-1, +-1, 1): written from the geometry
    "g_s": dict(vec=[1, -1, 1], pseudo=[-1, 1, -1], cmd=[1, -1, -1]),
    "g_t": dict(vec=[-1, 1, 1], pseudo=[1, -1, -1], cmd=[-1, 1, -1]),
    "g_r": dict(vec=[-1, -1, 1], pseudo=[-1, -1, 1], cmd=[-1, -1, 1]),
}
ELEMENTS = {"a": "g_s", "b": "g_t", "ab": "g_r"}


def _anymal_layouts(sym=None, **kw) -> TaskLayouts:
    sym = _toy_anymal() if sym is None else sym
    return isaaclab_layouts(sym, {"policy": POLICY}, ISAAC_ANYMAL, action_scale=0.5, default_pose=DEFAULT_POSE,
                            height_scan=HEIGHT_SCAN, **kw)


def _q0_isaac(sym) -> np.ndarray:
    """The symmetry's reference pose q0 (g.q = s (q - q0)[perm] + q0) read by joint name in Isaac Lab's order."""
    return np.array([sym.q0[sym.joint_names.index(n)] for n in ISAAC_ANYMAL])


def _hand_joints(x: np.ndarray, el: str, q0: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """g on joint coordinates u = q - shift: g.u = s (u + shift - q0)[perm] + q0 - shift."""
    perm, signs = _hand_joint_mirror(ISAAC_ANYMAL, el)
    return (x + shift - q0)[:, perm] * signs + q0 - shift


def _hand_policy_mirror(x: np.ndarray, el: str, R: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """The policy observation's mirror written term by term from the names (joints in Isaac Lab's order):
    joint_pos = q - q_default, actions = (q_target - q_default) / 0.5, joint_vel linear."""
    b = BASE[el]
    qd = joint_values(DEFAULT_POSE, ISAAC_ANYMAL, "pose")
    parts = [x[:, 0:3] * b["vec"], x[:, 3:6] * b["pseudo"], x[:, 6:9] * b["vec"], x[:, 9:12] * b["cmd"],
             _hand_joints(x[:, 12:24], el, q0, qd), _hand_joints(x[:, 24:36], el, 0 * q0, 0 * qd),
             _hand_joints(0.5 * x[:, 36:48], el, q0, qd) / 0.5, _grid_reflection(x[:, 48:], R, "xy", 17, 11)]
    return np.concatenate(parts, axis=1)


@pytest.mark.light
def test_isaac_lab_description_gives_the_hand_mirror():
    sym = _toy_anymal()
    tl = _anymal_layouts(sym)
    lay = tl.obs_layouts["policy"]
    assert lay.dim == 235 and lay.terms == [t for t, _ in POLICY]
    x = np.random.default_rng(0).normal(size=(6, 235))
    for a in range(1, 4):
        el = ELEMENTS[sym.group.names[a]]
        np.testing.assert_allclose(lay.apply(a, x), _hand_policy_mirror(x, el, sym.rep_E3.matrix(a), _q0_isaac(sym)),
                                   rtol=0, atol=1e-12)
    # actions: joint targets a = (q - q_default) / 0.5 in Isaac Lab's order
    act = np.random.default_rng(1).normal(size=(6, 12))
    qd = joint_values(DEFAULT_POSE, ISAAC_ANYMAL, "pose")
    np.testing.assert_allclose(tl.act_layout.apply(1, act), _hand_joints(0.5 * act, "g_s", _q0_isaac(sym), qd) / 0.5,
                               rtol=0, atol=1e-12)
    assert tl.act_layout.joint_order == tuple(ISAAC_ANYMAL)


@pytest.mark.light
def test_height_scan_yx_and_shape_forms():
    sym = _toy_anymal()
    for hs, ordering in (({"shape": (17, 11), "ordering": "yx"}, "yx"), ({"shape": (17, 11)}, "xy")):
        tl = isaaclab_layouts(sym, {"policy": [("height_scan", 187)]}, ISAAC_ANYMAL, height_scan=hs)
        h = np.random.default_rng(2).normal(size=(3, 187))
        for a in range(4):
            np.testing.assert_array_equal(tl.obs_layouts["policy"].apply(a, h),
                                          _grid_reflection(h, sym.rep_E3.matrix(a), ordering, 17, 11))
    with pytest.raises(LayoutError, match="has size 187"):
        isaaclab_layouts(sym, {"policy": [("height_scan", 160)]}, ISAAC_ANYMAL, height_scan=HEIGHT_SCAN)
    with pytest.raises(LayoutError, match="needs 'size' and 'resolution'"):
        isaaclab_layouts(sym, {"policy": [("height_scan", 187)]}, ISAAC_ANYMAL, height_scan={"size": (1.6, 1.0)})


@pytest.mark.light
def test_unknown_terms_need_a_declaration():
    sym = _toy_anymal()
    G = sym.group
    groups = {"policy": POLICY[:4], "extra": [("terrain_level", 1), ("feet_force", 4)]}
    with pytest.raises(LayoutError, match=r"group 'extra': unknown term 'terrain_level'.*invariant_terms"):
        isaaclab_layouts(sym, groups, ISAAC_ANYMAL)
    feet = Rep(G, perms=sym.rep_limbs.perms)
    tl = isaaclab_layouts(sym, groups, ISAAC_ANYMAL, invariant_terms=["terrain_level"],
                          term_reps={"feet_force": (feet, [1.0, 1.0, 1.0, 1.0])})
    x = np.arange(5.0)[None]
    y = tl.obs_layouts["extra"].apply(1, x)
    assert y[0, 0] == 0.0  # invariant
    np.testing.assert_array_equal(y[0, 1:], x[0, 1:][sym.rep_limbs.perms[1]])
    # a whole group passes through only when declared invariant
    tl = isaaclab_layouts(sym, {"policy": POLICY[:4], "extra": [("terrain_level", 1), ("anything", 7)]},
                          ISAAC_ANYMAL, invariant_groups=["extra"])
    z = np.random.default_rng(3).normal(size=(2, 8))
    np.testing.assert_array_equal(tl.obs_layouts["extra"].apply(3, z), z)
    cases = [
        (dict(invariant_groups=["critic"]), r"invariant_groups \['critic'\] are not observation groups"),
        (dict(invariant_terms=["joint_pos"], obs={"policy": [("joint_pos", 12)]}), "known term 'joint_pos'"),
        (dict(invariant_terms=["x"], term_reps={"x": trivial(G, 1)}), "both invariant and with a rep"),
        (dict(term_reps={"terrain_level": trivial(G, 2)}), "has dim 2, the term has size 1"),
        (dict(obs={"policy": [("joint_pos", 12), ("joint_pos", 12)]}), "more than once"),
        (dict(obs={"policy": ["joint_pos"]}), r"\(term, size\) pairs"),
        (dict(action_scale={".*HAA": 0.5}), "no entry"),
        (dict(action_scale=[0.5] * 11 + [0.25]), "differs from"),
    ]
    for kw, msg in cases:
        obs = kw.pop("obs", {"policy": [("terrain_level", 1)]})
        with pytest.raises(LayoutError, match=msg):
            isaaclab_layouts(sym, obs, ISAAC_ANYMAL, **kw)


@pytest.mark.light
def test_observation_joint_order_and_feet_order_differ_from_the_action_order():
    sym = _toy_anymal()
    obs_order = sorted(ISAAC_ANYMAL)
    tl = isaaclab_layouts(sym, {"policy": [("joint_vel", 12), ("actions", 12), ("foot_contact", 4)]}, ISAAC_ANYMAL,
                          joint_order=obs_order, feet_order=ANYMAL_FEET_ISAAC)
    x = np.random.default_rng(4).normal(size=(2, 28))
    y = tl.obs_layouts["policy"].apply(2, x)
    p_obs, s_obs = _hand_joint_mirror(obs_order, "g_t")
    p_act, s_act = _hand_joint_mirror(ISAAC_ANYMAL, "g_t")
    fperm = [ANYMAL_FEET_ISAAC.index(f"{_swap(f[:2], 'g_t')}_FOOT") for f in ANYMAL_FEET_ISAAC]
    np.testing.assert_array_equal(y, np.concatenate([x[:, :12][:, p_obs] * s_obs, x[:, 12:24][:, p_act] * s_act,
                                                     x[:, 24:][:, fperm]], axis=1))


def toy_task(env=None):
    """A "module:function" source for the tests: the toy ANYmal layouts."""
    return _anymal_layouts()


@pytest.mark.light
def test_symmetry_cfg_keys_and_string_sources():
    cfg = rsl_symmetry_cfg("test_rl_isaaclab:toy_task", use_mirror_loss=True)
    assert set(cfg) == {"use_data_augmentation", "use_mirror_loss", "data_augmentation_func", "mirror_loss_coeff"}
    assert cfg["mirror_loss_coeff"] == 1.0
    func = cfg["data_augmentation_func"]
    assert isinstance(func, LazySymmetryFunction) and not func.bound  # resolved at the first call
    obs, act = func(env=None, obs=None, actions=torch.randn(3, 12))
    assert func.bound and obs is None and act.shape == (4 * 3, 12)  # |G| = 4 copies of 3 actions
    for src, msg in (("no_such_module_xyz:f", "cannot import 'no_such_module_xyz'"),
                     ("morphsym.rl:no_such_function", "has no 'no_such_function'"),
                     ("morphsym.rl.no_colon", "must be written 'module:function'")):
        f = rsl_symmetry_cfg(src)["data_augmentation_func"]
        with pytest.raises(LayoutError, match=msg):
            f(env=None, obs=None, actions=torch.zeros(1, 12))
    bad = [(dict(use_mirror_loss=True, mirror_loss_coeff=0.0), "adds nothing"),
           (dict(mirror_loss_coeff=float("nan")), "finite number"), (dict(use_mirror_loss=1), "True or False"),
           (dict(obs_group={}), r"unknown keys \['obs_group'\]")]
    for kw, msg in bad:
        with pytest.raises(LayoutError, match=msg):
            rsl_symmetry_cfg(_toy_anymal(), **kw)
    with pytest.raises(LayoutError, match="unknown term"):  # a robot with a description is built at once
        rsl_symmetry_cfg(_toy_anymal(), obs_groups={"policy": [("odd", 2)]}, action_joints=ISAAC_ANYMAL)


class _FakeIsaacEnv:
    """The attributes of Isaac Lab's RslRlVecEnvWrapper / ManagerBasedRLEnv that describe_env reads."""

    def __init__(self, action_joints, joint_names, num_actions=12):
        class JointPositionAction:
            _joint_names = list(action_joints)
            _scale = 0.5

        dims = {"policy": [(n,) for _, n in POLICY[:7]]}
        manager = SimpleNamespace(active_terms={"policy": [t for t, _ in POLICY[:7]]}, group_obs_term_dim=dims)
        actions = SimpleNamespace(active_terms=["joint_pos"], get_term=lambda name: JointPositionAction())
        pose = torch.tensor([[joint_values(DEFAULT_POSE, joint_names, "pose")[k] for k in range(12)]] * 2)
        robot = SimpleNamespace(joint_names=list(joint_names), data=SimpleNamespace(default_joint_pos=pose))
        self.unwrapped = SimpleNamespace(observation_manager=manager, action_manager=actions,
                                         scene={"robot": robot})
        self.num_actions = num_actions


@pytest.mark.light
def test_lazy_binding_reads_the_env_description():
    sym = _toy_anymal()
    env = _FakeIsaacEnv(ISAAC_ANYMAL, ISAAC_ANYMAL)
    desc = describe_env(env)
    assert desc["action_joints"] == ISAAC_ANYMAL and desc["action_scale"] == 0.5
    assert desc["obs_groups"]["policy"][3] == ("velocity_commands", 3) and desc["default_pose"]["LH_HFE"] == -0.4
    func = rsl_symmetry_cfg(sym)["data_augmentation_func"]  # written before the env exists
    x = torch.as_tensor(np.random.default_rng(5).normal(size=(4, 48)))
    obs, _ = func(env=env, obs=x, actions=None)  # one group: a plain tensor (rsl_rl passes a TensorDict)
    expect = _hand_policy_mirror(np.concatenate([x.numpy(), np.zeros((4, 187))], axis=1), "g_s",
                                 sym.rep_E3.matrix(1), _q0_isaac(sym))[:, :48]
    np.testing.assert_allclose(obs[4:8].numpy(), expect, atol=1e-12)
    # the env is checked at binding: its action joints must be the layouts' joints
    tl = _anymal_layouts(sym)
    for env, msg in ((_FakeIsaacEnv(sym.joint_names, ISAAC_ANYMAL), "the env's action joints are"),
                     (_FakeIsaacEnv(ISAAC_ANYMAL, ISAAC_ANYMAL, num_actions=8), "has 8 actions")):
        with pytest.raises(LayoutError, match=msg):
            rsl_symmetry_cfg(tl)["data_augmentation_func"](env=env, obs=None, actions=torch.zeros(1, 12))
    with pytest.raises(LayoutError, match="observation group 'policy' has size 48, its layout 235"):
        rsl_symmetry_cfg(tl)["data_augmentation_func"](env=_FakeIsaacEnv(ISAAC_ANYMAL, ISAAC_ANYMAL),
                                                       obs=None, actions=torch.zeros(1, 12))
    with pytest.raises(LayoutError, match="no observation_manager"):
        describe_env(object())


def test_keys_match_the_installed_rsl_rl():
    from rsl_rl.extensions import Symmetry

    params = set(inspect.signature(Symmetry.__init__).parameters) - {"self", "env"}
    assert set(rsl_symmetry_cfg(_toy_anymal())) == params


def test_on_policy_runner_binds_the_function_to_the_bundled_env():
    """rsl_rl's OnPolicyRunner with rsl_symmetry_cfg on the MuJoCo quadruped: layouts from the env's terms."""
    from rsl_rl.runners import OnPolicyRunner

    from morphsym.rl import EnvConfig, QuadrupedVelocityEnv
    from morphsym.rl.env import CRITIC_TERMS, POLICY_TERMS
    from morphsym.rl.rsl import rsl_rl_version  # noqa: F401  (registers the env as a VecEnv)
    from morphsym.rl.train import Budget, build_train_cfg

    torch.manual_seed(0)
    env = QuadrupedVelocityEnv(EnvConfig(num_envs=4), seed=0)
    sizes = env.obs_layouts["critic"].sizes
    groups = {"policy": [(t, sizes[t]) for t in POLICY_TERMS], "critic": [(t, sizes[t]) for t in CRITIC_TERMS]}
    cfg = build_train_cfg("plain", env, Budget(steps_per_env=8, hidden=16))
    sym_cfg = rsl_symmetry_cfg(env.symmetry, obs_groups=groups, action_joints=env.symmetry.joint_names,
                               action_scale=env.cfg.action_scale, default_pose=env.q_default, use_mirror_loss=True)
    func = sym_cfg["data_augmentation_func"]
    cfg["algorithm"]["symmetry_cfg"] = sym_cfg
    cfg.update({"save_interval": 100, "logger": "tensorboard", "run_name": "", "experiment_name": "t"})
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(env, cfg, log_dir=None, device="cpu")
        runner.learn(2)
    assert func.bound
    aug = func.bind()
    for g in ("policy", "critic"):  # the same layouts as the env's own
        np.testing.assert_array_equal(aug.obs_layouts[g].rep.perms, env.obs_layouts[g].rep.perms)
        np.testing.assert_array_equal(aug.obs_layouts[g].rep.signs, env.obs_layouts[g].rep.signs)
        np.testing.assert_allclose(aug.obs_layouts[g].offset, env.obs_layouts[g].offset, atol=1e-12)
    np.testing.assert_allclose(aug.act_layout.offset, env.act_layout.offset, atol=1e-12)
