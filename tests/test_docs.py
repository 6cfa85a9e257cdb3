"""The docs run as written: every fenced Python block of README.md and docs/*.md is executed, and every
`morphsym ...` command line in a fenced block names an existing subcommand with flags it accepts.

Python blocks of one file run in order in one fresh interpreter (later blocks see earlier names), with a
temporary working directory and a timeout. A block is skipped only when the line before its fence is
``<!-- skip: reason -->`` with a non-empty reason. Tracebacks name the Markdown file and line.
New doc pages are picked up automatically.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYTHON_LANGS = {"python", "py", "python3"}
SHELL_LANGS = {"bash", "sh", "shell", "console", ""}
TIMEOUT_S = 300  # per file; each block should run in well under a minute
FENCE = re.compile(r"^```([\w+-]*)[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)
SKIP = re.compile(r"^<!--\s*skip\s*:(.*?)-->\s*$")


@dataclass
class Block:
    path: Path
    line: int  # 1-based line of the first code line
    lang: str
    code: str
    skip: str | None  # the stated reason, "" for a marker without one, None when not marked

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def doc_files() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


def blocks(path: Path) -> list[Block]:
    text = path.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        fence_line = text.count("\n", 0, m.start()) + 1
        before = [ln for ln in text[:m.start()].split("\n")[:-1]]
        prev = next((ln.strip() for ln in reversed(before) if ln.strip()), "")
        sk = SKIP.match(prev)
        out.append(Block(path, fence_line + 1, m.group(1).lower(), m.group(2),
                         sk.group(1).strip() if sk else None))
    return out


def python_blocks(path: Path) -> list[Block]:
    return [b for b in blocks(path) if b.lang in PYTHON_LANGS]


FILES_WITH_PYTHON = [p for p in doc_files() if python_blocks(p)]

RUNNER = r"""
import json, sys, traceback
ns = {"__name__": "__main__"}
for where, line, code in json.load(sys.stdin):
    print(f"--- {where}", flush=True)
    try:
        exec(compile("\n" * (line - 1) + code, where.rsplit(":", 1)[0], "exec"), ns)
    except BaseException:
        traceback.print_exc()
        print(f"DOC BLOCK FAILED: {where}", file=sys.stderr, flush=True)
        sys.exit(1)
"""


def test_there_are_doc_blocks_and_the_readme_has_python():
    assert ROOT / "README.md" in FILES_WITH_PYTHON
    assert len(FILES_WITH_PYTHON) >= 4


def test_skip_markers_state_a_reason():
    for path in doc_files():
        text = path.read_text(encoding="utf-8")
        for i, ln in enumerate(text.split("\n"), 1):
            if re.match(r"^<!--\s*skip\b", ln.strip()):
                m = SKIP.match(ln.strip())
                assert m and m.group(1).strip(), f"{path.relative_to(ROOT)}:{i}: a skip marker needs a reason " \
                                                 "(<!-- skip: why -->)"
        for b in blocks(path):
            if b.skip is not None:
                assert b.lang in PYTHON_LANGS, f"{b.where}: skip markers are only for python blocks"


def _run_python_blocks(path: Path, tmp_path: Path) -> str:
    """Run the file's unmarked python blocks in one fresh interpreter; return its stdout (fail on error)."""
    todo = [(b.where, b.line, b.code) for b in python_blocks(path) if b.skip is None]
    if not todo:
        pytest.skip(f"every python block of {path.name} is marked skip (with a reason)")
    # the doc examples are small: one torch thread each (with 2 threads on a loaded 2-core machine the README
    # tour's 400 training steps took 75 s instead of 6 s, every parallel region waiting for a core)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               MPLBACKEND="Agg", PYTHONHASHSEED="0", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    try:
        out = subprocess.run([sys.executable, "-c", RUNNER], input=json.dumps(todo), capture_output=True,
                             text=True, timeout=TIMEOUT_S, cwd=tmp_path, env=env)
    except subprocess.TimeoutExpired as exc:
        ran = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        last = [ln for ln in ran.split("\n") if ln.startswith("--- ")]
        pytest.fail(f"{path.name}: timed out after {TIMEOUT_S} s in {last[-1][4:] if last else 'the first block'}")
    assert out.returncode == 0, f"{out.stderr[-4000:]}\n(stdout tail: {out.stdout[-1000:]})"
    return out.stdout


@pytest.mark.parametrize("path", [p for p in FILES_WITH_PYTHON if p.name != "README.md"],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_python_blocks_run(path, tmp_path):
    _run_python_blocks(path, tmp_path)


def test_readme_tour_runs_and_learns(tmp_path):
    """README.md's blocks run (as every doc's), and the tour's printed results mean what its comments say."""
    out = [ln for ln in _run_python_blocks(ROOT / "README.md", tmp_path).split("\n") if not ln.startswith("--- ")]
    assert out[0] == "K4 ['e', 'g_s', 'g_t', 'g_r']"
    # EMLP 2 x 128 neurons: about 1/|G| of the MLP's 20,486 parameters; the count printed is the model's
    from morphsym.nn import EMLP
    from morphsym.observables import observation  # (also installs robot.observation; robots never imports it)
    from morphsym.robots import load_robot

    robot = load_robot("solo")
    x_rep, y_rep = observation(robot, ["q_js", "v_js"]).rep, observation(robot, ["com_momentum"]).rep
    assert int(out[1]) == sum(p.numel() for p in EMLP(x_rep, y_rep, hidden_copies=32, num_layers=2).parameters())
    mse = float(re.match(r"test MSE ([0-9.]+) \(predicting the mean: 1.00\)", out[2]).group(1))
    assert 0 < mse < 0.8, "the standardized tour must learn clearly better than predicting the mean"
    eq = float(re.match(r"equivariance error (\S+)$", out[3]).group(1))
    assert eq < 1e-5


# ------------------------------------------------------------------------------------------- CLI lines
def _command_segments(code: str) -> list[tuple[int, list[str], bool]]:
    """(line offset, argv after `morphsym`, parseable) of every morphsym invocation in a shell block.

    ``parseable`` is False for usage synopses (``[--flag]``, ``NAME_OR_FILE``): then only the subcommand and
    the ``--flags`` named are checked.
    """
    out = []
    lines = code.replace("\\\n", " ").split("\n")
    for k, raw in enumerate(lines):
        line = raw.strip()
        if line.startswith("$ "):
            line = line[2:]
        try:
            words = shlex.split(line, comments=True)
        except ValueError:
            words = line.split()
        synopsis = any(w.startswith("[") or w.endswith("]") or "|" in w for w in words)
        seg: list[list[str]] = [[]]
        for w in words:
            if w in ("&&", "||", ";", "|"):
                seg.append([])
            else:
                seg[-1].append(w)
        for s in seg:
            if s[:1] == ["morphsym"]:
                out.append((k, s[1:], not synopsis))
            elif s[:3] in (["python", "-m", "morphsym"], ["python3", "-m", "morphsym"]):
                out.append((k, s[3:], not synopsis))
            elif s[:3] in (["python", "-m", "morphsym.bench.isotypic"], ["python3", "-m", "morphsym.bench.isotypic"]):
                out.append((k, ["bench", "layers", "--isotypic"] + s[3:], not synopsis))
    return out


def _cli_lines():
    for path in doc_files():
        for b in blocks(path):
            if b.lang in SHELL_LANGS:
                for k, argv, parseable in _command_segments(b.code):
                    yield f"{path.relative_to(ROOT)}:{b.line + k}", argv, parseable


def _subparsers(parser):
    import argparse

    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _resolve(parser, argv: list[str]):
    """(the subcommand's parser, the remaining argv, the command words)."""
    words = []
    while (sub := _subparsers(parser)) is not None and argv and argv[0] in sub.choices:
        words.append(argv[0])
        parser, argv = sub.choices[argv[0]], argv[1:]
    return parser, argv, words


def test_every_documented_command_exists_and_its_flags_parse():
    lines = list(_cli_lines())
    assert len(lines) >= 10, "expected the docs to show morphsym commands"
    problems = _cli_problems(lines)
    assert not problems, "\n".join(problems)


def test_the_cli_check_catches_drift():
    drift = "\n".join(["morphsym bench augment --gruop k4", "morphsym identfy solo",
                        "morphsym show ROBOT [--colour red]", "morphsym bench layers --isotypic --widht 8",
                        "python -m morphsym experiment com --quick --models", "morphsym robots --json  # fine"])
    lines = [(f"drift:{k}", argv, ok) for k, argv, ok in _command_segments(drift)]
    problems = _cli_problems(lines)
    assert len(problems) == 5 and not any("drift:5" in p for p in problems), problems


def _cli_problems(lines) -> list[str]:
    import contextlib
    import io

    from morphsym.bench.isotypic import build_parser as isotypic_parser
    from morphsym.cli.main import build_parser

    root = build_parser()
    problems = []
    for where, argv, parseable in lines:
        parser, rest, words = _resolve(root, argv)
        if _subparsers(parser) is not None and not (rest and rest[0].startswith("-")):
            problems.append(f"{where}: `morphsym {' '.join(argv)}`: no such command")
            continue
        checks = [(parser, rest)]
        if words[:2] == ["bench", "layers"] and "--isotypic" in rest:  # the arguments after it go to its parser
            i = rest.index("--isotypic")
            checks = [(parser, rest[:i]), (isotypic_parser("morphsym bench layers --isotypic"), rest[i + 1:])]
        for parser, rest in checks:
            if not parseable:  # a synopsis: every --flag it names must exist
                known = {s for a in parser._actions for s in a.option_strings}
                flags = {f.split("=")[0].strip("[]") for w in rest for f in w.split("|")
                         if f.lstrip("[").startswith("--")}
                unknown = sorted(f for f in flags if f not in known)
                if unknown:
                    problems.append(f"{where}: `morphsym {' '.join(words)}` has no flag(s) {', '.join(unknown)}")
                continue
            err = io.StringIO()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    parser.parse_args(rest)
            except SystemExit as exc:
                if exc.code not in (0, None):
                    why = err.getvalue().strip().split("\n")[-1]
                    problems.append(f"{where}: `morphsym {' '.join(argv)}` does not parse: {why}")
    return problems
