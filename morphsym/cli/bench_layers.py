"""`morphsym bench layers [--quick] [--json] [--groups C2,K4] [--batch N] [--cases perm,gru,conv2d] [--isotypic]`."""

from __future__ import annotations

import argparse
import importlib.util


def register(cli) -> None:
    p = cli.subcommand("bench", "layers",
                       help="equivariant layers vs torch.nn of the same size: build time, storage, params, "
                            "train/eval time ratios")
    from morphsym.bench.layers import add_arguments

    add_arguments(p)
    p.add_argument("--isotypic", nargs=argparse.REMAINDER, default=None, metavar="ARGS",
                   help="run the isotypic fast-path benchmark instead; the arguments after it go to it "
                        "(`morphsym bench layers --isotypic --help` lists them)")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.isotypic is not None:
        if importlib.util.find_spec("morphsym.bench.isotypic") is None:
            raise ValueError("--isotypic needs morphsym.bench.isotypic, which is not installed in this version")
        from morphsym.bench import isotypic

        return int(isotypic.main(list(args.isotypic), prog="morphsym bench layers --isotypic") or 0)
    from morphsym.bench.layers import run as run_layers

    return run_layers(args)
