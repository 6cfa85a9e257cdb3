"""EMLP vs MLP train steps under a competing CPU load; see morphsym/bench/contention.py (`morphsym bench
contention`)."""

from morphsym.bench.contention import main

if __name__ == "__main__":
    raise SystemExit(main())
