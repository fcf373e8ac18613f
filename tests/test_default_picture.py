"""The default picture shows the phenomenon (issue 12): ``python -m blender_addon render``
at a Martian sunset keeps the blue glow around the sun in colour in the PNG (auto exposure
capped by the aureole's luminance, Khronos PBR Neutral view transform), where Standard with
the sky's mean exposure clipped everything within ~10° of the sun to white."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.render


def panorama_angles_from_sun(width, height, below_deg, sun_elevation_deg):
    """Angle [deg] of each pixel centre of the command's panorama (row 0 at the top, the
    sun at azimuth 0 in the middle) from the sun, and each pixel's elevation [deg]."""
    lon = np.radians((np.arange(width) + 0.5) / width * 360.0 - 180.0)
    lat = np.radians(90.0 - (np.arange(height) + 0.5) / height * (90.0 + below_deg))
    lon, lat = np.meshgrid(lon, lat)
    e = math.radians(sun_elevation_deg)
    cos_angle = np.cos(lat) * np.cos(lon) * math.cos(e) + np.sin(lat) * math.sin(e)
    return np.degrees(np.arccos(np.clip(cos_angle, -1, 1))), np.degrees(lat)


def read_png(bpy, path):
    img = bpy.data.images.load(str(path))
    w, h = img.size
    px = np.array(img.pixels[:]).reshape(h, w, 4)[::-1, :, :3] * 255.0  # row 0 at the top
    bpy.data.images.remove(img)
    return px


def test_mars_sunset_glow_keeps_its_blue(bpy_module, tmp_path):
    from blender_addon.__main__ import main

    out = tmp_path / "mars.png"
    w, h, below, elev = 360, 100, 10.0, 4.0   # 1° a pixel
    assert main(["render", "--preset", "mars-dust", "--sun-elevation", str(elev),
                 "--resolution", f"{w}x{h}", "--samples", "2", "-o", str(out)]) == 0
    assert bpy_module.context.scene.view_settings.view_transform in (
        "Khronos PBR Neutral", "AgX")
    px = read_png(bpy_module, out)
    angle, lat = panorama_angles_from_sun(w, h, below, elev)
    ring = px[(angle > 1.5) & (angle < 2.5)]
    far = px[(angle > 20.0) & (lat > 2.0)]
    assert len(ring) >= 4 and len(far) > 100
    # Not clipped to white: no pixel has all three channels at the top (on Blender 4.2 a
    # few pixels reach 255 in blue alone, R ≈ 235, G ≈ 241 — still blue, hue kept).
    assert np.all(ring.min(axis=-1) < 250.0), "the glow near the sun is clipped to white"
    assert np.mean(ring.max(axis=-1) >= 254.5) < 0.5, "most of the glow is clipped"
    ring_b_r = float(np.mean(ring[:, 2] - ring[:, 0]))
    far_b_r = float(np.mean(far[:, 2] - far[:, 0]))
    assert ring_b_r > 5.0 and ring_b_r > far_b_r + 10.0, (ring_b_r, far_b_r)


def test_panel_auto_exposure_is_the_commands(addon, bpy_module):
    """The panel's **Auto Exposure** sets what the ``render`` command picks."""
    from blender_addon import api

    bpy = bpy_module
    scene = bpy.context.scene
    world = api.setup_sky(scene, "mars-dust", "preview", 4.0, 0.0, fixed_sun=True)
    scene.view_settings.view_transform = "Standard"
    assert bpy.ops.world.mie_sky_auto_exposure() == {"FINISHED"}
    assert scene.view_settings.view_transform == api.default_view_transform(scene)
    expected = api.auto_exposure(world, 4.0, 0.0)
    assert scene.view_settings.exposure == pytest.approx(expected, abs=1e-4)
    # Capped by the aureole: darker than the sky's mean alone would give.
    assert expected < api.auto_exposure(world, 4.0, 0.0, aureole_key=None) - 1.0
