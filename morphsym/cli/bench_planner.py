"""`morphsym bench planner [--groups ...] [--threads 1,2] [--modes train,eval] [--widths ...] [--batches ...]`."""

from __future__ import annotations


def register(cli) -> None:
    p = cli.subcommand("bench", "planner",
                       help="EMLP paths (orbit, isotypic blocks, isotypic dense) and the planner's automatic choice "
                            "against the plain MLP: time ratios per group, threads, mode, width and batch, and the "
                            "speed targets")
    from morphsym.bench.planner import add_arguments

    add_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from morphsym.bench.planner import run as run_planner

    return run_planner(args)
