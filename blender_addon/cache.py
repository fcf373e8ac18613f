"""What the add-on keeps on disk and in memory between calls: the cache of baked LUT bundles
(named by the content hash of their inputs, guarded by a lock file so that two processes
sharing a cache bake a bundle once, verified on load), the loaded bundle of a world, the
user's preset folder and the preset descriptions the panel lists."""
from __future__ import annotations

import os
from pathlib import Path

import bpy

from mie_core.atmosphere import cost
from mie_core.atmosphere.bake import bake, cached_stages, stage_hashes
from mie_core.atmosphere.bake import bake_locked as _bake_locked
from mie_core.atmosphere.settings import DEFAULT_TIER, resolve_settings
from mie_core.atmosphere.spec import (DEFAULT_PRESET, apply_overrides, list_presets,
                                      load_preset, preset_path, safe_name)
from mie_core.errors import BundleError, MieSkyError
from mie_core.lut.bundle import bundle_lock, load_bundle, recover_bundle

ADDON_PACKAGE = __package__ or "blender_addon"


def _user_folder(env: str, sub: str) -> Path:
    """``$env`` if set, else ``sub`` in the extension's user directory (Blender 4.2+), else
    in Blender's user data folder."""
    if os.environ.get(env):
        return Path(os.environ[env])
    try:
        return Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path=sub, create=True))
    except (ValueError, AttributeError):  # not installed as an extension
        return Path(bpy.utils.user_resource("DATAFILES", path=f"mie_sky/{sub}", create=True))


def cache_dir() -> Path:
    """Folder of cached LUT bundles: ``$MIE_SKY_CACHE`` if set, else the extension's user
    directory (Blender 4.2+), else Blender's user data folder."""
    return _user_folder("MIE_SKY_CACHE", "bundles")


def user_presets_dir() -> Path:
    """Folder of the user's own presets: ``$MIE_SKY_USER_PRESETS`` if set, else the
    extension's user directory (Blender 4.2+), else Blender's user data folder."""
    return _user_folder("MIE_SKY_USER_PRESETS", "presets")


def bundle_path(preset: str, tier: str, settings=None, overrides=None) -> Path:
    """Where the bundle of ``preset`` at ``tier`` (with the artist's ``overrides``, see
    :func:`mie_core.atmosphere.spec.apply_overrides`) lives in the cache, named by the hash
    of its last stage, which covers every input."""
    spec = apply_overrides(load_preset(preset), overrides)
    settings = settings or resolve_settings(tier)
    h = stage_hashes(spec, settings)["multiple_scattering"]
    return cache_dir() / f"{safe_name(spec.name)}-{safe_name(tier)}-{h}"


def bake_locked(spec, settings, path: Path, progress=None) -> bool:
    """Bake ``spec`` into ``path`` unless a valid bundle is there (also after waiting for
    another process that bakes the same bundle): :func:`mie_core.atmosphere.bake.bake_locked`,
    under the same lock as the command line's bake. Thread-safe, no bpy. Returns whether
    this call baked."""
    return _bake_locked(spec, settings, path, progress)


def stage_cache_dir() -> Path:
    """The stage cache the add-on's bakes use (:func:`mie_core.atmosphere.bake.bake`'s
    default for a bundle in :func:`cache_dir`)."""
    return cache_dir() / ".stages"


_RATES: dict = {}
_ESTIMATES: dict = {}


def _mtime(path: Path) -> int:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return 0


def predicted_seconds(spec, settings, path: Path) -> float:
    """Predicted seconds to bake ``spec`` with ``settings`` into ``path``: 0 if a bundle is
    there, else the cost model (:mod:`mie_core.atmosphere.cost`) with the stages in the
    stage cache at 0 and the rates measured from this machine's earlier bakes (those of the
    same preset first). Cached per input and per state of the two folders: cheap enough to
    call from the panel's draw."""
    root, stages = cache_dir(), stage_cache_dir()
    if (Path(path) / "metadata.json").is_file():
        return 0.0
    key = (str(path), _mtime(root), _mtime(stages))
    if key not in _ESTIMATES:
        rkey = (str(root), _mtime(root), spec.name)
        if rkey not in _RATES:
            _RATES.clear()
            bundles = [p for p in root.iterdir() if p.is_dir()] if root.is_dir() else []
            _RATES[rkey] = cost.measured_rates(bundles, spec.name)
        cached, optics_cached = cached_stages(spec, settings, stages)
        if len(_ESTIMATES) > 64:
            _ESTIMATES.clear()
        _ESTIMATES[key] = cost.predict(spec, settings, cached, optics_cached,
                                       _RATES[rkey])["total"]
    return _ESTIMATES[key]


def load_or_bake(preset, tier, progress=None, overrides=None, narrowing=None):
    """(bundle, baked): the cached bundle of ``preset``/``tier`` with ``overrides`` and the
    settings ``narrowing`` (see :mod:`blender_addon.scene_needs`), baked first if it is
    missing or fails verification."""
    spec = apply_overrides(load_preset(preset), overrides)
    settings = resolve_settings(tier, **(narrowing or {}))
    path = bundle_path(preset, tier, settings, overrides)
    baked = bake_locked(spec, settings, path, progress)
    try:
        return load_bundle(path), baked
    except BundleError as exc:  # damaged between the check and the load: bake once more
        print(f"Mie Sky: {exc}; re-baking")
        with bundle_lock(path):
            bake(spec, settings, path, progress)
        return load_bundle(path), True


def ensure_bundle(preset: str = DEFAULT_PRESET, tier: str = DEFAULT_TIER, progress=None):
    """Load the cached bundle of ``preset``/``tier``, baking it first if it is missing or
    fails verification. Returns the loaded :class:`mie_core.lut.bundle.Bundle`."""
    return load_or_bake(preset, tier, progress)[0]


_BUNDLES: dict = {}


def world_bundle(world):
    """The loaded bundle the world was built from (cached per folder and metadata mtime);
    None when its files are not on this machine (e.g. a packed .blend from elsewhere)."""
    path = world.get("mie_sky_bundle") or ""
    if not path:
        return None
    try:
        key = (path, os.stat(os.path.join(path, "metadata.json")).st_mtime_ns)
    except OSError:
        # A bake killed between its two renames leaves the old bundle aside: put it back
        # (under the bundle's lock, as a bake would) before giving up.
        try:
            with bundle_lock(Path(path)):
                if not recover_bundle(Path(path)):
                    return None
            key = (path, os.stat(os.path.join(path, "metadata.json")).st_mtime_ns)
        except (OSError, MieSkyError):
            return None
    if key not in _BUNDLES:
        try:
            bundle = load_bundle(path)
        except BundleError:
            return None
        _BUNDLES.clear()
        _BUNDLES[key] = bundle
    return _BUNDLES[key]


# --- preset descriptions for the panel's list ----------------------------------------------

_PRESET_CACHE: dict = {}


def forget_preset_items() -> None:
    """Drop the cached preset descriptions (a user preset was saved or changed)."""
    _PRESET_CACHE.clear()


def preset_items() -> list[tuple[str, str, str, int]]:
    """(name, name, description, index) of every preset, for an enum property; a broken
    user preset is listed with why (cached per file and mtime)."""
    items = []
    for i, name in enumerate(list_presets()):
        try:
            path = preset_path(name)
            key = (name, os.stat(path).st_mtime_ns)
            if key not in _PRESET_CACHE:
                spec = load_preset(name)
                _PRESET_CACHE[key] = f"{spec.description or name} ({spec.body.capitalize()})"
            desc = _PRESET_CACHE[key]
        except Exception as exc:  # a broken user preset must not break the panel
            desc = f"invalid preset: {exc}"
        items.append((name, name, desc, i))
    return items
