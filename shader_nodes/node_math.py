"""Arithmetic on shader-node sockets, so formulas written for numpy build node trees.

:class:`Value` wraps an output socket; ``+ - * /`` and the methods of :class:`NodeOps` add
Math nodes to the tree. Python numbers stay Python numbers (constants fold before they reach
the tree), so a formula with a constant radius costs no nodes for the constant parts.
:class:`NodeOps` is the node back end of :mod:`mie_core.atmosphere.parametrisation`: the same safe semantics as
:class:`mie_core.ops.NumpyOps` (Blender's Math node returns 0 for the square root of a
negative number and for a division by zero).
"""
from __future__ import annotations

import math
from numbers import Real

from mie_core.ops import OpsValue


class Value(OpsValue):
    """A float-valued output socket in a node tree under construction (its operators add
    Math nodes, see :class:`mie_core.ops.OpsValue`)."""

    __array_priority__ = 1000  # keep numpy scalars from swallowing the operators

    def __init__(self, ops: "NodeOps", socket):
        self.ops = ops
        self.socket = socket


class Color:
    """An RGB (vector) output socket."""

    def __init__(self, ops: "NodeOps", socket):
        self.ops = ops
        self.socket = socket


class Branch:
    """Two colours and the 0/1 factor that chooses between them (see NodeOps.branch)."""

    def __init__(self, ops, cond, if_false, if_true):
        self.ops, self.cond, self.if_false, self.if_true = ops, cond, if_false, if_true

    @property
    def socket(self):
        """As a plain colour (mixed), for callers that need one socket."""
        ops = self.ops
        mixed = ops.cadd(ops.cscale(self.if_false, 1.0 - self.cond), ops.cscale(self.if_true, self.cond))
        return mixed.socket


def _is_num(x) -> bool:
    return isinstance(x, Real)


class NodeOps:
    """The shader-node back end for :mod:`mie_core.atmosphere.parametrisation` formulas.

    Parameters
    ----------
    tree : bpy.types.NodeTree
        The tree to add nodes to.
    frame : bpy.types.Node, optional
        A Frame node that new nodes are parented to (keeps the tree readable).
    """

    def __init__(self, tree, images=None, frame=None):
        self.tree = tree
        self.images = images or {}
        self.frame = frame
        self.count = 0

    def node(self, bl_idname: str, **props):
        n = self.tree.nodes.new(bl_idname)
        for k, v in props.items():
            setattr(n, k, v)
        if self.frame is not None:
            n.parent = self.frame
        # Lay nodes out in columns so that the tree opens readably in the editor.
        n.location = (200.0 * (self.count // 40), -60.0 * (self.count % 40))
        n.hide = True
        self.count += 1
        return n

    def _link(self, value, socket):
        if _is_num(value):
            socket.default_value = float(value)
        else:
            self.tree.links.new(value.socket, socket)

    _ARITHMETIC = {"+": "ADD", "-": "SUBTRACT", "*": "MULTIPLY", "/": "DIVIDE"}

    def arithmetic(self, op: str, a, b):
        """a op b for ``op`` in + − * / (the operators of :class:`Value`): one Math node."""
        return self.math(self._ARITHMETIC[op], a, b)

    def math(self, op: str, a, b=None, c=None):
        """A Math node ``op`` on up to three inputs; folds when all inputs are numbers.

        ``a·b + c`` becomes one Multiply Add node: the renderer evaluates every node of the
        world for every ray, so fewer nodes render faster. (The Multiply node stays in the
        tree for any other user; Cycles drops it when nothing else reads it.)
        """
        if _is_num(a) and (b is None or _is_num(b)) and (c is None or _is_num(c)):
            return _fold(op, a, b, c)
        if op in ("ADD", "SUBTRACT") and c is None:
            fused = self._fuse_multiply_add(op, a, b)
            if fused is not None:
                return fused
        n = self.node("ShaderNodeMath", operation=op, use_clamp=False)
        for i, v in enumerate((a, b, c)):
            if v is not None:
                self._link(v, n.inputs[i])
        return Value(self, n.outputs[0])

    def _fuse_multiply_add(self, op, a, b):
        def product(v):
            if isinstance(v, Value) and v.socket.node.bl_idname == "ShaderNodeMath" \
                    and v.socket.node.operation == "MULTIPLY":
                node = v.socket.node
                return [(s.links[0].from_socket if s.links else s.default_value) for s in node.inputs[:2]]
            return None

        def operand(x):
            return x if _is_num(x) else Value(self, x)

        if product(a) is not None and (op == "ADD" or _is_num(b)):
            addend = b if op == "ADD" else -b
            x, y = (operand(v) for v in product(a))
        elif op == "ADD" and product(b) is not None:
            addend = a
            x, y = (operand(v) for v in product(b))
        else:
            return None
        n = self.node("ShaderNodeMath", operation="MULTIPLY_ADD", use_clamp=False)
        for i, v in enumerate((x, y, addend)):
            self._link(v, n.inputs[i])
        return Value(self, n.outputs[0])

    # The NumpyOps interface -------------------------------------------------------------
    def sqrt(self, x):
        return self.math("SQRT", x)

    def div(self, a, b):
        return self.math("DIVIDE", a, b)

    def maximum(self, a, b):
        return self.math("MAXIMUM", a, b)

    def minimum(self, a, b):
        return self.math("MINIMUM", a, b)

    def floor(self, x):
        return self.math("FLOOR", x)

    def clamp(self, x, lo, hi):
        if _is_num(x) or not (_is_num(lo) and _is_num(hi)):
            return self.minimum(self.maximum(x, lo), hi)
        n = self.node("ShaderNodeClamp", clamp_type="MINMAX")  # one node instead of two
        self._link(x, n.inputs["Value"])
        n.inputs["Min"].default_value = float(lo)
        n.inputs["Max"].default_value = float(hi)
        return Value(self, n.outputs[0])

    def less(self, a, b):
        return self.math("LESS_THAN", a, b)

    def arccos(self, x):
        return self.math("ARCCOSINE", x)

    # colours (Vector Math nodes; constants are 3-tuples) ---------------------------------
    def _vector(self, value, socket):
        if isinstance(value, Color):
            self.tree.links.new(value.socket, socket)
        else:
            values = tuple(float(c) for c in value)
            if len(socket.default_value) == 4 and len(values) == 3:  # colour sockets: RGBA
                values += (1.0,)
            socket.default_value = values

    def vmath(self, op: str, a, b=None, scale=None, c=None):
        n = self.node("ShaderNodeVectorMath", operation=op)
        self._vector(a, n.inputs[0])
        if b is not None:
            self._vector(b, n.inputs[1])
        if c is not None:
            self._vector(c, n.inputs[2])
        if scale is not None:
            self._link(scale, n.inputs["Scale"])
        return Color(self, n.outputs["Vector"])

    def texture(self, name: str, u, v):
        """Image Texture lookup (Linear, Extend) of the bundle image ``name`` at (u, v).
        With ``u is v`` (a value node) the value itself is the lookup vector (Blender turns
        a value t into (t, t, t)): no Combine XYZ node."""
        return self._lookup(name, u, v, "Linear")

    def texel(self, name: str, u, v):
        """Unfiltered lookup (Closest, Extend) of image ``name`` at (u, v)."""
        return self._lookup(name, u, v, "Closest")

    def _lookup(self, name: str, u, v, interpolation: str):
        tex = self.node("ShaderNodeTexImage", image=self.images[name],
                        interpolation=interpolation, extension="EXTEND")
        if u is v and isinstance(u, Value):
            self.tree.links.new(u.socket, tex.inputs["Vector"])
        else:
            xyz = self.node("ShaderNodeCombineXYZ")
            self._link(u, xyz.inputs[0])
            self._link(v, xyz.inputs[1])
            self.tree.links.new(xyz.outputs[0], tex.inputs["Vector"])
        return Color(self, tex.outputs["Color"])

    def cscale(self, c, s):
        if _is_num(s) and s == 1.0:
            return c
        return self.vmath("SCALE", c, scale=s)

    def cadd(self, a, b):
        return self.vmath("ADD", a, b)

    def cmul(self, a, b):
        return self.vmath("MULTIPLY", a, b)

    def cmuladd(self, a, b, c):
        """a · b + c as one Vector Math node."""
        return self.vmath("MULTIPLY_ADD", a, b, c=c)

    def cblend(self, a, b, f):
        """a (1 − f) + b f as one Mix node (factor not clamped)."""
        if _is_num(f) and f == 0.0:
            return a
        n = self.node("ShaderNodeMix", data_type="RGBA", blend_type="MIX", clamp_factor=False)
        self._link(f, n.inputs[0])
        sockets = [s for s in n.inputs if s.type == "RGBA"]
        self._vector(a, sockets[0])
        self._vector(b, sockets[1])
        out = next(s for s in n.outputs if s.type == "RGBA")
        return Color(self, out)

    def cdiv(self, a, b):
        return self.vmath("DIVIDE", a, b)  # Blender's Divide returns 0 where b is 0

    def cmin(self, a, value):
        return self.vmath("MINIMUM", a, (value, value, value))

    def cmax(self, a, value):
        return self.vmath("MAXIMUM", a, (value, value, value))

    @staticmethod
    def constant_color(rgb):
        return tuple(float(c) for c in rgb)

    def branch(self, cond, if_false, if_true):
        """A colour that is ``if_true`` where cond is 1: kept as a :class:`Branch` so the
        world can mix two Background shaders with it (Cycles skips the nodes of a Mix
        Shader's branch whose weight is 0)."""
        return Branch(self, cond, if_false, if_true)

    def select(self, cond, a, b):
        # b + cond·(a − b): cond is exactly 0 or 1 and a, b are finite (safe math).
        if _is_num(cond):
            return a if cond > 0.5 else b
        return b + cond * (a - b)


def _fold(op, a, b, c):
    if op == "ADD":
        return a + b
    if op == "SUBTRACT":
        return a - b
    if op == "MULTIPLY":
        return a * b
    if op == "DIVIDE":
        return 0.0 if b == 0 else a / b
    if op == "SQRT":
        return math.sqrt(a) if a > 0 else 0.0
    if op == "MAXIMUM":
        return max(a, b)
    if op == "MINIMUM":
        return min(a, b)
    if op == "FLOOR":
        return float(math.floor(a))
    if op == "LESS_THAN":
        return 1.0 if a < b else 0.0
    if op == "MULTIPLY_ADD":
        return a * b + c
    if op == "ARCCOSINE":
        return math.acos(max(-1.0, min(1.0, a)))
    raise ValueError(f"no constant folding for Math operation {op!r}")
