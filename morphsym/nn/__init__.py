"""G-equivariant layers and models: orbit-basis linear maps, 1D/2D convolutions, GRU/LSTM, EMLP, a model registry."""

from .basis import BasisError, dense_hom_basis, orbit_basis
from .batchnorm import EquivariantBatchNorm
from .conv import EquivariantConv1d
from .conv2d import EquivariantConv2d, HeightMapEncoder, height_channel_rep, planar_rep
from .head import InvariantHead, InvariantMLP
from .init import GAMMA, InitError, equivariant_std, gamma
from .isocoords import IsotypicCoordinates
from .isotypic import IsotypicEMLP, IsotypicLinear, choose_basis, make_emlp
from .linear import EquivariantLinear, EquivariantShapeError
from .models import EMLP, MLP, MODEL_REGISTRY, ModelError, build_model, register_model
from .recurrent import EquivariantGRU, EquivariantLSTM, RecurrentError
from .rpp import RPPMLP, RPPLinear, equivariant_projection, with_prior

__all__ = [
    "EquivariantLinear",
    "EquivariantConv1d",
    "EquivariantConv2d",
    "HeightMapEncoder",
    "planar_rep",
    "height_channel_rep",
    "EquivariantGRU",
    "EquivariantLSTM",
    "RecurrentError",
    "EMLP",
    "MLP",
    "IsotypicLinear",
    "IsotypicEMLP",
    "make_emlp",
    "choose_basis",
    "build_model",
    "register_model",
    "MODEL_REGISTRY",
    "BasisError",
    "EquivariantShapeError",
    "ModelError",
    "InitError",
    "GAMMA",
    "gamma",
    "equivariant_std",
    "orbit_basis",
    "dense_hom_basis",
    "InvariantHead",
    "InvariantMLP",
    "EquivariantBatchNorm",
    "IsotypicCoordinates",
    "RPPLinear",
    "RPPMLP",
    "with_prior",
    "equivariant_projection",
]
