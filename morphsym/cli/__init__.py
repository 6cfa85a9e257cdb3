"""Command-line interface. Each module in this package defines ``register(cli)`` (see ``main.CLI``)."""
