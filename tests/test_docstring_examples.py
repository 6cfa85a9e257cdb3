"""The Example sections of the public docstrings run as written (doctest), so the API reference cannot drift
from the code: every module below is imported and its ``>>>`` examples are executed and compared."""

from __future__ import annotations

import doctest
import importlib

import pytest

pytestmark = pytest.mark.light

MODULES = ["morphsym.groups", "morphsym.reps", "morphsym.irreps", "morphsym.observables.spec",
           "morphsym.observables.fields", "morphsym.observables.augmentation", "morphsym.observables.standardize",
           "morphsym.observables.equivariance", "morphsym.observables.decomposition", "morphsym.nn.linear",
           "morphsym.nn.models", "morphsym.nn.conv", "morphsym.nn.isotypic", "morphsym.nn.head",
           "morphsym.nn.batchnorm", "morphsym.nn.recurrent", "morphsym.nn.conv2d", "morphsym.nn.init"]
#: examples that identify the bundled quadruped (the robots extra: Pinocchio)
ROBOT_MODULES = ["morphsym.rl.layout", "morphsym.rl.augmentation", "morphsym.rl.models"]


def _run(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples of {name} failed"


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    _run(name)


@pytest.mark.parametrize("name", ROBOT_MODULES)
def test_docstring_examples_with_a_robot_run(name):
    pytest.importorskip("pinocchio", reason="the examples identify the bundled quadruped (morphsym[robots])")
    _run(name)


def test_the_core_modules_have_examples():
    """A module list whose examples were all removed would pass vacuously."""
    finder = doctest.DocTestFinder()
    for name in ("morphsym.groups", "morphsym.reps", "morphsym.nn.linear", "morphsym.rl.layout"):
        tests = [t for t in finder.find(importlib.import_module(name)) if t.examples]
        assert tests, name
