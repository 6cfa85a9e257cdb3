"""Identification time of synthetic chains and trees of 10 to 1,000 links (load + identify, one process).

    PYTHONPATH=. python benchmarks/identify_scaling.py [--links 10,100,300,1000] [--shapes chain,tree,star]

Links count the base: n links are n - 1 movable joints (a 1,000-link chain is as deep as a URDF may be,
``MAX_TREE_DEPTH``). Shapes (all :func:`morphsym.robots.synthetic.radial`, so the true group is known): ``chain``
one leg of n - 1 joints (C2, the leg's own mirror), ``tree`` two legs of (n - 1) // 2 joints (K4), ``star``
(n - 1) // 10 legs of 10 joints (D_{(n-1)/10}). A chain's mass matrix is dense (n(n+1)/2 pattern pairs), so its
dynamics checks cost O(n^2) per candidate whatever the code; the tree matching and the group closure are near linear.
Prints one row per robot and the group found next to the expected one (``ok``); no assertions on time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def _robot_text(shape: str, links: int):
    from morphsym.robots import synthetic

    joints = max(links - 1, 1)
    if shape == "chain":
        return synthetic.radial(1, joints), "C2"
    if shape == "tree":
        return synthetic.radial(2, max(joints // 2, 1)), "K4"
    if shape == "star":
        n = max(joints // 10, 1)
        return synthetic.radial(n, 10), {1: "C2", 2: "K4"}.get(n, f"D{n}")
    raise ValueError(f"unknown shape {shape!r} (chain, tree or star)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--links", default="10,100,300,1000", help="comma-separated link counts (the base included)")
    ap.add_argument("--shapes", default="chain,tree,star", help="comma-separated shapes: chain, tree, star")
    args = ap.parse_args(argv)
    links = [int(x) for x in args.links.split(",") if x.strip()]
    shapes = [x.strip().lower() for x in args.shapes.split(",") if x.strip()]
    if not links or min(links) < 1:
        ap.error(f"--links must be positive integers, got {args.links!r}")

    import numpy  # noqa: F401  (imports outside the timings)
    import pinocchio  # noqa: F401
    import scipy.sparse.csgraph  # noqa: F401
    import scipy.spatial  # noqa: F401

    from morphsym.robots import identify, load_robot, synthetic

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {load:.2f} at the start")
    print(f"{'shape':>6} {'links':>6} {'joints':>6} {'load s':>7} {'identify s':>10} {'group':>6} {'expected':>8}  ok")
    total = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for shape in shapes:
            for n in links:
                text, expected = _robot_text(shape, n)
                path = synthetic.write(text, Path(tmp) / f"{shape}{n}.urdf")
                t0 = time.perf_counter()
                robot = load_robot(path)
                t1 = time.perf_counter()
                sym = identify(robot, allow_trivial=True)
                t2 = time.perf_counter()
                name = sym.group.name
                print(f"{shape:>6} {n:>6} {robot.nv_j:>6} {t1 - t0:>7.2f} {t2 - t1:>10.2f} {name:>6} {expected:>8}  "
                      f"{'yes' if name == expected else 'NO'}", flush=True)
    print(f"# total {time.perf_counter() - total:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
