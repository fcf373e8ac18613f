"""Scripting API of Mie Sky, for pipelines and ``blender -b`` (no UI needed).

    import blender_addon.api as mie_sky      # installed extension: bl_ext.user_default.mie_sky.api
    scene = bpy.context.scene
    mie_sky.setup_sky(scene, "earth-rayleigh", sun_elevation_deg=30)          # manual sun
    mie_sky.setup_sky(scene, "earth-rayleigh", site="Brocken",                 # place and time
                      time="2024-06-21T21:15")                                 # (site's zone)
    mie_sky.setup_sky(scene, "earth-rayleigh", site="Curiosity", sol=1000, ltst_hours=17.5)
    mie_sky.bake_sun_animation(scene)         # plain keyframes: animates without the add-on,
                                              # and per-frame anchor images (fast there too)
    mie_sky.make_portable(scene.world, "PACKED")
    mie_sky.render_still(scene, "sky.png")

Bakes run synchronously here; the World-properties button runs the same bake without
freezing the UI. Bakes are cached by the content hash of their inputs (so asking twice for
the same sky bakes once), guarded by a lock file so that two processes sharing a cache bake
a bundle once, and verified on load (a corrupt or truncated file is re-baked).

The same operations as operators: ``bpy.ops.world.mie_sky_bake``,
``bpy.ops.world.mie_sky_bake_sun_animation``, ``bpy.ops.world.mie_sky_clear_sun_animation``,
``bpy.ops.world.mie_sky_make_portable``.

This module is the façade: each name lives in the layer it belongs to (:mod:`.world_state`,
:mod:`.cache`, :mod:`.build`, :mod:`.sun`, :mod:`.portable`, :mod:`.render`; see
docs/ARCHITECTURE.md) and is re-exported here; :data:`__all__` is the public API.
"""
from __future__ import annotations

from mie_core.errors import MieSkyError

from .anchor_frames import anchor_frames_state
from .build import (VARIANTS, bake_sun_animation, bake_world, clear_sun_animation,
                    place_and_time, reanchor_sky_view, save_preset, set_sun, setup_sky,
                    sun_direction, sun_info)
from .cache import (ADDON_PACKAGE, bake_locked, bundle_path, cache_dir, ensure_bundle,
                    user_presets_dir)
from .portable import BLEND_DIR_NAME, LUT_STORAGE, make_portable
from .render import (AUREOLE_KEY, add_fisheye_camera, add_panorama_camera, aureole_luminance, auto_exposure,
                     configure_cycles, default_view_transform, paper_tonemap,
                     render_paper_tonemapped, render_still)
from .world_state import (SkyRequest, camera_height, observer_altitude, overrides_of,
                          request_from_world, sky_group, world_images)

__all__ = [
    # the sky
    "setup_sky", "bake_world", "SkyRequest", "request_from_world", "place_and_time",
    "VARIANTS", "observer_altitude", "camera_height", "overrides_of", "save_preset",
    # the sun
    "set_sun", "sun_info", "sun_direction", "bake_sun_animation", "clear_sun_animation",
    "anchor_frames_state", "reanchor_sky_view",
    # the tables
    "cache_dir", "user_presets_dir", "bundle_path", "bake_locked", "ensure_bundle",
    "ADDON_PACKAGE", "sky_group", "world_images",
    # portability
    "make_portable", "LUT_STORAGE", "BLEND_DIR_NAME",
    # rendering
    "auto_exposure", "aureole_luminance", "default_view_transform", "add_panorama_camera",
    "configure_cycles", "render_still", "add_fisheye_camera", "paper_tonemap",
    "render_paper_tonemapped",
    "MieSkyError",
]
