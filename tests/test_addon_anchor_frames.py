"""Anchor frames (issue 17): Bake Sun Animation also writes the sky view's anchor images for
every keyed frame as image sequences, so a render-farm worker without the add-on renders
each keyed frame with the one-lookup sky — the same pixels as the add-on's world re-anchored
on that frame's sun — and frames off the keys with the tiles. Where the files go with each
LUT storage, and that clearing, rebuilding and packing remove what the bake wrote (and
nothing else)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.render
ROOT = Path(__file__).resolve().parent.parent

#: A fresh Blender (the bpy module) without the add-on: opens the .blend, renders the
#: frames as `blender -b file.blend -a` would, and writes them as one .npy.
_WORKER = textwrap.dedent("""
    import sys
    import bpy
    import numpy as np
    from mie_core.lut.bundle import read_exr

    blend, out, first, last = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    assert not hasattr(scene.world, "mie_sky"), "the add-on is registered"
    assert not [m for m in sys.modules if m.split(".")[0] == "blender_addon"
                or m.startswith("bl_ext.") and "mie_sky" in m], "the add-on is imported"
    scene.frame_start, scene.frame_end = first, last
    s = scene.render.image_settings
    s.file_format, s.color_depth = "OPEN_EXR", "32"
    scene.render.filepath = out + "/f_####"
    bpy.ops.render.render(animation=True, scene=scene.name)
    frames = []
    for f in range(first, last + 1):
        ch = read_exr(f"{out}/f_{f:04d}.exr")
        frames.append(ch.get("RGBA", ch.get("RGB"))[..., :3])
    np.save(out + "/frames.npy", np.array(frames))
""")


def _worker(tmp_path, blend: Path, first: int, last: int, name: str) -> np.ndarray:
    out = tmp_path / name
    out.mkdir()
    script = tmp_path / "worker.py"
    script.write_text(_WORKER)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "worker_user"),
               MIE_SKY_CACHE=str(tmp_path / "worker_cache"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, str(script), str(blend), str(out), str(first),
                        str(last)], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return np.load(out / "frames.npy")


def _scene(bpy, api, preset="earth-clear", frames=3, lut_storage="CACHE"):
    """A sunset over frames 1…``frames`` (keyframed time), a panorama and a diffuse ground
    plane (lit by the world: the lighting image), tiny Cycles CPU renders."""
    scene = bpy.context.scene
    world = api.setup_sky(scene, preset, "preview", site="Greenwich", time="2024-06-21T20:30",
                          lut_storage=lut_storage)
    s = world.mie_sky
    s.time_of_day = 20.5
    world.keyframe_insert("mie_sky.time_of_day", frame=1)
    s.time_of_day = 20.5 + 0.4 * (frames - 1)
    world.keyframe_insert("mie_sky.time_of_day", frame=frames)
    scene.frame_start, scene.frame_end = 1, frames
    scene.frame_set(1)
    api.add_panorama_camera(scene, latitude_min_deg=-10.0)
    bpy.ops.mesh.primitive_plane_add(size=200.0, location=(0.0, 0.0, -1.0))
    api.configure_cycles(scene, 64, 32, 4)
    world.cycles.sampling_method = "NONE"  # no importance map: tiny renders stay fast
    return scene, world


def _render(bpy, scene, path):
    from mie_core.lut.bundle import read_exr

    from blender_addon.api import render_still

    scene.view_settings.view_transform = "Standard"
    render_still(scene, path)
    ch = read_exr(path)
    return ch.get("RGBA", ch.get("RGB"))[..., :3]


def _reanchored(bpy, api, scene, world, frames, tmp_path):
    """Each frame rendered from a world built for that frame's sun (what the add-on's
    re-anchoring renders), and from the tiles (the world at another anchor)."""
    from blender_addon.anchor_frames import sun_keys
    from blender_addon.cache import world_bundle
    from shader_nodes.sky_view import build_sky_view_world

    group = api.sky_group(world, "mie_sky_anchor")
    bundle = world_bundle(world)
    ref, tiles = [], []
    for f, d in zip(frames, sun_keys(world, frames)):
        for out, anchor in ((ref, d), (tiles, group["mie_sky_anchor"])):
            w = bpy.data.worlds.new("reference")
            build_sky_view_world(bundle, w, group["mie_sky_altitude"], anchor,
                                 group["mie_sky_ground"])
            for i in range(3):
                w.node_tree.nodes["Mie Sky Sun"].inputs[i].default_value = float(d[i])
            w.cycles.sampling_method = "NONE"
            scene.world = w
            scene.frame_set(f)
            out.append(_render(bpy, scene, tmp_path / "reference.exr"))
    scene.world = world
    return np.array(ref), np.array(tiles)


def _folder(world) -> Path:
    import bpy

    from blender_addon.anchor_frames import recorded

    return Path(bpy.path.abspath(recorded(world)["folder"]))


def test_worker_without_the_addon_renders_each_keyed_frame_from_its_anchor_images(
        bpy_module, addon, tmp_path):
    bpy = bpy_module
    from blender_addon import api

    scene, world = _scene(bpy, api)
    assert api.bake_sun_animation(scene) == 3
    assert api.anchor_frames_state(world) == "current"
    folder = _folder(world)
    assert folder.parent == Path(world["mie_sky_bundle"]) / "anchor-sequences"  # CACHE
    manifest = json.loads((folder / "sequence.json").read_text())
    assert [f["index"] for f in manifest["frames"]] == [1, 2, 3]
    assert len(manifest["names"]) == 3  # base, the aerosol's single scattering, lighting
    sequences = [i for i in api.world_images(world) if i.source == "SEQUENCE"]
    assert len(sequences) == 3
    addon.unregister()
    ref, tiles = _reanchored(bpy, api, scene, world, [1, 2, 3], tmp_path)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "sky.blend"))

    keyed = _worker(tmp_path, tmp_path / "sky.blend", 1, 3, "keyed")
    # every keyed frame: the re-anchored world's pixels (same samples, same seed) ...
    np.testing.assert_allclose(keyed, ref, rtol=1e-4, atol=1e-7)
    # ... which are not the tiles' (frames 1 and 2: the world's anchor is frame 1's sun, as
    # built, so frame 1 is the same either way)
    rel = np.abs(tiles[1:] - ref[1:]) / np.maximum(ref[1:], 1e-4 * ref.max())
    assert np.percentile(rel, 99) > 1e-3
    # and the images read are the sequence's: with frame 2's files gone, frame 2 (only)
    # renders Cycles' missing-texture colour
    for p in folder.glob("*_0002.exr"):
        p.rename(p.with_suffix(".gone"))
    gone = _worker(tmp_path, tmp_path / "sky.blend", 1, 3, "gone")
    np.testing.assert_allclose(gone[[0, 2]], ref[[0, 2]], rtol=1e-4, atol=1e-7)
    assert np.abs(gone[1] - ref[1]).mean() > 0.1 * ref[1].mean()
    for p in folder.glob("*.gone"):
        p.rename(p.with_suffix(".exr"))
    addon.register()


def test_frame_step_keys_some_frames_and_the_others_render_the_tiles(bpy_module, addon,
                                                                     tmp_path):
    bpy = bpy_module
    from blender_addon import api

    scene, world = _scene(bpy, api, "earth-rayleigh", frames=5)
    assert api.bake_sun_animation(scene, step=2) == 3
    folder = _folder(world)
    assert sorted(p.name for p in folder.glob("*.exr")) == [
        f"anchor_skyview_base_{i:04d}.exr" for i in (1, 3, 5)]
    addon.unregister()
    ref, tiles = _reanchored(bpy, api, scene, world, [1, 2, 3, 4, 5], tmp_path)
    got = []
    for f in range(1, 6):
        scene.frame_set(f)
        got.append(_render(bpy, scene, tmp_path / "f.exr"))
    got = np.array(got)
    np.testing.assert_allclose(got[[0, 2, 4]], ref[[0, 2, 4]], rtol=1e-4, atol=1e-7)
    # between keys the sun moves on (linear keys) and the anchor holds (constant): tiles,
    # the same pixels as the world built at another anchor, no missing-image colour
    np.testing.assert_allclose(got[[1, 3]], tiles[[1, 3]], rtol=1e-4, atol=1e-7)
    # a subframe (motion blur, a retimed shot) is off the keys too
    scene.frame_set(3, subframe=0.5)
    sub = _render(bpy, scene, tmp_path / "sub.exr")
    lo, hi = np.minimum(got[2], got[3]), np.maximum(got[2], got[3])
    assert np.all(sub >= 0.98 * lo - 1e-6) and np.all(sub <= 1.02 * hi + 1e-6)
    addon.register()


def test_clear_rebuild_and_rebake_remove_only_what_the_bake_wrote(bpy_module, addon, tmp_path):
    bpy = bpy_module
    from blender_addon import api

    scene, world = _scene(bpy, api, "earth-rayleigh")
    group = api.sky_group(world, "mie_sky_anchor")
    own = {n.name: n.image.name for n in group.nodes if n.name.startswith("Mie Sky anchor_")}
    api.bake_sun_animation(scene)
    first = _folder(world)
    # a re-bake of another range: a new folder, the unchanged frames reused, the old one gone
    api.bake_sun_animation(scene, 1, 2)
    second = _folder(world)
    assert second != first and not first.exists()
    assert api.anchor_frames_state(world) == "current"
    mine = second / "notes.txt"
    mine.write_text("not Mie Sky's")
    assert bpy.ops.world.mie_sky_clear_sun_animation() == {"FINISHED"}
    assert api.anchor_frames_state(world) == "none"
    assert [p.name for p in second.iterdir()] == ["notes.txt"]  # only ours deleted
    assert not [i for i in api.world_images(world) if i.source == "SEQUENCE"]
    assert {n.name: n.image.name for n in group.nodes
            if n.name.startswith("Mie Sky anchor_")} == own  # its own anchor images back
    assert group.animation_data is None
    mine.unlink()

    # a rebuild of the sky drops them (its new nodes do not read them)
    api.bake_sun_animation(scene)
    folder = _folder(world)
    assert bpy.ops.world.mie_sky_bake() == {"FINISHED"}
    assert api.anchor_frames_state(world) == "none" and not folder.exists()
    assert api.sky_group(world, "mie_sky_anchor").animation_data is None


def test_sun_keys_moved_since_are_rewritten_before_the_render(bpy_module, addon, tmp_path):
    bpy = bpy_module
    from blender_addon import api

    scene, world = _scene(bpy, api, "earth-rayleigh")
    api.bake_sun_animation(scene)
    world.mie_sky.time_of_day = 21.9
    world.keyframe_insert("mie_sky.time_of_day", frame=3)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "a.blend"))  # sun keys refreshed
    assert api.anchor_frames_state(world) == "current"  # ... and the anchor frames with them
    # keys moved by hand: written again before the next render
    from blender_addon.world_state import fcurves

    fc = next(f for f in fcurves(world.node_tree)
              if f.data_path == 'nodes["Mie Sky Sun"].inputs[2].default_value')
    fc.keyframe_points[1].co.y -= 0.01
    assert api.anchor_frames_state(world) == "stale"
    scene.frame_set(2)
    _render(bpy, scene, tmp_path / "r.exr")
    assert api.anchor_frames_state(world) == "current"


def test_packed_keeps_the_tiles_and_next_to_blend_ships_the_frames(bpy_module, addon,
                                                                   tmp_path, monkeypatch,
                                                                   capsys):
    bpy = bpy_module
    from blender_addon import api

    own_cache = tmp_path / "cache"
    monkeypatch.setenv("MIE_SKY_CACHE", str(own_cache))
    scene, world = _scene(bpy, api, "earth-rayleigh", lut_storage="PACKED")
    assert api.bake_sun_animation(scene) == 3  # the sun keys ...
    assert api.anchor_frames_state(world) == "none"  # ... but no sequence: it cannot be packed
    assert "cannot pack image sequences" in capsys.readouterr().out
    # Next to .blend: the frames go beside it, relative
    blend = tmp_path / "a" / "sky.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    world = scene.world
    api.make_portable(world, "BLEND_DIR")
    world.mie_sky.lut_storage = "BLEND_DIR"
    api.bake_sun_animation(scene)
    info = world["mie_sky_anchor_frames"]
    assert info["folder"].startswith("//mie_sky_luts/") and _folder(world).is_dir()
    assert all(i.filepath.startswith("//mie_sky_luts/") for i in api.world_images(world))
    # Packing removes the frames (and says why), and packs everything else ...
    folder = _folder(world)
    api.make_portable(world, "PACKED")
    assert "cannot pack image sequences" in capsys.readouterr().out
    assert api.anchor_frames_state(world) == "none" and not folder.exists()
    assert all(i.packed_file for i in api.world_images(world))
    # ... and back beside the .blend they are written again
    api.make_portable(world, "BLEND_DIR")
    api.bake_sun_animation(scene)
    # to the cache and out again: the folder moves (copied, checked, the old one gone)
    beside = _folder(world)
    api.make_portable(world, "CACHE")
    in_cache = _folder(world)
    assert str(in_cache).startswith(str(own_cache)) and not beside.exists()
    api.make_portable(world, "BLEND_DIR")
    assert not in_cache.exists() and _folder(world) == beside and beside.is_dir()
    addon.unregister()
    ref = []
    for f in (1, 2, 3):
        scene.frame_set(f)
        ref.append(_render(bpy, scene, tmp_path / "f.exr"))
    bpy.ops.wm.save_mainfile()
    shutil.rmtree(own_cache)  # another machine: no cache, no add-on, the folder moved
    moved = tmp_path / "elsewhere"
    shutil.copytree(blend.parent, moved)
    shutil.rmtree(blend.parent)
    got = _worker(tmp_path, moved / "sky.blend", 1, 3, "moved")
    np.testing.assert_allclose(got, np.array(ref), rtol=1e-4, atol=1e-7)
    addon.register()
