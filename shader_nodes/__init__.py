"""Builds Blender worlds from a Mie Sky LUT bundle: the sky view (default,
:mod:`shader_nodes.sky_view`: the sky pre-sliced at the camera's altitude), the node sky on
the full 4D tables (:mod:`shader_nodes.world`), the OSL sky (:mod:`shader_nodes.osl`), the
Sun lamp and the aerial perspective.

The node variants use built-in nodes only (Image Texture on the EXR tables, Math and Vector
Math), so a saved .blend renders in Cycles (CPU and GPU) and EEVEE on a machine without the
add-on. No UI here.
"""
from shader_nodes.world import SKY_GROUP_PREFIX, build_sky_group, build_world, set_sun_direction

__all__ = ["SKY_GROUP_PREFIX", "build_sky_group", "build_world", "set_sun_direction"]
