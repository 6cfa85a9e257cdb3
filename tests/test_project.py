"""The README's two set-up commands are the ones CI runs, and the CLI is reachable both ways."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)
    assert len(blocks) >= 2, "README must start with two bash blocks: install + main job, tests"
    return blocks[0].strip(), blocks[1].strip()


def test_ci_runs_the_readme_commands():
    install, tests = _readme_commands()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert install in ci, "the README's install command must appear verbatim in .ci/run"
    assert tests in ci, "the README's test command must appear verbatim in .ci/run"
    assert "pytest" in tests and "pip install" in install


def test_python_dash_m_and_help():
    out = subprocess.run([sys.executable, "-m", "morphsym", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "morphsym" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "morphsym", "no-such-command"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2


def test_readme_tour_runs():
    text = (ROOT / "README.md").read_text()
    tour = re.findall(r"```python\n(.*?)\n```", text, flags=re.S)[0]
    out = subprocess.run([sys.executable, "-c", tour], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split("\n")
    assert lines[0].startswith("K4 ['e', 'g_s', 'g_t', 'g_r']")
    assert 0 < int(lines[1]) < 8000  # EMLP of 2 x 128 neurons: about 1/4 of the MLP's 20,486 parameters
