"""Bad input to ``show`` and ``view``: configurations, resolutions, hosts, robot names that look like mathtext."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from bad_input_checks import MATH, cli_or_usage

from morphsym.cli.main import main


# --- show --config: every value real and finite, the file read as a bounded regular file ------------------------
@pytest.fixture(scope="module")
def solo():
    from morphsym.robots import load_robot

    robot = load_robot("solo")
    robot.symmetry  # noqa: B018 - identify once
    return robot


@pytest.mark.parametrize("content,match", [
    ({"q": [math.inf] + [0.0] * 11}, "'q' in .* holds 1 non-finite value"),
    ({"q": [0.0] * 12, "v": [1e400] + [0.0] * 11}, "'v' in .* holds 1 non-finite value"),
    ({"q": [True, False] + [0.0] * 10}, "'q' in .* must hold real numbers, got a boolean"),
    ({"q": "abc"}, "'q' in .* must hold real numbers, got strings"),
    ({"q": None}, "'q' in .* must hold real numbers, got objects"),
])
def test_show_configuration_values_are_checked(solo, tmp_path, content, match):
    from morphsym.viz.show import ConfigError, resolve_configuration

    path = tmp_path / "config.json"
    path.write_text(json.dumps(content).replace("Infinity", "1e400"))
    with pytest.raises(ConfigError, match=match):
        resolve_configuration(solo, str(path))


def test_show_configuration_npz_complex_and_nan(solo, tmp_path):
    from morphsym.viz.show import ConfigError, resolve_configuration

    np.savez(tmp_path / "c.npz", q=np.ones(12) * 1j)
    with pytest.raises(ConfigError, match="got complex numbers"):
        resolve_configuration(solo, str(tmp_path / "c.npz"))
    np.savez(tmp_path / "n.npz", q=np.zeros(12), v=np.full(18, np.inf))
    with pytest.raises(ConfigError, match="'v' in .* holds 18 non-finite"):
        resolve_configuration(solo, str(tmp_path / "n.npz"))
    np.savez(tmp_path / "ok.npz", q=np.full(12, 0.1))
    q, v = resolve_configuration(solo, str(tmp_path / "ok.npz"))
    assert np.allclose(q[7:], 0.1) and np.all(np.isfinite(v))


def test_show_huge_dpi_is_one_line(capsys, tmp_path):
    rc, line = cli_or_usage(["show", "solo", "--dpi", "100000", "--out", tmp_path / "o.png"], capsys)
    assert rc == 2 and "too large" in line and "use a smaller dpi" in line
    assert not (tmp_path / "o.png").exists()


def test_view_host_that_cannot_be_served_is_one_line(capsys):
    pytest.importorskip("viser")
    rc, line = cli_or_usage(["view", "solo", "--host", "bogus.invalid", "--port", "8099"], capsys)
    assert rc == 2 and line.startswith("morphsym: error: --host bogus.invalid: cannot resolve it"), line


def test_show_draws_a_robot_named_like_broken_mathtext(tmp_path, capsys):
    from xml.sax.saxutils import quoteattr

    from morphsym.robots.library import resolve

    head, rest = resolve("bolt")[1].read_text().split("<robot", 1)
    urdf = tmp_path / "bolt.urdf"
    urdf.write_text(f"{head}<robot name={quoteattr(MATH)}>{rest.split('>', 1)[1]}")
    rc = main(["show", str(urdf), "--out", str(tmp_path / "o.png"), "--cayley", str(tmp_path / "c.png")])
    assert "Traceback" not in capsys.readouterr().err
    assert rc == 0 and (tmp_path / "o.png").stat().st_size > 0 and (tmp_path / "c.png").stat().st_size > 0
