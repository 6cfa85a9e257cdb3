"""Observables: how a robot's DMS group acts on every measurement, observation specs, batched augmentation.

>>> spec = observation(robot, ["q_js", "v_js", "base_ang_vel", "feet_pos"])
>>> x_aug, g = augment_random(x, spec)            # x: (batch, spec.dim) or (batch, time, spec.dim)
>>> z = EquivariantStandardizer(spec).fit(x).transform(x)   # z(g.x) = rho(g) z(x): scaled, still equivariant
>>> equivariance_error(model, z, spec.rep, out_spec.rep)    # ~1e-7 for an equivariant model
"""

from ..robots import model as _robot_model
from .augmentation import augment, augment_labels, augment_random, random_elements
from .data import AugmentedDataset, augment_collate, augment_npz, augment_pair
from .decomposition import SignalDecomposition, decompose_signals, isotypic_projectors
from .equivariance import RandomGroupAugment, equivariance_error
from .fields import (
    ObservableError,
    contact_state_index,
    contact_state_rep,
    cos_sin_rep,
    euler_rep,
    height_map_rep,
    limb_stack_rep,
    momentum_rep,
    point_cloud_rep,
    pseudovector_rep,
    quaternion_rep,
    rotation_rep,
    vector_rep,
)
from .spec import FIELD_NAMES, Field, ObservationSpec, field_rep, observation
from .standardize import EquivariantStandardizer, coordinate_blocks

_robot_model.observation_hook = observation  # robot.observation(fields): the shorthand this layer installs below it

__all__ = [
    "FIELD_NAMES",
    "SignalDecomposition",
    "decompose_signals",
    "isotypic_projectors",
    "AugmentedDataset",
    "EquivariantStandardizer",
    "Field",
    "ObservableError",
    "ObservationSpec",
    "RandomGroupAugment",
    "augment",
    "augment_collate",
    "augment_labels",
    "augment_npz",
    "augment_pair",
    "augment_random",
    "contact_state_index",
    "coordinate_blocks",
    "contact_state_rep",
    "cos_sin_rep",
    "equivariance_error",
    "euler_rep",
    "field_rep",
    "height_map_rep",
    "limb_stack_rep",
    "momentum_rep",
    "observation",
    "point_cloud_rep",
    "pseudovector_rep",
    "quaternion_rep",
    "random_elements",
    "rotation_rep",
    "vector_rep",
]
