"""Save and re-open: a sky set up through the operators renders the same pixels after the
.blend is saved, the add-on unregistered and the file re-opened — with the tables in the
cache, packed into the .blend, or next to it (moved to another folder, cache deleted)."""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

pytestmark = pytest.mark.render



def _render(bpy, scene, path):
    from mie_core.lut.bundle import read_exr

    from blender_addon.api import render_still

    scene.view_settings.view_transform = "Standard"
    render_still(scene, path)
    ch = read_exr(path)
    return ch.get("RGBA", ch.get("RGB"))[..., :3]


def _scene_through_operators(bpy, preset="earth-rayleigh"):
    """Register → preset → place and time → bake (operator) → tiny camera set-up."""
    from blender_addon import api

    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("Sky")
    s = scene.world.mie_sky
    s.preset, s.tier = preset, "preview"
    s.sun_source = "PLACE_TIME"
    if s.body == "earth":  # the preset chose the body
        s.site = "Mauna Kea"
        s.year, s.month, s.day, s.time_of_day = 2024, 3, 20, 17.25
    else:
        s.site = "Perseverance"
        s.mars_mode, s.sol, s.ltst = "SOL", 300, 17.25
    assert bpy.ops.world.mie_sky_bake() == {"FINISHED"}
    assert not s.stale
    api.add_panorama_camera(scene, latitude_min_deg=-10.0)
    api.configure_cycles(scene, 32, 16, 2)
    scene.world.cycles.sampling_method = "NONE"
    return scene


def _reopen_without_addon(bpy, addon, path):
    addon.unregister()
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.context.scene


@pytest.mark.parametrize("preset", __import__("mie_core.atmosphere.spec", fromlist=["x"]).list_presets())
def test_save_unregister_reopen_renders_identical_pixels(bpy_module, addon, tmp_path, preset):
    bpy = bpy_module
    scene = _scene_through_operators(bpy, preset)
    before = _render(bpy, scene, tmp_path / "before.exr")
    assert before.mean() > 0
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "sky.blend"))
    scene = _reopen_without_addon(bpy, addon, tmp_path / "sky.blend")
    assert not hasattr(scene.world, "mie_sky")
    after = _render(bpy, scene, tmp_path / "after.exr")
    np.testing.assert_array_equal(after, before)
    addon.register()  # the settings come back with the add-on
    s = scene.world.mie_sky
    assert s.site_name == ("Mauna Kea" if s.body == "earth" else "Perseverance")
    assert (s.time_of_day if s.body == "earth" else s.ltst) == pytest.approx(17.25)


@pytest.mark.parametrize("mode", ["PACKED", "BLEND_DIR"])
def test_portable_blend_renders_without_cache(bpy_module, addon, tmp_path, monkeypatch, mode):
    bpy = bpy_module
    own_cache = tmp_path / "cache"
    monkeypatch.setenv("MIE_SKY_CACHE", str(own_cache))
    scene = _scene_through_operators(bpy)
    assert any(own_cache.iterdir())
    first = tmp_path / "a" / "sky.blend"
    first.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(first))
    if mode == "BLEND_DIR":
        with pytest.raises(Exception):  # an unsaved file cannot hold relative tables
            bpy.ops.wm.read_homefile(use_empty=True)
            s2 = bpy.context.scene
            s2.world = bpy.data.worlds.new("x")
            from blender_addon import api

            api.setup_sky(s2, "earth-rayleigh", "preview", 20, 0)
            api.make_portable(s2.world, "BLEND_DIR")
        bpy.ops.wm.open_mainfile(filepath=str(first))
        scene = bpy.context.scene
    assert bpy.ops.world.mie_sky_make_portable(mode=mode) == {"FINISHED"}
    from blender_addon.api import world_images

    images = world_images(scene.world)
    assert images
    if mode == "PACKED":
        assert all(img.packed_file for img in images)
    else:
        assert all(img.filepath.startswith("//mie_sky_luts/") for img in images)
    before = _render(bpy, scene, tmp_path / "before.exr")
    bpy.ops.wm.save_mainfile()
    shutil.rmtree(own_cache)  # another machine: no cache, no add-on
    moved = tmp_path / "elsewhere"
    shutil.copytree(first.parent, moved)
    shutil.rmtree(first.parent)
    scene = _reopen_without_addon(bpy, addon, moved / "sky.blend")
    after = _render(bpy, scene, tmp_path / "after.exr")
    np.testing.assert_array_equal(after, before)
    addon.register()
    assert scene.world.mie_sky.lut_storage == mode


def test_make_portable_back_to_cache_unpacks(bpy_module, addon, tmp_path):
    bpy = bpy_module
    from blender_addon import api

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 0.0, lut_storage="PACKED")
    assert all(img.packed_file for img in api.world_images(world))
    api.make_portable(world, "CACHE")
    imgs = api.world_images(world)
    assert not any(img.packed_file for img in imgs)
    assert all(bpy.path.abspath(img.filepath).startswith(str(api.cache_dir())) for img in imgs)
    with pytest.raises(Exception, match="allowed"):
        api.make_portable(world, "ZIP")
    assert math.isfinite(sum(img.size[0] for img in imgs))
