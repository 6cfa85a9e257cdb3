"""rsl_rl recurrent adapters (rsl-rl-lib 6.x, ``rsl_rl.models.RNNModel``): an equivariant GRU / LSTM actor and an
invariant recurrent critic, and a sequence mirror loss for plain recurrent policies.

* :class:`EquivariantRNNModel`: rsl_rl's ``RNNModel`` (``reset(dones)``, ``get_hidden_state``,
  ``detach_hidden_state``, padded-trajectory updates with stored hidden states) with the RNN an
  :class:`~morphsym.nn.EquivariantGRU` / :class:`~morphsym.nn.EquivariantLSTM` (hidden state: copies of the
  regular rep) and the head an EMLP from the hidden rep to the action rep (actor) or the trivial rep (critic).
  Observations go through :class:`~morphsym.rl.rsl.EquivariantNormalization` (or are centred on the layout's
  fixed point), so z_t transforms linearly and, as h_0 = 0 is fixed by G, the whole rollout is equivariant:
  pi(g.o_1..t) = g.pi(o_1..t), with resets on done (h -> 0) keeping it so.
* ``as_jit()`` / ``as_onnx()``: the policy as ``nn.GRU`` / ``nn.LSTM`` with the expanded weights, rsl_rl's
  normalizer and dense ``nn.Linear`` head, in the interfaces of rsl_rl's exported RNN models (JIT: one step
  per call with the state in a buffer, ``reset()``; ONNX: ``(obs, h_in[, c_in]) -> (actions, h_out[, c_out])``);
  both are checked against the model on a 6-step sequence.
* rsl_rl 6.1 refuses any ``symmetry_cfg`` (data augmentation and mirror loss) for recurrent models
  (``PPO.__init__``: "Symmetry augmentation is not supported for recurrent policies"). Augmenting a recurrent
  batch would need the hidden state of the mirrored history at each stored trajectory start, which a plain
  GRU does not have. :class:`RecurrentMirrorLoss` is a mirror loss that needs no such state:
  mean_g ||pi(g.o_1..T | 0) - g.pi(o_1..T | 0)||^2 over the padded trajectories of each mini-batch, both from
  the zero state (which an equivariant policy satisfies exactly); :func:`attach_recurrent_mirror_loss` installs
  it on a constructed PPO.
"""

# no ``from __future__ import annotations``: TorchScript reads the buffer annotations of the exported modules,
# which it cannot resolve from strings
import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import nn

from ..extras import missing_extra

try:
    from rsl_rl.models import RNNModel
    from rsl_rl.modules import EmpiricalNormalization
except ModuleNotFoundError as _exc:  # one line naming the [rl] extra
    raise (missing_extra(_exc, "morphsym.rl.rsl_recurrent", extra="rl") or _exc) from None
except ImportError as _exc:  # an rsl_rl without RNNModel (before 6.x)
    raise ImportError(f"morphsym.rl.rsl_recurrent needs rsl-rl-lib 6.x (rsl_rl.models.RNNModel): {_exc}") from None

from ..nn import EMLP, EquivariantGRU, EquivariantLinear, EquivariantLSTM
from ..nn.models import _Perceptron
from ..reps import trivial
from .augmentation import stack_orbit
from .layout import Layout, LayoutError
from .models import WidthsEMLP, _hidden_copies, anchor
from .rsl import (
    EquivariantNormalization,
    OrbitGaussianDistribution,
    _activation,
    _hidden,
    _linear_layout,
    _orbit_gaussian_kwargs,
    actor_critic_cfgs,
    model_obs_layout,
)

__all__ = ["EquivariantRNNModel", "RecurrentMirrorLoss", "attach_recurrent_mirror_loss",
           "equivariant_rnn_model_cfgs"]

RNN_TYPES = {"gru": EquivariantGRU, "lstm": EquivariantLSTM}


class _Head(nn.Module):
    """h -> EMLP(h) + c_out: the hidden rep (copies of regular) to the action rep (actor) or trivial (critic)."""

    out_offset: torch.Tensor

    def __init__(self, hidden_rep, out_rep, hidden_dims: Sequence[int], activation: str, out_offset: np.ndarray):
        super().__init__()
        copies = _hidden_copies(hidden_dims, len(hidden_rep.group))
        net: _Perceptron
        if len(set(copies)) == 1:
            net = EMLP(hidden_rep, out_rep, copies[0], len(copies), activation="identity")
        else:
            net = WidthsEMLP(hidden_rep, out_rep, copies, "identity")
        for lin in net.layers:  # nn.Linear's default scale, as rsl_rl's MLP (see models.emlp_for)
            assert isinstance(lin, EquivariantLinear)  # every map of an EMLP is one
            lin.reset_parameters(std=float(1.0 / np.sqrt(3.0 * lin.in_features)))
        act = _activation(activation)
        net.net = nn.Sequential(*[type(act)() if isinstance(m, nn.Identity) else m for m in net.net])
        net.activation_name = str(activation).lower()
        self.net = net
        self.register_buffer("out_offset", torch.as_tensor(out_offset, dtype=torch.get_default_dtype()))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h) + self.out_offset


class EquivariantRNNModel(RNNModel):
    """rsl_rl ``RNNModel`` with an equivariant GRU / LSTM and EMLP head: actor (output_dim = actions) or critic (1).

    rsl_rl's keywords keep their meaning: ``rnn_type`` ("gru" or "lstm"), ``rnn_hidden_dim`` (a multiple of
    |G|: that many / |G| copies of the regular rep), ``rnn_num_layers``, ``hidden_dims`` / ``activation`` of the
    head (widths multiples of |G|, a pointwise activation), ``obs_normalization`` (an
    :class:`~morphsym.rl.rsl.EquivariantNormalization`), ``distribution_cfg`` (a Gaussian with one std per
    action orbit); ``network_cfg`` other than None is refused. ``obs_layouts``, ``act_layout``, ``joint_order``,
    ``feet_order`` as for :class:`~morphsym.rl.rsl.EquivariantMLPModel`.
    """

    def __init__(self, obs, obs_groups: dict, obs_set: str, output_dim: int,
                 hidden_dims: Sequence[int] = (256, 256, 256), activation: str = "elu", obs_normalization: bool = False,
                 network_cfg: dict | None = None, distribution_cfg: dict | None = None, rnn_type: str = "lstm",
                 rnn_hidden_dim: int = 256, rnn_num_layers: int = 1, *, obs_layouts: Mapping[str, Layout],
                 act_layout: Layout | None = None, joint_order: Sequence[str] | None = None,
                 feet_order: Sequence[str] | None = None):
        if network_cfg is not None:
            raise LayoutError(f"EquivariantRNNModel: network_cfg {network_cfg!r} asks for another head, which is not "
                              "G-equivariant; the head is set by hidden_dims and activation")
        kind = rnn_type.lower() if isinstance(rnn_type, str) else None
        if kind not in RNN_TYPES:
            raise LayoutError(f"EquivariantRNNModel: rnn_type must be 'gru' or 'lstm', got {rnn_type!r}")
        _activation(activation)  # a non-pointwise activation is refused before anything is built
        actor = output_dim != 1 or obs_set == "actor"
        act = act_layout if actor else None
        if actor and not isinstance(act, Layout):
            raise LayoutError(f"the {obs_set!r} model (output dim {output_dim}) needs act_layout= (the action Layout)")
        if act is not None and output_dim != act.dim:
            raise LayoutError(f"output_dim {output_dim} is neither the action dim {act.dim} nor 1 (value)")
        if distribution_cfg is not None and act is None:
            raise LayoutError("a distribution_cfg needs the actor (the action layout and output dim); the critic "
                              "outputs one value")
        dist = None if act is None else _orbit_gaussian_kwargs(distribution_cfg, act)
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims=[1], activation="elu",
                         obs_normalization=False, distribution_cfg=None, rnn_type=kind, rnn_hidden_dim=1,
                         rnn_num_layers=1)
        layout = self._layout(obs_layouts, act, joint_order, feet_order)
        self.obs_layout = layout
        self.obs_normalization = bool(obs_normalization)
        center = anchor(layout)
        if self.obs_normalization:  # z = (x - mu) / s with mu a fixed point: z transforms linearly
            self.obs_normalizer = EquivariantNormalization(layout)
            layout, center = _linear_layout(layout), np.zeros(layout.dim)
        self.register_buffer("obs_center", torch.as_tensor(center, dtype=torch.get_default_dtype()))
        eq_rnn = RNN_TYPES[kind](layout.rep, rnn_hidden_dim, rnn_num_layers)
        self.rnn.rnn = eq_rnn
        self.latent_dim = eq_rnn.hidden_size
        hidden_rep = eq_rnn.hidden_rep
        if act is not None:
            out_rep, out_offset = act.rep, anchor(act)
        else:
            out_rep, out_offset = trivial(layout.group, 1), np.zeros(1)
        self.mlp = _Head(hidden_rep, out_rep, _hidden(hidden_dims, hidden_rep.dim), activation, out_offset)
        self.act_layout = act
        if dist is not None:
            self.distribution = OrbitGaussianDistribution(output_dim, **dist)
            self.distribution.init_mlp_weights(self.mlp)

    def _layout(self, obs_layouts, act_layout, joint_order, feet_order) -> Layout:
        """The concatenated layout of this model's observation groups, orders checked."""
        return model_obs_layout(list(self.obs_groups), obs_layouts, self.obs_dim, act_layout, joint_order,
                                feet_order)

    def get_latent(self, obs, masks=None, hidden_state=None) -> torch.Tensor:
        """h_t of the equivariant RNN on z_t = normalize(o_t) - c (rollout: carried state; update: padded batch)."""
        x = torch.cat([obs[g] for g in self.obs_groups], dim=-1)
        z = self.obs_normalizer(x) - self.obs_center
        return self.rnn(z, masks, hidden_state).squeeze(0)

    def sequence_output(self, obs_seq: torch.Tensor, state=None) -> torch.Tensor:
        """Deterministic outputs on an observation sequence (T, B, obs dim) from ``state`` (zeros when None); the
        model's own rollout state is not touched."""
        z = self.obs_normalizer(obs_seq) - self.obs_center
        h, _ = self.rnn.rnn(z, state)
        out = self.mlp(h)
        return out if self.distribution is None else self.distribution.deterministic_output(out)

    def as_jit(self) -> nn.Module:
        """The deterministic policy as nn.GRU / nn.LSTM + rsl_rl modules, one step per call (``reset()`` zeroes)."""
        return _JitGRU(self) if isinstance(self.rnn.rnn, EquivariantGRU) else _JitLSTM(self)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        """The deterministic policy for torch.onnx.export: (obs, h_in[, c_in]) -> (actions, h_out[, c_out])."""
        return _OnnxRNN(self)


def _plain_rnn(eq: EquivariantGRU | EquivariantLSTM) -> nn.GRU | nn.LSTM:
    """nn.GRU / nn.LSTM holding the expanded weights of an EquivariantGRU / EquivariantLSTM (CPU)."""
    cls: type[nn.GRU] | type[nn.LSTM] = nn.GRU if isinstance(eq, EquivariantGRU) else nn.LSTM
    plain = cls(eq.input_size, eq.hidden_size, eq.num_layers, bias=eq.bias)
    with torch.no_grad():
        flat = eq.flat_weights()
        for name, w in zip(plain._flat_weights_names, flat):
            getattr(plain, name).copy_(w.detach().cpu())
    return plain


class _ExportBase(nn.Module):
    """normalizer -> centre -> nn.GRU / nn.LSTM -> dense head -> deterministic output (checked against the model)."""

    hidden_state: torch.Tensor
    cell_state: torch.Tensor
    obs_center: torch.Tensor
    out_offset: torch.Tensor

    def __init__(self, model: EquivariantRNNModel):
        from ..nn.export import to_dense

        super().__init__()
        eq = model.rnn.rnn
        assert isinstance(eq, (EquivariantGRU, EquivariantLSTM))  # set in EquivariantRNNModel.__init__
        norm: nn.Module = model.obs_normalizer
        if isinstance(norm, EmpiricalNormalization):
            plain = EmpiricalNormalization(model.obs_dim, eps=norm.eps, until=norm.until)
            plain.load_state_dict(norm.state_dict())
            norm = plain
        else:
            norm = nn.Identity()
        self.obs_normalizer = norm.cpu()
        self.register_buffer("obs_center", model.obs_center.detach().cpu().clone())
        self.rnn = _plain_rnn(eq)
        head = model.mlp
        assert isinstance(head, _Head)
        self.mlp = nn.Sequential(to_dense(head.net)).cpu()
        self.register_buffer("out_offset", head.out_offset.detach().cpu().clone())
        dist = model.distribution
        self.deterministic_output = nn.Identity() if dist is None else dist.as_deterministic_output_module().cpu()
        self.input_size: int = model.obs_dim
        self.hidden_size: int = eq.hidden_size
        self.num_layers: int = eq.num_layers

    def head(self, h: torch.Tensor) -> torch.Tensor:
        return self.deterministic_output(self.mlp(h) + self.out_offset)

    def _sequence(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover (each subclass)
        raise NotImplementedError

    @torch.jit.unused
    def _check_against(self, model: EquivariantRNNModel) -> None:
        """Refuse an export whose 6-step outputs (batch 1, from the zero state) differ from the model's."""
        from ..nn.export import ExportError

        p = next(model.parameters())
        gen = np.random.default_rng(0)
        x = model.obs_layout.offset + 0.5 * gen.standard_normal((6, 1, model.obs_dim))
        with torch.no_grad():
            want = model.sequence_output(torch.as_tensor(x, dtype=p.dtype, device=p.device)).cpu()
            got = self._sequence(torch.as_tensor(x, dtype=torch.float32))
            err = float((got - want).abs().max())
        if not err <= 1e-5 * max(1.0, float(want.abs().max())):
            raise ExportError(f"exported recurrent policy differs from the model by {err:.2e}")


class _JitBase(_ExportBase):
    """rsl_rl's exported recurrent interface: one step per call, the state in buffers, ``reset()`` between
    episodes."""

    @torch.jit.export
    def reset(self) -> None:  # pragma: no cover (each subclass)
        pass

    @torch.jit.unused
    def _sequence(self, x: torch.Tensor) -> torch.Tensor:
        """Outputs over the steps of ``x`` (T, 1, obs dim) from the zero state, which is restored after."""
        self.reset()
        out = torch.stack([self(xt) for xt in x])
        self.reset()
        return out


class _JitGRU(_JitBase):
    """rsl_rl's exported GRU interface: forward(obs (1, d)) -> actions, the state in ``hidden_state``."""

    def __init__(self, model: EquivariantRNNModel):
        super().__init__(model)
        self.register_buffer("hidden_state", torch.zeros(self.num_layers, 1, self.hidden_size))
        self._check_against(model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.obs_normalizer(x) - self.obs_center
        out, h = self.rnn(z.unsqueeze(0), self.hidden_state)
        self.hidden_state[:] = h
        return self.head(out.squeeze(0))

    @torch.jit.export
    def reset(self) -> None:
        """h -> 0 (a new episode)."""
        self.hidden_state[:] = 0.0


class _JitLSTM(_JitBase):
    """rsl_rl's exported LSTM interface: the state in ``hidden_state`` and ``cell_state``."""

    def __init__(self, model: EquivariantRNNModel):
        super().__init__(model)
        self.register_buffer("hidden_state", torch.zeros(self.num_layers, 1, self.hidden_size))
        self.register_buffer("cell_state", torch.zeros(self.num_layers, 1, self.hidden_size))
        self._check_against(model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.obs_normalizer(x) - self.obs_center
        out, (h, c) = self.rnn(z.unsqueeze(0), (self.hidden_state, self.cell_state))
        self.hidden_state[:] = h
        self.cell_state[:] = c
        return self.head(out.squeeze(0))

    @torch.jit.export
    def reset(self) -> None:
        """h, c -> 0 (a new episode)."""
        self.hidden_state[:] = 0.0
        self.cell_state[:] = 0.0


class _OnnxRNN(_ExportBase):
    """rsl_rl's ONNX RNN interface: inputs obs, h_in (and c_in for an LSTM), outputs actions, h_out (c_out)."""

    is_recurrent: bool = True

    def __init__(self, model: EquivariantRNNModel):
        super().__init__(model)
        self.rnn_type = "gru" if isinstance(self.rnn, nn.GRU) else "lstm"
        self._check_against(model)

    def forward(self, obs: torch.Tensor, h_in: torch.Tensor, c_in: torch.Tensor | None = None):
        z = (self.obs_normalizer(obs) - self.obs_center).unsqueeze(0)
        if self.rnn_type == "lstm":
            out, (h, c) = self.rnn(z, (h_in, c_in))
            return self.head(out.squeeze(0)), h, c
        out, h = self.rnn(z, h_in)
        return self.head(out.squeeze(0)), h

    def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
        h = torch.zeros(self.num_layers, 1, self.hidden_size)
        obs = torch.zeros(1, self.input_size)
        return (obs, h, h.clone()) if self.rnn_type == "lstm" else (obs, h)

    @property
    def input_names(self) -> list[str]:
        return ["obs", "h_in", "c_in"] if self.rnn_type == "lstm" else ["obs", "h_in"]

    @property
    def output_names(self) -> list[str]:
        return ["actions", "h_out", "c_out"] if self.rnn_type == "lstm" else ["actions", "h_out"]

    def _sequence(self, x: torch.Tensor) -> torch.Tensor:
        state = self.get_dummy_inputs()[1:]
        outs = []
        for xt in x:
            y, *state = self(xt, *state)
            outs.append(y)
        return torch.stack(outs)


class RecurrentMirrorLoss:
    """A mirror loss for recurrent actors, duck-typing rsl_rl's ``Symmetry`` extension inside ``PPO.update``.

    On each mini-batch of padded trajectories (T, n, d) with masks: mean over g != e of
    ||pi(g.o_1..T | 0) - g.pi(o_1..T | 0)||^2 / |A| on the valid steps, both sequences from the zero state
    (the target detached). ``augment_batch`` leaves the batch unchanged (no augmentation).
    """

    use_data_augmentation = False
    use_mirror_loss = True

    def __init__(self, obs_layouts: Mapping[str, Layout], act_layout: Layout, mirror_loss_coeff: float = 1.0):
        if not isinstance(act_layout, Layout):
            raise LayoutError(f"act_layout must be a Layout, got {type(act_layout).__name__}")
        bad = [k for k, v in obs_layouts.items() if not isinstance(v, Layout) or v.group is not act_layout.group]
        if bad:
            raise LayoutError(f"observation groups {bad} need Layouts of the action layout's group")
        if not math.isfinite(mirror_loss_coeff) or mirror_loss_coeff < 0:
            raise LayoutError(f"mirror_loss_coeff must be finite and >= 0, got {mirror_loss_coeff!r}")
        self.obs_layouts, self.act_layout = dict(obs_layouts), act_layout
        self.mirror_loss_coeff = float(mirror_loss_coeff)

    def augment_batch(self, batch, original_batch_size: int) -> None:
        return None

    def _mirror(self, x: torch.Tensor, layout: Layout, g: int) -> torch.Tensor:
        return stack_orbit(x.reshape(-1, x.shape[-1]), layout, np.array([g])).reshape(x.shape)

    def compute_loss(self, actor, batch, original_batch_size: int) -> torch.Tensor:
        obs, masks = batch.observations, batch.masks
        if masks is None:
            raise LayoutError("RecurrentMirrorLoss needs padded trajectories (a recurrent actor's mini-batches)")
        state = _zero_state(actor, obs)
        mean = actor(obs, masks=masks, hidden_state=state)
        target = mean.detach()
        losses = []
        for g in range(1, len(self.act_layout.group)):
            mirrored = obs.clone()
            for k in actor.obs_groups:
                mirrored[k] = self._mirror(obs[k], self.obs_layouts[k], g)
            out = actor(mirrored, masks=masks, hidden_state=state)
            losses.append(nn.functional.mse_loss(out, self._mirror(target, self.act_layout, g)))
        return torch.stack(losses).mean()


def _zero_state(actor, obs):
    """The zero hidden state (num_layers, n trajectories, H) of an rsl_rl RNNModel (a pair for an LSTM)."""
    rnn = actor.rnn.rnn
    n = obs.batch_size[1]
    p = next(actor.parameters())
    h = torch.zeros(rnn.num_layers, n, rnn.hidden_size, dtype=p.dtype, device=p.device)
    return (h, h.clone()) if isinstance(rnn, (nn.LSTM, EquivariantLSTM)) else h


def attach_recurrent_mirror_loss(alg, obs_layouts: Mapping[str, Layout], act_layout: Layout,
                                 mirror_loss_coeff: float = 1.0) -> RecurrentMirrorLoss:
    """Install a :class:`RecurrentMirrorLoss` on a constructed rsl_rl PPO with a recurrent actor (rsl_rl's own
    ``symmetry_cfg`` is refused for recurrent models); PPO.update then adds ``coeff * loss`` and logs it."""
    if not getattr(alg.actor, "is_recurrent", False):
        raise LayoutError("attach_recurrent_mirror_loss is for recurrent actors; use rsl_rl's symmetry_cfg "
                          "(use_mirror_loss) for an MLP actor")
    if getattr(alg, "symmetry", None) is not None:
        raise LayoutError("this PPO already has a symmetry extension")
    alg.symmetry = RecurrentMirrorLoss(obs_layouts, act_layout, mirror_loss_coeff)
    return alg.symmetry


def equivariant_rnn_model_cfgs(obs_layouts: Mapping[str, Layout], act_layout: Layout, hidden_dims=(128,),
                               rnn_type: str = "gru", rnn_hidden_dim: int = 128, rnn_num_layers: int = 1,
                               activation: str = "elu", init_std: float = 1.0, obs_normalization: bool = False, *,
                               joint_order: Sequence[str] | None = None,
                               feet_order: Sequence[str] | None = None) -> tuple[dict, dict]:
    """``(actor_cfg, critic_cfg)`` for rsl_rl's train config with :class:`EquivariantRNNModel` actor and critic."""
    common = {"class_name": EquivariantRNNModel, "obs_layouts": dict(obs_layouts), "act_layout": act_layout,
              "hidden_dims": list(hidden_dims), "activation": activation, "obs_normalization": obs_normalization,
              "rnn_type": rnn_type, "rnn_hidden_dim": rnn_hidden_dim, "rnn_num_layers": rnn_num_layers}
    return actor_critic_cfgs(common, init_std, joint_order, feet_order)
