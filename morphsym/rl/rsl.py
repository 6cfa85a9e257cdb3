"""rsl_rl adapters (needs ``pip install morphsym[rl]``: ``rsl-rl-lib`` >= 5.0, < 7; tested with 5.0.0, 5.5.2 and 6.1.0).

* :class:`EquivariantMLPModel`: an ``rsl_rl.models.MLPModel`` whose MLP is the equivariant actor (output
  dim = actions) or the invariant critic (output dim 1); built by rsl_rl as
  ``cls(obs, obs_groups, obs_set, output_dim, **cfg)`` (the signature of ``PPO.construct_algorithm``). It takes
  every keyword of rsl_rl's ``MLPModel``; ``as_jit()`` / ``as_onnx()`` give the plain modules that
  ``OnPolicyRunner.export_policy_to_jit`` / ``export_policy_to_onnx`` script and export.
* :class:`EquivariantNormalization`: rsl_rl's ``EmpiricalNormalization`` with statistics that keep
  z(g.x) = rho(g) z(x): the running mean is a fixed point of x -> rho(g)(x - x0) + x0, the variance is shared
  within each orbit of coordinates.
* :class:`OrbitGaussianDistribution`: rsl_rl's Gaussian with one std per action-coordinate orbit, so that
  pi(. | g.o) = g.pi(. | o) holds for the whole distribution, not only its mean.
* :func:`equivariant_model_cfgs`: the ``actor`` / ``critic`` config dicts of a PPO train config.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

from ..extras import missing_extra

try:
    from rsl_rl.env import VecEnv
    from rsl_rl.models import MLPModel
    from rsl_rl.modules import EmpiricalNormalization
    from rsl_rl.modules.distribution import GaussianDistribution
except ModuleNotFoundError as _exc:  # one line naming the [rl] extra, not a bare "No module named 'rsl_rl'"
    raise (missing_extra(_exc, "morphsym.rl.rsl", extra="rl") or _exc) from None

from ..observables import Field
from ..observables.standardize import coordinate_blocks
from ..reps import coordinate_orbits
from .env import QuadrupedVelocityEnv
from .layout import Layout, LayoutError, check_order, concat_layouts
from .models import EquivariantActor, InvariantCritic, action_orbits

__all__ = ["EquivariantMLPModel", "EquivariantNormalization", "OrbitGaussianDistribution", "POINTWISE_ACTIVATIONS",
           "equivariant_model_cfgs", "rsl_rl_version"]

VecEnv.register(QuadrupedVelocityEnv)  # it implements the VecEnv interface (duck-typed, no rsl_rl import there)

#: rsl_rl activation name -> the torch module rsl_rl builds for it (``resolve_nn_activation``); all act
#: coordinate-wise, so they commute with the permutations of the regular rep on the hidden layers
POINTWISE_ACTIVATIONS = {"elu": nn.ELU, "selu": nn.SELU, "relu": nn.ReLU, "crelu": nn.CELU, "lrelu": nn.LeakyReLU,
                         "tanh": nn.Tanh, "sigmoid": nn.Sigmoid, "softplus": nn.Softplus, "gelu": nn.GELU,
                         "swish": nn.SiLU, "mish": nn.Mish, "identity": nn.Identity}


def rsl_rl_version() -> str:
    from importlib.metadata import version

    return version("rsl-rl-lib")


class EquivariantNormalization(EmpiricalNormalization):
    """Running z = (x - mu) / (s + eps) with z(g.x) = rho(g) z(x), for a layout with a signed-permutation rep.

    Each batch contributes the statistics of its G-orbit {g.x}: mean mu = x0 + P(m - x0) (P = mean_g rho(g),
    the projection on the fixed points; x0 the layout's offset) and variance the orbit average of
    var_i + (m_i - mu_i)^2 (as :class:`~morphsym.observables.EquivariantStandardizer` fits them); batches are
    merged like ``EmpiricalNormalization`` (same buffers ``_mean``, ``_var``, ``_std``, ``count``, same
    ``eps``, ``until``, training-mode updates, multi-GPU reduction), and the merge keeps g.mu = mu and s
    constant on orbits. Before any update mu is the fixed point nearest 0 and s = 1.
    """

    def __init__(self, layout: Layout, eps: float = 1e-2, until: int | None = None):
        if not isinstance(layout, Layout):
            raise LayoutError(f"EquivariantNormalization needs a Layout, got {type(layout).__name__}")
        if not layout.rep.is_signed_perm:
            raise LayoutError("EquivariantNormalization needs a layout with a signed-permutation rep")
        super().__init__(layout.dim, eps=eps, until=until)
        labels = torch.as_tensor(coordinate_blocks(layout.rep), dtype=torch.int64)
        _, sign = coordinate_orbits(layout.rep)  # invariant vectors: v[i] = sign[i] v[root(i)], 0 on a conflict
        dtype = self._mean.dtype
        self.register_buffer("_orbit", labels, persistent=False)
        self.register_buffer("_orbit_size", torch.bincount(labels).to(dtype), persistent=False)
        self.register_buffer("_sign", torch.as_tensor(sign, dtype=dtype), persistent=False)
        self.register_buffer("_offset", torch.as_tensor(layout.offset, dtype=dtype), persistent=False)
        with torch.no_grad():
            self._mean.copy_(self.fixed_point(self._mean))

    @torch.jit.unused
    def orbit_mean(self, v: torch.Tensor) -> torch.Tensor:
        """v averaged over each coordinate orbit (last axis)."""
        total = torch.zeros(v.shape[:-1] + self._orbit_size.shape, dtype=v.dtype, device=v.device)
        return (total.index_add(-1, self._orbit, v) / self._orbit_size)[..., self._orbit]

    @torch.jit.unused
    def fixed_point(self, m: torch.Tensor) -> torch.Tensor:
        """x0 + P(m - x0): the fixed point of the affine action nearest m (P the orthogonal projection)."""
        return self._offset + self._sign * self.orbit_mean(self._sign * (m - self._offset))

    @torch.jit.unused
    def update(self, x: torch.Tensor) -> None:
        """Merge the G-orbit statistics of the batch x (B, d) into the running ones (training mode only)."""
        if not self.training or (self.until is not None and self.count >= self.until):
            return
        count_x = torch.full_like(self.count, x.shape[0])
        var_x = torch.var(x, dim=0, unbiased=False, keepdim=True)
        mean_x = torch.mean(x, dim=0, keepdim=True)
        if torch.distributed.is_initialized():  # global mean first, then the local variances around it
            local_mean_x = mean_x
            torch.distributed.all_reduce(count_x)
            mean_sum_x = mean_x * x.shape[0]
            torch.distributed.all_reduce(mean_sum_x)
            mean_x = mean_sum_x / count_x
            var_sum_x = x.shape[0] * (var_x + (local_mean_x - mean_x).square())
            torch.distributed.all_reduce(var_sum_x)
            var_x = var_sum_x / count_x
        mean_g = self.fixed_point(mean_x)
        var_g = self.orbit_mean(var_x + (mean_x - mean_g).square())
        self.count += count_x
        rate = count_x / self.count
        delta = mean_g - self._mean
        self._mean.copy_(self.fixed_point(self._mean + rate * delta))  # re-projected: no round-off drift
        self._var.copy_(self.orbit_mean(self._var + rate * (var_g - self._var + delta * (mean_g - self._mean))))
        self._std.copy_(torch.sqrt(self._var))


class OrbitGaussianDistribution(GaussianDistribution):
    """Diagonal Gaussian whose std is shared within each orbit of action coordinates (``orbits[i]``).

    ``std_range`` / ``learn_std`` (rsl_rl >= 5.x releases that have them) default to rsl_rl's defaults; given to an
    rsl_rl without them, they are refused.
    """

    def __init__(self, output_dim: int, orbits: Sequence[int], init_std: float = 1.0,
                 std_range: tuple[float, float] | None = None, std_type: str = "scalar", learn_std: bool | None = None):
        import inspect

        known = inspect.signature(GaussianDistribution.__init__).parameters
        extra = {k: v for k, v in (("std_range", std_range), ("learn_std", learn_std)) if v is not None}
        unknown = sorted(set(extra) - set(known))
        if unknown:
            raise LayoutError(f"rsl-rl-lib {rsl_rl_version()}'s GaussianDistribution has no {unknown}")
        super().__init__(output_dim, init_std=init_std, std_type=std_type, **extra)
        idx = torch.as_tensor(list(orbits), dtype=torch.int64)
        if idx.shape != (output_dim,) or idx.min() < 0:
            raise LayoutError(f"orbits must give one non-negative orbit index per action ({output_dim}), "
                              f"got {list(orbits)}")
        n = int(idx.max()) + 1
        grad = True if learn_std is None else bool(learn_std)
        self.register_buffer("orbit_index", idx, persistent=False)
        if std_type == "scalar":
            self.std_param = nn.Parameter(init_std * torch.ones(n), requires_grad=grad)
        else:
            self.log_std_param = nn.Parameter(torch.log(init_std * torch.ones(n)), requires_grad=grad)

    def update(self, mlp_output: torch.Tensor) -> None:
        clamp = hasattr(self, "std_range")  # rsl_rl 5.0 does not clamp the std
        if self.std_type == "scalar":
            std = self.std_param.clamp(*self.std_range) if clamp else self.std_param
        else:
            std = torch.exp(self.log_std_param.clamp(*self.log_std_range) if clamp else self.log_std_param)
        self._distribution = Normal(mlp_output, std[self.orbit_index].expand_as(mlp_output))


def _linear_layout(layout: Layout) -> Layout:
    """The same terms without offsets: the layout of z = (x - mu) / s, which transforms linearly."""
    fields = [Field(t, layout.spec.field_reps[t]) for t in layout.terms]
    return Layout(fields, layout.group, layout.robot_name, layout.kind)


def _activation(name) -> nn.Module:
    """rsl_rl's module for an activation name, refused unless it acts coordinate-wise (else not equivariant)."""
    key = name.lower() if isinstance(name, str) else None
    if key not in POINTWISE_ACTIVATIONS:
        raise LayoutError(f"EquivariantMLPModel: activation {name!r} is not one of rsl_rl's pointwise activations "
                          f"{sorted(POINTWISE_ACTIVATIONS)}; a non-pointwise activation breaks equivariance")
    return POINTWISE_ACTIVATIONS[key]()


def _hidden(hidden_dims, in_dim: int) -> list[int]:
    """hidden_dims with rsl_rl's -1 (the input dimension) resolved."""
    if isinstance(hidden_dims, (str, bytes)) or not isinstance(hidden_dims, Sequence):
        raise LayoutError(f"hidden_dims must be a list of layer widths, got {hidden_dims!r}")
    return [in_dim if h == -1 else h for h in hidden_dims]


def _orbit_gaussian_kwargs(distribution_cfg, act_layout: Layout) -> dict | None:
    """The OrbitGaussianDistribution keywords of a distribution_cfg (Gaussian policies only)."""
    if distribution_cfg is None:
        return None
    from rsl_rl.utils import resolve_callable

    dist = dict(distribution_cfg)
    name = dist.pop("class_name", "GaussianDistribution")
    try:
        cls = resolve_callable(name)
    except (ImportError, AttributeError, ValueError, TypeError) as exc:
        raise LayoutError(f"EquivariantMLPModel: cannot resolve distribution {name!r}: {exc}") from None
    if cls not in (GaussianDistribution, OrbitGaussianDistribution):
        raise LayoutError(f"EquivariantMLPModel supports GaussianDistribution policies only (one std per action "
                          f"orbit), got distribution {name!r}")
    tied = action_orbits(act_layout)
    if "orbits" in dist:  # a coarser tying (unions of orbits) keeps equivariance; a finer one does not
        given = np.asarray(dist["orbits"])
        if given.shape != tied.shape or any(np.unique(given[tied == k]).size != 1 for k in np.unique(tied)):
            raise LayoutError(f"distribution orbits {np.asarray(dist['orbits']).tolist()} split an orbit of "
                              f"action coordinates {tied.tolist()}: the std must be equal within each orbit")
    else:
        dist["orbits"] = tied.tolist()
    return dist


def model_obs_layout(groups: Sequence[str], obs_layouts: Mapping[str, Layout], obs_dim: int,
                     out_layout: Layout | None, joint_order=None, feet_order=None, what: str = "this model") -> Layout:
    """The concatenated layout of a model's observation groups: every group has a layout, built in the simulator's
    joint / foot order when one is given (as is ``out_layout``), and their dims add up to ``obs_dim``."""
    if not isinstance(obs_layouts, Mapping):
        raise LayoutError(f"obs_layouts must map observation groups to Layouts, got {type(obs_layouts).__name__}")
    missing = [g for g in groups if g not in obs_layouts]
    if missing:
        raise LayoutError(f"observation groups {missing} of {what} have no layout")
    for g in groups:
        check_order(obs_layouts[g], joint_order, feet_order, f"the layout of observation group {g!r}")
    if out_layout is not None:
        check_order(out_layout, joint_order, None, "the action layout")
    layout = concat_layouts([obs_layouts[g] for g in groups], list(groups))
    if layout.dim != obs_dim:
        raise LayoutError(f"layouts of {list(groups)} have dim {layout.dim}, the observations have {obs_dim}")
    return layout


class EquivariantMLPModel(MLPModel):
    """rsl_rl model with a G-equivariant actor network (output_dim = actions) or invariant critic (output 1).

    The keywords of rsl_rl's ``MLPModel`` keep their meaning: ``hidden_dims`` (one width per hidden layer, each a
    multiple of |G|; -1 is the input dim), ``activation`` (any of rsl_rl's, all pointwise), ``obs_normalization`` (an
    :class:`EquivariantNormalization`; the network then sees z, which transforms linearly),
    ``distribution_cfg`` (a Gaussian, its std tied per action orbit); ``network_cfg`` other than None (an
    arbitrary network, not equivariant) is refused. ``obs_layouts``: observation group -> Layout (the groups
    this model reads are concatenated in ``obs_groups[obs_set]`` order); ``act_layout``: the action Layout
    (needed by the actor).
    """

    def __init__(self, obs, obs_groups: dict, obs_set: str, output_dim: int,
                 hidden_dims: Sequence[int] = (256, 256, 256), activation: str = "elu", obs_normalization: bool = False,
                 network_cfg: dict | None = None, distribution_cfg: dict | None = None, *,
                 obs_layouts: Mapping[str, Layout], act_layout: Layout | None = None,
                 joint_order: Sequence[str] | None = None, feet_order: Sequence[str] | None = None):
        if network_cfg is not None:
            raise LayoutError(f"EquivariantMLPModel: network_cfg {network_cfg!r} asks for another network, which is "
                              "not G-equivariant; the equivariant network is set by hidden_dims and activation")
        act = _activation(activation)
        actor = output_dim != 1 or obs_set == "actor"
        out_layout: Layout | None = None  # the action layout of an actor, None for a critic
        dist = None
        if actor:
            if not isinstance(act_layout, Layout):
                raise LayoutError(f"the {obs_set!r} model (output dim {output_dim}) needs act_layout= (the action "
                                  "Layout)")
            if output_dim != act_layout.dim:
                raise LayoutError(f"output_dim {output_dim} is neither the action dim {act_layout.dim} nor 1 (value)")
            out_layout = act_layout
            dist = _orbit_gaussian_kwargs(distribution_cfg, act_layout)
        if distribution_cfg is not None and not actor:
            raise LayoutError("a distribution_cfg needs the actor (the action layout and output dim); the critic "
                              "outputs one value")
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims=[1], activation="elu",
                         obs_normalization=False, distribution_cfg=None)
        layout = model_obs_layout(list(self.obs_groups), obs_layouts, self.obs_dim, out_layout, joint_order,
                                  feet_order, f"set {obs_set!r}")
        self.obs_layout = layout
        self.obs_normalization = bool(obs_normalization)
        if self.obs_normalization:
            self.obs_normalizer = EquivariantNormalization(layout)
            layout = _linear_layout(layout)
        hidden = _hidden(hidden_dims, layout.dim)
        self.mlp: EquivariantActor | InvariantCritic
        if out_layout is not None:
            self.mlp = EquivariantActor(layout, out_layout, hidden, "identity")
        else:
            self.mlp = InvariantCritic(layout, hidden, "identity")
        emlp = self.mlp.net  # built with identity activations, now rsl_rl's module (the same function as MLPModel's)
        emlp.net = nn.Sequential(*[type(act)() if isinstance(m, nn.Identity) else m for m in emlp.net])
        emlp.activation_name = str(activation).lower()
        if dist is not None:
            self.distribution = OrbitGaussianDistribution(output_dim, **dist)
            self.distribution.init_mlp_weights(self.mlp)

    def as_jit(self) -> nn.Module:
        """The deterministic policy as plain torch modules (dense weights, rsl_rl's normalizer) for torch.jit.script."""
        return _JitPolicy(self)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        """The deterministic policy as plain torch modules for torch.onnx.export (input ``obs``, output ``actions``;
        ``verbose`` is the argument rsl_rl 5.0 passes)."""
        return _OnnxPolicy(self)


class _DenseHead(nn.Module):
    """net(x - c_obs) + c_act with the EMLP expanded into nn.Linear layers (the actor's / critic's forward)."""

    def __init__(self, mlp: EquivariantActor | InvariantCritic):
        from ..nn.export import to_dense

        super().__init__()
        self.net = to_dense(mlp.net)
        self.register_buffer("obs_offset", mlp.obs_offset.detach().clone())
        out = getattr(mlp, "act_offset", None)
        self.register_buffer("act_offset", torch.zeros(1) if out is None else out.detach().clone())
        self.obs_offset: torch.Tensor
        self.act_offset: torch.Tensor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x - self.obs_offset) + self.act_offset


class _JitPolicy(nn.Module):
    """normalizer -> dense network -> deterministic output, as rsl_rl's exported MLPModel (checked equal)."""

    def __init__(self, model: EquivariantMLPModel):
        super().__init__()
        norm = model.obs_normalizer
        if isinstance(norm, EmpiricalNormalization):
            plain = EmpiricalNormalization(model.obs_dim, eps=norm.eps, until=norm.until)
            plain.load_state_dict(norm.state_dict())
            norm = plain.to(norm._mean.device)
        self.obs_normalizer = norm
        self.mlp = _DenseHead(model.mlp)
        dist = model.distribution
        self.deterministic_output = nn.Identity() if dist is None else dist.as_deterministic_output_module()
        self._check_against(model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.deterministic_output(self.mlp(self.obs_normalizer(x)))

    @torch.jit.export
    def reset(self) -> None:
        """No recurrent state (rsl_rl's exported models offer reset())."""
        pass

    def _check_against(self, model: EquivariantMLPModel) -> None:
        """Refuse an export whose outputs differ from the model's (a forward the copy does not reproduce)."""
        from ..nn.export import ExportError

        p = next(model.parameters())
        x0 = model.obs_layout.offset + np.random.default_rng(0).standard_normal((4, model.obs_dim))
        x = torch.as_tensor(x0, dtype=p.dtype, device=p.device)
        with torch.no_grad():
            want = model.mlp(model.obs_normalizer(x))
            want = want if model.distribution is None else model.distribution.deterministic_output(want)
            err = float((self(x) - want).abs().max())
        if not err <= 1e-5 * max(1.0, float(want.abs().max())):
            raise ExportError(f"exported policy differs from the model by {err:.2e}")


class _OnnxPolicy(_JitPolicy):
    """The exported policy with the attributes rsl_rl's ONNX export reads."""

    is_recurrent: bool = False

    def __init__(self, model: EquivariantMLPModel):
        super().__init__(model)
        self.input_size = model.obs_dim

    def get_dummy_inputs(self) -> tuple[torch.Tensor]:
        return (torch.zeros(1, self.input_size),)

    @property
    def input_names(self) -> list[str]:
        return ["obs"]

    @property
    def output_names(self) -> list[str]:
        return ["actions"]


def actor_critic_cfgs(common: dict, init_std: float, joint_order=None, feet_order=None) -> tuple[dict, dict]:
    """``(actor_cfg, critic_cfg)`` from the keys both share: the actor adds a Gaussian distribution of
    ``init_std``; the simulator's ``joint_order`` / ``feet_order``, when given, go to both."""
    common = dict(common)
    if joint_order is not None:
        common["joint_order"] = list(joint_order)
    if feet_order is not None:
        common["feet_order"] = list(feet_order)
    actor = dict(common, distribution_cfg={"class_name": "GaussianDistribution", "init_std": init_std})
    return actor, dict(common)


def equivariant_model_cfgs(obs_layouts: Mapping[str, Layout], act_layout: Layout, hidden_dims=(128, 128),
                           activation: str = "elu", init_std: float = 1.0, obs_normalization: bool = False, *,
                           joint_order: Sequence[str] | None = None,
                           feet_order: Sequence[str] | None = None) -> tuple[dict, dict]:
    """``(actor_cfg, critic_cfg)`` for rsl_rl's train config (``cfg["actor"]``, ``cfg["critic"]``); ``joint_order`` /
    ``feet_order`` (the simulator's) are checked against the layouts when rsl_rl builds the models."""
    common = {"class_name": EquivariantMLPModel, "obs_layouts": dict(obs_layouts), "act_layout": act_layout,
              "hidden_dims": list(hidden_dims), "activation": activation, "obs_normalization": obs_normalization}
    return actor_critic_cfgs(common, init_std, joint_order, feet_order)
