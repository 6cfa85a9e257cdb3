"""morphsym.rl layouts, the generated rsl_rl augmentation (against a hand-written one), equivariance checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from morphsym.rl import (
    EnvConfig,
    EquivariantActor,
    InvariantCritic,
    LayoutError,
    QuadrupedVelocityEnv,
    action_layout,
    is_equivariant,
    mirror_loss,
    obs_layout,
    quadruped_symmetry,
    symmetry_augmentation,
    value_layout,
)
from morphsym.rl.train import contact_asymmetry


@pytest.fixture(scope="module")
def env_c2():
    return QuadrupedVelocityEnv(EnvConfig(num_envs=8, group="C2"), seed=1)


@pytest.fixture(scope="module")
def env_k4():
    return QuadrupedVelocityEnv(EnvConfig(num_envs=8, group="K4"), seed=2)


def _hand_mirror(joint_names, limb_names):
    """The sagittal mirror of the quadruped's obs written by hand from the names: L <-> R, abduction sign -1."""
    swap = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}
    jperm = [joint_names.index(swap[n[:2]] + n[2:]) for n in joint_names]
    jsign = [-1.0 if "_hip_" in n else 1.0 for n in joint_names]
    lperm = [limb_names.index(swap[n[:2]] + n[2:]) for n in limb_names]

    def joints(x):
        return x[:, jperm] * torch.tensor(jsign)

    def policy(o):
        return torch.cat([o[:, 0:3] * torch.tensor([1.0, -1, 1]),   # base linear velocity (vector)
                          o[:, 3:6] * torch.tensor([-1.0, 1, -1]),  # angular velocity (pseudo-vector)
                          o[:, 6:9] * torch.tensor([1.0, -1, 1]),   # projected gravity
                          o[:, 9:12] * torch.tensor([1.0, -1, -1]),  # command vx, vy, yaw rate
                          joints(o[:, 12:24]), joints(o[:, 24:36]), joints(o[:, 36:48])], dim=1)

    def critic(o):
        return torch.cat([policy(o[:, :48]), o[:, 48:52][:, lperm]], dim=1)

    return policy, critic, joints


def test_generated_augmentation_matches_hand_written(env_c2):
    sym = env_c2.symmetry
    aug = symmetry_augmentation(sym, env_c2.obs_layouts, env_c2.act_layout)
    hp, hc, hj = _hand_mirror(sym.joint_names, sym.limb_names)
    gen = torch.Generator().manual_seed(0)
    B = 5
    obs = TensorDict({"policy": torch.randn(B, 48, generator=gen), "critic": torch.randn(B, 52, generator=gen)},
                     batch_size=[B])
    act = torch.randn(B, 12, generator=gen)
    o2, a2 = aug(env=None, obs=obs, actions=act)  # rsl_rl's call
    assert o2.batch_size[0] == 2 * B and a2.shape == (2 * B, 12)
    torch.testing.assert_close(o2["policy"][:B], obs["policy"])  # slice 0 is the original batch
    torch.testing.assert_close(o2["policy"][B:], hp(obs["policy"]))
    torch.testing.assert_close(o2["critic"][B:], hc(obs["critic"]))
    torch.testing.assert_close(a2[B:], hj(act))
    o3, none = aug(env=None, obs=obs, actions=None)
    assert none is None and o3.batch_size[0] == 2 * B
    assert aug(env=None, obs=None, actions=act)[0] is None


def test_augmentation_stacks_k4_in_group_order(env_k4):
    lay = env_k4.obs_layouts["policy"]
    aug = symmetry_augmentation(env_k4.symmetry, env_k4.obs_layouts, env_k4.act_layout)
    x = torch.randn(3, 52)
    out = aug.observations(TensorDict({"critic": x, "policy": x[:, :48]}, batch_size=[3]))
    assert out.batch_size[0] == 12
    for k in range(4):
        expect = lay.apply(k, x[:, :48].numpy())
        np.testing.assert_allclose(out["policy"][3 * k:3 * k + 3].numpy(), expect, atol=1e-6)


def test_augmentation_rejects_bad_inputs(env_c2):
    aug = symmetry_augmentation(env_c2.symmetry, env_c2.obs_layouts, env_c2.act_layout)
    with pytest.raises(LayoutError, match="no layout"):
        aug.observations(TensorDict({"height": torch.zeros(2, 4)}, batch_size=[2]))
    with pytest.raises(LayoutError, match="last dimension 11"):
        aug.actions(torch.zeros(2, 11))
    with pytest.raises(LayoutError, match="identity"):
        symmetry_augmentation(env_c2.symmetry, env_c2.obs_layouts, env_c2.act_layout, elements=["g_s", "e"])
    with pytest.raises(LayoutError, match="another group"):
        symmetry_augmentation(quadruped_symmetry(), env_c2.obs_layouts, env_c2.act_layout)


def test_layout_sizes_and_errors():
    sym = quadruped_symmetry(["g_s"])
    act = action_layout(sym, "joint_targets", scale=0.5)
    lay = obs_layout(sym, [("base_lin_vel", 3), "velocity_command", ("joint_pos", 12), "last_actions", "clock",
                           "gait_phase", ("foot_contacts", 4), "height_scan"], action=act,
                     height_scan={"shape": (3, 5), "spacing": 0.1})
    assert lay.sizes == {"base_lin_vel": 3, "velocity_command": 3, "joint_pos": 12, "last_actions": 12,
                         "clock": 2, "gait_phase": 8, "foot_contacts": 4, "height_scan": 15}
    # clock invariant; gait phases permuted with the feet (FL <-> FR), values unchanged
    x = np.arange(lay.dim, dtype=float)
    y = lay.apply("g_s", x)
    s = lay.slices
    np.testing.assert_array_equal(y[s["clock"]], x[s["clock"]])
    np.testing.assert_array_equal(y[s["gait_phase"]], x[s["gait_phase"]].reshape(4, 2)[[1, 0, 3, 2]].ravel())
    cases = [(["base_speed"], "unknown observation term"), ([("joint_pos", 11)], "has size 12"),
             (["last_actions"], "needs the action layout"), (["height_scan"], "needs height_scan"),
             ([("joint_vel", 0)], "positive integer"), ("joint_vel", "list of names")]
    for terms, msg in cases:
        with pytest.raises(LayoutError, match=msg):
            obs_layout(sym, terms)
    with pytest.raises(LayoutError, match="default_pose has 3"):
        obs_layout(sym, ["joint_pos"], default_pose=[0, 0, 0])
    with pytest.raises(LayoutError, match="non-finite"):
        obs_layout(sym, ["joint_pos"], default_pose=[np.nan] * 12)
    with pytest.raises(LayoutError, match="not closed"):
        obs_layout(sym, ["foot_contacts"], feet=["FL_foot"])
    # a repeated foot was reported as "not closed under" an element; a string was split into letters
    feet = list(sym.limb_names)
    with pytest.raises(LayoutError, match="more than once"):
        obs_layout(sym, ["foot_contacts"], feet=feet + feet[:1])
    with pytest.raises(LayoutError, match="list of limb names"):
        obs_layout(sym, ["foot_contacts"], feet=feet[0])
    with pytest.raises(LayoutError, match="unknown action"):
        action_layout(sym, "joint_velocity")
    with pytest.raises(LayoutError, match="positive finite"):
        action_layout(sym, scale=0.0)


def test_fixed_base_robot_has_no_base_terms():
    from morphsym.robots import load_robot

    with pytest.raises(LayoutError, match="fixed-base"):
        obs_layout(load_robot("trifinger"), ["base_ang_vel"])


def test_command_ranges_must_be_symmetric():
    with pytest.raises(LayoutError, match="not mapped onto themselves by 'g_s'"):
        QuadrupedVelocityEnv(EnvConfig(num_envs=2, command_ranges=((0, 1), (0.0, 0.3), (-0.5, 0.5))))
    with pytest.raises(LayoutError, match="g_t"):  # forward-only commands are not front/back symmetric
        QuadrupedVelocityEnv(EnvConfig(num_envs=2, group="K4", command_ranges=((0, 1), (-0.2, 0.2), (-0.5, 0.5))))
    with pytest.raises(LayoutError, match="num_envs"):
        QuadrupedVelocityEnv(EnvConfig(num_envs=0))


@pytest.mark.parametrize("group", ["C2", "K4"])
def test_actor_equivariant_critic_invariant(group, env_c2, env_k4):
    env = env_c2 if group == "C2" else env_k4
    torch.manual_seed(0)
    lay = env.obs_layouts["critic"]
    actor = EquivariantActor(lay, env.act_layout, hidden_dims=(64, 64))
    critic = InvariantCritic(lay, hidden_dims=(64, 64))
    obs = torch.randn(32, lay.dim) + torch.as_tensor(lay.offset, dtype=torch.float32)
    ra = is_equivariant(actor, lay, env.act_layout, obs)
    rc = is_equivariant(critic, lay, value_layout(lay.group), obs)
    assert ra.ok and max(ra.max_error.values()) < 1e-5, ra.max_error
    assert rc.ok and max(rc.max_error.values()) < 1e-5, rc.max_error
    assert mirror_loss(actor, obs, lay, env.act_layout).item() < 1e-10
    # a plain MLP is not equivariant: the check must see it
    mlp = torch.nn.Sequential(torch.nn.Linear(lay.dim, 32), torch.nn.ELU(), torch.nn.Linear(32, 12))
    rm = is_equivariant(mlp, lay, env.act_layout, obs)
    assert not rm.ok and rm.symmetry_index > 1e-2
    assert mirror_loss(mlp, obs, lay, env.act_layout).item() > 1e-4


def test_contact_asymmetry_formula():
    perm = np.array([1, 0, 3, 2])
    c = np.zeros((10, 1, 4))
    c[:5, 0, 0] = 1  # FL on the ground half the time, FR never: |0.5 - 0| * 2 / (0.5 * 2) = 1
    assert contact_asymmetry(c, perm) == pytest.approx(1.0)
    c[:5, 0, 1] = 1  # FR mirrors FL
    assert contact_asymmetry(c, perm) == pytest.approx(0.0)
    c[:, 0, 2] = 1
    c[:5, 0, 3] = 1  # duty (0.5, 0.5, 1.0, 0.5): (0 + 0 + 0.5 + 0.5) / (1 + 1 + 1.5 + 1.5)
    assert contact_asymmetry(c, perm) == pytest.approx(0.2)
