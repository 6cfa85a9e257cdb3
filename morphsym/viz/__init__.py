"""Pictures of morphological symmetries: orbit renders, Cayley diagrams and an interactive web viewer.

Submodules import matplotlib, Pinocchio and viser lazily; ``import morphsym.viz`` stays light.
"""

from .cayley import cayley_edges, cayley_layout, draw_cayley
from .orbit import OrbitConfiguration, orbit_configurations, transform_momentum

__all__ = ["cayley_edges", "cayley_layout", "draw_cayley", "OrbitConfiguration", "orbit_configurations",
           "transform_momentum"]
