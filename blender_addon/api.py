"""Scripting API of Mie Sky, for pipelines and ``blender -b`` (no UI needed).

    import blender_addon.api as mie_sky      # installed extension: bl_ext.user_default.mie_sky.api
    scene = bpy.context.scene
    mie_sky.setup_sky(scene, "earth-rayleigh", sun_elevation_deg=30)          # manual sun
    mie_sky.setup_sky(scene, "earth-rayleigh", site="Brocken",                 # place and time
                      time="2024-06-21T21:15")                                 # (site's zone)
    mie_sky.setup_sky(scene, "earth-rayleigh", site="Curiosity", sol=1000, ltst_hours=17.5)
    mie_sky.bake_sun_animation(scene)         # plain keyframes: animates without the add-on
    mie_sky.make_portable(scene.world, "PACKED")
    mie_sky.render_still(scene, "sky.png")

Bakes run synchronously here; the World-properties button runs the same bake without
freezing the UI. Bakes are cached by the content hash of their inputs (so asking twice for
the same sky bakes once), guarded by a lock file so that two processes sharing a cache bake
a bundle once, and verified on load (a corrupt or truncated file is re-baked).

The same operations as operators: ``bpy.ops.world.mie_sky_bake``,
``bpy.ops.world.mie_sky_bake_sun_animation``, ``bpy.ops.world.mie_sky_clear_sun_animation``,
``bpy.ops.world.mie_sky_make_portable``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import math
import os
import shutil
import uuid
from pathlib import Path

import bpy
import numpy as np

from mie_core.atmosphere.bake import bake, stage_hashes
from mie_core.lut.bundle import load_bundle, verify_bundle
from mie_core.errors import BundleError, MieSkyError
from mie_core.runtime.evaluate import GROUND_MODES, direction_from_angles, sky_rgb
from mie_core.atmosphere.settings import DEFAULT_TIER, resolve_settings
from mie_core.atmosphere.spec import DEFAULT_PRESET, apply_overrides, load_preset
from shader_nodes import build_world, set_sun_direction

from . import place_time

ADDON_PACKAGE = __package__ or "blender_addon"
LUT_STORAGE = ("CACHE", "BLEND_DIR", "PACKED")
BLEND_DIR_NAME = "mie_sky_luts"


# --- the cache -------------------------------------------------------------------------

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


def save_preset(world, name: str, description: str = "", overwrite: bool = False) -> Path:
    """Save the world's preset with its knobs (aerosol/dust amount, ground albedo, hematite
    fraction, fog height) as the user preset ``name`` (a small TOML data file in
    :func:`user_presets_dir`, see :func:`mie_core.atmosphere.spec.save_user_preset`), and switch the
    world to it with the knobs back at the preset's values (they are in the preset now).
    Returns the file. Raises :class:`MieSkyError` naming a bad name or an existing preset."""
    from mie_core.atmosphere.spec import save_user_preset, set_user_presets_dir

    s = getattr(world, "mie_sky", None)
    if s is None:
        raise MieSkyError("the Mie Sky add-on is not registered")
    set_user_presets_dir(user_presets_dir())
    path = save_user_preset(name, s.preset, overrides_of(s), description, overwrite)
    from .properties import forget_preset_items

    forget_preset_items()
    s.preset = name
    s.particle_amount = 1.0
    s.use_ground_albedo = s.use_inclusion_fraction = s.use_layer_top = False
    return path


def bundle_path(preset: str, tier: str, settings=None, overrides=None) -> Path:
    """Where the bundle of ``preset`` at ``tier`` (with the artist's ``overrides``, see
    :func:`mie_core.atmosphere.spec.apply_overrides`) lives in the cache, named by the hash of its
    last stage, which covers every input."""
    spec = apply_overrides(load_preset(preset), overrides)
    settings = settings or resolve_settings(tier)
    h = stage_hashes(spec, settings)["multiple_scattering"]
    return cache_dir() / f"{spec.name}-{tier}-{h}"


@contextlib.contextmanager
def _cache_lock(path: Path):
    """An exclusive lock on ``path``'s bundle across processes (a lock file beside it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = open(path.parent / f".{path.name}.lock", "a+b")
    try:
        if os.name == "nt":
            import msvcrt

            lock.seek(0)
            while True:
                try:
                    msvcrt.locking(lock.fileno(), msvcrt.LK_LOCK, 1)
                    break
                except OSError:  # LK_LOCK gives up after 10 s: keep waiting
                    continue
        else:
            import fcntl

            fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        if os.name == "nt":
            import msvcrt

            with contextlib.suppress(OSError):
                lock.seek(0)
                msvcrt.locking(lock.fileno(), msvcrt.LK_UNLCK, 1)
        lock.close()  # closing releases a flock


def bake_locked(spec, settings, path: Path, progress=None) -> bool:
    """Bake ``spec`` into ``path`` unless a valid bundle is there (also after waiting for
    another process that bakes the same bundle). Thread-safe, no bpy. Returns whether this
    call baked."""
    try:
        verify_bundle(path)
        return False
    except BundleError:
        pass
    with _cache_lock(path):
        try:
            verify_bundle(path)  # baked by someone else while we waited
            return False
        except BundleError:
            pass
        bake(spec, settings, path, progress)
    return True


def _ensure_bundle(preset, tier, progress=None, overrides=None, narrowing=None):
    spec = apply_overrides(load_preset(preset), overrides)
    settings = resolve_settings(tier, **(narrowing or {}))
    path = bundle_path(preset, tier, settings, overrides)
    baked = bake_locked(spec, settings, path, progress)
    try:
        return load_bundle(path), baked
    except BundleError:  # damaged between the check and the load: bake once more
        with _cache_lock(path):
            bake(spec, settings, path, progress)
        return load_bundle(path), True


def ensure_bundle(preset: str = DEFAULT_PRESET, tier: str = DEFAULT_TIER, progress=None):
    """Load the cached bundle of ``preset``/``tier``, baking it first if it is missing or
    fails verification. Returns the loaded :class:`mie_core.lut.bundle.Bundle`."""
    return _ensure_bundle(preset, tier, progress)[0]


# --- what a sky is made of -------------------------------------------------------------

@dataclasses.dataclass
class SkyRequest:
    """One sky: preset, tier, camera altitude [m], and either manual sun angles [deg] or a
    place and time (:class:`blender_addon.place_time.PlaceTime`)."""

    preset: str = DEFAULT_PRESET
    tier: str = DEFAULT_TIER
    altitude_m: float = 0.0
    sun_elevation_deg: float = 30.0
    sun_azimuth_deg: float = 180.0
    north_offset_deg: float = 0.0
    place: place_time.PlaceTime | None = None
    use_site_elevation: bool = True
    lut_storage: str = "CACHE"
    sun_lamp: bool = True
    variant: str = "sky_view"
    ground: str = "lit"
    aerial_perspective: bool = False
    overrides: dict = dataclasses.field(default_factory=dict)
    scene_needs: bool = True
    use_camera_height: bool = False
    fixed_sun: bool = False  # the sun will not move: the bake may be narrowed to it
    camera_height_m: float = 0.0  # the scene camera's z [m], filled in by _build

    def needs(self, scene, world=None):
        """What the bake may leave out for ``scene`` and its sky ``world`` (default: the
        scene's; see :mod:`blender_addon.scene_needs`)."""
        from . import animation
        from .scene_needs import SceneNeeds, scene_needs

        if not self.scene_needs:
            return SceneNeeds()
        # The sun's elevations over the shot: over the frame range where it is keyframed,
        # or just the current one for a sun that is declared fixed (a batch still). A
        # still's sun otherwise stays free to move without a re-bake.
        elevations = animation.sun_elevations(scene, world or scene.world)
        if elevations or self.fixed_sun:
            elevations.append(self.sun()[1])
        return scene_needs(scene, self.preset, self.tier, self.overrides,
                           self.observer_altitude(), self.aerial_perspective, elevations)

    def sun(self):
        """(direction, elevation_deg, azimuth_deg, SunInfo or None)."""
        if self.place is None:
            e, a, info = self.sun_elevation_deg, self.sun_azimuth_deg, None
        else:
            info = place_time.sun_info(self.place)
            e, a = info.elevation_deg, info.azimuth_deg
        return place_time.direction(e, a, self.north_offset_deg), e, a, info

    def observer_altitude(self) -> float:
        alt = self.altitude_m + self.camera_height_m
        if self.place is not None and self.use_site_elevation:
            alt += self.place.elevation_m
        return max(0.0, alt)


def request_from_world(world) -> SkyRequest:
    """The :class:`SkyRequest` of a world's panel settings (``world.mie_sky``)."""
    from .animation import place_time_of

    s = world.mie_sky
    return SkyRequest(
        preset=s.preset, tier=s.tier, altitude_m=s.altitude,
        sun_elevation_deg=math.degrees(s.sun_elevation),
        sun_azimuth_deg=math.degrees(s.sun_azimuth),
        north_offset_deg=math.degrees(s.north_offset),
        place=place_time_of(world) if s.sun_source == "PLACE_TIME" else None,
        use_site_elevation=s.use_site_elevation, lut_storage=s.lut_storage,
        sun_lamp=s.use_sun_lamp, variant=s.sky_variant.lower(), ground=s.ground.lower(),
        aerial_perspective=s.use_aerial_perspective, overrides=overrides_of(s),
        scene_needs=s.use_scene_needs, use_camera_height=s.use_camera_height)


def camera_height(scene) -> float:
    """The scene camera's height above the scene origin [m] (scene units are metres)."""
    cam = scene.camera
    return float(cam.matrix_world.translation.z) if cam is not None else 0.0


def overrides_of(s) -> dict:
    """The artist's knobs of ``world.mie_sky`` as :func:`mie_core.atmosphere.spec.apply_overrides` takes
    them (only those switched on)."""
    out = {"particle_amount": s.particle_amount} if s.particle_amount != 1.0 else {}
    if s.use_ground_albedo:
        out["ground_albedo"] = s.ground_albedo
    if s.use_inclusion_fraction:
        out["inclusion_fraction"] = s.inclusion_fraction
    if s.use_layer_top:
        out["layer_top"] = s.layer_top
    return out


def _store(world, req: SkyRequest) -> None:
    """Write a request into ``world.mie_sky`` (when the add-on is registered)."""
    s = getattr(world, "mie_sky", None)
    if s is None:
        return
    s.suppress_updates = True
    try:
        s.enabled = True
        s.preset, s.tier = load_preset(req.preset).name, req.tier
        s.altitude = req.altitude_m
        s.north_offset = math.radians(req.north_offset_deg)
        s.use_site_elevation = req.use_site_elevation
        s.lut_storage = req.lut_storage
        s.use_sun_lamp = req.sun_lamp
        s.sky_variant, s.ground = req.variant.upper(), req.ground.upper()
        s.use_aerial_perspective = req.aerial_perspective
        s.use_scene_needs = req.scene_needs
        s.use_camera_height = req.use_camera_height
        o = req.overrides
        s.particle_amount = o.get("particle_amount", 1.0)
        s.use_ground_albedo = "ground_albedo" in o
        s.ground_albedo = o.get("ground_albedo", s.ground_albedo)
        s.use_inclusion_fraction = "inclusion_fraction" in o
        s.inclusion_fraction = o.get("inclusion_fraction", s.inclusion_fraction)
        s.use_layer_top = "layer_top" in o
        s.layer_top = o.get("layer_top", s.layer_top)
        p = req.place
        if p is None:
            s.sun_source = "MANUAL"
            s.sun_elevation = math.radians(req.sun_elevation_deg)
            s.sun_azimuth = math.radians(((req.sun_azimuth_deg + 360.0) % 720.0) - 360.0)
        else:
            s.sun_source = "PLACE_TIME"
            s.body = p.body
            s.latitude, s.longitude = math.radians(p.latitude_deg), math.radians(p.longitude_deg)
            s.elevation = p.elevation_m
            s.site_name = p.site_name
            s.year, s.month, s.day, s.time_of_day = p.year, p.month, p.day, p.hours
            s.timezone = str(p.tz)
            if p.body == "mars":
                s.mars_mode, s.mission_name = p.mars_mode, p.mission
            s.sol, s.ltst = int(p.sol), p.ltst_hours
    finally:
        s.suppress_updates = False


VARIANTS = ("nodes", "osl", "sky_view")


def _call_build_world(scene, bundle, world, altitude, direction, req=None):
    """Build the world (node tree or OSL), and the aerial perspective when asked for."""
    req = req or SkyRequest()
    if req.variant == "osl":
        from shader_nodes.osl import build_osl_world

        scene.render.engine = "CYCLES"  # OSL: Cycles on the CPU (or OptiX) only; the
        scene.cycles.shading_system = True  # Script node compiles only in such a scene
        world = build_osl_world(bundle, world, altitude, direction, req.ground)
    elif req.variant == "sky_view":
        from shader_nodes.sky_view import build_sky_view_world

        world = build_sky_view_world(bundle, world, altitude, direction, req.ground)
    else:
        world = build_world(bundle, world, altitude, direction, req.ground)
    if req.aerial_perspective:
        from shader_nodes.aerial import apply_to_materials, build_aerial_group, enable_aovs

        apply_to_materials(scene, build_aerial_group(bundle, altitude, direction))
        for layer in scene.view_layers:
            enable_aovs(layer)
    return world


def _build(scene, world, req: SkyRequest, progress=None):
    from . import animation

    d, elev, az, info = req.sun()  # a bad place or time fails before anything changes
    if req.variant not in VARIANTS:
        raise MieSkyError(f"sky variant {req.variant!r}; allowed: {', '.join(VARIANTS)}")
    if req.ground not in GROUND_MODES:
        raise MieSkyError(f"ground {req.ground!r}; allowed: {', '.join(GROUND_MODES)}")
    if req.lut_storage not in LUT_STORAGE:
        raise MieSkyError(f"lut_storage {req.lut_storage!r}; allowed: {', '.join(LUT_STORAGE)}")
    apply_overrides(load_preset(req.preset), req.overrides)  # bad knobs fail before any change
    if req.use_camera_height:
        req = dataclasses.replace(req, camera_height_m=camera_height(scene))
    needs = req.needs(scene, world)
    bundle, baked = _ensure_bundle(req.preset, req.tier, progress, req.overrides, needs.settings)
    if baked:  # images already loaded from a re-baked (e.g. once corrupt) bundle: re-read
        root = Path(bundle.path).resolve()
        for img in bpy.data.images:
            if img.filepath and not img.packed_file and \
                    Path(bpy.path.abspath(img.filepath)).resolve().parent == root:
                img.reload()
    if req.variant == "sky_view":  # an observer above the atmosphere fails before any change
        from mie_core.runtime.sky_view import plan_layout

        plan_layout(bundle, req.observer_altitude(), req.ground, d)
    _store(world, req)
    _call_build_world(scene, bundle, world, req.observer_altitude(), d, req)
    scene.world = world
    world["mie_sky_bundle"] = str(bundle.path)
    s = getattr(world, "mie_sky", None)
    if s is not None:
        s.suppress_updates = True
        try:
            s.bundle = str(bundle.path)
            s.stale = False
            from .scene_needs import saved_seconds

            saved = saved_seconds(bundle, needs)
            s.needs_report = needs.describe() + (f" — saved at least {saved:.1f} s" if saved else "")
            s.sun_status, s.sun_error = animation.describe(elev, az, info), False
        finally:
            s.suppress_updates = False
    animation.write_sun(scene, world, d, create_lamp=req.sun_lamp)
    if req.lut_storage != "CACHE":
        try:
            make_portable(world, req.lut_storage)
        except MieSkyError as exc:  # e.g. an unsaved .blend: the sky works from the cache
            print(f"Mie Sky: {exc}")
    return world


def reanchor_sky_view(world, direction) -> bool:
    """Rebuild a sky-view world for the sun ``direction`` (unit vector, x east, y north,
    z up) from the tables it was built on: new anchor images (the tiles are reused; about
    0.3 s at the production tier), no bake. Returns False, changing nothing, for a world
    that is not a sky view or whose sun is already its anchor. Raises :class:`MieSkyError`
    when its tables are not on this machine."""
    from mie_core.runtime.sky_view import AT_ANCHOR
    from shader_nodes.sky_view import build_sky_view_world

    from . import animation

    group = sky_group(world, "mie_sky_anchor")
    if group is None:
        return False
    d = np.asarray(direction, float)
    if float(np.linalg.norm(d - np.asarray(group["mie_sky_anchor"]))) < AT_ANCHOR:
        return False
    bundle = animation.world_bundle(world)  # loaded once per version of the tables
    if bundle is None:
        raise MieSkyError(f"the tables of world {world.name!r} are not on this machine")
    before = set(world_images(world))
    build_sky_view_world(bundle, world, group["mie_sky_altitude"], d, group["mie_sky_ground"])
    for img in before - set(world_images(world)):
        if img.users == 0:  # the last frame's anchor images: not kept in memory
            bpy.data.images.remove(img)
    return True


def bake_world(scene, world=None, progress=None):
    """Bake (or reuse) the sky that ``world.mie_sky`` (default: the scene's world)
    describes and build it. Needs the add-on registered. Returns the world."""
    world = world or scene.world
    if world is None:
        world = bpy.data.worlds.new("Mie Sky")
    if getattr(world, "mie_sky", None) is None:
        raise MieSkyError("the Mie Sky add-on is not registered: use setup_sky()")
    return _build(scene, world, request_from_world(world), progress)


def _parse_time(time, tz):
    """(naive local datetime in ``tz``, tz) from ISO text or a datetime; an aware time (or
    text with an offset) is converted to the local clock of ``tz``."""
    from mie_core.ephemeris.time_scales import parse_tz

    if isinstance(time, str):
        text = time.strip()
        if text.endswith(("Z", "z")):
            text = text[:-1] + "+00:00"
        try:
            time = _dt.datetime.fromisoformat(text)
        except ValueError:
            raise MieSkyError(f"time {time!r} is not an ISO 8601 date-time such as "
                              "'2024-06-21T19:30' (optionally with 'Z' or '+HH:MM')") from None
    elif isinstance(time, _dt.date) and not isinstance(time, _dt.datetime):
        time = _dt.datetime(time.year, time.month, time.day, 12)
    if not isinstance(time, _dt.datetime):
        raise MieSkyError(f"time {time!r} is not a date-time (ISO text or datetime)")
    if time.tzinfo is not None:
        zone = parse_tz(tz)
        time = time.astimezone(zone).replace(tzinfo=None)
    return time


def place_and_time(site=None, time=None, *, tz=None, latitude_deg=None, longitude_deg=None,
                   elevation_m=None, body=None, sol=None, ltst_hours=None, mission=None,
                   msd=None, north_offset_deg=0.0) -> place_time.PlaceTime:
    """A :class:`~blender_addon.place_time.PlaceTime` from a named ``site`` (see
    ``presets/sites.toml``) and/or ``latitude_deg``/``longitude_deg``/``elevation_m``, and
    a time: Earth ``time`` as local clock time in ``tz`` (default: the site's zone, else
    UTC; ISO text or datetime); Mars ``sol`` (of ``mission``, default the site's) or
    ``msd`` (Mars Sol Date) with ``ltst_hours`` (local true solar time, default 12), or
    ``time`` on an Earth clock."""
    from mie_core.ephemeris.sites import get_site

    p = place_time.PlaceTime(north_offset_deg=float(north_offset_deg))
    if site is not None:
        st = get_site(site, body)
        p.body, p.site_name = st.body, st.name
        p.latitude_deg, p.longitude_deg = st.latitude_deg, st.longitude_deg
        p.elevation_m = st.elevation_m or 0.0
        p.tz = st.tz or "UTC"
        if st.has_sol_epoch:
            p.mission = st.name
    elif body is not None:
        if body not in place_time.BODIES:
            raise MieSkyError(f"body {body!r} is unknown; allowed: {', '.join(place_time.BODIES)}")
        p.body = body
    if site is None and (latitude_deg is None or longitude_deg is None):
        raise MieSkyError("a place needs site=... or both latitude_deg and longitude_deg")
    if latitude_deg is not None:
        p.latitude_deg, p.site_name = float(latitude_deg), ""
    if longitude_deg is not None:
        p.longitude_deg, p.site_name = float(longitude_deg), ""
    if elevation_m is not None:
        p.elevation_m = float(elevation_m)
    if tz is not None:
        p.tz = str(tz)
    elif site is None:
        p.tz = "UTC"
    if p.body == "earth" or time is not None:
        if sol is not None or msd is not None:
            raise MieSkyError(f"sol/msd are Mars times; {p.body.capitalize()} takes time=...")
        if time is None:
            raise MieSkyError("a place on Earth needs time=... (local clock time, ISO text)")
        local = _parse_time(time, p.tz)
        p.year, p.month, p.day = local.year, local.month, local.day
        p.hours = (local.hour + local.minute / 60.0 + local.second / 3600.0
                   + local.microsecond / 3.6e9)
        if p.body == "mars":
            p.mars_mode = "UTC"  # an Earth clock on Mars
        return p
    p.ltst_hours = 12.0 if ltst_hours is None else float(ltst_hours)
    if msd is not None:
        p.mars_mode, p.sol = "MSD", int(msd)
    else:
        if sol is None:
            raise MieSkyError("a place on Mars needs sol=... (with ltst_hours), msd=... or time=...")
        p.mars_mode, p.sol = "SOL", int(sol)
        if mission is not None:
            p.mission = get_site(mission, "mars").name
        elif not (site is not None and get_site(site, "mars").has_sol_epoch):
            raise MieSkyError(f"sol {sol} of which mission? pass mission=... (site {site!r} "
                              "has no sol epoch)")
    return p


def setup_sky(scene, preset: str = DEFAULT_PRESET, tier: str = DEFAULT_TIER,
              sun_elevation_deg: float = 30.0, sun_azimuth_deg: float = 180.0,
              altitude_m: float = 0.0, progress=None, *, site=None, time=None, tz=None,
              latitude_deg=None, longitude_deg=None, elevation_m=None, body=None, sol=None,
              ltst_hours=None, mission=None, msd=None, north_offset_deg: float = 0.0,
              use_site_elevation: bool = True, lut_storage: str = "CACHE",
              sun_lamp: bool = True, variant: str = "sky_view", ground: str = "lit",
              aerial_perspective: bool = False, overrides: dict | None = None,
              scene_needs: bool = True, use_camera_height: bool = False,
              fixed_sun: bool = False):
    """Bake (or reuse) ``preset`` and make it the scene's world. Returns the world.

    The sun: manual ``sun_elevation_deg``/``sun_azimuth_deg`` (degrees, azimuth from north,
    clockwise), or — when any of ``site``, ``latitude_deg``/``longitude_deg`` is given — from
    a place and time (see :func:`place_and_time`: ``time`` and ``tz`` on Earth, ``sol``/
    ``msd`` and ``ltst_hours`` and ``mission`` on Mars). ``altitude_m`` is the camera's
    height above the ground; with a place and ``use_site_elevation`` the site's elevation
    is added. ``lut_storage``: "CACHE", "BLEND_DIR" or "PACKED" (see :func:`make_portable`).
    ``sun_lamp`` adds (or updates) the scene's "Mie Sky Sun Lamp", whose direction, colour
    and strength come from the model; the world holds the sky without the sun's disc.
    ``variant``: "sky_view" (default: built-in nodes on the sky pre-sliced at the observer's
    altitude, :mod:`shader_nodes.sky_view`, the fastest; observers inside the atmosphere),
    "nodes" (built-in nodes on the 4D tables: any altitude, from the ground to space) or
    "osl" (a Script node; Cycles CPU or OptiX). ``ground``: "lit" (rays below the horizon see the planet, lit by sun and sky) or
    "transparent" (only the haze in front of it, for scenes with their own terrain).
    ``aerial_perspective`` puts the haze between the camera and every material of the scene
    (:func:`shader_nodes.aerial.apply_to_materials`) and adds its AOVs. ``overrides``: the
    artist's knobs (``particle_amount``, ``ground_albedo``, ``inclusion_fraction``,
    ``layer_top``; see :func:`mie_core.atmosphere.spec.apply_overrides`). ``scene_needs`` bakes only
    what the scene calls for (:mod:`blender_addon.scene_needs`): with ``fixed_sun`` (a
    batch still whose sun will not move) also tables for suns near this one only, which a
    sun moved lower later marks stale; a keyframed sun narrows to its range anyway.
    ``use_camera_height`` adds the scene camera's z (metres above the scene origin) to the
    observer altitude.

    Also stores the choices in ``world.mie_sky`` when the add-on is registered, so the panel
    shows them. A failed bake leaves the scene's world as it was.
    """
    place = None
    if site is not None or latitude_deg is not None or longitude_deg is not None:
        place = place_and_time(site, time, tz=tz, latitude_deg=latitude_deg,
                               longitude_deg=longitude_deg, elevation_m=elevation_m, body=body,
                               sol=sol, ltst_hours=ltst_hours, mission=mission, msd=msd,
                               north_offset_deg=north_offset_deg)
    elif any(v is not None for v in (time, sol, msd, ltst_hours)):
        raise MieSkyError("a time needs a place: pass site=... or latitude_deg/longitude_deg")
    req = SkyRequest(preset=preset, tier=tier, altitude_m=float(altitude_m),
                     sun_elevation_deg=float(sun_elevation_deg),
                     sun_azimuth_deg=float(sun_azimuth_deg),
                     north_offset_deg=float(north_offset_deg), place=place,
                     use_site_elevation=use_site_elevation, lut_storage=lut_storage,
                     sun_lamp=sun_lamp, variant=variant, ground=ground,
                     aerial_perspective=aerial_perspective, overrides=dict(overrides or {}),
                     scene_needs=scene_needs, use_camera_height=use_camera_height,
                     fixed_sun=fixed_sun)
    world = scene.world if scene.world is not None else bpy.data.worlds.new("Mie Sky")
    return _build(scene, world, req, progress)


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector to the sun (x east, y north, z up) from elevation and azimuth (degrees,
    azimuth from north, clockwise)."""
    return direction_from_angles(math.radians(90.0 - elevation_deg), math.radians(azimuth_deg))


def set_sun(world, elevation_deg: float, azimuth_deg: float) -> None:
    """Move the sun of a Mie Sky world to manual angles (no re-bake); also the Sun lamp
    and the panel's settings when the add-on is registered."""
    s = getattr(world, "mie_sky", None)
    if s is None:
        set_sun_direction(world, sun_direction(elevation_deg, azimuth_deg))
        return
    from . import animation

    s.suppress_updates = True
    try:
        s.sun_source = "MANUAL"
        s.sun_elevation = math.radians(elevation_deg)
        s.sun_azimuth = math.radians(((azimuth_deg + 360.0) % 720.0) - 360.0)
    finally:
        s.suppress_updates = False
    scene = next((sc for sc in bpy.data.scenes if sc.world == world), None)
    animation.apply_sun(scene, world)


def sun_info(world, frame=None):
    """The sun of a world's settings at ``frame``: (elevation_deg, azimuth_deg, SunInfo or
    None for manual angles). Needs the add-on registered."""
    from . import animation

    _, e, a, info = animation.sun_at(world, frame)
    return e, a, info


def bake_sun_animation(scene, frame_start=None, frame_end=None, step: int = 1) -> int:
    """Write the sun's path over the frame range (default: the scene's) as plain
    keyframes on the world's sun node and the Sun lamp, so the .blend animates on a machine
    without the add-on. Returns the number of keyed frames."""
    from . import animation

    if scene.world is None:
        raise MieSkyError(f"scene {scene.name!r} has no world")
    return animation.bake_sun_path(scene, scene.world, frame_start, frame_end, step)


# --- portability -----------------------------------------------------------------------

def sky_group(world, key: str = "mie_sky_altitude"):
    """The node group of the world's sky (the group node's tree carrying the custom
    property ``key``: "mie_sky_altitude" for every sky, "mie_sky_anchor" for a sky view
    only), or None."""
    tree = world.node_tree
    if tree is None:
        return None
    return next((n.node_tree for n in tree.nodes if n.type == "GROUP" and n.node_tree is not None
                 and key in n.node_tree), None)


def world_images(world) -> list:
    """The images the world's node tree uses (node groups included)."""
    seen, out = set(), []

    def walk(tree):
        if tree is None or tree.name_full in seen:
            return
        seen.add(tree.name_full)
        for node in tree.nodes:
            if node.type == "TEX_IMAGE" and node.image is not None and node.image not in out:
                out.append(node.image)
            elif node.type == "GROUP":
                walk(node.node_tree)

    if world.node_tree is not None:
        walk(world.node_tree)
    return out


def _copy_bundle(src: Path, dest: Path) -> None:
    """Copy a bundle folder atomically (temporary name, verify, rename)."""
    try:
        verify_bundle(dest)
        return  # already there
    except BundleError:
        pass
    tmp = dest.parent / f".{dest.name}.tmp-{uuid.uuid4().hex[:8]}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        shutil.copytree(src, tmp)
        verify_bundle(tmp)
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def make_portable(world, mode: str = "PACKED") -> list:
    """Make a Mie Sky world's tables travel with the .blend. ``mode``:

    - ``"PACKED"``: pack the EXR tables into the .blend (always portable);
    - ``"BLEND_DIR"``: copy the bundle into ``mie_sky_luts/`` next to the saved .blend and
      reference it with ``//``-relative paths (the .blend must be saved);
    - ``"CACHE"``: back to the cache files on this machine (unpacks).

    Returns the images touched. Raises :class:`MieSkyError` naming what is missing.
    """
    if mode not in LUT_STORAGE:
        raise MieSkyError(f"mode {mode!r}; allowed: {', '.join(LUT_STORAGE)}")
    images = world_images(world)
    if not images:
        raise MieSkyError(f"world {world.name!r} has no Mie Sky tables: bake it first")
    bundle = Path(world.get("mie_sky_bundle", "") or "")
    s = getattr(world, "mie_sky", None)
    if mode == "PACKED":
        for img in images:
            if not img.packed_file:
                img.pack()
    else:
        if mode == "BLEND_DIR":
            if not bpy.data.filepath:
                raise MieSkyError("save the .blend first: 'Next to .blend' stores the tables "
                                  f"in a {BLEND_DIR_NAME} folder beside it")
            target = Path(bpy.path.abspath(f"//{BLEND_DIR_NAME}")) / bundle.name
        else:
            target = bundle
        if not bundle.name:
            raise MieSkyError(f"world {world.name!r} records no bundle: bake it first")
        if mode == "BLEND_DIR":
            if not (bundle / "metadata.json").is_file():
                raise MieSkyError(f"the bundle {bundle} is not in the cache: bake first")
            _copy_bundle(bundle, target)
        elif not (target / "metadata.json").is_file():
            raise MieSkyError(f"the bundle {target} is not in the cache: bake first")
        for img in images:
            source = Path(bpy.path.abspath(img.filepath))
            file = target / source.name
            if mode == "BLEND_DIR" and not file.is_file() and source.is_file() \
                    and source.parent.resolve() == bundle.resolve():
                # made after the bundle was copied (a sky view of a new altitude or sun)
                tmp = file.parent / f".{file.name}.tmp-{uuid.uuid4().hex[:8]}"
                shutil.copy2(source, tmp)
                os.replace(tmp, file)
            if not file.is_file():
                continue  # not one of ours
            if img.packed_file:
                img.unpack(method="REMOVE")
            img.filepath = bpy.path.relpath(str(file)) if mode == "BLEND_DIR" else str(file)
            img.reload()
    if s is not None:
        s.suppress_updates = True
        try:
            s.lut_storage = mode
        finally:
            s.suppress_updates = False
    return images


# --- rendering helpers -------------------------------------------------------------------

def auto_exposure(world, sun_elevation_deg: float, sun_azimuth_deg: float,
                  altitude_m: float = 0.0, key: float = 0.3) -> float:
    """A film exposure [EV] that maps the mean sky luminance of the upper hemisphere to
    ``key`` (computed with the numpy evaluator, so it needs no render)."""
    bundle = load_bundle(Path(world["mie_sky_bundle"]))
    zen, az = np.meshgrid(np.radians(np.linspace(2.0, 88.0, 12)),
                          np.radians(np.arange(0.0, 360.0, 30.0)), indexing="ij")
    dirs = direction_from_angles(zen, az)
    rgb = sky_rgb(bundle, dirs, sun_direction(sun_elevation_deg, sun_azimuth_deg), altitude_m)
    y = float(np.mean(rgb @ np.array([0.2126, 0.7152, 0.0722])))
    if not y > 0:
        return 0.0
    return float(np.clip(math.log2(key / y), -20.0, 20.0))


def add_panorama_camera(scene, name: str = "Mie Sky Panorama", latitude_min_deg: float = -90.0):
    """An equirectangular camera at the origin looking north (image centre) with the zenith
    at the image top, covering elevations from ``latitude_min_deg`` to 90°."""
    data = bpy.data.cameras.new(name)
    data.type = "PANO"
    data.panorama_type = "EQUIRECTANGULAR"
    data.latitude_min = math.radians(latitude_min_deg)
    data.latitude_max = math.pi / 2
    cam = bpy.data.objects.new(name, data)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def configure_cycles(scene, width: int = 512, height: int = 256, samples: int = 16) -> None:
    """Cycles on the CPU at a given resolution and sample count (no denoising, so renders
    are deterministic and comparable)."""
    if width < 1 or height < 1 or samples < 1:
        raise MieSkyError(f"resolution {width}x{height} and samples {samples} must be >= 1")
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100


def render_still(scene, path: str | Path) -> Path:
    """Render the scene's camera to ``path`` (format from the suffix: .png or .exr)."""
    path = Path(path).resolve()
    settings = scene.render.image_settings
    if path.suffix.lower() == ".exr":
        settings.file_format = "OPEN_EXR"
        settings.color_depth = "32"
    elif path.suffix.lower() == ".png":
        settings.file_format = "PNG"
        settings.color_mode = "RGB"
        settings.color_depth = "8"
    else:
        raise MieSkyError(f"output {str(path)!r}: the file name must end in .png or .exr")
    path.parent.mkdir(parents=True, exist_ok=True)
    # Render to a temporary name and rename, so a failed render never leaves a half file.
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    scene.render.filepath = str(tmp)
    try:
        bpy.ops.render.render(write_still=True, scene=scene.name)
        if not tmp.is_file():
            raise MieSkyError(f"Blender did not write {path}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
