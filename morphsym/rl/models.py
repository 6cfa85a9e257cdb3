"""Equivariant actor and invariant critic as plain torch modules (any RL library).

Actor: ``mu(o) = EMLP(o - c_obs) + c_act`` with the EMLP equivariant from the observation rep to the action
rep and c the fixed point of each affine action nearest 0 (:func:`anchor`), so
``mu(rho_o(g)(o - x0) + x0) = rho_a(g)(mu(o) - x0_a) + x0_a``. Critic: ``V(o) = EMLP(o - c_obs)`` into the
trivial rep, so ``V(g.o) = V(o)``. Hidden layer k is ``hidden_k // |G|`` copies of the regular rep with a
pointwise activation. A Gaussian policy stays equivariant when its std is constant on the action's
coordinate orbits (:func:`action_orbits` ties them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from ..nn import EMLP, EquivariantLinear
from ..nn.basis import check_same_group
from ..nn.fingerprint import FingerprintMixin
from ..nn.inputs import quiet_while_tracing
from ..nn.models import _Perceptron
from ..reps import coordinate_orbits, regular, trivial
from .layout import Layout, LayoutError, check_order

__all__ = ["EquivariantActor", "InvariantCritic", "WidthsEMLP", "action_orbits", "anchor", "emlp_for",
           "parameter_count"]


def parameter_count(module: nn.Module) -> int:
    """Number of trainable scalars.

    Args:
        module: any torch module.

    Returns:
        The sum of ``numel`` over the parameters that require gradients.
    """
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def _hidden_copies(hidden_dims: Sequence[int], order: int) -> list[int]:
    """Regular-rep copies per hidden layer (each width a positive multiple of |G|)."""
    dims = [h for h in hidden_dims]
    if not dims:
        raise LayoutError("hidden_dims must list at least one hidden layer width")
    bad = [h for h in dims if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < order or h % order]
    if bad:
        raise LayoutError(f"hidden widths {bad} of hidden_dims {dims} must be positive multiples of |G| = {order}")
    return [int(h) // order for h in dims]


class WidthsEMLP(FingerprintMixin, _Perceptron):
    """EMLP with its own width per hidden layer: in_rep -> regular(G) * c_1 -> ... -> regular(G) * c_L -> out_rep."""

    def __init__(self, in_rep, out_rep, copies: Sequence[int], activation: str = "elu"):
        super().__init__()
        check_same_group(in_rep, out_rep)
        self.in_rep, self.out_rep, self.group = in_rep, out_rep, in_rep.group
        self.hidden_reps = [regular(in_rep.group) * int(c) for c in copies]
        chain = [in_rep, *self.hidden_reps, out_rep]
        self._finish([EquivariantLinear(a, b) for a, b in zip(chain[:-1], chain[1:])], activation)

    def _fingerprint_reps(self) -> dict:
        hidden = {f"hidden_rep_{k}": r for k, r in enumerate(self.hidden_reps)}
        return {"in_rep": self.in_rep, **hidden, "out_rep": self.out_rep}


def emlp_for(in_layout: Layout, out_rep, hidden_dims: Sequence[int], activation: str = "elu",
             init: str = "torch") -> _Perceptron:
    """EMLP from a layout's rep to ``out_rep`` with hidden widths ``hidden_dims`` (multiples of |G|; all equal gives
    an :class:`~morphsym.nn.EMLP`, else a :class:`WidthsEMLP`).

    ``init="torch"``: every weight entry with the variance of ``nn.Linear``'s default, 1 / (3 fan_in) (what
    rsl_rl's MLP uses; an orbit-basis weight entry is +-one coefficient), so both start at the same output
    scale; ``init="emlp"``: the EMLP's own init (supp. D.2).
    """
    copies = _hidden_copies(hidden_dims, len(in_layout.group))
    net: _Perceptron
    if len(set(copies)) == 1:
        net = EMLP(in_layout.rep, out_rep, copies[0], len(copies), activation=activation)
    else:
        net = WidthsEMLP(in_layout.rep, out_rep, copies, activation)
    if init == "torch":
        for lin in net.layers:
            assert isinstance(lin, EquivariantLinear)  # every map of an EMLP is one
            lin.reset_parameters(std=float(1.0 / np.sqrt(3.0 * lin.in_features)))
    elif init != "emlp":
        raise LayoutError(f"init must be 'torch' or 'emlp', got {init!r}")
    return net


def anchor(layout: Layout) -> np.ndarray:
    """The fixed point c = x0 - mean_g rho(g) x0 of x -> rho(g)(x - x0) + x0 nearest 0.

    x - c transforms linearly (x - c -> rho(g)(x - c)); c = 0 when x0 is fixed by G, so a layout whose offset
    G fixes is used as is (the default pose stays at a = 0).
    """
    x0 = layout.offset
    if not np.any(x0):
        return np.zeros_like(x0)
    mean = np.mean([layout.rep.apply(a, x0) for a in range(len(layout.group))], axis=0)
    return x0 - mean


class _Centered(nn.Module):
    def __init__(self, obs_layout: Layout, joint_order=None, feet_order=None):
        super().__init__()
        if not isinstance(obs_layout, Layout):
            raise LayoutError(f"obs_layout must be a Layout, got {type(obs_layout).__name__}")
        check_order(obs_layout, joint_order, feet_order, "the observation layout")
        self.obs_layout = obs_layout
        self.register_buffer("obs_offset", torch.as_tensor(anchor(obs_layout), dtype=torch.get_default_dtype()),
                             persistent=False)
        self.obs_offset: torch.Tensor

    @quiet_while_tracing  # traced (export): the check runs once, on the example, with no TracerWarning
    def _check(self, x: torch.Tensor) -> None:
        if x.dim() < 1 or x.shape[-1] != self.obs_layout.dim:
            raise LayoutError(f"expected observations with last dimension {self.obs_layout.dim}, got "
                              f"{tuple(x.shape)}")


class EquivariantActor(_Centered):
    """o (..., obs dim) -> action mean (..., action dim), G-equivariant (see module docstring).

    pi(o) = EMLP(o - c_obs) + c_act with c the layouts' orbit-constant anchors, so pi(g.o) = g.pi(o) for the
    affine actions x -> rho(g) (x - x0) + x0 of both layouts. The joint and foot orders are the layouts' (built
    with ``joint_order=`` / ``feet_order=``); given here, ``joint_order`` / ``feet_order`` are checked against
    both layouts.

    Args:
        obs_layout: the observation layout.
        act_layout: the action layout, of the same group object.
        hidden_dims: hidden widths, each a multiple of |G| (all equal: an EMLP; else one width per layer).
        activation: a pointwise activation name (``"elu"``, ``"relu"``, ``"tanh"``, ...).
        init: ``"torch"`` (nn.Linear's variance, as rsl_rl's MLP) or ``"emlp"`` (the paper's init).
        joint_order: the simulator's joint order, checked against the layouts.
        feet_order: the simulator's foot order, checked against the observation layout.

    Shape:
        input (..., obs_layout.dim); output (..., act_layout.dim).

    Example:
        >>> import torch
        >>> from morphsym.rl import action_layout, is_equivariant, obs_layout, quadruped_symmetry
        >>> sym = quadruped_symmetry(["g_s"])
        >>> act = action_layout(sym, "joint_targets", scale=0.25)
        >>> obs = obs_layout(sym, ["base_ang_vel", "projected_gravity", "joint_pos", "joint_vel", "last_actions"],
        ...                  action=act)
        >>> actor = EquivariantActor(obs, act, [64, 64])
        >>> actor(torch.randn(2, obs.dim)).shape
        torch.Size([2, 12])
        >>> max(is_equivariant(actor, obs, act).max_error.values()) < 1e-5
        True
    """

    def __init__(self, obs_layout: Layout, act_layout: Layout, hidden_dims: Sequence[int] = (128, 128),
                 activation: str = "elu", init: str = "torch", *, joint_order=None, feet_order=None):
        super().__init__(obs_layout, joint_order, feet_order)
        if not isinstance(act_layout, Layout):
            raise LayoutError(f"act_layout must be a Layout, got {type(act_layout).__name__}")
        check_order(act_layout, joint_order, None, "the action layout")
        if act_layout.group is not obs_layout.group:
            raise LayoutError("observation and action layouts are of different group objects")
        self.act_layout = act_layout
        self.net = emlp_for(obs_layout, act_layout.rep, hidden_dims, activation, init)
        self.register_buffer("act_offset", torch.as_tensor(anchor(act_layout), dtype=torch.get_default_dtype()),
                             persistent=False)
        self.act_offset: torch.Tensor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return self.net(x - self.obs_offset) + self.act_offset


class InvariantCritic(_Centered):
    """o (..., obs dim) -> value (..., 1), invariant: V(g.o) = V(o).

    Args:
        obs_layout: the observation layout.
        hidden_dims: hidden widths, each a multiple of |G|.
        activation: a pointwise activation name.
        init: ``"torch"`` or ``"emlp"`` (as :class:`EquivariantActor`).
        joint_order: the simulator's joint order, checked against the layout.
        feet_order: the simulator's foot order, checked against the layout.

    Shape:
        input (..., obs_layout.dim); output (..., 1).
    """

    def __init__(self, obs_layout: Layout, hidden_dims: Sequence[int] = (128, 128), activation: str = "elu",
                 init: str = "torch", *, joint_order=None, feet_order=None):
        super().__init__(obs_layout, joint_order, feet_order)
        self.net = emlp_for(obs_layout, trivial(obs_layout.group, 1), hidden_dims, activation, init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check(x)
        return self.net(x - self.obs_offset)


def action_orbits(act_layout: Layout) -> np.ndarray:
    """Per action coordinate, the index of its orbit under |rho_a| (a std shared per orbit keeps pi equivariant).

    Args:
        act_layout: the action layout (signed-permutation rep).

    Returns:
        (action dim,) orbit labels ``0..K-1``.
    """
    rep = act_layout.rep
    if not rep.is_signed_perm:
        raise LayoutError("tying the policy std per orbit needs a signed-permutation action rep")
    unsigned = type(rep)(rep.group, perms=rep.perms, name="abs")
    root, _ = coordinate_orbits(unsigned)
    _, inverse = np.unique(root, return_inverse=True)
    return inverse.astype(np.int64)
