"""Helpers shared by the ``test_*_bad_input.py`` files: running the CLI on bad input, snapshots of a folder, a
2-d rotation and a robot name that is broken mathtext.

Only numpy is imported at module level (``morphsym.cli`` is imported inside the CLI helpers), so light-core test
files may import this module too.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import numpy as np

#: a robot name / title that matplotlib's mathtext cannot parse: it must be drawn as plain text
MATH = "$\\foo{$"


def snapshot(root: Path) -> dict:
    """{path: (file type, content hash or link target)} of everything under ``root`` (lstat, links kept)."""
    snap = {}
    for p in sorted(root.rglob("*")):
        st = os.lstat(p)
        if stat.S_ISREG(st.st_mode):
            snap[p] = ("file", hashlib.sha256(p.read_bytes()).hexdigest(), stat.S_IMODE(st.st_mode))
        elif stat.S_ISLNK(st.st_mode):
            snap[p] = ("link", os.readlink(p))
        else:
            snap[p] = (stat.S_IFMT(st.st_mode),)
    return snap


def cli(capsys, *argv) -> tuple[int, str]:
    """(exit code, first line of stderr); stderr must hold no traceback."""
    from morphsym.cli.main import main

    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, (err.strip().splitlines() or [""])[0]


def cli_or_usage(argv, capsys) -> tuple[int, str]:
    """(exit status, last stderr line starting with 'morphsym'), argparse's exit included."""
    from morphsym.cli.main import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse: usage + one error line
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("morphsym")]
    return rc, lines[-1] if lines else ""


def rotation(n: int) -> np.ndarray:
    """The 2-d rotation by 2 pi / n."""
    t = 2 * np.pi / n
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
