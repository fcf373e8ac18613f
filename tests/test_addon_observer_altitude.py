"""One observer altitude for the sky and its Sun lamp (issue 14): with *Add Camera Height* on,
the sky is built for the camera-raised altitude, and the Sun lamp's colour and strength (the
transmitted solar irradiance) are computed for that same altitude, not for the panel's."""
from __future__ import annotations

import math

import numpy as np
import pytest

CAMERA_Z = 3000.0  # m


def _lamp(bpy, scene):
    return next(o for o in scene.objects if o.type == "LIGHT" and o.get("mie_sky_sun_lamp"))


@pytest.mark.parametrize("move_sun_after", [False, True])
def test_sun_lamp_is_computed_at_the_camera_raised_altitude(bpy_module, addon, cache_dir,
                                                           move_sun_after):
    bpy = bpy_module
    from blender_addon import api
    from mie_core.lut.bundle import load_bundle
    from mie_core.runtime.evaluate import sun_irradiance_rgb

    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = (0.0, 0.0, CAMERA_Z)
    bpy.context.view_layer.update()
    elevation, azimuth = 4.0, 250.0  # a low sun: the path through the air depends on height
    world = api.setup_sky(scene, "earth-rayleigh", "preview", sun_elevation_deg=elevation,
                          sun_azimuth_deg=azimuth, altitude_m=20.0, use_camera_height=True,
                          scene_needs=False)
    if move_sun_after:  # the lamp is rewritten when the sun moves (no re-bake)
        elevation = 6.0
        world.mie_sky.sun_elevation = math.radians(elevation)
    altitude = 20.0 + CAMERA_Z
    group = api.sky_group(world)
    assert group["mie_sky_altitude"] == pytest.approx(altitude, abs=1e-3)  # the sky's
    assert api.observer_altitude(world, scene) == pytest.approx(altitude, abs=1e-3)

    bundle = load_bundle(world["mie_sky_bundle"])
    d = api.sun_direction(elevation, azimuth)
    rgb = sun_irradiance_rgb(bundle, d, altitude)  # the evaluator at the sky's altitude
    light = _lamp(bpy, scene).data
    np.testing.assert_allclose(light.energy * np.array(light.color), rgb, rtol=1e-5)
    # ... and not at the panel's altitude, where a low sun is visibly redder and dimmer
    low = sun_irradiance_rgb(bundle, d, 20.0)
    assert np.max(np.abs(rgb / low - 1.0)) > 0.01
