"""The examples in mie_core's docstrings run, with the values they print (doctest)."""
from __future__ import annotations

import doctest
import importlib
import pkgutil

import numpy as np
import pytest

import mie_core

MODULES = sorted(m.name for m in pkgutil.walk_packages(mie_core.__path__, "mie_core.")
                 if not m.name.endswith("__main__"))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    with np.printoptions(legacy=False):  # numpy's default printing, whatever ran before
        result = doctest.testmod(module,
                                 optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_there_are_examples():
    finder = doctest.DocTestFinder()
    count = sum(len(t.examples) for name in MODULES
                for t in finder.find(importlib.import_module(name)))
    assert count >= 10
