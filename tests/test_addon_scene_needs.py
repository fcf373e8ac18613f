"""Simulate only what the scene calls for (issue 7, item 7): a daytime ground-level shot
without aerial perspective bakes its 4D tables for the observer's altitude and for suns
near its own only — a fraction of the full bake's work — and renders the same within 1 %;
a sun moved below what the bake holds marks it stale.

Reference: the full bake of the same preset and tier (the narrowed tables hold the same
values at the observer's altitude, which is a texel of both, and at the sun-angle texels
they keep, which are the full axis's own)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from render_helpers import render_exr, tiny_panorama

pytestmark = pytest.mark.render



def test_ground_level_daytime_shot_bakes_less_and_renders_the_same(bpy_module, addon, tmp_path):
    from blender_addon import api

    bpy = bpy_module
    scene = bpy.context.scene
    tiny_panorama(bpy, scene, 32, 16, 2)
    images, meta = {}, {}
    for needs in (False, True):
        world = api.setup_sky(scene, "earth-haze", "preview", 35.0, 120.0, altitude_m=0.0,
                              scene_needs=needs, fixed_sun=True)
        meta[needs] = json.loads((Path(world.mie_sky.bundle) / "metadata.json").read_text())
        images[needs] = render_exr(bpy, scene, tmp_path / f"needs{needs}.exr")
        if needs:
            assert "altitude slices" in world.mie_sky.needs_report
            assert "sun-angle texels" in world.mie_sky.needs_report
    full, narrow = meta[False], meta[True]
    assert narrow["shape"]["scattering"][0] == 2 < full["shape"]["scattering"][0]
    # at most half the sun-angle texels (the μ_s axis gives half its length to the zenith angle)
    assert narrow["shape"]["scattering"][2] <= full["shape"]["scattering"][2] / 2
    work = lambda m: np.prod(m["shape"]["scattering"])
    assert work(narrow) <= work(full) / 8  # an eighth of the single-scattering texels
    for stage in ("single_scattering", "multiple_scattering"):
        print(f"{stage}: full {full['timings_s'][stage]:.2f} s, "
              f"narrowed {narrow['timings_s'][stage]:.2f} s")
    a, b = images[False], images[True]
    keep = a.mean(axis=-1) > 1e-3 * a.max()
    assert np.max(np.abs(a - b)[keep] / a[keep]) < 0.01


def test_aerial_perspective_keeps_every_altitude(bpy_module, addon):
    from blender_addon import api

    scene = bpy_module.context.scene
    world = api.setup_sky(scene, "earth-haze", "preview", 35.0, 120.0, aerial_perspective=True)
    meta = json.loads((Path(world.mie_sky.bundle) / "metadata.json").read_text())
    assert meta["shape"]["rho_range"] is None and meta["settings"]["scattering_size"][0] > 2


def test_a_sun_moved_below_the_narrowed_bake_marks_it_stale(bpy_module, addon):
    """A bake narrowed to a sun at 35° holds suns down to the elevation its metadata
    records (≤ 35°): moving the sun within that keeps it; below, marks it stale (and the
    render would re-bake first); the bake for the new sun holds it again."""
    from blender_addon import api
    from blender_addon.world_state import needs_bake

    scene = bpy_module.context.scene
    world = api.setup_sky(scene, "earth-haze", "preview", 35.0, 120.0, fixed_sun=True)
    s = world.mie_sky
    assert "sun-angle texels" in s.needs_report and not s.stale and not needs_bake(world)
    meta = json.loads((Path(s.bundle) / "metadata.json").read_text())
    covered = math.degrees(meta["settings"]["min_sun_elevation"])
    assert 0.0 < covered <= 35.0
    s.sun_elevation = math.radians(0.5 * (covered + 35.0))
    assert not s.stale and not needs_bake(world)
    s.sun_elevation = math.radians(covered - 3.0)
    assert s.stale and needs_bake(world)
    api.bake_world(scene, world)
    assert not s.stale and not needs_bake(world)


def test_a_keyframed_sun_narrows_to_its_range_and_a_free_one_not(bpy_module, addon):
    """A still's sun (not keyframed, not declared fixed) stays free: no narrowing by the
    sun. A sun keyframed from 60° to 40° narrows the bake to that range: every frame is
    covered; moving a key down to 2° marks the bake stale."""
    from blender_addon import api
    from blender_addon.world_state import needs_bake

    scene = bpy_module.context.scene
    world = api.setup_sky(scene, "earth-haze", "preview", 60.0, 120.0)
    assert "sun-angle texels" not in world.mie_sky.needs_report
    s = world.mie_sky
    s.sun_elevation = math.radians(60.0)
    world.keyframe_insert("mie_sky.sun_elevation", frame=1)
    s.sun_elevation = math.radians(40.0)
    world.keyframe_insert("mie_sky.sun_elevation", frame=10)
    scene.frame_start, scene.frame_end = 1, 10
    api.bake_world(scene, world)
    assert "sun above 40.0°" in s.needs_report.replace("stays above", "sun above")
    assert not needs_bake(world)
    from blender_addon.world_state import fcurves

    key = next(fc for fc in fcurves(world) if fc.data_path == "mie_sky.sun_elevation").keyframe_points[1]
    key.co[1] = math.radians(2.0)
    assert needs_bake(world)
