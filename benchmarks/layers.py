"""Equivariant layers vs torch.nn of the same size: ``python benchmarks/layers.py [--quick] [--json]``."""

from morphsym.bench.layers import main

if __name__ == "__main__":
    raise SystemExit(main())
