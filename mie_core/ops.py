"""The arithmetic back ends that the table formulas are written against.

The parametrisation (:mod:`mie_core.atmosphere.parametrisation`) and the evaluator
(:mod:`mie_core.runtime.evaluate`, :mod:`mie_core.runtime.sky_view`) take an ``ops``
argument for everything that plain ``+ − × /`` cannot express. Three back ends implement
:class:`Ops`:

- :class:`NumpyOps` (:data:`NUMPY`): evaluates on float arrays (this module);
- ``shader_nodes.node_math.NodeOps``: each call adds shader nodes, values are sockets;
- ``shader_nodes.osl.OslOps``: each call writes an OSL expression.

So the numpy evaluator, the node tree and the OSL script are one set of formulas. All
three are *safe* where Blender's Math node is: the square root of a negative is 0,
division by 0 is 0. Scalars are floats or the back end's values; colours have 3
channels (numpy: the last axis).
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from mie_core.lut.texture import log_cubic_blend, sample_bilinear

__all__ = ["Ops", "OpsValue", "NumpyOps", "NUMPY"]


@runtime_checkable
class Ops(Protocol):
    """What an ops back end provides (scalars ``x``, colours ``c``; conditions are 0/1)."""

    def sqrt(self, x) -> Any:
        """√max(x, 0)."""

    def div(self, a, b) -> Any:
        """a / b, 0 where b is 0."""

    def maximum(self, a, b) -> Any: ...

    def minimum(self, a, b) -> Any: ...

    def floor(self, x) -> Any: ...

    def clamp(self, x, lo, hi) -> Any: ...

    def less(self, a, b) -> Any:
        """1.0 where a < b, else 0.0."""

    def select(self, cond, a, b) -> Any:
        """Scalar a where cond is 1, else b."""

    def arccos(self, x) -> Any:
        """arccos of x clamped to [−1, 1]."""

    def texture(self, name: str, u, v) -> Any:
        """Filtered colour lookup of image ``name`` at (u, v)."""

    def texel(self, name: str, u, v) -> Any:
        """Unfiltered colour of the texel of image ``name`` that holds (u, v) (edge texels
        beyond the image), for filtering by hand (:class:`mie_core.lut.atlas.AtlasOps`)."""

    def cscale(self, c, s) -> Any:
        """Colour times scalar."""

    def cadd(self, a, b) -> Any: ...

    def cblend(self, a, b, f) -> Any:
        """a (1 − f) + b f, per channel."""

    def cmul(self, a, b) -> Any: ...

    def cmuladd(self, a, b, c) -> Any:
        """a · b + c, per channel."""

    def cdiv(self, a, b) -> Any:
        """Per-channel a / b, 0 where b is 0."""

    def cmin(self, a, value) -> Any: ...

    def cmax(self, a, value) -> Any: ...

    def constant_color(self, rgb) -> Any: ...

    def branch(self, cond, if_false, if_true) -> Any:
        """Colour ``if_true`` where cond is 1, else ``if_false``."""


class OpsValue:
    """The arithmetic of a back end's scalar values (a node socket, an OSL variable): ``+``,
    ``−``, ``×``, ``/`` and unary ``−`` each call ``self.ops.arithmetic(op, a, b)`` with
    ``op`` one of ``"+"``, ``"-"``, ``"*"``, ``"/"``, so the formulas' plain operators build
    nodes or code. Subclasses set ``self.ops``."""

    ops: Any

    def __add__(self, o):
        return self.ops.arithmetic("+", self, o)

    def __radd__(self, o):
        return self.ops.arithmetic("+", o, self)

    def __sub__(self, o):
        return self.ops.arithmetic("-", self, o)

    def __rsub__(self, o):
        return self.ops.arithmetic("-", o, self)

    def __mul__(self, o):
        return self.ops.arithmetic("*", self, o)

    def __rmul__(self, o):
        return self.ops.arithmetic("*", o, self)

    def __truediv__(self, o):
        return self.ops.arithmetic("/", self, o)

    def __rtruediv__(self, o):
        return self.ops.arithmetic("/", o, self)

    def __neg__(self):
        return self.ops.arithmetic("*", self, -1.0)


class NumpyOps:
    """The numpy back end: safe operations on float arrays.

    Colours are arrays whose last axis has 3 channels; ``textures`` maps an image name to an
    (H, W, 3) table sampled like Cycles' Image Texture node (see :mod:`mie_core.lut.texture`).
    """

    def __init__(self, textures=None):
        self.textures = textures or {}

    @staticmethod
    def sqrt(x):
        return np.sqrt(np.maximum(x, 0.0))

    @staticmethod
    def div(a, b):
        b = np.asarray(b, dtype=float)
        safe = np.where(b == 0.0, 1.0, b)
        return np.where(b == 0.0, 0.0, np.asarray(a, dtype=float) / safe)

    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    floor = staticmethod(np.floor)

    @staticmethod
    def clamp(x, lo, hi):
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def less(a, b):
        """1.0 where a < b, else 0.0."""
        return (np.asarray(a) < np.asarray(b)).astype(float)

    @staticmethod
    def select(cond, a, b):
        """a where cond (a 0/1 float) is 1, else b."""
        return np.where(np.asarray(cond) > 0.5, a, b)

    @staticmethod
    def arccos(x):
        return np.arccos(np.clip(x, -1.0, 1.0))

    # colours ------------------------------------------------------------------------------
    def texture(self, name, u, v):
        """Filtered lookup of image ``name`` at (u, v)."""
        return sample_bilinear(self.textures[name], u, v)

    def texel(self, name, u, v):
        """Unfiltered lookup (Blender's Closest) of image ``name`` at (u, v)."""
        image = self.textures[name]
        height, width = image.shape[:2]
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        x = np.clip(np.floor(u * width), 0, width - 1).astype(np.intp)
        y = np.clip(np.floor(v * height), 0, height - 1).astype(np.intp)
        return image[y, x]

    @staticmethod
    def cscale(c, s):
        """Colour times scalar."""
        return c * (s[..., None] if isinstance(s, np.ndarray) else s)

    @staticmethod
    def cadd(a, b):
        return a + b

    @staticmethod
    def cblend(a, b, f):
        """a (1 − f) + b f, per channel."""
        f = f[..., None] if isinstance(f, np.ndarray) else f
        return a * (1.0 - f) + b * f

    @staticmethod
    def cblend_log_cubic(a, b, c, d, f):
        """The monotone cubic of ln(x + ε) between b (f = 0) and c (f = 1) from four colours
        at equally spaced texels, per channel (numpy only:
        :func:`mie_core.lut.texture.log_cubic_blend`)."""
        return log_cubic_blend((a, b, c, d), np.asarray(f, float)[..., None])

    @staticmethod
    def cmul(a, b):
        return a * b

    @staticmethod
    def cmuladd(a, b, c):
        """a · b + c, per channel."""
        return a * b + c

    @staticmethod
    def cdiv(a, b):
        """Per-channel a / b, 0 where b is 0 (Blender's Vector Math Divide)."""
        return NumpyOps.div(a, b)

    @staticmethod
    def cmin(a, value):
        return np.minimum(a, value)

    @staticmethod
    def cmax(a, value):
        return np.maximum(a, value)

    @staticmethod
    def constant_color(rgb):
        return np.asarray(rgb, float)

    @staticmethod
    def branch(cond, if_false, if_true):
        """Colour ``if_true`` where cond (0/1) is 1, else ``if_false``."""
        return np.where(np.asarray(cond)[..., None] > 0.5, if_true, if_false)


NUMPY = NumpyOps()
