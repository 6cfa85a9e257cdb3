"""rsl_rl adapters (needs ``pip install morphsym[rl]``: ``rsl-rl-lib`` >= 5.0, tested with 5.5.2).

* :class:`EquivariantMLPModel`: an ``rsl_rl.models.MLPModel`` whose MLP is the equivariant actor (output
  dim = actions) or the invariant critic (output dim 1); built by rsl_rl as
  ``cls(obs, obs_groups, obs_set, output_dim, **cfg)`` (the signature of ``PPO.construct_algorithm``).
* :class:`OrbitGaussianDistribution`: rsl_rl's Gaussian with one std per action-coordinate orbit, so that
  pi(. | g.o) = g.pi(. | o) holds for the whole distribution, not only its mean.
* :func:`equivariant_model_cfgs`: the ``actor`` / ``critic`` config dicts of a PPO train config.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import nn
from torch.distributions import Normal

from ..extras import missing_extra

try:
    from rsl_rl.env import VecEnv
    from rsl_rl.models import MLPModel
    from rsl_rl.modules.distribution import GaussianDistribution
except ModuleNotFoundError as _exc:  # one line naming the [rl] extra, not a bare "No module named 'rsl_rl'"
    raise (missing_extra(_exc, "morphsym.rl.rsl", extra="rl") or _exc) from None

from .env import QuadrupedVelocityEnv
from .layout import Layout, LayoutError, concat_layouts
from .models import EquivariantActor, InvariantCritic, action_orbits

__all__ = ["EquivariantMLPModel", "OrbitGaussianDistribution", "equivariant_model_cfgs", "rsl_rl_version"]

VecEnv.register(QuadrupedVelocityEnv)  # it implements the VecEnv interface (duck-typed, no rsl_rl import there)


def rsl_rl_version() -> str:
    from importlib.metadata import version

    return version("rsl-rl-lib")


class OrbitGaussianDistribution(GaussianDistribution):
    """Diagonal Gaussian whose std is shared within each orbit of action coordinates (``orbits[i]``)."""

    def __init__(self, output_dim: int, orbits: Sequence[int], init_std: float = 1.0,
                 std_range: tuple[float, float] = (1e-6, 1e6), std_type: str = "scalar", learn_std: bool = True):
        super().__init__(output_dim, init_std=init_std, std_range=std_range, std_type=std_type, learn_std=learn_std)
        idx = torch.as_tensor(list(orbits), dtype=torch.int64)
        if idx.shape != (output_dim,) or idx.min() < 0:
            raise LayoutError(f"orbits must give one non-negative orbit index per action ({output_dim}), "
                              f"got {list(orbits)}")
        n = int(idx.max()) + 1
        self.register_buffer("orbit_index", idx, persistent=False)
        if std_type == "scalar":
            self.std_param = nn.Parameter(init_std * torch.ones(n), requires_grad=learn_std)
        else:
            self.log_std_param = nn.Parameter(torch.log(init_std * torch.ones(n)), requires_grad=learn_std)

    def update(self, mlp_output: torch.Tensor) -> None:
        if self.std_type == "scalar":
            std = self.std_param.clamp(self.std_range[0], self.std_range[1])[self.orbit_index]
        else:
            std = torch.exp(self.log_std_param.clamp(self.log_std_range[0], self.log_std_range[1]))[self.orbit_index]
        self._distribution = Normal(mlp_output, std.expand_as(mlp_output))


class EquivariantMLPModel(MLPModel):
    """rsl_rl model with a G-equivariant actor network (output_dim = actions) or invariant critic (output 1).

    ``obs_layouts``: observation group -> Layout (the groups this model reads are concatenated in
    ``obs_groups[obs_set]`` order); ``act_layout``: the action Layout. Observation normalization is refused
    (a per-coordinate running mean/std is not equivariant).
    """

    def __init__(self, obs, obs_groups: dict, obs_set: str, output_dim: int, *, obs_layouts: Mapping[str, Layout],
                 act_layout: Layout, hidden_dims: Sequence[int] = (128, 128), activation: str = "elu",
                 obs_normalization: bool = False, distribution_cfg: dict | None = None):
        if obs_normalization:
            raise LayoutError("EquivariantMLPModel: obs_normalization breaks equivariance (per-coordinate "
                              "statistics); scale the observation terms in the environment instead")
        dist = None
        if distribution_cfg is not None:
            dist = dict(distribution_cfg)
            name = dist.pop("class_name", "GaussianDistribution")
            if name not in ("GaussianDistribution", OrbitGaussianDistribution, GaussianDistribution,
                            "OrbitGaussianDistribution"):
                raise LayoutError(f"EquivariantMLPModel supports Gaussian policies only, got {name!r}")
            dist.pop("orbits", None)
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims=[1], activation=activation,
                         obs_normalization=False, distribution_cfg=None)
        groups = list(self.obs_groups)
        missing = [g for g in groups if g not in obs_layouts]
        if missing:
            raise LayoutError(f"observation groups {missing} of set {obs_set!r} have no layout")
        layout = concat_layouts([obs_layouts[g] for g in groups], groups)
        if layout.dim != self.obs_dim:
            raise LayoutError(f"layouts of {groups} have dim {layout.dim}, the observations have {self.obs_dim}")
        self.obs_layout = layout
        if output_dim == act_layout.dim and obs_set != "critic":
            self.mlp = EquivariantActor(layout, act_layout, hidden_dims, activation)
        elif output_dim == 1:
            self.mlp = InvariantCritic(layout, hidden_dims, activation)
        else:
            raise LayoutError(f"output_dim {output_dim} is neither the action dim {act_layout.dim} nor 1 (value)")
        if dist is not None:
            self.distribution = OrbitGaussianDistribution(output_dim, action_orbits(act_layout).tolist(), **dist)


def equivariant_model_cfgs(obs_layouts: Mapping[str, Layout], act_layout: Layout, hidden_dims=(128, 128),
                           activation: str = "elu", init_std: float = 1.0) -> tuple[dict, dict]:
    """``(actor_cfg, critic_cfg)`` for rsl_rl's train config (``cfg["actor"]``, ``cfg["critic"]``)."""
    common = {"class_name": EquivariantMLPModel, "obs_layouts": dict(obs_layouts), "act_layout": act_layout,
              "hidden_dims": list(hidden_dims), "activation": activation}
    actor = dict(common, distribution_cfg={"class_name": "GaussianDistribution", "init_std": init_std})
    return actor, dict(common)
