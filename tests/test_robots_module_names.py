"""``identify`` / ``verify`` are functions of ``morphsym.robots``; their modules have names of their own
(``identification`` / ``verification``) that every dotted-path tool resolves to the module, and the old module
paths stay importable as aliases of the same module objects."""

import importlib
import inspect
import pickle
import pydoc
import subprocess
import sys
from unittest import mock

import pytest

import morphsym.robots
import morphsym.robots.identification as identification
import morphsym.robots.verification as verification

PAIRS = [("identify", identification, "MATCH_TOL"), ("verify", verification, "identification_tolerances")]


@pytest.mark.parametrize("func, module, attr", PAIRS)
def test_public_function_and_its_module(func, module, attr):
    fn = getattr(morphsym.robots, func)
    assert inspect.isfunction(fn) and fn.__module__ == module.__name__ and getattr(module, func) is fn
    assert pickle.loads(pickle.dumps(fn)) is fn  # pickled by reference, as ray / multiprocessing need
    assert inspect.ismodule(module) and hasattr(module, attr)
    assert pydoc.locate(module.__name__) is module  # help("morphsym.robots.identification") shows the module
    assert pydoc.locate(f"{module.__name__}.{attr}") is getattr(module, attr)


@pytest.mark.parametrize("func, module, attr", PAIRS)
def test_old_module_paths_are_the_same_module(func, module, attr):
    old = f"morphsym.robots.{func}"
    assert importlib.import_module(old) is module and sys.modules[old] is module
    ns: dict = {}
    exec(f"from {old} import {attr}", ns)
    assert ns[attr] is getattr(module, attr)
    with mock.patch(f"{old}.{attr}", "patched"):  # a patch through the old path reaches the code's module
        assert getattr(module, attr) == "patched"
    assert getattr(module, attr) != "patched"


def test_new_paths_work_with_pytest_monkeypatch(monkeypatch):
    monkeypatch.setattr("morphsym.robots.identification.MATCH_TOL", {"position": 1.0})
    assert identification.MATCH_TOL == {"position": 1.0}


def test_fresh_interpreter_imports_both_spellings():
    code = ("import morphsym.robots.identification as m, importlib, inspect; "
            "from morphsym.robots.identify import match_joints; from morphsym.robots.verify import verify; "
            "import morphsym.robots.verify; "
            "assert inspect.ismodule(m) and match_joints is m.match_joints; "
            "assert importlib.import_module('morphsym.robots.verify').verify is verify; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
