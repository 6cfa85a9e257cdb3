"""Symmetry functions for PPO: rsl_rl's ``data_augmentation_func``, a mirror loss, and an equivariance check.

rsl_rl (``rsl-rl-lib`` 5.x/6.x, ``rsl_rl.extensions.symmetry.Symmetry``) calls
``data_augmentation_func(env=env, obs=obs, actions=actions)`` with ``obs`` a TensorDict of observation groups
(batch size [B]) or None and ``actions`` a (B, na) tensor or None, and expects ``(obs_aug, actions_aug)``
stacked element-major: ``[x; g_1 x; ...; g_{|G|-1} x]`` of batch |G| B (None where the input was None). Each
group tensor is augmented with one gather (``morphsym.observables.augment`` with one element per block).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch

from ..observables import augment
from .layout import Layout, LayoutError, action_layout, check_order, in_order, obs_layout

__all__ = ["SymmetryAugmentation", "symmetry_augmentation", "mirror_loss", "EquivarianceReport", "is_equivariant",
           "stack_orbit"]


def stack_orbit(x: torch.Tensor, layout: Layout, elements: torch.Tensor | np.ndarray) -> torch.Tensor:
    """``[g_0 x; g_1 x; ...]`` (len(elements) B, dim) for x (B, dim): one gather over a broadcast view.

    Args:
        x: the batch (B, layout.dim), any device.
        layout: the layout x is in.
        elements: the element indices to stack.

    Returns:
        The element-major stack (len(elements) B, layout.dim).
    """
    if not isinstance(x, torch.Tensor) or x.dim() != 2:
        raise LayoutError(f"expected a (batch, dim) tensor, got {type(x).__name__} of shape "
                          f"{getattr(x, 'shape', None)}")
    if x.shape[-1] != layout.dim:
        raise LayoutError(f"tensor has last dimension {x.shape[-1]}, the {layout.kind} layout has dim {layout.dim}")
    n = len(elements)
    idx = torch.as_tensor(np.asarray(elements), dtype=torch.int64)
    y = augment(x.unsqueeze(0).expand(n, *x.shape), layout.spec, idx)
    return y.reshape(n * x.shape[0], x.shape[1]).to(x.device)


class SymmetryAugmentation:
    """The callable rsl_rl takes as ``symmetry_cfg["data_augmentation_func"]``.

    Args:
        obs_layouts: observation group name -> Layout (e.g. ``{"policy": L, "critic": Lc}``).
        act_layout: the action Layout.
        elements: group element indices to stack, identity first (default all of G).

    Shape:
        called with ``obs`` (a TensorDict of groups with batch size [B], or one (B, dim) tensor) and ``actions``
        (B, na); returns both stacked element-major, batch len(elements) B.
    """

    def __init__(self, obs_layouts: Mapping[str, Layout], act_layout: Layout, elements=None):
        if not obs_layouts:
            raise LayoutError("symmetry_augmentation needs at least one observation layout")
        G = act_layout.group
        for name, lay in obs_layouts.items():
            if not isinstance(lay, Layout):
                raise LayoutError(f"observation group {name!r}: expected a Layout, got {type(lay).__name__}")
            if lay.group is not G:
                raise LayoutError(f"observation group {name!r} has a layout of another group object than the actions")
        if elements is None:
            elements = list(range(len(G)))
        else:
            elements = [G.index(e) for e in elements]
        if not elements or elements[0] != 0:
            raise LayoutError("the stacked elements must start with the identity (rsl_rl keeps slice 0 as the "
                              "original batch)")
        if len(set(elements)) != len(elements):
            raise LayoutError(f"repeated group elements in {elements}")
        self.obs_layouts = dict(obs_layouts)
        self.act_layout = act_layout
        self.group = G
        self.elements = np.asarray(elements, dtype=np.int64)
        self.element_names = [G.names[a] for a in elements]

    @property
    def num_aug(self) -> int:
        """Copies per sample (|G| by default), the factor rsl_rl divides the batch size by."""
        return len(self.elements)

    def __deepcopy__(self, memo):
        return self

    def observations(self, obs):
        """Augment a TensorDict (every group must have a layout) or a plain tensor of the single group."""
        if isinstance(obs, torch.Tensor):
            if len(self.obs_layouts) != 1:
                raise LayoutError(f"a plain tensor is ambiguous with observation groups {list(self.obs_layouts)}")
            return stack_orbit(obs, next(iter(self.obs_layouts.values())), self.elements)
        from tensordict import TensorDict

        if not isinstance(obs, TensorDict):
            raise LayoutError(f"observations must be a TensorDict or a tensor, got {type(obs).__name__}")
        unknown = [k for k in obs.keys() if k not in self.obs_layouts]
        if unknown:
            raise LayoutError(f"observation groups {unknown} have no layout (layouts for {list(self.obs_layouts)})")
        B = obs.batch_size[0]
        out = {k: stack_orbit(obs[k], self.obs_layouts[k], self.elements) for k in obs.keys()}
        return TensorDict(out, batch_size=[B * self.num_aug], device=obs.device)

    def actions(self, actions: torch.Tensor) -> torch.Tensor:
        return stack_orbit(actions, self.act_layout, self.elements)

    def __call__(self, env=None, obs=None, actions=None):
        """rsl_rl's signature: ``(env=..., obs=TensorDict | None, actions=Tensor | None) -> (obs_aug, act_aug)``."""
        return (None if obs is None else self.observations(obs),
                None if actions is None else self.actions(actions))


def symmetry_augmentation(robot_or_symmetry, obs_layout, act_layout, *, elements=None,
                          group_name: str = "policy", joint_order=None, feet_order=None) -> SymmetryAugmentation:
    """rsl_rl's ``data_augmentation_func`` for a robot's layouts.

    The callable takes ``(env=None, obs=None, actions=None)``, ``obs`` a TensorDict of observation groups or one
    tensor, and returns ``(obs_aug, actions_aug)`` stacked element-major ``[x; g_1 x; ...]`` (batch |G| B), None
    where the input was None, as rsl_rl's PPO expects.

    Args:
        robot_or_symmetry: a Robot or a RobotSymmetry.
        obs_layout: one Layout (the observation group ``group_name``) or a mapping group name -> Layout, or term
            lists in their place (built with :func:`~morphsym.rl.layout.obs_layout`).
        act_layout: a Layout or an action kind (``"joint_targets"``).
        elements: the group elements to stack (default all, identity first).
        group_name: the observation group of a single ``obs_layout``.
        joint_order: the simulator's joint names; term lists are built in this order, Layouts given must have
            been built in it (else LayoutError).
        feet_order: the simulator's foot names, likewise.

    Returns:
        The ``data_augmentation_func`` (a :class:`SymmetryAugmentation`).

    Example:
        >>> import torch
        >>> from morphsym.rl import action_layout, obs_layout, quadruped_symmetry
        >>> sym = quadruped_symmetry(["g_s"])
        >>> act = action_layout(sym, "joint_targets", scale=0.25)
        >>> obs = obs_layout(sym, ["base_ang_vel", "projected_gravity", "joint_pos", "joint_vel"])
        >>> aug = symmetry_augmentation(sym, obs, act)
        >>> obs_aug, act_aug = aug(obs=torch.randn(4, obs.dim), actions=torch.randn(4, act.dim))
        >>> obs_aug.shape, act_aug.shape
        (torch.Size([8, 30]), torch.Size([8, 12]))
    """
    sym = in_order(robot_or_symmetry, joint_order, feet_order)
    if isinstance(act_layout, str):
        act_layout = action_layout(sym, act_layout)
    if not isinstance(act_layout, Layout):
        raise LayoutError(f"act_layout must be a Layout or an action kind, got {type(act_layout).__name__}")
    if act_layout.group is not sym.group:
        raise LayoutError(f"the layouts are for another group object than robot {sym.robot_name!r}'s symmetry")
    check_order(act_layout, joint_order, None, "the action layout")
    layouts = dict(obs_layout) if isinstance(obs_layout, Mapping) else {group_name: obs_layout}
    for name, lay in layouts.items():
        if not isinstance(lay, Layout):
            layouts[name] = lay = _build_obs(sym, lay, act_layout, name)
        check_order(lay, joint_order, feet_order, f"observation group {name!r}")
    return SymmetryAugmentation(layouts, act_layout, elements)


def _build_obs(sym, terms, act_layout: Layout, name: str) -> Layout:
    try:
        return obs_layout(sym, terms, action=act_layout)
    except LayoutError as exc:
        raise LayoutError(f"observation group {name!r}: {exc}") from None


def _check_pair(obs_layout: Layout, out_layout: Layout, what: str) -> None:
    """Both layouts must be Layouts of one group: element indices mean the same elements on both sides."""
    for name, lay in (("obs_layout", obs_layout), (what, out_layout)):
        if not isinstance(lay, Layout):
            raise LayoutError(f"{name} must be a Layout, got {type(lay).__name__}")
    if obs_layout.group != out_layout.group:
        raise LayoutError(f"obs_layout and {what} are layouts of different groups ({obs_layout.group.name} and "
                          f"{out_layout.group.name}): their Cayley tables or element names differ")


def _check_output(y, rows: int, dim: int) -> None:
    if not isinstance(y, torch.Tensor) or y.dim() != 2 or tuple(y.shape) != (rows, dim):
        raise LayoutError(f"the policy returned shape {tuple(getattr(y, 'shape', ()))} for {rows} stacked "
                               f"observations, expected ({rows}, {dim})")


def mirror_loss(policy: Callable, obs: torch.Tensor, obs_layout: Layout, act_layout: Layout) -> torch.Tensor:
    """mean_g ||pi(g.o) - g.pi(o)||^2 / na over the non-identity elements (target g.pi(o) detached).

    Args:
        policy: a callable o (B, obs dim) -> (B, na).
        obs: observations (B, obs dim).
        obs_layout: the observation layout.
        act_layout: the action layout.

    Returns:
        The scalar loss, differentiable in ``policy``'s parameters (add it to the PPO loss with a coefficient).
    """
    _check_pair(obs_layout, act_layout, "act_layout")
    G = obs_layout.group
    els = np.arange(len(G))
    if isinstance(obs, torch.Tensor) and obs.dim() == 2 and obs.shape[0] == 0:
        raise LayoutError("mirror_loss needs at least one observation (an empty batch has no mean)")
    a = policy(stack_orbit(obs, obs_layout, els))
    B = obs.shape[0]
    _check_output(a, len(G) * B, act_layout.dim)
    target = stack_orbit(a[:B].detach(), act_layout, els)
    return torch.nn.functional.mse_loss(a[B:], target[B:])


@dataclass
class EquivarianceReport:
    """Per element g: max and mean ||pi(g.o) - g.pi(o)|| and the relative mean (divided by mean ||pi(o)||).

    Attributes:
        elements: the element names checked.
        max_error: element -> max over observations of ||pi(g.o) - g.pi(o)||.
        mean_error: element -> the mean.
        relative: element -> mean error / mean ||pi(o)||.
        atol: the tolerance of ``ok``.
    """

    elements: list[str]
    max_error: dict[str, float]
    mean_error: dict[str, float]
    relative: dict[str, float]
    atol: float

    @property
    def ok(self) -> bool:
        return all(v <= self.atol for v in self.max_error.values())

    @property
    def symmetry_index(self) -> float:
        """mean over g != e and o of ||pi(g.o) - g.pi(o)|| / ||pi(o)||."""
        vals = [self.relative[n] for n in self.elements[1:]]
        return float(np.mean(vals)) if vals else 0.0


@torch.no_grad()
def is_equivariant(policy: Callable, obs_layout: Layout, out_layout: Layout, obs: torch.Tensor | None = None, *,
                   n: int = 64, atol: float = 1e-5, seed: int = 0) -> EquivarianceReport:
    """Check pi(g.o) = g.pi(o) on ``obs`` (default ``n`` standard-normal observations), per element.

    Args:
        policy: a callable o (B, obs dim) -> (B, out dim), e.g. an actor or a critic.
        obs_layout: the observation layout.
        out_layout: an action Layout or an invariant one (a critic: ``trivial`` rep) built with
            :func:`~morphsym.rl.layout.value_layout`.
        obs: observations to check on (B, obs dim).
        n: the number of standard-normal observations when ``obs`` is None.
        atol: the absolute tolerance the report's ``ok`` uses.
        seed: seed of the random observations.

    Returns:
        An :class:`EquivarianceReport`: per element, the max and mean error and the relative mean error.
    """
    _check_pair(obs_layout, out_layout, "out_layout")
    if obs is None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise LayoutError(f"n (random observations) must be an integer >= 1, got {n!r}")
        gen = torch.Generator().manual_seed(seed)
        obs = torch.randn(n, obs_layout.dim, generator=gen)
    elif isinstance(obs, torch.Tensor) and obs.dim() == 2 and obs.shape[0] == 0:
        raise LayoutError("is_equivariant needs at least one observation")
    G = obs_layout.group
    els = np.arange(len(G))
    B = obs.shape[0]
    y = policy(stack_orbit(obs, obs_layout, els))
    _check_output(y, len(G) * B, out_layout.dim)
    target = stack_orbit(y[:B], out_layout, els).to(y.dtype)
    err = (y - target).reshape(len(G), B, -1).norm(dim=-1)
    scale = y[:B].norm(dim=-1).mean().clamp_min(1e-12)
    names = [G.names[a] for a in els]
    return EquivarianceReport(
        elements=names,
        max_error={nm: float(err[k].max()) for k, nm in enumerate(names)},
        mean_error={nm: float(err[k].mean()) for k, nm in enumerate(names)},
        relative={nm: float(err[k].mean() / scale) for k, nm in enumerate(names)},
        atol=float(atol))
