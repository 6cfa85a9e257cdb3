"""The public surface stays typed: mypy (a dev dependency; settings and files in pyproject.toml's [tool.mypy])
reports no error in groups, reps, irreps, observables, rl and nn, and the API reference builds from their
docstrings without a pdoc warning (tools/api_docs.sh). Without mypy / pdoc installed these are skipped, except
where MORPHSYM_REQUIRE_DEV_TOOLS=1 (the CI, which installs the dev extra) makes a missing tool a failure."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow  # mypy over the public packages: about 20 s, pdoc about 15 s


def _missing(tool: str) -> None:
    msg = f"{tool} is a dev dependency (pip install -e .[dev]) but is not installed next to this Python"
    if os.environ.get("MORPHSYM_REQUIRE_DEV_TOOLS") == "1":
        pytest.fail(msg)
    pytest.skip(msg)


def _mypy_command() -> list[str]:
    """mypy of this Python, else a mypy on PATH pointed at this Python's packages (numpy, torch stubs)."""
    if importlib.util.find_spec("mypy") is not None:
        return [sys.executable, "-m", "mypy"]
    exe = shutil.which("mypy")
    if exe is None:
        _missing("mypy")
    return [str(exe), "--python-executable", sys.executable]


def test_public_packages_pass_mypy(tmp_path):
    cmd = _mypy_command() + ["--cache-dir", str(tmp_path / "cache"), "--no-error-summary"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, f"mypy (files in pyproject.toml) reports:\n{out.stdout}{out.stderr}"


def test_mypy_checks_the_public_packages():
    """The configured files are the public packages (a narrowed list would pass vacuously)."""
    import tomllib

    files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]["files"]
    for pkg in ("morphsym/groups.py", "morphsym/reps.py", "morphsym/irreps.py", "morphsym/observables",
                "morphsym/rl", "morphsym/nn"):
        assert pkg in files and (ROOT / pkg).exists(), pkg


def test_api_reference_builds_without_warnings(tmp_path):
    if importlib.util.find_spec("pdoc") is None:
        _missing("pdoc")
    out = subprocess.run(["bash", str(ROOT / "tools" / "api_docs.sh"), str(tmp_path / "api")], cwd=ROOT,
                         capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHON": sys.executable})
    assert out.returncode == 0, out.stdout + out.stderr
    pages = {p.relative_to(tmp_path / "api").as_posix() for p in (tmp_path / "api").rglob("*.html")}
    for page in ("morphsym/groups.html", "morphsym/nn.html", "morphsym/rl.html", "morphsym/observables.html"):
        assert page in pages, sorted(pages)
    assert "EquivariantLinear" in (tmp_path / "api" / "morphsym" / "nn.html").read_text()
