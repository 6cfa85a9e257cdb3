"""Deep nesting in any JSON or YAML morphsym parses: one guard (``morphsym.io.parse_json`` / ``parse_yaml`` /
``check_nesting``), a one-line error instead of a raw RecursionError, at every place that reads such a file."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest
import torch

from morphsym.cli.main import main
from morphsym.io import MAX_NESTING, NestingError, check_nesting, parse_json, parse_yaml

DEEP = 5000  # Python's recursive parsers and walkers fail near 1000


def _deep_list(n: int = DEEP) -> str:
    return "[" * n + "]" * n


def _cli(capsys, *argv) -> tuple[int, str]:
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err and "RecursionError" not in err
    return rc, (err.strip().splitlines() or [""])[0]


@pytest.mark.light
def test_parse_json_and_yaml_refuse_deep_nesting_and_read_the_rest():
    with pytest.raises(NestingError, match=f"more than {MAX_NESTING} levels"):
        parse_json('{"q": ' + _deep_list() + "}", what="x.json")
    block = "a:\n" + "".join(" " * (i + 1) + f"k{i}:\n" for i in range(DEEP))
    for text in (block, "a: " + "[" * 150 + "]" * 150):
        with pytest.raises(NestingError):
            parse_yaml(text, what="x.yaml")
    # brackets inside strings do not count, and nesting up to the limit is read
    assert parse_json(json.dumps({"s": "[" * 500, "v": json.loads(_deep_list(MAX_NESTING - 1))}))["s"] == "[" * 500
    assert parse_yaml("s: '" + "[" * 500 + "'\nv: " + _deep_list(50))["s"] == "[" * 500
    check_nesting("- - - 1\n", "yaml")


def test_identify_spec_deeply_nested(tmp_path, capsys):
    for name, text in [("deep.json", '{"robot": "bolt", "joints": ' + _deep_list() + "}"),
                       ("deep.yaml", "robot: bolt\njoints:\n" + "".join(" " * (i + 1) + f"k{i}:\n"
                                                                      for i in range(DEEP)))]:
        (tmp_path / name).write_text(text)
        rc, line = _cli(capsys, "identify", "bolt", "--spec", tmp_path / name)
        assert rc == 2 and "nested too deeply" in line and name in line


def test_show_config_deeply_nested(tmp_path, capsys):
    (tmp_path / "q.json").write_text('{"q": ' + _deep_list() + "}")
    rc, line = _cli(capsys, "show", "bolt", "--config", tmp_path / "q.json", "--out", tmp_path / "o.png")
    assert rc == 2 and "more than 100 levels" in line and not (tmp_path / "o.png").exists()


def test_model_file_with_a_deeply_nested_spec(tmp_path):
    from morphsym.nn.export import FORMAT, VERSION, ModelFileError, load_model

    buf = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, "spec": '{"kind": ' + _deep_list() + "}", "state_dict": {}},
               buf)
    (tmp_path / "m.pt").write_bytes(buf.getvalue())
    with pytest.raises(ModelFileError, match="levels deep"):
        load_model(tmp_path / "m.pt")


def test_nested_run_file_is_refused_by_name(tmp_path):
    from morphsym.experiments.com.sweep import _read_runs
    from morphsym.experiments.common import read_run_jsons
    from morphsym.experiments.contact.train import _read_contact_runs

    (tmp_path / "x.json").write_text('{"config": {}, "result": ' + _deep_list() + "}")
    for read in (_read_runs, _read_contact_runs):
        with pytest.raises(ValueError, match=r"malformed run file .*x\.json.*levels deep"):
            read(tmp_path)
    with pytest.raises(NestingError, match=r"x\.json"):
        read_run_jsons(tmp_path)


@pytest.mark.light
def test_every_json_and_yaml_parse_goes_through_the_guard():
    """No module but morphsym/io.py calls json.load(s), yaml.safe_load / yaml.load or a yaml loader's
    construct_document without check_nesting first."""
    import morphsym

    root = Path(morphsym.__file__).resolve().parent  # the package that runs (the installed wheel in CI's light venv)
    direct = re.compile(r"\bjson\.loads?\(|\byaml\.(safe_)?load\(|\byaml\.load_all\(")
    offenders = [f"{p.relative_to(root)}:{i}" for p in root.rglob("*.py") if p.name != "io.py" or p.parent != root
                 for i, line in enumerate(p.read_text().splitlines(), 1) if direct.search(line)]
    assert offenders == []
    spec_input = (root / "robots" / "spec_input.py").read_text()
    assert "construct_document" not in spec_input or "check_nesting(" in spec_input
