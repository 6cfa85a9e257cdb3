"""Load + identify radial robots of n legs (3 joints each), each n in a fresh subprocess: time, peak memory, group.

    PYTHONPATH=. python benchmarks/radial_scale.py [--legs 8,12,24,50,100,200] [--joints 3]

Peak memory is the subprocess's ``ru_maxrss`` (the whole interpreter, NumPy/Pinocchio/SciPy imports included),
minus nothing; ``import s`` is the interpreter's RSS after the imports, before loading the robot, for reference.
Target: 200 legs x 3 joints in < 30 s and < 2 GB in total, with cost about linear in the joints.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
import numpy as np, pinocchio, scipy.sparse.csgraph, scipy.spatial  # noqa: F401  (imports outside the timing)
from morphsym.robots import identify, load_robot, synthetic
n, nj, path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
synthetic.write(synthetic.radial(n, nj), path)
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
robot = load_robot(path)
t1 = time.perf_counter()
sym = identify(robot)
t2 = time.perf_counter()
print(json.dumps({"n": n, "joints": robot.nv_j, "load_s": t1 - t0, "identify_s": t2 - t1,
                  "rss_import_mb": rss0 / 1024,
                  "rss_peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "group": sym.group.name, "order": len(sym.group), "expected": f"D{n}",
                  "verified": len(sym.verified_elements) if sym.verified_elements else len(sym.group)}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--legs", default="8,12,24,50,100,200", help="comma-separated leg counts")
    ap.add_argument("--joints", type=int, default=3, help="joints per leg")
    ap.add_argument("--timeout", type=float, default=600, help="seconds per robot")
    args = ap.parse_args(argv)
    legs = [int(x) for x in args.legs.split(",") if x.strip()]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in legs:
            path = str(Path(tmp) / f"radial{n}.urdf")
            try:
                out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(args.joints), path], capture_output=True,
                                     text=True, timeout=args.timeout, check=True)
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            except subprocess.TimeoutExpired:
                rows.append({"n": n, "error": f"timeout after {args.timeout:g} s"})
            except subprocess.CalledProcessError as exc:
                rows.append({"n": n, "error": (exc.stderr.strip().splitlines() or ["failed"])[-1]})
    print(f"{'legs':>5} {'joints':>6} {'load s':>7} {'identify s':>10} {'total s':>8} {'peak MB':>8} {'import MB':>9} "
          f"{'group':>6} {'verified':>8}  ok")
    for r in rows:
        if "error" in r:
            print(f"{r['n']:>5}  error: {r['error']}")
            continue
        total = r["load_s"] + r["identify_s"]
        ok = r["group"] == r["expected"] and r["order"] == 2 * r["n"]
        print(f"{r['n']:>5} {r['joints']:>6} {r['load_s']:>7.2f} {r['identify_s']:>10.2f} {total:>8.2f} "
              f"{r['rss_peak_mb']:>8.0f} {r['rss_import_mb']:>9.0f} {r['group']:>6} {r['verified']:>8}  "
              f"{'yes' if ok else 'NO (expected ' + r['expected'] + ')'}")
    good = [r for r in rows if "error" not in r]
    if len(good) >= 2:
        a, b = good[0], good[-1]
        t = lambda r: r["load_s"] + r["identify_s"]  # noqa: E731
        print(f"joints x{b['joints'] / a['joints']:.1f} -> time x{t(b) / t(a):.1f} "
              f"({a['n']} -> {b['n']} legs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
