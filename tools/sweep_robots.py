"""Identify every robot description installable offline and tabulate group, residuals and time per model.

Sources (each skipped when its package is not installed): example-robot-data's URDFs (``erd``), gymnasium's
MuJoCo models (``gym``), dm_control's MJCF models (``dmc``, suite and locomotion assets), MuJoCo's own test
models (``mujoco``), and any folder given with ``--dir`` (e.g. a wheel's data unpacked by hand: pybullet ships
``pybullet_data`` with URDF and MJCF files). Files whose root element is neither ``<robot>`` nor ``<mujoco>``
(MJCF include fragments, SDF, ...) are not models and are left out of the table.

    python tools/sweep_robots.py --out sweep.csv --markdown sweep.md
    python tools/sweep_robots.py --sources erd gym --timeout 60
    python tools/sweep_robots.py --sources none --dir /tmp/pybullet_data --out pb.csv

Per model: outcome (the group name, ``C1`` for no symmetry, or ``refused`` with the one-line message), order,
base, joints, max centroidal-momentum and mass-matrix residuals, load and identify seconds. A model that takes
longer than ``--timeout`` seconds is reported as ``timeout``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
import warnings
from pathlib import Path

SOURCES = ("erd", "gym", "dmc", "mujoco")
FIELDS = ["source", "model", "outcome", "order", "base", "joints", "residual_cm", "residual_mm", "approximate",
          "load_s", "identify_s", "message"]


class _Timeout(Exception):
    pass


def _package_dir(module: str) -> Path | None:
    try:
        mod = __import__(module)
    except Exception:  # noqa: BLE001 - any import failure: the source is skipped
        return None
    return Path(mod.__file__).resolve().parent


def model_files(sources, dirs) -> list[tuple[str, Path, Path]]:
    """(source, root folder, file) for every candidate file of the chosen sources and folders."""
    out = []
    if "erd" in sources:
        try:
            from morphsym.robots.library import _erd_dir

            root = _erd_dir()
            out += [("erd", root, p) for p in sorted(root.rglob("*.urdf"))]
        except Exception:  # noqa: BLE001 - example-robot-data not installed
            pass
    for name, module, sub, pattern in (("gym", "gymnasium", "envs/mujoco/assets", "*.xml"),
                                       ("dmc", "dm_control", ".", "*.xml"),
                                       ("mujoco", "mujoco", "testdata", "*")):
        base = _package_dir(module) if name in sources else None
        if base is not None and (base / sub).is_dir():
            root = (base / sub).resolve()
            out += [(name, root, p) for p in sorted(root.rglob(pattern)) if p.suffix in (".xml", ".urdf")]
    for d in dirs:
        root = Path(d).resolve()
        out += [(root.name, root, p) for p in sorted(root.rglob("*")) if p.suffix in (".xml", ".urdf", ".mjcf")]
    return out


def _root_element(path: Path) -> str | None:
    from morphsym.robots.mjcf import root_element

    try:
        return root_element(path.read_text(errors="replace")[:1 << 20])
    except OSError:
        return None


def sweep_one(path: Path, n_samples: int, timeout: float) -> dict:
    """The table row of one model (without source and model name)."""
    from morphsym.robots import identify, load_robot

    row = {"outcome": "", "order": "", "base": "", "joints": "", "residual_cm": "", "residual_mm": "",
           "approximate": "", "load_s": "", "identify_s": "", "message": ""}

    def expired(signum, frame):
        raise _Timeout()

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = load_robot(path)
            t1 = time.perf_counter()
            row.update(load_s=f"{t1 - t0:.2f}", base="floating" if robot.floating_base else "fixed",
                       joints=len(robot.joint_names))
            sym = identify(robot, allow_trivial=True, n_samples=n_samples)
        t2 = time.perf_counter()
        res = {k: max([x for x in v if x == x] or [0.0]) for k, v in sym.residuals.items()}
        row.update(outcome=sym.group.name, order=len(sym.group), identify_s=f"{t2 - t1:.2f}",
                   residual_cm=f"{res.get('centroidal_momentum', 0.0):.1e}",
                   residual_mm=f"{res.get('mass_matrix', 0.0):.1e}",
                   approximate=" ".join(f"{a['name']}({max(a['residuals'].values()):.1e})"
                                        for a in getattr(sym, "approximate", [])),
                   message="; ".join(getattr(robot, "load_notes", []))[:160])
    except _Timeout:
        row.update(outcome="timeout", message=f"over {timeout:g} s")
    except (ValueError, FileNotFoundError, OSError, RuntimeError, MemoryError) as exc:
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        # the model's own path is the table's row already: leave this machine's folders out of the message
        line = line.replace(str(path), Path(path).name).replace(str(Path(path).parent) + "/", "")
        row.update(outcome="refused", message=line[:200])
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    if not row["load_s"]:
        row["load_s"] = f"{time.perf_counter() - t0:.2f}"
    return row


def markdown(rows: list[dict]) -> str:
    """The rows as a markdown table, then the outcome counts per source."""
    from collections import Counter

    lines = ["| " + " | ".join(FIELDS) + " |", "|" + "---|" * len(FIELDS)]
    for r in rows:
        lines.append("| " + " | ".join(str(r.get(k, "")).replace("|", "/") for k in FIELDS) + " |")
    lines += ["", "| source | models | outcomes |", "|---|---|---|"]
    for src in dict.fromkeys(r["source"] for r in rows):
        c = Counter(r["outcome"] if r["outcome"] in ("refused", "timeout") else r["outcome"]
                    for r in rows if r["source"] == src)
        lines.append(f"| {src} | {sum(c.values())} | " + ", ".join(f"{k} {v}" for k, v in c.most_common()) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sources", nargs="+", default=list(SOURCES), choices=SOURCES + ("none",),
                   help="which installed packages to sweep (default all: erd gym dmc mujoco)")
    p.add_argument("--dir", action="append", default=[], help="also sweep every URDF/MJCF file under this folder")
    p.add_argument("--samples", type=int, default=4, help="random states per element check (default 4)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per model (default 120)")
    p.add_argument("--out", default=None, help="write the table as CSV here")
    p.add_argument("--markdown", default=None, help="write the table as markdown here (default: stdout)")
    args = p.parse_args(argv)
    from morphsym.io import atomic_write_text, write_csv

    rows = []
    files = model_files([s for s in args.sources if s != "none"], args.dir)
    for k, (src, root, path) in enumerate(files):
        if _root_element(path) not in ("robot", "mujoco"):
            continue
        row = {"source": src, "model": path.relative_to(root).as_posix(), **sweep_one(path, args.samples,
                                                                                       args.timeout)}
        rows.append(row)
        print(f"[{k + 1}/{len(files)}] {src}:{row['model']}: {row['outcome']} ({row['load_s']} + "
              f"{row['identify_s'] or '-'} s) {row['message'][:100]}", file=sys.stderr, flush=True)
        if args.out and len(rows) % 25 == 0:  # partial results survive an interrupted sweep
            write_csv(args.out, rows, FIELDS)
    if args.out:
        write_csv(args.out, rows, FIELDS)
    table = markdown(rows)
    if args.markdown:
        atomic_write_text(args.markdown, table)
    else:
        print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
