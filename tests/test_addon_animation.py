"""Animation: keyframed time moves the sun on every frame of a background-mode animation
render without a re-bake, and the plain keyframes written by the sun-path bake reproduce
the same frames with the add-on unregistered (a render-farm worker without it)."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.render



@pytest.fixture()
def count_bakes(monkeypatch):
    from blender_addon import cache as api

    calls = []
    real = api.bake

    def counting(*args, **kwargs):
        calls.append(args[2])
        return real(*args, **kwargs)

    monkeypatch.setattr(api, "bake", counting)
    return calls


def _sunset_scene(bpy, api):
    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", site="Greenwich",
                          time="2024-06-21T20:30")  # sunset in London: about 21:21 BST
    s = world.mie_sky
    s.time_of_day = 20.5
    world.keyframe_insert("mie_sky.time_of_day", frame=1)
    s.time_of_day = 21.7
    world.keyframe_insert("mie_sky.time_of_day", frame=3)
    scene.frame_start, scene.frame_end = 1, 3
    scene.frame_set(1)
    api.add_panorama_camera(scene, latitude_min_deg=-10.0)
    api.configure_cycles(scene, 32, 16, 2)
    world.cycles.sampling_method = "NONE"  # no importance map: tiny renders stay fast
    return scene, world


def _render_frames(bpy, scene, out_dir):
    from mie_core.lut.bundle import read_exr

    s = scene.render.image_settings
    s.file_format, s.color_depth = "OPEN_EXR", "32"
    scene.view_settings.view_transform = "Standard"
    scene.render.filepath = str(out_dir / "f_####")
    bpy.ops.render.render(animation=True, scene=scene.name)
    frames = []
    for f in range(scene.frame_start, scene.frame_end + 1):
        ch = read_exr(out_dir / f"f_{f:04d}.exr")
        frames.append(ch.get("RGBA", ch.get("RGB"))[..., :3])
    return np.array(frames)


def _sun(world):
    node = world.node_tree.nodes["Mie Sky Sun"]
    return np.array([node.inputs[i].default_value for i in range(3)])


def test_animated_sunset_renders_three_frames_without_rebake(bpy_module, addon, tmp_path,
                                                             cache_dir, count_bakes):
    bpy = bpy_module
    from blender_addon import api
    from mie_core.ephemeris.sun_earth import sun_position

    scene, world = _sunset_scene(bpy, api)
    cache_before = {p.name: (p / "metadata.json").stat().st_mtime_ns
                    for p in cache_dir.iterdir() if (p / "metadata.json").exists()}
    baked_before = list(count_bakes)

    ours = lambda: sorted(i.name for i in bpy.data.images if i.name.startswith("MieSky"))
    images_before = len(ours())
    live = _render_frames(bpy, scene, tmp_path / "live")  # the frame handler moves the sun
    assert count_bakes == baked_before  # no re-bake
    # ... and re-anchors the sky view on each frame's sun (the last frame's is kept), with
    # the earlier frames' anchor images freed
    group = next(n.node_tree for n in world.node_tree.nodes if n.type == "GROUP")
    assert len(ours()) == images_before
    assert {p.name: (p / "metadata.json").stat().st_mtime_ns for p in cache_dir.iterdir()
            if (p / "metadata.json").exists()} == cache_before
    lum = live.mean(axis=(1, 2, 3))
    assert lum[0] > lum[1] > lum[2] > 0  # the sky darkens as the sun sets
    suns = []
    for f, hours in zip((1, 2, 3), (20.5, 21.1, 21.7)):
        scene.frame_set(f)
        suns.append(_sun(world))
        pos = sun_position(f"2024-06-21T{int(hours):02d}:{round(hours % 1 * 60):02d}:00",
                           51.4769, -0.0005, 46.0, tz="Europe/London")
        np.testing.assert_allclose(suns[-1], pos.direction_enu(), atol=2e-5)
    assert suns[0][2] > suns[1][2] > 0 > suns[2][2]  # the sun went down
    np.testing.assert_allclose(group["mie_sky_anchor"], suns[2], atol=1e-6)
    lamp = scene.objects["Mie Sky Sun Lamp"]
    scene.frame_set(1)
    e1 = lamp.data.energy
    scene.frame_set(2)
    assert lamp.data.energy < e1  # the lamp follows the model as the sun sinks

    # plain keyframes: the same frames with the add-on gone
    assert bpy.ops.world.mie_sky_bake_sun_animation() == {"FINISHED"}
    from blender_addon import sun as animation

    assert animation.sun_path_state(scene, world) == "current"
    addon.unregister()
    scene.frame_set(2)
    np.testing.assert_allclose(_sun(world), suns[1], atol=1e-6)
    keyed = _render_frames(bpy, scene, tmp_path / "keyed")
    # Without the add-on no frame is re-anchored: frame 3 is the world's anchor, the same
    # pixels; frames 1 and 2 blend the sky view's tiles, within 2 % of the anchors but at
    # the horizon (the tiles' and the anchor images' rows meet it differently: 6 of 3072
    # values here)
    np.testing.assert_allclose(keyed[2], live[2], rtol=1e-4, atol=1e-7)
    rel = np.abs(keyed[:2] - live[:2]) / np.maximum(live[:2], 1e-4 * live.max())
    assert np.percentile(rel, 99) < 0.02 and np.median(rel) < 0.005, np.percentile(rel, 99)
    addon.register()
    assert count_bakes == baked_before


def test_save_writes_sun_keys_and_refreshes_them_when_time_keys_change(bpy_module, addon,
                                                                      tmp_path):
    bpy = bpy_module
    from blender_addon import api
    from blender_addon import sun as animation

    scene, world = _sunset_scene(bpy, api)
    assert animation.sun_path_state(scene, world) == "none"
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "a.blend"))
    world = bpy.context.scene.world
    assert animation.sun_path_state(scene, world) == "current"
    fc = [f for f in animation.fcurves(world.node_tree) if f.data_path.endswith("default_value")]
    assert len(fc) == 3 and all(len(f.keyframe_points) == 3 for f in fc)

    world.mie_sky.time_of_day = 22.5  # a new key at frame 3: the keys are now out of date
    world.keyframe_insert("mie_sky.time_of_day", frame=3)
    assert animation.sun_path_state(scene, world) == "stale"
    bpy.ops.wm.save_mainfile()
    assert animation.sun_path_state(scene, world) == "current"
    scene.frame_set(3)
    z_handler = _sun(world)[2]
    addon.unregister()
    scene.frame_set(1)
    scene.frame_set(3)
    assert _sun(world)[2] == pytest.approx(z_handler, abs=1e-6)
    addon.register()

    bpy.ops.world.mie_sky_clear_sun_animation()
    assert animation.sun_path_state(scene, world) == "none"
    assert not [f for f in animation.fcurves(world.node_tree)]


def test_keyframed_mars_sol_moves_sun_and_errors_name_frames(bpy_module, addon):
    bpy = bpy_module
    from blender_addon import api
    from mie_core.errors import MieSkyError

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", site="Curiosity", sol=2000,
                          ltst_hours=6.0)
    s = world.mie_sky
    world.keyframe_insert("mie_sky.ltst", frame=1)
    s.ltst = 18.0
    world.keyframe_insert("mie_sky.ltst", frame=25)
    scene.frame_set(1)
    az1 = math.atan2(*_sun(world)[:2])
    scene.frame_set(25)
    az2 = math.atan2(*_sun(world)[:2])
    assert math.degrees(az1) % 360 < 180 < math.degrees(az2) % 360  # east at dawn, west at dusk
    with pytest.raises(MieSkyError, match="frame range 5…1"):
        api.bake_sun_animation(scene, 5, 1)
