"""Shared fixtures. Blender (the bpy module) is imported at most once per process, and only
by the tests that need it; its user config and our bundle cache go to temporary folders."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("mie_sky_cache")
    os.environ["MIE_SKY_CACHE"] = str(path)
    return path


@pytest.fixture(scope="session")
def preview_bundle(tmp_path_factory):
    """The default preset baked at the preview tier (3 wavelengths, small tables)."""
    from mie_core.atmosphere.bake import bake
    from mie_core.lut.bundle import load_bundle
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset

    out = tmp_path_factory.mktemp("bundles") / "earth-rayleigh-preview"
    bake(load_preset("earth-rayleigh"), resolve_settings("preview"), out)
    return load_bundle(out)


@pytest.fixture(scope="session")
def bundles(tmp_path_factory):
    """Earth (earth-clear) and Mars (mars-dust) baked at the preview tier, by name: the
    bundles the sky render and sky-view tests compare against."""
    from mie_core.atmosphere.bake import bake
    from mie_core.lut.bundle import load_bundle
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset

    root = tmp_path_factory.mktemp("sky_bundles")
    return {name: load_bundle(bake(load_preset(name), resolve_settings("preview"), root / name))
            for name in ("earth-clear", "mars-dust")}


@pytest.fixture(scope="session")
def bpy_module(tmp_path_factory, cache_dir):
    """The bpy module with an isolated user-resources folder."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", str(tmp_path_factory.mktemp("blender_user")))
    return pytest.importorskip("bpy")


@pytest.fixture()
def addon(bpy_module):
    """The add-on registered on an empty scene, unregistered afterwards (unless the test did)."""
    import blender_addon

    bpy_module.ops.wm.read_homefile(use_empty=True)
    # The add-on's tests render with Cycles (the EEVEE tests set EEVEE): the empty scene's
    # default EEVEE would get the atlas worlds (shader_nodes.world.needs_atlas).
    bpy_module.context.scene.render.engine = "CYCLES"
    blender_addon.register()
    yield blender_addon
    if hasattr(bpy_module.types.World, "mie_sky"):
        blender_addon.unregister()


def pytest_sessionfinish(session, exitstatus):
    session.config._mie_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    # bpy 4.2 LTS segfaults at interpreter exit once a class with a Python property callback
    # has been registered (even after unregistering): leave with pytest's status before that.
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.version < (4, 3, 0):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(getattr(config, "_mie_exitstatus", 0))
