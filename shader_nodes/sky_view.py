"""The fast world: the sky pre-sliced at the camera's altitude (:mod:`mie_core.runtime.sky_view`).

:func:`build_sky_view_world` builds the same world interface as
:func:`shader_nodes.world.build_world` (Texture Coordinate → node group → Background, the
sun in the Combine XYZ node "Mie Sky Sun", the ``mie_sky`` AOV, the fixed importance map),
but its group reads the sky-view images. For the sun it was built for, the anchor images:
one Vector Math node and one lookup per image (plus the phase function per particle
constituent, read by the scattering angle: a dot product, an arccosine and one lookup);
for any other sun (an animation, where the add-on does not re-anchor each frame:
:func:`blender_addon.api.reanchor_sky_view`), the tiles, two lookups per image and a short
chain of maths. Which of the two runs depends on the sun alone, as do the tile and its blend
factor: constant per frame, so Cycles folds them before rendering and compiles one sky.

With ``atlas`` (EEVEE, which samples at most 4 images in a world:
:func:`shader_nodes.world.needs_atlas`) all these images are read from one atlas image
(:mod:`mie_core.lut.atlas`), and the anchor images' Sphere projection is computed in Math
nodes (:func:`anchor_coords`) so that the lookup can be moved into the atlas.

At the anchor sun, the rays that only light the scene (all but camera rays and glossy or
glossy bounces, mirrors and glass included, by the Light Path node) read the lighting image instead: one lookup for
the whole sky, in a Mix Shader whose other branch Cycles then skips.

The group's body is :func:`mie_core.runtime.sky_view.sky_view_radiance` run with
:class:`~shader_nodes.node_math.NodeOps`, the function the numpy reference runs.
"""
from __future__ import annotations

import math
from pathlib import Path

import bpy

from mie_core.lut.atlas import ATLAS, AtlasOps
from mie_core.lut.bundle import Bundle
from mie_core.runtime.sky_view import (ANCHOR, AT_ANCHOR, BASE, LIGHTING, STRETCH, SkyViewLayout,
                               ensure_sky_view, phases, plan_layout, sky_view_hashes,
                               sky_view_radiance)
from shader_nodes.node_math import Color, NodeOps, Value
from shader_nodes.world import (SKY_GROUP_PREFIX, atlas_image, empty_sky_group, group_name,
                                load_table_image, ray_cosines, wire_world)

#: Custom property of the group naming the variant, so the add-on knows what it built.
VARIANT = "sky_view"
#: The group's Vector Math node comparing the sun with the anchor sun (DISTANCE; its
#: second input is the anchor sun, keyframed by an anchor sequence).
ANCHOR_SUN_NODE = "Mie Sky Anchor Sun"
#: The group's Vector Math node mapping a view vector to the anchor images' Sphere
#: projection (MULTIPLY_ADD; its scale's y is the anchor's ``flip_y``).
ANCHOR_VECTOR_NODE = "Mie Sky Anchor Vector"


def anchor_node_name(image: str) -> str:
    """The name of the group's Image Texture node reading anchor image ``image``."""
    return f"Mie Sky {image}"


def anchor_coords(ops: NodeOps, layout: SkyViewLayout, view):
    """(u, v) of the unit view vector socket ``view`` in the anchor images, as Math nodes:
    what the Image Texture node's Sphere projection of :meth:`SkyViewLayout.anchor_vector`
    computes (:func:`mie_core.runtime.sky_view.anchor_uv`), for lookups that the atlas
    moves (a projected lookup always spans the whole image)."""
    q = ops.node("ShaderNodeVectorMath", operation="MULTIPLY_ADD")
    ops.tree.links.new(view, q.inputs[0])
    q.inputs[1].default_value = (1.0, layout.flip_y, STRETCH)
    q.inputs[2].default_value = (0.0, 0.0, -STRETCH * layout.horizon_mu)
    xyz = ops.node("ShaderNodeSeparateXYZ")
    ops.tree.links.new(q.outputs["Vector"], xyz.inputs[0])
    length = ops.node("ShaderNodeVectorMath", operation="LENGTH")
    ops.tree.links.new(q.outputs["Vector"], length.inputs[0])
    x, y, z = (Value(ops, xyz.outputs[c]) for c in "XYZ")
    u = ops.math("ARCTAN2", x, y) * (-0.5 / math.pi) + 0.5
    v = ops.arccos(ops.div(z, Value(ops, length.outputs["Value"]))) * (-1.0 / math.pi) + 1.0
    return u, v


def build_sky_view_group(bundle: Bundle, layout: SkyViewLayout, paths: dict, name: str | None = None,
                         atlas: bool = False):
    """Build (or rebuild) the sky-view node group of ``layout`` whose images lie at
    ``paths`` (from :func:`mie_core.runtime.sky_view.ensure_sky_view`). Inputs *Direction* (a unit
    vector, as the world's Generated coordinates are: not normalised again, one node less
    per ray) and *Sun Direction* (world axes); outputs *Background* (the world's shader) and
    *Color* (Blender RGB radiance as camera rays see it, no sun disc: the AOV). With
    ``atlas``, every image is read from one atlas image (module docstring)."""
    group = empty_sky_group(name or f"{SKY_GROUP_PREFIX} View ({bundle.metadata['preset']})",
                            bundle, layout.altitude, layout.ground)
    group["mie_sky_variant"] = VARIANT
    # Keyframes on the old nodes (an anchor sequence's) would drive the new ones of the
    # same name: the rebuilt group starts without them.
    group.animation_data_clear()
    group["mie_sky_anchor"] = list(layout.anchor_sun)
    group["mie_sky_atlas"] = bool(atlas)

    sha = sky_view_hashes(paths)
    if atlas:
        image, atlas_layout = atlas_image(Path(bundle.path), paths, sha)
        nodes = NodeOps(group, {ATLAS: image})
        ops = AtlasOps(nodes, atlas_layout)
    else:
        images = {n: load_table_image(p, f"MieSky {p.stem}", sha[n]) for n, p in paths.items()}
        ops = nodes = NodeOps(group, images)
    g_in = group.nodes.new("NodeGroupInput")
    g_in.location = (-600, 0)
    g_out = group.nodes.new("NodeGroupOutput")
    g_out.location = (1200, 0)
    view, sun, mu, mu_s, nu = ray_cosines(ops, g_in.outputs["Direction"],
                                          g_in.outputs["Sun Direction"], vectors=True,
                                          unit_view=True)
    phase_colors = phases(layout, ops, nu)
    tiles = sky_view_radiance(layout, ops, mu, mu_s, nu, phase_colors)

    if atlas:
        anchor_u, anchor_v = anchor_coords(nodes, layout, view)

        def anchor_lookup(name):
            return ops.texture(ANCHOR + name, anchor_u, anchor_v)
    else:
        # The anchor images: one Vector Math node, then the Image Texture's Sphere projection.
        q = ops.node("ShaderNodeVectorMath", operation="MULTIPLY_ADD")
        q.name = q.label = ANCHOR_VECTOR_NODE
        group.links.new(view, q.inputs[0])
        scale, offset = layout.anchor_vector()
        q.inputs[1].default_value, q.inputs[2].default_value = scale, offset

        def anchor_lookup(name):
            tex = ops.node("ShaderNodeTexImage", image=images[ANCHOR + name],
                           interpolation="Linear", extension="EXTEND", projection="SPHERE")
            tex.name = tex.label = anchor_node_name(ANCHOR + name)
            group.links.new(q.outputs["Vector"], tex.inputs["Vector"])
            return Color(ops, tex.outputs["Color"])

    anchor = anchor_lookup(BASE)
    for (image, _, _), p in zip(layout.particles, phase_colors):
        anchor = ops.cmuladd(anchor_lookup(image), p, anchor)
    # 1 for the anchor's sun: depends on the sun alone, so Cycles folds the Mix and compiles
    # only one of the two skies.
    distance = ops.node("ShaderNodeVectorMath", operation="DISTANCE")
    distance.name = distance.label = ANCHOR_SUN_NODE
    group.links.new(sun, distance.inputs[0])
    distance.inputs[1].default_value = layout.anchor_sun
    at_anchor = ops.less(Value(nodes, distance.outputs["Value"]), AT_ANCHOR)
    color = ops.cblend(tiles, anchor, at_anchor)
    group.links.new(color.socket, g_out.inputs["Color"])

    group.interface.new_socket("Background", in_out="OUTPUT", socket_type="NodeSocketShader")
    sharp = ops.node("ShaderNodeBackground")
    group.links.new(color.socket, sharp.inputs["Color"])
    if not layout.particles:  # nothing sharp: one sky for every ray
        group.links.new(sharp.outputs[0], g_out.inputs["Background"])
        return group
    # Rays that light the scene read the lighting image (one lookup, phase included); camera
    # rays and glossy bounces (mirrors and glass included), which show the sky sharply, the
    # phase images. The Mix Shader's factor is 0 or 1 per ray: Cycles skips the branch of
    # weight 0. (A moved sun reads the tiles on both branches: lighting tiles with the phase
    # folded in over ν lost up to 19 % of the irradiance at twilight, see the issue notes.)
    lighting = ops.cblend(tiles, anchor_lookup(LIGHTING), at_anchor)
    soft = ops.node("ShaderNodeBackground")
    group.links.new(lighting.socket, soft.inputs["Color"])
    path = ops.node("ShaderNodeLightPath")
    # Is Glossy Ray is 1 after mirror and glass (singular) bounces too: measured on Cycles 5.0.
    shows = ops.math("MAXIMUM", Value(nodes, path.outputs["Is Camera Ray"]),
                     Value(nodes, path.outputs["Is Glossy Ray"]))
    mix = ops.node("ShaderNodeMixShader")
    nodes._link(shows, mix.inputs["Fac"])
    group.links.new(soft.outputs[0], mix.inputs[1])
    group.links.new(sharp.outputs[0], mix.inputs[2])
    group.links.new(mix.outputs[0], g_out.inputs["Background"])
    return group


def build_sky_view_world(bundle: Bundle, world=None, altitude: float = 0.0,
                         sun_direction=(0.0, 0.0, 1.0), ground: str = "lit", atlas: bool = False,
                         **resolution):
    """Build the sky-view world for an observer at ``altitude`` [m], anchored at
    ``sun_direction`` (unit vector, x east, y north, z up; the sun may move afterwards, at
    the cost of a second lookup per image). ``atlas``: read every image from one atlas
    (:func:`shader_nodes.world.needs_atlas`). ``resolution``: ``n_nu``, ``n_view`` of
    :func:`mie_core.runtime.sky_view.plan_layout`. Returns the world.

    Raises :class:`mie_core.errors.MieSkyError` for an observer above the atmosphere.
    """
    layout = plan_layout(bundle, altitude, ground, sun_direction, **resolution)
    paths = ensure_sky_view(bundle, layout)
    world = world or bpy.data.worlds.new("Mie Sky")
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) from 5.0
        world.use_nodes = True
    world.node_tree.nodes.clear()
    group_node = world.node_tree.nodes.new("ShaderNodeGroup")
    group_node.node_tree = build_sky_view_group(bundle, layout, paths,
                                                group_name(bundle, world, " View"), atlas)
    return wire_world(world, group_node, "Direction", "Sun Direction", sun_direction)


def use_anchor_sequence(group, first_files: dict, frame_start: int, duration: int):
    """Make the anchor Image Texture nodes of a sky-view ``group`` (not an atlas one) read
    image sequences: ``first_files`` maps each anchor image name to the file path of its
    number 1 (as Blender stores it: absolute, or ``//``-relative), numbered frames
    ``frame_start`` … ``frame_start + duration − 1`` (number n at frame
    ``frame_start + n − 1``). The anchor sun and the anchor vector's ``flip_y``
    (:data:`ANCHOR_SUN_NODE`, :data:`ANCHOR_VECTOR_NODE`) are the caller's to keyframe.
    Returns the images (one per name, named ``MieSky <folder>-<name>``).

    Raises KeyError for a group without the named anchor nodes (built before they were
    named, or an atlas group)."""
    images = []
    for name, path in first_files.items():
        node = group.nodes[anchor_node_name(name)]
        folder = Path(bpy.path.abspath(str(path))).parent.name
        label = f"MieSky {folder}-{name}"
        img = bpy.data.images.get(label)
        if img is None or img.filepath != str(path):
            img = bpy.data.images.load(bpy.path.abspath(str(path)), check_existing=False)
            img.name = label
            img.filepath = str(path)
        img.source = "SEQUENCE"
        img.colorspace_settings.name = "Non-Color"
        img.alpha_mode = "NONE"
        node.image = img
        user = node.image_user
        user.frame_start, user.frame_offset = int(frame_start), 0
        user.frame_duration = int(duration)
        user.use_cyclic = False
        user.use_auto_refresh = True
        images.append(img)
    return images
