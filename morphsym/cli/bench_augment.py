"""`morphsym bench augment [--n 1000000] [--dim 54] [--group C2|K4] [--device cpu] [--repeats 3] [--json]`."""

from __future__ import annotations

import json

from .args import add_device_argument, add_seed_argument, group_choice, positive_int


def register(cli) -> None:
    p = cli.subcommand("bench", "augment",
                       help="time batched augmentation: gather (signed permutation) vs dense matmul, as a ratio")
    p.add_argument("--n", type=positive_int, default=1_000_000, help="number of samples (default 1,000,000)")
    p.add_argument("--dim", type=positive_int, default=54, help="sample dimension (default 54, the contact input)")
    p.add_argument("--group", type=group_choice(["C2", "K4"]), default="C2", metavar="{C2,K4}",
                   help="C2: the Mini-Cheetah's contact input rep (default); K4: the same 54 fields on Solo "
                        "(any case)")
    add_device_argument(p, default="cpu")
    p.add_argument("--repeats", type=positive_int, default=3,
                   help="timed repeats; the best is reported (default 3)")
    add_seed_argument(p, "the random data and group elements")
    p.add_argument("--json", action="store_true", help="print one JSON object {gather_s, matmul_s, ratio}")
    p.set_defaults(func=run)


def run(args) -> int:
    from morphsym.bench.augment import run_augment_benchmark
    from morphsym.nn.memory import check_fits

    # the samples, the dense path's stacked product (|G| <= 4 blocks per sample) and the outputs, in float32
    check_fits(f"bench augment --n {args.n:,} --dim {args.dim}", 4 * args.n * args.dim * 7,
               "the samples, the stacked dense product and the outputs in float32", "use a smaller --n")

    res = run_augment_benchmark(n=args.n, dim=args.dim, group=args.group.lower(), repeats=args.repeats,
                                device=args.device, seed=args.seed)
    if args.json:
        print(json.dumps({k: res[k] for k in ("gather_s", "matmul_s", "ratio")}))
        return 0
    print(f"augment {res['n']:,} x {res['dim']} float32 ({res['bytes'] / 2**20:.0f} MiB), G = {res['group']}, "
          f"device {res['device']}, {res['torch_threads']} torch threads, best of {res['repeats']}")
    threads = f" ({res['gather_threads']} threads)" if res["gather_threads"] else ""
    print(f"  gather + sign multiply   : {res['gather_s'] * 1e3:9.1f} ms{threads}")
    if res["gather_1t_s"] is not None:
        print(f"  gather, single-threaded  : {res['gather_1t_s'] * 1e3:9.1f} ms")
    for name, t in res["baselines"].items():
        print(f"  dense matmul ({name:10s}): {t * 1e3:9.1f} ms")
    print(f"  ratio matmul_s / gather_s = {res['ratio']:.2f}  (strongest dense baseline: {res['matmul_baseline']})")
    return 0
