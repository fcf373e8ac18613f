"""The sun as a Sun lamp whose direction, size, colour and strength come from the sky model.

The world carries the sky only; the sun's disc is this lamp (Cycles shows an angled Sun
lamp to the camera as a disc of radiance strength / (π sin²(angle/2))), so the sun is never
counted twice, casts proper shadows, and is sampled without the noise a tiny bright disc in
the world would cause. Strength × colour is the transmitted solar irradiance at the observer
(:func:`mie_core.runtime.evaluate.sun_irradiance_rgb`) in Blender W/m².
"""
from __future__ import annotations


import bpy
import numpy as np
from mathutils import Vector

from mie_core.lut.bundle import Bundle
from mie_core.runtime.evaluate import sun_irradiance_rgb

SUN_LAMP = "Mie Sky Sun Lamp"


def sun_lamp_values(bundle: Bundle, sun_direction, altitude: float = 0.0):
    """(strength [W/m²], colour (r, g, b) with max 1, angle [rad]) of the Sun lamp."""
    rgb = sun_irradiance_rgb(bundle, sun_direction, altitude)
    strength = float(np.max(rgb))
    color = tuple(float(c) for c in (rgb / strength if strength > 0 else np.ones(3)))
    angle = 2.0 * float(bundle.metadata["sun_angular_radius"])
    return strength, color, angle


def update_sun_lamp(scene, bundle: Bundle, sun_direction, altitude: float = 0.0):
    """Create or update the scene's Mie Sky Sun lamp for ``sun_direction`` (unit vector, x
    east, y north, z up). Returns the lamp object."""
    obj = scene.objects.get(SUN_LAMP)
    if obj is None or obj.type != "LIGHT":
        data = bpy.data.lights.new(SUN_LAMP, "SUN")
        obj = bpy.data.objects.new(SUN_LAMP, data)
        scene.collection.objects.link(obj)
        obj["mie_sky_sun_lamp"] = True
        obj.visible_camera = True  # the sun's disc, seen by the camera, is this lamp
    strength, color, angle = sun_lamp_values(bundle, sun_direction, altitude)
    light = obj.data
    light.energy = strength
    light.color = color
    light.angle = angle
    # A Sun lamp shines along its local −Z: point −Z away from the sun.
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = (-Vector(sun_direction)).to_track_quat("-Z", "Y")
    obj.location = (0.0, 0.0, 10.0)
    return obj
