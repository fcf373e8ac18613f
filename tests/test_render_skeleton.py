"""Render tests of the walking skeleton: Cycles CPU renders of the node-tree sky agree with
the numpy evaluator of the same tables, and the sky has the colours of a real one.

Reference: the numpy evaluator (mie_core.runtime.evaluate), an independent implementation of the
texture filtering (mie_core.lut.texture) over the same formulas; the colour relations are the
qualitative facts of a Rayleigh sky (blue zenith, paler brighter horizon, red sunset sun
side; e.g. Bohren & Clothiaux, Fundamentals of Atmospheric Radiation, ch. 8)."""
from __future__ import annotations

import numpy as np
import pytest

from render_helpers import pixel_directions, render_exr, tiny_panorama

pytestmark = pytest.mark.render


@pytest.fixture()
def scene(bpy_module):
    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


def _render_sky(bpy, scene, bundle, sun, tmp_path):
    """A tiny panorama of the node sky (observer on the ground): (RGB, pixel directions)."""
    from shader_nodes import build_world

    tiny_panorama(bpy, scene)
    scene.world = build_world(bundle, altitude=0.0, sun_direction=sun)
    rgb = render_exr(bpy, scene, tmp_path / "sky.exr")
    return rgb, pixel_directions(bpy, scene, tmp_path)


@pytest.mark.parametrize("elevation", [30.0, 2.0])
def test_render_matches_numpy_evaluator(bpy_module, scene, preview_bundle, tmp_path, elevation):
    from blender_addon.api import sun_direction
    from mie_core.runtime.evaluate import sky_rgb

    sun = sun_direction(elevation, 20.0)
    rendered, dirs = _render_sky(bpy_module, scene, preview_bundle, sun, tmp_path)
    expected = sky_rgb(preview_bundle, dirs, sun, 0.0)
    # Away from the horizon (|elevation| > 6°) and the sun (> 10°): within 2 % per channel.
    keep = (np.abs(dirs[..., 2]) > np.sin(np.radians(6))) & (dirs @ sun < np.cos(np.radians(10)))
    keep &= dirs[..., 2] > 0  # the sky only (the ground is tested in test_render_sky)
    assert keep.sum() > 500
    rel = np.abs(rendered - expected)[keep] / np.maximum(expected[keep], 1e-9)
    assert rel.max() < 0.02, f"max relative error {rel.max():.4f}"
    assert np.all(np.isfinite(rendered))


def _at(rendered, dirs, direction):
    """Rendered RGB of the pixel looking closest to ``direction``."""
    i = np.argmax(dirs @ np.asarray(direction, float))
    return rendered.reshape(-1, 3)[i]


def test_daytime_sky_colours(bpy_module, scene, preview_bundle, tmp_path):
    from blender_addon.api import sun_direction

    sun = sun_direction(45.0, 180.0)
    rgb, dirs = _render_sky(bpy_module, scene, preview_bundle, sun, tmp_path)
    zenith = _at(rgb, dirs, (0, 0, 1))
    # Horizon at right angles to the sun, 3° up.
    horizon = _at(rgb, dirs, (np.cos(np.radians(3)), 0, np.sin(np.radians(3))))
    assert zenith[2] > zenith[1] > zenith[0], f"zenith {zenith} is not blue"
    lum = np.array([0.2126, 0.7152, 0.0722])
    assert horizon @ lum > 1.5 * (zenith @ lum), "horizon not brighter than zenith"
    assert horizon[2] / horizon[0] < zenith[2] / zenith[0], "horizon not paler than zenith"


def test_low_sun_gives_orange_red_horizon(bpy_module, scene, preview_bundle, tmp_path):
    from blender_addon.api import sun_direction

    sun = sun_direction(2.0, 90.0)
    rgb, dirs = _render_sky(bpy_module, scene, preview_bundle, sun, tmp_path)
    # 12° of azimuth from the sun, 4° up: the horizon next to the sun.
    az, el = np.radians(90 - 12), np.radians(4)
    near_sun = _at(rgb, dirs, (np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)))
    assert near_sun[0] > near_sun[1] > near_sun[2], f"{near_sun} is not orange-red"
    assert near_sun[0] > 1.8 * near_sun[2]
