"""Regenerate (or check) the results tables of the docs from the raw per-run CSVs under ``docs/results/``.

A table in a docs page that comes from a CSV carries a marker on the line above it::

    <!-- table: com docs/results/com-solo-k4-h128.csv --fractions 0.05,0.1,0.25 -->
    <!-- table: rl docs/results/rl_full.csv --eval-steps 500 -->
    <!-- table: rl docs/results/rl_blind.csv --methods plain,gru,gru-mirror,equivariant-gru -->

and this tool replaces the markdown table that follows each marker with the one computed from the CSV: mean +-
sample sd (ddof 1, :func:`morphsym.stats.mean_sd`) over the seeds of each cell. ``com``: rows are training
fractions, columns the models, cells ``mean +- sd (n=N, how the runs stopped)``; ``rl``: one row per method, the
evaluation return, episode length, symmetry index, contact asymmetry and wall time per run.

Usage (from the repository root): ``python tools/results_tables.py docs/results.md docs/rl.md`` rewrites the
tables in place; ``--check`` only reports the tables that differ and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import shlex
import sys
from collections import defaultdict
from pathlib import Path

from morphsym.io import atomic_write_text, read_regular_text
from morphsym.stats import mean_sd

MARKER = re.compile(r"^<!-- table: (.+?) -->\s*$")
COM_MODELS = {"mlp": "MLP", "mlp-aug": "MLP-aug", "emlp": "EMLP"}
RL_METHODS = ("plain", "aug", "mirror", "equivariant")
RL_COLUMNS = (("return", "eval return"), ("episode_length", "episode length (of {steps})"),
              ("symmetry_index", "symmetry index"), ("contact_asymmetry", "contact asymmetry"),
              ("wall_s", "wall per run (s)"))


class TableError(ValueError):
    """A marker or CSV the tables cannot be built from."""


def read_rows(path: Path) -> list[dict]:
    """The CSV's rows as dicts of strings."""
    return list(csv.DictReader(read_regular_text(path, what="results CSV").splitlines()))


def _decimals(x: float, digits: int) -> int:
    """Decimal places that show ``digits`` significant digits of ``x`` (0 for large numbers)."""
    return max(0, digits - 1 - math.floor(math.log10(abs(x)))) if x else 0


def fmt_mean_sd(values: list[float]) -> str:
    """``mean +- sd``: the sd to two significant digits, the mean to three or to the sd's last place, whichever is
    finer (scientific notation below 1e-3)."""
    m, s = mean_sd(values)
    if not (math.isfinite(m) and math.isfinite(s)):
        return f"{m} +- {s}"
    if 0 < abs(m) < 1e-3:
        return f"{m:.3g} +- {s:.2g}"
    sd_place = _decimals(s, 2) if s else 0
    sd = f"{round(s, -math.floor(math.log10(s)) + 1):.{sd_place}f}" if s else "0"
    return f"{m:.{max(sd_place, _decimals(m, 3))}f} +- {sd}"


def _stopping(rows: list[dict]) -> str:
    """``all stopped early`` / ``capped`` / ``K capped``: how the runs of a cell ended."""
    capped = sum(r["stopped"] == "cap" for r in rows)
    return "capped" if capped == len(rows) else "all stopped early" if capped == 0 else f"{capped} capped"


def com_table(rows: list[dict], fractions: list[str], models: list[str], digits: int = 3) -> list[str]:
    """Test MSE per (fraction, model): ``m +- sd (n=N, stopping)``, or ``pending`` where no run finished."""
    cells = defaultdict(list)
    for r in rows:
        cells[(float(r["fraction"]), r["model"])].append(r)
    n_train = {float(r["fraction"]): int(r["n_train"]) for r in rows}
    out = ["| n_train (fraction) | " + " | ".join(COM_MODELS.get(m, m) for m in models) + " |",
           "|---" * (len(models) + 1) + "|"]
    for f in fractions:
        line = []
        for m in models:
            runs = cells.get((float(f), m), [])
            if not runs:
                line.append("pending")
                continue
            mean, sd = mean_sd([float(r["test_mse"]) for r in runs])
            line.append(f"{mean:.{digits}f} +- {sd:.{digits}f} (n={len(runs)}, {_stopping(runs)})")
        n = f"{n_train[float(f)]:,}" if float(f) in n_train else "?"
        out.append(f"| {n} ({f}) | " + " | ".join(line) + " |")
    return out


def rl_table(rows: list[dict], eval_steps: int, methods=RL_METHODS) -> list[str]:
    """Per method (``methods`` order): mean +- sd over seeds of each column of :data:`RL_COLUMNS`."""
    heads = [h.format(steps=eval_steps) for _, h in RL_COLUMNS]
    out = ["| method | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
    for method in methods:
        runs = [r for r in rows if r["method"] == method]
        if not runs:
            raise TableError(f"no rows for method {method!r}")
        out.append(f"| {method} | " + " | ".join(fmt_mean_sd([float(r[c]) for r in runs]) for c, _ in RL_COLUMNS)
                   + " |")
    return out


def build(spec: str, root: Path) -> list[str]:
    """The table a marker's ``spec`` (``KIND CSV [options]``) asks for, CSV relative to ``root``."""
    p = argparse.ArgumentParser(prog="table", add_help=False, exit_on_error=False)
    p.add_argument("kind", choices=("com", "rl"))
    p.add_argument("csv")
    p.add_argument("--fractions", default="0.05,0.1,0.25,0.5,1.0")
    p.add_argument("--models", default="mlp,mlp-aug,emlp")
    p.add_argument("--digits", type=int, default=3)
    p.add_argument("--eval-steps", type=int, default=500)
    p.add_argument("--methods", default=",".join(RL_METHODS))
    try:
        a = p.parse_args(shlex.split(spec))
    except (argparse.ArgumentError, SystemExit) as exc:
        raise TableError(f"bad table marker {spec!r}: {exc}") from None
    rows = read_rows(root / a.csv)
    if a.kind == "com":
        return com_table(rows, a.fractions.split(","), a.models.split(","), a.digits)
    return rl_table(rows, a.eval_steps, a.methods.split(","))


def regenerate(text: str, root: Path) -> str:
    """``text`` with the table after every marker replaced by the one built from its CSV."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        out.append(lines[i])
        m = MARKER.match(lines[i])
        i += 1
        if not m:
            continue
        if i >= len(lines) or not lines[i].startswith("|"):
            raise TableError(f"marker {m.group(1)!r} is not followed by a table")
        while i < len(lines) and lines[i].startswith("|"):
            i += 1
        out.extend(build(m.group(1), root))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pages", nargs="+", help="markdown pages with table markers")
    p.add_argument("--check", action="store_true", help="report stale tables instead of rewriting them")
    p.add_argument("--root", default=".", help="folder the markers' CSV paths are relative to (default .)")
    args = p.parse_args(argv)
    stale = []
    for page in args.pages:
        text = read_regular_text(page, what="docs page")
        new = regenerate(text, Path(args.root))
        if new != text:
            stale.append(page)
            if not args.check:
                atomic_write_text(page, new)
    for page in stale:
        print(f"{page}: {'stale tables' if args.check else 'tables rewritten'}")
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
