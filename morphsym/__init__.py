"""morphsym: discrete morphological symmetries of robots, from URDF to G-equivariant networks.

Layers (each imports only those before it): ``groups`` -> ``reps`` -> ``nn`` / ``robots`` ->
``observables`` -> ``experiments`` -> ``cli``. ``import morphsym`` imports nothing else and changes nothing in the
process (no environment variables, no thread settings); ``morphsym.load_symmetry`` is the one name it offers beyond
``__version__``, resolved on first use.
"""

__version__ = "0.1.0"

__all__ = ["__version__", "load_symmetry"]


def __getattr__(name: str):
    """``morphsym.load_symmetry``: :func:`morphsym.robots.spec.load_symmetry`, imported on first access."""
    if name == "load_symmetry":
        from .robots.spec import load_symmetry

        return load_symmetry
    raise AttributeError(f"module 'morphsym' has no attribute {name!r}")
