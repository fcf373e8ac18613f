"""Reliability: two processes baking into one cache bake once and leave a valid bundle; a
corrupt or truncated cache file is detected and re-baked (and Blender re-reads it); a
render started with a stale or missing bake bakes first, unless the preference is off."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.render
ROOT = Path(__file__).resolve().parent.parent



@pytest.fixture()
def own_cache(tmp_path, monkeypatch):
    path = tmp_path / "cache"
    monkeypatch.setenv("MIE_SKY_CACHE", str(path))
    return path


_BAKER = textwrap.dedent("""
    import sys, time
    import bpy
    from blender_addon import cache
    t0 = time.time()
    bundle, baked = cache.load_or_bake("earth-rayleigh", "preview")
    print("BAKED" if baked else "REUSED", bundle.path, f"{time.time() - t0:.2f}")
""")


def test_two_processes_baking_into_one_cache(bpy_module, tmp_path):
    """Both start before either has a bundle; the lock makes one bake and the other wait
    and reuse it. The cache then holds one valid bundle and no temporary folders."""
    from mie_core.lut.bundle import verify_bundle

    cache = tmp_path / "shared_cache"
    env = dict(os.environ, MIE_SKY_CACHE=str(cache),
               BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    script = tmp_path / "bake.py"
    script.write_text(_BAKER)
    procs = [subprocess.Popen([sys.executable, str(script)], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-2000:]
    words = sorted(o.split()[0] for o, _ in outs)
    assert words == ["BAKED", "REUSED"], outs
    bundles = [p for p in cache.iterdir() if not p.name.startswith(".")]
    assert len(bundles) == 1
    verify_bundle(bundles[0])
    leftovers = [p.name for p in cache.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert leftovers == []


def test_truncated_cache_file_is_rebaked_and_reloaded(bpy_module, addon, own_cache, tmp_path):
    bpy = bpy_module
    from blender_addon import api
    from blender_addon.world_state import needs_bake
    from mie_core.lut.bundle import verify_bundle
    from mie_core.errors import BundleError

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0, variant="nodes")
    path = Path(world.mie_sky.bundle)
    scattering = path / "scattering.exr"
    good = scattering.read_bytes()
    img = next(i for i in api.world_images(world) if Path(i.filepath).name == "scattering.exr")
    good_pixels = np.array(img.pixels[:])
    assert not needs_bake(world)

    scattering.write_bytes(good[: len(good) // 3])  # truncated
    with pytest.raises(BundleError, match="corrupt or truncated"):
        verify_bundle(path)
    assert needs_bake(world)
    api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0, variant="nodes")
    verify_bundle(path)
    assert scattering.read_bytes() == good  # the bake is deterministic
    np.testing.assert_array_equal(np.array(img.pixels[:]), good_pixels)

    (path / "metadata.json").write_text("{ not json")
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0, variant="nodes")
    verify_bundle(path)

    # The sky view's own files (the default world): a truncated one is noticed and rewritten,
    # and the image in Blender shows the good pixels again.
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0)
    img = next(i for i in api.world_images(world) if Path(i.filepath).name.startswith("skyview-"))
    file = Path(bpy.path.abspath(img.filepath))
    good, good_pixels = file.read_bytes(), np.array(img.pixels[:])
    assert not needs_bake(world)
    file.write_bytes(good[:100])
    assert needs_bake(world)
    api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0)
    assert file.read_bytes() == good and not needs_bake(world)
    np.testing.assert_array_equal(np.array(img.pixels[:]), good_pixels)


def _tiny_camera(bpy, scene):
    from blender_addon import api

    api.add_panorama_camera(scene, latitude_min_deg=-10.0)
    api.configure_cycles(scene, 16, 8, 1)
    scene.world.cycles.sampling_method = "NONE"  # no importance map: tiny renders stay fast


def test_render_with_stale_or_missing_bake_bakes_first(bpy_module, addon, own_cache, tmp_path):
    bpy = bpy_module
    from blender_addon import api

    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("Sky")
    s = scene.world.mie_sky
    s.preset, s.tier = "earth-rayleigh", "preview"  # set in the panel, never baked
    assert s.enabled and s.stale
    _tiny_camera(bpy, scene)
    api.render_still(scene, tmp_path / "a.png")
    assert not s.stale and Path(s.bundle).is_dir()
    assert "Mie Sky Sun" in scene.world.node_tree.nodes
    first = Path(s.bundle)

    s.altitude = 2000.0  # stale: the observer altitude is in the node group
    api.render_still(scene, tmp_path / "b.png")
    assert not s.stale
    group = next(n.node_tree for n in scene.world.node_tree.nodes if n.type == "GROUP")
    assert group["mie_sky_altitude"] == pytest.approx(2000.0)

    import shutil

    # (With "only what the scene needs" the altitude is part of the bake: a new bundle.)
    current = Path(s.bundle)
    assert first.is_dir()
    shutil.rmtree(current)  # the cache was cleared: the next render bakes again
    api.render_still(scene, tmp_path / "c.png")
    assert (current / "metadata.json").is_file()


def test_bake_before_render_preference_off(bpy_module, own_cache, tmp_path):
    """Enabled through addon_utils (so the preferences exist); with the preference off a
    stale world renders as it is and stays stale."""
    import addon_utils

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    addon_utils.enable("blender_addon", default_set=True)
    try:
        prefs = bpy.context.preferences.addons["blender_addon"].preferences
        assert prefs.bake_before_render and prefs.sun_keys_on_save
        prefs.bake_before_render = False
        scene = bpy.context.scene
        scene.world = bpy.data.worlds.new("Sky")
        s = scene.world.mie_sky
        s.preset, s.tier = "earth-rayleigh", "preview"
        _tiny_camera(bpy, scene)
        from blender_addon import api

        api.render_still(scene, tmp_path / "a.png")
        assert s.stale and not s.bundle
        assert not own_cache.exists() or not any(own_cache.iterdir())
        prefs.bake_before_render = True
        api.render_still(scene, tmp_path / "b.png")
        assert not s.stale and s.bundle
    finally:
        addon_utils.disable("blender_addon", default_set=True)
    assert not hasattr(bpy.types.World, "mie_sky")


def test_failed_bake_keeps_the_last_good_sky(bpy_module, addon, own_cache, monkeypatch):
    bpy = bpy_module
    from blender_addon import api, cache
    from mie_core.errors import MieSkyError

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0)
    nodes = sorted(n.name for n in world.node_tree.nodes)
    bundle = world.mie_sky.bundle

    def broken(*args, **kwargs):
        raise MieSkyError("simulated bake failure")

    from mie_core.atmosphere import bake as bake_mod

    monkeypatch.setattr(bake_mod, "_bake", broken)  # the bake under the bundle's lock
    world.mie_sky.tier = "production"  # not cached: would need a bake
    with pytest.raises(RuntimeError, match="simulated bake failure"):
        bpy.ops.world.mie_sky_bake()
    assert sorted(n.name for n in world.node_tree.nodes) == nodes
    assert world.mie_sky.bundle == bundle and world.mie_sky.stale


def test_still_with_a_moved_sun_gets_its_sky_view_rebuilt(bpy_module, addon, own_cache, tmp_path):
    """The sky view is fastest for the sun it was built for: a still whose sun was moved
    afterwards is rebuilt for the new sun before rendering (no re-bake); an animated sun,
    or a sun set by a script behind the panel's back, is left alone."""
    bpy = bpy_module
    from blender_addon import api
    from blender_addon.world_state import needs_reanchor

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0)
    bundle = world.mie_sky.bundle

    def anchor():
        group = next(n.node_tree for n in world.node_tree.nodes if n.type == "GROUP")
        return np.array(group["mie_sky_anchor"])

    assert not needs_reanchor(world)
    api.set_sun(world, 25.0, 40.0)
    assert needs_reanchor(world)
    _tiny_camera(bpy, scene)
    api.render_still(scene, tmp_path / "a.png")
    assert not needs_reanchor(world) and world.mie_sky.bundle == bundle
    assert np.allclose(anchor(), api.sun_direction(25.0, 40.0), atol=1e-6)

    from shader_nodes import set_sun_direction

    set_sun_direction(world, api.sun_direction(5.0, 40.0))  # not the panel's sun
    assert not needs_reanchor(world)
    api.set_sun(world, 30.0, 40.0)
    world.mie_sky.keyframe_insert("sun_elevation", frame=1)  # an animated sun: tiles it is
    assert not needs_reanchor(world)


# --- issue 15: preset identity by name ------------------------------------------------------

def _user_preset(folder, name, base="earth-rayleigh"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.toml").write_text(f'name = "{name}"\nbase = "{base}"\n')


def test_preset_is_stored_by_name_not_index(bpy_module, addon, tmp_path, monkeypatch):
    """A world set to user preset 'zeta'; a user preset 'alpha' sorting before it appears:
    the world keeps 'zeta', also after saving and reopening the .blend; a deleted preset is
    reported by its name."""
    import bpy
    from blender_addon.cache import forget_preset_items
    from blender_addon.world_state import request_from_world

    presets = tmp_path / "presets"
    monkeypatch.setenv("MIE_SKY_USER_PRESETS", str(presets))
    _user_preset(presets, "zeta")
    forget_preset_items()
    world = bpy.data.worlds.new("W")
    world.mie_sky.preset = "zeta"
    assert world.mie_sky.preset_name == "zeta"
    _user_preset(presets, "alpha")
    forget_preset_items()
    assert world.mie_sky.preset == "zeta"
    assert request_from_world(world).preset == "zeta"
    world.use_fake_user = True
    blend = tmp_path / "w.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    _user_preset(presets, "aaa")
    forget_preset_items()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    w = bpy.data.worlds["W"]
    assert w.mie_sky.preset == "zeta" and request_from_world(w).preset == "zeta"
    (presets / "zeta.toml").unlink()
    forget_preset_items()
    assert w.mie_sky.preset == "zeta"  # listed as missing, by its name
    from mie_core.errors import MieSkyError
    from blender_addon.build import bake_world

    with pytest.raises(MieSkyError, match="unknown preset 'zeta'"):
        bake_world(bpy.context.scene, w)


def test_old_blend_preset_index_is_upgraded(bpy_module, addon):
    import bpy
    from blender_addon.properties import upgrade_preset_index
    from mie_core.atmosphere.spec import list_presets

    world = bpy.data.worlds.new("Old")
    s = world.mie_sky
    s["preset"] = 2  # how an older version stored the enum
    assert upgrade_preset_index(s)
    assert s.preset_name == list_presets()[2] and s.preset == list_presets()[2]
    assert "preset" not in s.keys()
    assert not upgrade_preset_index(s)


# --- issue 15: the API refuses bad input before any change; the panel tells the truth ------

_REENTRANT = textwrap.dedent("""
    import bpy
    from blender_addon import api
    scene = bpy.context.scene
    inner = []

    def progress(stage, fraction):
        if stage == "single_scattering" and not inner:
            inner.append(1)
            api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 0.0)  # the same bundle
            print("INNER-DONE")

    api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 0.0, progress=progress)
    print("OUTER-DONE", scene.world["mie_sky_bundle"])
""")


def test_setup_sky_from_a_bakes_progress_callback_does_not_deadlock(bpy_module, tmp_path):
    env = dict(os.environ, MIE_SKY_CACHE=str(tmp_path / "cache"),
               BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    script = tmp_path / "reenter.py"
    script.write_text(_REENTRANT)
    out = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "INNER-DONE" in out.stdout and "OUTER-DONE" in out.stdout


def test_api_rejects_bad_input_before_any_change(bpy_module, addon, own_cache):
    import bpy
    from blender_addon import api
    from mie_core.errors import MieSkyError

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0)
    s = world.mie_sky
    before = {k: getattr(s, k) for k in ("sun_elevation", "sun_azimuth", "altitude", "preset",
                                          "sun_source", "bundle", "sol", "ltst")}
    nodes = sorted(n.name for n in world.node_tree.nodes)
    cube = bpy.data.objects.new("Thing", None)
    bad_calls = [
        lambda: api.setup_sky(None, "earth-rayleigh", "preview"),
        lambda: api.setup_sky(42, "earth-rayleigh", "preview"),
        lambda: api.setup_sky(cube, "earth-rayleigh", "preview"),
        lambda: api.setup_sky(scene, None, "preview"),
        lambda: api.setup_sky(scene, 42, "preview"),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", 95.0),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", 1e6),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", float("nan")),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", 10.0, float("inf")),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", 10.0, 0.0, -1e9),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", 10.0, 0.0, float("nan")),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", site="Curiosity", sol=100,
                              ltst_hours=25.0),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", site="Curiosity",
                              sol=10 ** 12, ltst_hours=12.0),
        lambda: api.setup_sky(scene, "earth-rayleigh", "preview", overrides="dusty"),
        lambda: api.set_sun(world, float("nan"), 0.0),
        lambda: api.set_sun(world, 95.0, 0.0),
        lambda: api.set_sun(None, 10.0, 0.0),
        lambda: api.bake_world(scene, cube),
        lambda: api.bake_world(42),
        lambda: api.make_portable(None, "PACKED"),
        lambda: api.make_portable(cube, "PACKED"),
        lambda: api.bake_sun_animation(42),
        lambda: api.render_still(None, "x.png"),
        lambda: api.save_preset(42, "mine"),
        lambda: api.sun_info(cube),
    ]
    for i, call in enumerate(bad_calls):
        with pytest.raises(MieSkyError):
            call()
        assert {k: getattr(s, k) for k in before} == before, i
        assert sorted(n.name for n in world.node_tree.nodes) == nodes, i
        assert scene.world == world


def test_failure_after_the_bake_leaves_the_panel_unchanged(bpy_module, addon, own_cache,
                                                           monkeypatch):
    import bpy
    from blender_addon import api, build

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 15.0, 0.0)
    s = world.mie_sky
    before = (s.sun_elevation, s.altitude, s.sun_source, s.bundle, s.tier)

    def broken(*args, **kwargs):
        raise RuntimeError("simulated failure while building the nodes")

    monkeypatch.setattr(build, "call_build_world", broken)
    with pytest.raises(RuntimeError, match="simulated"):
        api.setup_sky(scene, "earth-rayleigh", "preview", 40.0, 0.0, 100.0)
    assert (s.sun_elevation, s.altitude, s.sun_source, s.bundle, s.tier) == before


def test_preset_by_path_is_stored_as_that_path(bpy_module, addon, own_cache, tmp_path):
    import bpy
    from blender_addon import api
    from blender_addon.world_state import request_from_world

    path = tmp_path / "mine.toml"
    path.write_text((ROOT / "presets" / "earth-rayleigh.toml").read_text()
                    .replace('name = "earth-rayleigh"', 'name = "mine"', 1))
    world = api.setup_sky(bpy.context.scene, str(path), "preview", 15.0, 0.0)
    assert world.mie_sky.preset_name == str(path)
    assert request_from_world(world).preset == str(path)


def test_render_time_loader_recovers_a_bundle_left_aside(bpy_module, tmp_path):
    """A bake killed between its two renames leaves the world's bundle aside as
    ``.NAME.old-*``: the loader the add-on renders from (``cache.world_bundle``) puts it back
    instead of rendering without tables."""
    from blender_addon.cache import world_bundle
    from mie_core.atmosphere.bake import bake
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset

    out = tmp_path / "b"
    bake(load_preset("earth-rayleigh"), resolve_settings("preview"), out)
    aside = tmp_path / ".b.old-999999999-0000abcd"
    os.replace(out, aside)
    bundle = world_bundle({"mie_sky_bundle": str(out)})  # the world's custom property
    assert bundle is not None and (out / "metadata.json").is_file() and not aside.exists()


@pytest.mark.parametrize("variant", ["sky_view", "nodes"])
def test_eevee_gets_the_atlas_world(bpy_module, addon, own_cache, monkeypatch, variant):
    """A scene rendered in EEVEE gets the atlas world (one image); switching the engine
    rebuilds the world at render time, without a bake."""
    bpy = bpy_module
    from blender_addon import api, handlers
    from blender_addon.world_state import eevee_warning, needs_bake, needs_engine_rebuild, sky_group

    scene = bpy.context.scene
    engines = {e.identifier for e in scene.render.bl_rna.properties["engine"].enum_items}
    eevee = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in engines else "BLENDER_EEVEE"
    scene.render.engine = eevee
    world = api.setup_sky(scene, "earth-clear", "preview", 20.0, 0.0, variant=variant)
    assert sky_group(world)["mie_sky_atlas"] and len(api.world_images(world)) == 1
    assert not needs_engine_rebuild(scene, world) and eevee_warning(scene, world) == ""
    bundle = Path(world.mie_sky.bundle)
    baked = (bundle / "metadata.json").stat().st_mtime_ns

    scene.render.engine = "CYCLES"
    assert needs_engine_rebuild(scene, world)
    handlers.mie_sky_render_pre(scene)
    assert not sky_group(world)["mie_sky_atlas"] and len(api.world_images(world)) > 4
    scene.render.engine = eevee
    handlers.mie_sky_render_pre(scene)
    assert sky_group(world)["mie_sky_atlas"] and len(api.world_images(world)) == 1
    # No bake: the same bundle, not rewritten.
    assert Path(world.mie_sky.bundle) == bundle
    assert (bundle / "metadata.json").stat().st_mtime_ns == baked
    # The atlas is checked as the bundle's own files are: a damaged one makes the sky stale.
    atlas = Path(bpy.path.abspath(api.world_images(world)[0].filepath))
    assert atlas.name.startswith("atlas-") and not needs_bake(world)
    atlas.write_bytes(atlas.read_bytes()[:100])
    assert needs_bake(world)
