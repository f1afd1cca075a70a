"""The runnable examples in the docstrings of the library's user-facing modules."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ("teleseg.api", "teleseg.cli.checks", "teleseg.bench.targets",
           "teleseg.bench.recbench.random_splits", "teleseg.recognition.scaled")


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 0, f"{name} has no examples"
    assert res.failed == 0
