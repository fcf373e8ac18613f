"""Aerial perspective: light between the camera and a shading point, for materials.

:func:`build_aerial_group` builds a node group *Mie Sky Aerial Perspective* from
:func:`mie_core.runtime.evaluate.aerial_perspective` (the same formulas as the numpy evaluator):
input *Color* (the surface's radiance), outputs *Color* = Color × Transmittance + Inscatter,
*Transmittance* and *Inscatter*. The view ray is the Geometry node's −Incoming, its length
the Camera Data node's View Distance (scene units are metres); the camera altitude is a
constant of the group, like the sky's. The group also writes the AOVs ``mie_transmittance``
and ``mie_inscatter`` (enable them with :func:`enable_aovs`) so a compositor can apply the
haze itself.

:func:`apply_to_materials` is the one-click set-up for a whole scene: each material's
surface shader S becomes T̄·S + Inscatter, with a Mix Shader whose factor is the
luminance of the transmittance, T̄ (a shader cannot be multiplied by a colour in Blender,
so the reddening of the surface itself is approximated by its luminance; the in-scattered
light is exact). Use the group's Color output for exact per-channel results where the
surface colour is at hand (emission, unlit textures), or the AOVs in the compositor.
"""
from __future__ import annotations

import bpy

from mie_core.lut.bundle import Bundle
from mie_core.runtime.evaluate import SkyModel, aerial_perspective, observer_radius
from shader_nodes.node_math import Color, NodeOps, Value
from shader_nodes.world import SUN_NODE, _image, ray_cosines

AERIAL_GROUP = "Mie Sky Aerial Perspective"
AOVS = ("mie_transmittance", "mie_inscatter")


def build_aerial_group(bundle: Bundle, altitude: float = 0.0, sun_direction=(0.0, 0.0, 1.0)):
    """Build (or rebuild) the aerial-perspective node group. Returns the group."""
    model = SkyModel.from_bundle(bundle)
    r = observer_radius(model.shape, altitude)
    group = bpy.data.node_groups.get(AERIAL_GROUP) or bpy.data.node_groups.new(AERIAL_GROUP,
                                                                              "ShaderNodeTree")
    group.nodes.clear()
    group.interface.clear()
    group.interface.new_socket("Color", in_out="INPUT", socket_type="NodeSocketColor")
    for name in ("Color", "Transmittance", "Inscatter"):
        group.interface.new_socket(name, in_out="OUTPUT", socket_type="NodeSocketColor")
    group["mie_sky_altitude"] = float(altitude)
    group["mie_sky_bundle"] = str(bundle.path)
    ops = NodeOps(group, {n: _image(bundle, n) for n in model.table_names()
                          if n != "irradiance"})
    g_in = group.nodes.new("NodeGroupInput")
    g_out = group.nodes.new("NodeGroupOutput")
    geometry = ops.node("ShaderNodeNewGeometry")
    camera = ops.node("ShaderNodeCameraData")
    sun = group.nodes.new("ShaderNodeCombineXYZ")
    sun.name = sun.label = SUN_NODE
    for i in range(3):
        sun.inputs[i].default_value = float(sun_direction[i])
    view = ops.node("ShaderNodeVectorMath", operation="SCALE")
    group.links.new(geometry.outputs["Incoming"], view.inputs[0])
    view.inputs["Scale"].default_value = -1.0
    mu, mu_s, nu = ray_cosines(ops, view.outputs["Vector"], sun.outputs[0])
    d = Value(ops, camera.outputs["View Distance"])
    inscatter, t = aerial_perspective(model, ops, r, mu, mu_s, nu, d)
    surface = Color(ops, g_in.outputs["Color"])
    color = ops.cadd(ops.cmul(surface, t), inscatter)
    group.links.new(color.socket, g_out.inputs["Color"])
    group.links.new(t.socket, g_out.inputs["Transmittance"])
    group.links.new(inscatter.socket, g_out.inputs["Inscatter"])
    for name, value in zip(AOVS, (t, inscatter)):
        aov = ops.node("ShaderNodeOutputAOV")
        aov.aov_name = name
        group.links.new(value.socket, aov.inputs["Color"])
    return group


def set_aerial_sun(direction) -> None:
    """Point the aerial-perspective group's sun (if the group exists) along ``direction``."""
    group = bpy.data.node_groups.get(AERIAL_GROUP)
    if group is not None and SUN_NODE in group.nodes:
        for i in range(3):
            group.nodes[SUN_NODE].inputs[i].default_value = float(direction[i])


def enable_aovs(view_layer) -> None:
    """Add Mie Sky's AOVs — the sky (``mie_sky``, written by the world) and the aerial
    perspective's transmittance and in-scattered light — to a view layer (idempotent)."""
    from shader_nodes.world import SKY_AOV

    existing = {a.name for a in view_layer.aovs}
    for name in (SKY_AOV,) + AOVS:
        if name not in existing:
            aov = view_layer.aovs.add()
            aov.name = name
            aov.type = "COLOR"


def apply_to_materials(scene, group=None) -> int:
    """Insert the aerial perspective after the surface shader of every material used in
    ``scene`` (once per material). Returns how many materials were changed."""
    group = group or bpy.data.node_groups[AERIAL_GROUP]
    materials = {slot.material for obj in scene.objects for slot in getattr(obj, "material_slots", [])
                 if slot.material is not None and slot.material.node_tree is not None}
    changed = 0
    for mat in materials:
        tree = mat.node_tree
        if any(n.type == "GROUP" and n.node_tree == group for n in tree.nodes):
            continue
        out = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
        if out is None or not out.inputs["Surface"].links:
            continue
        shader = out.inputs["Surface"].links[0].from_socket
        ap = tree.nodes.new("ShaderNodeGroup")
        ap.node_tree = group
        ap.label = "Mie Sky Aerial Perspective"
        lum = tree.nodes.new("ShaderNodeRGBToBW")
        tree.links.new(ap.outputs["Transmittance"], lum.inputs[0])
        fac = tree.nodes.new("ShaderNodeMath")
        fac.operation = "SUBTRACT"
        fac.inputs[0].default_value = 1.0
        tree.links.new(lum.outputs[0], fac.inputs[1])
        # Emission(Inscatter / (1 − T̄)) mixed in with factor 1 − T̄ adds exactly Inscatter.
        scaled = tree.nodes.new("ShaderNodeVectorMath")
        scaled.operation = "DIVIDE"
        tree.links.new(ap.outputs["Inscatter"], scaled.inputs[0])
        combine = tree.nodes.new("ShaderNodeCombineXYZ")
        for i in range(3):
            tree.links.new(fac.outputs[0], combine.inputs[i])
        tree.links.new(combine.outputs[0], scaled.inputs[1])
        emission = tree.nodes.new("ShaderNodeEmission")
        tree.links.new(scaled.outputs["Vector"], emission.inputs["Color"])
        mix = tree.nodes.new("ShaderNodeMixShader")
        tree.links.new(fac.outputs[0], mix.inputs["Fac"])
        tree.links.new(shader, mix.inputs[1])
        tree.links.new(emission.outputs["Emission"], mix.inputs[2])
        tree.links.new(mix.outputs["Shader"], out.inputs["Surface"])
        changed += 1
    return changed
