"""The three ops back ends (numpy, shader nodes, OSL) implement all of :class:`mie_core.ops.Ops`,
with the same number of arguments, so the formulas written once run on each (no bpy needed: the
classes are inspected, not instantiated on a node tree)."""
from __future__ import annotations

import inspect

import numpy as np
import pytest

from mie_core.ops import NUMPY, NumpyOps, Ops
from shader_nodes.node_math import NodeOps
from shader_nodes.osl import OslOps

PROTOCOL = sorted(n for n, v in vars(Ops).items() if callable(v) and not n.startswith("_"))


def _arity(fn) -> int:
    """Number of arguments (numpy ufuncs, as NumpyOps uses for max/min/floor: ``nin``)."""
    if isinstance(fn, np.ufunc):
        return fn.nin
    return len([p for p in inspect.signature(fn).parameters if p != "self"])


def test_the_protocol_is_the_whole_interface():
    assert {"sqrt", "div", "select", "texture", "cmuladd", "branch"} <= set(PROTOCOL)


@pytest.mark.parametrize("backend", [NumpyOps, NodeOps, OslOps], ids=lambda c: c.__name__)
def test_backend_implements_every_operation(backend):
    missing = [n for n in PROTOCOL if not callable(getattr(backend, n, None))]
    assert missing == []
    for name in PROTOCOL:
        assert _arity(getattr(backend, name)) == _arity(getattr(Ops, name)), name


def test_numpy_backend_is_an_ops_instance_and_safe():
    assert isinstance(NUMPY, Ops)
    np.testing.assert_array_equal(NUMPY.sqrt(np.array([-1.0, 4.0])), [0.0, 2.0])
    np.testing.assert_array_equal(NUMPY.div(np.array([1.0, 1.0]), np.array([0.0, 2.0])), [0.0, 0.5])


def test_osl_backend_writes_one_statement_per_operation():
    ops = OslOps({})
    c = ops.constant_color((1.0, 2.0, 3.0))
    out = ops.cmuladd(c, 0.5, c)
    assert ops.lines[-1] == f"color {out.code} = color(1.0, 2.0, 3.0) * 0.5 + color(1.0, 2.0, 3.0);"
