"""PPO (rsl_rl) on the quadruped task: plain, symmetry-augmented, mirror loss, equivariant actor-critic, and the
recurrent ones: GRU (rsl_rl's RNNModel), GRU + sequence mirror loss, equivariant GRU (EquivariantRNNModel).

``train_run(method, seed, budget)`` builds rsl_rl's PPO through ``PPO.construct_algorithm`` (the path
``OnPolicyRunner`` takes) and runs its act / process_env_step / compute_returns / update cycle, recording
the mean return of the episodes finished in each iteration. ``evaluate_policy`` rolls the deterministic policy
out and measures the return, episode length and the symmetry index of the gait: mean_g ||pi(g.o) - g.pi(o)|| /
||pi(o)|| on the visited observations (a recurrent policy: on the visited observation sequences, from the zero
state, with the resets on done) and the left/right asymmetry of the feet's duty factors. ``Budget(blind=True)``
drops ``base_lin_vel`` from the policy's observations (the critic keeps it).
"""

from __future__ import annotations

import contextlib
import io
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from .augmentation import is_equivariant, symmetry_augmentation
from .env import EnvConfig, QuadrupedVelocityEnv
from .layout import LayoutError
from .models import parameter_count

__all__ = ["METHODS", "Budget", "build_train_cfg", "train_run", "evaluate_policy", "contact_asymmetry"]

#: method -> what changes from plain PPO
METHODS = {
    "plain": "PPO with MLP actor-critic",
    "aug": "PPO + symmetry data augmentation (rsl_rl use_data_augmentation)",
    "mirror": "PPO + mirror loss (rsl_rl use_mirror_loss)",
    "equivariant": "PPO with the equivariant actor / invariant critic (EMLP)",
    "gru": "PPO with GRU actor-critic (rsl_rl RNNModel)",
    "gru-mirror": "PPO with GRU actor-critic + sequence mirror loss (rsl_rl refuses symmetry_cfg for recurrent models)",
    "equivariant-gru": "PPO with the equivariant GRU actor / invariant GRU critic (EquivariantRNNModel)",
}
RECURRENT = ("gru", "gru-mirror", "equivariant-gru")


@dataclass
class Budget:
    iterations: int = 300
    num_envs: int = 64
    steps_per_env: int = 24
    hidden: int = 128
    layers: int = 2
    mirror_coeff: float = 1.0
    eval_envs: int = 32
    eval_steps: int = 500
    group: str = "C2"
    blind: bool = False

    def validate(self) -> None:
        for k in ("iterations", "num_envs", "steps_per_env", "hidden", "layers", "eval_envs", "eval_steps"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise LayoutError(f"budget {k} must be a positive integer, got {v!r}")
        if not np.isfinite(self.mirror_coeff) or self.mirror_coeff < 0:
            raise LayoutError(f"mirror_coeff must be finite and >= 0, got {self.mirror_coeff!r}")
        if not isinstance(self.blind, bool):
            raise LayoutError(f"blind must be True or False, got {self.blind!r}")

    def env_config(self, num_envs: int) -> EnvConfig:
        return EnvConfig(num_envs=num_envs, group=self.group, blind=self.blind)


def build_train_cfg(method: str, env: QuadrupedVelocityEnv, budget: Budget) -> dict:
    """rsl_rl's train config (``algorithm``, ``actor``, ``critic``, ``obs_groups``, ...) of one method."""
    if method not in METHODS:
        raise LayoutError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    hidden = [budget.hidden] * budget.layers
    algorithm = {"class_name": "PPO", "num_learning_epochs": 5, "num_mini_batches": 4, "clip_param": 0.2,
                 "gamma": 0.99, "lam": 0.95, "value_loss_coef": 1.0, "entropy_coef": 0.01, "learning_rate": 1e-3,
                 "max_grad_norm": 1.0, "schedule": "adaptive", "desired_kl": 0.01}
    if method in ("aug", "mirror"):
        algorithm["symmetry_cfg"] = {
            "data_augmentation_func": symmetry_augmentation(env.symmetry, env.obs_layouts, env.act_layout),
            "use_data_augmentation": method == "aug", "use_mirror_loss": method == "mirror",
            "mirror_loss_coeff": budget.mirror_coeff if method == "mirror" else 0.0}
    head = [budget.hidden] * max(1, budget.layers - 1)  # recurrent: GRU(hidden) then an MLP head
    if method == "equivariant":
        from .rsl import equivariant_model_cfgs

        actor, critic = equivariant_model_cfgs(env.obs_layouts, env.act_layout, hidden, "elu", init_std=1.0)
    elif method == "equivariant-gru":
        from .rsl_recurrent import equivariant_rnn_model_cfgs

        actor, critic = equivariant_rnn_model_cfgs(env.obs_layouts, env.act_layout, head, "gru", budget.hidden,
                                                   init_std=1.0)
    elif method in RECURRENT:
        rnn = {"class_name": "RNNModel", "hidden_dims": head, "activation": "elu", "obs_normalization": False,
               "rnn_type": "gru", "rnn_hidden_dim": budget.hidden, "rnn_num_layers": 1}
        actor = dict(rnn, distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0})
        critic = dict(rnn)
    else:
        actor = {"class_name": "MLPModel", "hidden_dims": hidden, "activation": "elu", "obs_normalization": False,
                 "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0}}
        critic = {"class_name": "MLPModel", "hidden_dims": hidden, "activation": "elu", "obs_normalization": False}
    return {"algorithm": algorithm, "actor": actor, "critic": critic,
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "num_steps_per_env": budget.steps_per_env, "multi_gpu": None}


def train_run(method: str, seed: int, budget: Budget, device: str = "cpu", progress=None) -> dict:
    """Train one (method, seed); returns ``{"alg", "env", "curve", "wall_s", ...}``."""
    from rsl_rl.algorithms import PPO

    from . import rsl  # noqa: F401  (registers the env as an rsl_rl VecEnv)

    budget.validate()
    torch.manual_seed(seed)
    np.random.seed(seed)
    env = QuadrupedVelocityEnv(budget.env_config(budget.num_envs), device=device, seed=seed)
    cfg = build_train_cfg(method, env, budget)
    obs = env.get_observations()
    with contextlib.redirect_stdout(io.StringIO()):  # construct_algorithm prints the models
        alg = PPO.construct_algorithm(obs, env, cfg, str(device))
    if method == "gru-mirror":  # rsl_rl's symmetry_cfg is refused for recurrent models
        from .rsl_recurrent import attach_recurrent_mirror_loss

        attach_recurrent_mirror_loss(alg, env.obs_layouts, env.act_layout, budget.mirror_coeff)
    alg.train_mode()
    curve = []
    t0 = time.perf_counter()
    for it in range(budget.iterations):
        with torch.inference_mode():
            for _ in range(budget.steps_per_env):
                actions = alg.act(obs)
                obs, rewards, dones, extras = env.step(actions)
                alg.process_env_step(obs, rewards, dones, extras)
            alg.compute_returns(obs)
        out = alg.update()
        losses = out[0] if isinstance(out, tuple) else out  # rsl_rl 6 returns (losses, stats)
        eps = env.pop_episodes()
        curve.append({"iteration": it, "env_steps": (it + 1) * budget.num_envs * budget.steps_per_env,
                      "episodes": len(eps), "mean_return": float(np.mean([e[0] for e in eps])) if eps else np.nan,
                      "mean_length": float(np.mean([e[1] for e in eps])) if eps else np.nan,
                      "wall_s": time.perf_counter() - t0, **{f"loss_{k}": float(v) for k, v in losses.items()}})
        if progress is not None:
            progress(it, curve[-1])
    alg.eval_mode()
    return {"alg": alg, "env": env, "curve": curve, "wall_s": time.perf_counter() - t0,
            "actor_params": parameter_count(alg.actor), "critic_params": parameter_count(alg.critic)}


def contact_asymmetry(contacts: np.ndarray, limb_perm: np.ndarray) -> float:
    """Left/right asymmetry of the feet's duty factors: sum_k |d_k - d_pi(k)| / sum_k (d_k + d_pi(k)).

    ``contacts`` (T, N, L) 0/1; ``limb_perm`` the sagittal reflection's permutation of the feet. 0 for a
    symmetric gait (each foot as long on the ground as its mirror foot), up to 1.
    """
    duty = contacts.reshape(-1, contacts.shape[-1]).mean(axis=0)
    num = np.abs(duty - duty[limb_perm]).sum()
    den = (duty + duty[limb_perm]).sum()
    return float(num / den) if den > 0 else 0.0


@torch.no_grad()
def evaluate_policy(alg, budget: Budget, seed: int, device: str = "cpu", record: int = 0) -> dict:
    """Deterministic rollouts on fresh environments: return, length, symmetry index, contact asymmetry.

    With ``record`` > 0 also returns the first ``record`` steps of environment 0 (snapshots) for figures.
    """
    env = QuadrupedVelocityEnv(budget.env_config(budget.eval_envs), device=device, seed=10_000 + seed)
    actor = alg.get_policy() if hasattr(alg, "get_policy") else alg.actor
    actor.reset()  # a recurrent policy starts each evaluation episode from the zero state
    obs = env.get_observations()
    done_once = np.zeros(env.num_envs, bool)
    ret = np.zeros(env.num_envs)
    length = np.zeros(env.num_envs)
    contacts, visited, visited_dones, frames = [], [], [], []
    for t in range(budget.eval_steps):
        visited.append(obs["policy"][: min(8, env.num_envs)].clone())
        actions = actor(obs)
        if t < record:
            frames.append(env.snapshot())
        obs, rew, dones, _ = env.step(actions)
        actor.reset(dones)
        visited_dones.append(dones[: min(8, env.num_envs)].clone())
        alive = ~done_once
        ret[alive] += rew.cpu().numpy()[alive]
        length[alive] += 1
        contacts.append(env.contacts[alive] if alive.any() else np.zeros((0, env.contacts.shape[1])))
        done_once |= dones.cpu().numpy()
        if done_once.all():
            break
    sag = env.symmetry.group.index("g_s")
    perm = env.symmetry.rep_limbs.perms[sag]
    c = np.concatenate(contacts, axis=0) if contacts else np.zeros((0, len(perm)))
    if getattr(actor, "is_recurrent", False):
        obs_v = torch.cat(visited)
        policy = _sequence_policy(actor, torch.stack(visited_dones))
    else:
        obs_v = torch.cat(visited)[:: max(1, len(visited) // 64)]
        policy = lambda o: actor.mlp(actor.get_latent({"policy": o}))  # noqa: E731  (the deterministic mean)
    rep = is_equivariant(policy, env.obs_layouts["policy"], env.act_layout, obs_v)
    actor.reset()
    return {"return": float(ret.mean()), "episode_length": float(length.mean()),
            "symmetry_index": rep.symmetry_index, "contact_asymmetry": contact_asymmetry(c[None], perm),
            "frames": frames, "env": env}


def _sequence_policy(actor, dones: torch.Tensor):
    """rows (k T B, d) of k stacked copies of a (T, B) observation sequence -> the actor's deterministic outputs,
    each copy rolled out step by step from the zero state with the recorded resets ``dones`` (T, B)."""
    T, B = dones.shape

    def run(rows: torch.Tensor) -> torch.Tensor:
        k = rows.shape[0] // (T * B)
        seq = rows.reshape(k, T, B, -1).transpose(0, 1).reshape(T, k * B, -1)
        actor.reset()
        out = []
        for t in range(T):
            out.append(actor({"policy": seq[t]}))
            actor.reset(dones[t].repeat(k))
        actor.reset()
        y = torch.stack(out)
        return y.reshape(T, k, B, -1).transpose(0, 1).reshape(k * T * B, -1)
    return run


def budget_dict(budget: Budget) -> dict:
    """The budget's fields (run-file key); ``blind`` only when set, so that earlier run files keep their hash."""
    d = asdict(budget)
    if not d["blind"]:
        d.pop("blind")
    return d
