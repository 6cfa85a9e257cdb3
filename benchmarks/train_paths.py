"""Training paths of the equivariant layer vs nn.Linear: ``python benchmarks/train_paths.py [--quick] [--emlp]``."""

from morphsym.bench.train_paths import main

if __name__ == "__main__":
    raise SystemExit(main())
