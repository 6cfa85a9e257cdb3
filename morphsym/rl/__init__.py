"""Symmetric reinforcement learning from the URDF: RL layouts, rsl_rl symmetry functions, equivariant
actor-critic, and a MuJoCo quadruped velocity task.

>>> env = QuadrupedVelocityEnv(EnvConfig(num_envs=8))
>>> aug = symmetry_augmentation(env.symmetry, env.obs_layouts, env.act_layout)   # rsl_rl data_augmentation_func

Isaac Lab-style tasks (layouts from observation groups and action joints in the simulator's order, rsl_rl's
``symmetry_cfg``): :mod:`morphsym.rl.isaaclab` (no Isaac Lab or rsl_rl import).
rsl_rl adapters (``EquivariantMLPModel``, ``EquivariantNormalization``, ``OrbitGaussianDistribution``) live in
:mod:`morphsym.rl.rsl`
(imports ``rsl_rl``; install with ``pip install morphsym[rl]``); the recurrent ones (``EquivariantRNNModel``, a
sequence mirror loss) in :mod:`morphsym.rl.rsl_recurrent` (rsl-rl-lib 6.x).
"""

from .augmentation import (
    EquivarianceReport,
    SymmetryAugmentation,
    is_equivariant,
    mirror_loss,
    stack_orbit,
    symmetry_augmentation,
)
from .env import CRITIC_TERMS, POLICY_TERMS, EnvConfig, QuadrupedVelocityEnv, quadruped_symmetry
from .isaaclab import TaskLayouts, describe_env, isaaclab_layouts, rsl_symmetry_cfg
from .layout import (
    ACTION_TERMS,
    OBS_TERMS,
    Layout,
    LayoutError,
    action_layout,
    command_rep,
    concat_layouts,
    in_order,
    obs_layout,
    value_layout,
)
from .models import EquivariantActor, InvariantCritic, action_orbits, parameter_count

__all__ = [
    "ACTION_TERMS", "CRITIC_TERMS", "OBS_TERMS", "POLICY_TERMS", "EnvConfig", "EquivarianceReport",
    "EquivariantActor", "InvariantCritic", "Layout", "LayoutError", "QuadrupedVelocityEnv", "SymmetryAugmentation",
    "TaskLayouts", "action_layout", "action_orbits", "command_rep", "concat_layouts", "describe_env", "in_order",
    "is_equivariant", "isaaclab_layouts", "mirror_loss", "obs_layout", "parameter_count", "quadruped_symmetry",
    "rsl_symmetry_cfg", "stack_orbit", "symmetry_augmentation", "value_layout",
]
