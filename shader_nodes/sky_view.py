"""The fast world: the sky pre-sliced at the camera's altitude (:mod:`mie_core.sky_view`).

:func:`build_sky_view_world` builds the same world interface as
:func:`shader_nodes.world.build_world` (Texture Coordinate → node group → Background, the
sun in the Combine XYZ node "Mie Sky Sun", the ``mie_sky`` AOV, the fixed importance map),
but its group reads the sky-view images: one lookup per image for the shot's sun, and a
short chain of maths per ray, against four lookups per 4D table and the full
parametrisation of the 4D sky. Everything that depends on the sun alone (the tile and the
blend factor) is constant per frame, and Cycles folds it before rendering.

The group's body is :func:`mie_core.sky_view.sky_view_radiance` run with
:class:`~shader_nodes.node_math.NodeOps`, the function the numpy reference runs.
"""
from __future__ import annotations

import bpy

from mie_core.bundle import Bundle
from mie_core.sky_view import SkyViewLayout, ensure_sky_view, plan_layout, sky_view_radiance
from shader_nodes.node_math import NodeOps
from shader_nodes.world import SKY_GROUP_PREFIX, _image, load_table_image, ray_cosines, wire_world

#: Custom property of the group naming the variant, so the add-on knows what it built.
VARIANT = "sky_view"


def build_sky_view_group(bundle: Bundle, layout: SkyViewLayout, paths: dict, name: str | None = None):
    """Build (or rebuild) the sky-view node group of ``layout`` whose images lie at
    ``paths`` (from :func:`mie_core.sky_view.ensure_sky_view`). Inputs *Direction* and
    *Sun Direction* (world axes), output *Color* (Blender RGB radiance, no sun disc)."""
    name = name or f"{SKY_GROUP_PREFIX} View ({bundle.metadata['preset']})"
    group = bpy.data.node_groups.get(name)
    if group is None:
        group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    group.nodes.clear()
    group.interface.clear()
    group.interface.new_socket("Direction", in_out="INPUT", socket_type="NodeSocketVector")
    group.interface.new_socket("Sun Direction", in_out="INPUT", socket_type="NodeSocketVector")
    group.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    group["mie_sky_variant"] = VARIANT
    group["mie_sky_altitude"] = float(layout.altitude)
    group["mie_sky_ground"] = layout.ground
    group["mie_sky_bundle"] = str(bundle.path)

    images = {n: load_table_image(p, f"MieSky {p.stem}") for n, p in paths.items()}
    for _, phase, _ in layout.particles:
        images[phase] = _image(bundle, phase)
    ops = NodeOps(group, images)
    g_in = group.nodes.new("NodeGroupInput")
    g_in.location = (-600, 0)
    g_out = group.nodes.new("NodeGroupOutput")
    g_out.location = (1200, 0)
    mu, mu_s, nu = ray_cosines(ops, g_in.outputs["Direction"], g_in.outputs["Sun Direction"])
    color = sky_view_radiance(layout, ops, mu, mu_s, nu)
    group.links.new(color.socket, g_out.inputs["Color"])
    return group


def build_sky_view_world(bundle: Bundle, world=None, altitude: float = 0.0,
                         sun_direction=(0.0, 0.0, 1.0), ground: str = "lit", **resolution):
    """Build the sky-view world for an observer at ``altitude`` [m], anchored at
    ``sun_direction`` (unit vector, x east, y north, z up; the sun may move afterwards, at
    the cost of a second lookup per image). ``resolution``: ``n_azimuth``, ``n_view`` of
    :func:`mie_core.sky_view.plan_layout`. Returns the world.

    Raises :class:`mie_core.errors.MieSkyError` for an observer above the atmosphere.
    """
    layout = plan_layout(bundle, altitude, ground, float(sun_direction[2]), **resolution)
    paths = ensure_sky_view(bundle, layout)
    world = world or bpy.data.worlds.new("Mie Sky")
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) from 5.0
        world.use_nodes = True
    world.node_tree.nodes.clear()
    group_node = world.node_tree.nodes.new("ShaderNodeGroup")
    group_node.node_tree = build_sky_view_group(bundle, layout, paths)
    return wire_world(world, group_node, "Direction", "Sun Direction", sun_direction)
