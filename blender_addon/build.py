"""Building a Mie Sky world: from a :class:`~blender_addon.world_state.SkyRequest` (or the
panel's settings) through the cached bake to the world's node tree, the Sun lamp and the
aerial perspective; also the place-and-time helpers of the scripting API and saving a
preset with its knobs."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import bpy
import numpy as np

from mie_core.atmosphere.settings import DEFAULT_TIER
from mie_core.atmosphere.spec import (DEFAULT_PRESET, apply_overrides, load_preset,
                                      save_user_preset, set_user_presets_dir)
from mie_core.ephemeris.sites import get_site
from mie_core.ephemeris.time_scales import local_clock_time
from mie_core.errors import MieSkyError
from mie_core.lut.bundle import verify_bundle
from mie_core.runtime.evaluate import GROUND_MODES
from mie_core.runtime.sky_view import AT_ANCHOR, plan_layout
from shader_nodes import build_world, set_sun_direction
from shader_nodes.world import needs_atlas
from shader_nodes.aerial import apply_to_materials, build_aerial_group, enable_aovs
from shader_nodes.osl import build_osl_world
from shader_nodes.sky_view import build_sky_view_world

from . import anchor_frames, place_time, sun
from .cache import (bundle_path, forget_preset_items, load_or_bake, predicted_seconds,
                    user_presets_dir, world_bundle)
from .portable import LUT_STORAGE, make_portable
from .scene_needs import saved_seconds
from .world_state import (SkyRequest, check_request, expect_id, overrides_of, panel_snapshot,
                          request_from_world, reset_knobs, restore_snapshot, scene_of,
                          sky_group, store_request, sun_at, world_images)

VARIANTS = ("nodes", "osl", "sky_view")


def call_build_world(scene, bundle, world, altitude, direction, req=None):
    """Build the world (node tree or OSL), and the aerial perspective when asked for. The
    node worlds read one atlas image where the scene's engine needs it (EEVEE before
    Blender 4.5: :func:`shader_nodes.world.needs_atlas`)."""
    req = req or SkyRequest()
    if req.variant == "osl":
        scene.render.engine = "CYCLES"  # OSL: Cycles on the CPU (or OptiX) only; the
        scene.cycles.shading_system = True  # Script node compiles only in such a scene
        world = build_osl_world(bundle, world, altitude, direction, req.ground)
    elif req.variant == "sky_view":
        world = build_sky_view_world(bundle, world, altitude, direction, req.ground,
                                     atlas=needs_atlas(scene.render.engine))
    else:
        world = build_world(bundle, world, altitude, direction, req.ground,
                            atlas=needs_atlas(scene.render.engine))
    if req.aerial_perspective:
        apply_to_materials(scene, build_aerial_group(bundle, altitude, direction))
        for layer in scene.view_layers:
            enable_aovs(layer)
    return world


def check_scene_world(scene, world=None, what="setup_sky") -> None:
    """:class:`MieSkyError` unless ``scene`` is a Scene and ``world`` (if given) a World."""
    expect_id(scene, "Scene", what)
    if world is not None:
        expect_id(world, "World", what)


def build_sky(scene, world, req: SkyRequest, progress=None, bake_tier: str | None = None):
    """Bake (or reuse) the tables of ``req`` and build ``world`` from them; the scene's
    world then. Raises :class:`MieSkyError` before any change for a bad request; a failure
    after the bake leaves the panel's settings as they were.

    ``bake_tier``: build from the tables of this tier instead (the panel's preview while
    the asked-for tier bakes): the panel keeps ``req``'s tier and stays marked stale, since
    its tables are still to come."""
    check_scene_world(scene, world, "build_sky")
    d, elev, az, info = req.sun()  # a bad place or time fails before anything changes
    if not (np.all(np.isfinite(d)) and math.isfinite(elev) and math.isfinite(az)):
        raise MieSkyError(f"the sun's position is not finite (elevation {elev}, azimuth {az})")
    if req.variant not in VARIANTS:
        raise MieSkyError(f"sky variant {req.variant!r}; allowed: {', '.join(VARIANTS)}")
    if req.ground not in GROUND_MODES:
        raise MieSkyError(f"ground {req.ground!r}; allowed: {', '.join(GROUND_MODES)}")
    if req.lut_storage not in LUT_STORAGE:
        raise MieSkyError(f"lut_storage {req.lut_storage!r}; allowed: {', '.join(LUT_STORAGE)}")
    check_request(world, req)  # finite, in range, as the panel can hold it: before any work
    apply_overrides(load_preset(req.preset), req.overrides)  # bad knobs fail before any change
    req = req.with_camera(scene)
    shown = req if bake_tier in (None, req.tier) else dataclasses.replace(req, tier=bake_tier)
    needs = shown.needs(scene, world)
    bundle, baked = load_or_bake(shown.preset, shown.tier, progress, shown.overrides,
                                 needs.settings)
    if baked:  # images already loaded from a re-baked (e.g. once corrupt) bundle: re-read
        root = Path(bundle.path).resolve()
        for img in bpy.data.images:
            if img.filepath and not img.packed_file and \
                    Path(bpy.path.abspath(img.filepath)).resolve().parent == root:
                img.reload()
    altitude = req.observer_altitude()
    if req.variant == "sky_view":  # an observer above the atmosphere fails before any change
        plan_layout(bundle, altitude, req.ground, d)
    snapshot = panel_snapshot(world)
    store_request(world, req)
    try:
        call_build_world(scene, bundle, world, altitude, d, req)
    except BaseException:
        if snapshot is not None:  # the panel shows what the world still is
            restore_snapshot(world.mie_sky, snapshot)
        raise
    scene.world = world
    world["mie_sky_bundle"] = str(bundle.path)
    _forget_anchor_frames(world)
    s = getattr(world, "mie_sky", None)
    if s is not None:
        s.suppress_updates = True
        try:
            s.bundle = str(bundle.path)
            s.stale = shown is not req
            saved = saved_seconds(bundle, needs)
            s.needs_report = needs.describe() + (f" — saved at least {saved:.1f} s" if saved else "")
            s.sun_status, s.sun_error = sun.describe(elev, az, info), False
        finally:
            s.suppress_updates = False
    sun.write_sun(scene, world, d, create_lamp=req.sun_lamp, altitude=altitude)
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
    group = sky_group(world, "mie_sky_anchor")
    if group is None:
        return False
    d = np.asarray(direction, float)
    if float(np.linalg.norm(d - np.asarray(group["mie_sky_anchor"]))) < AT_ANCHOR:
        return False
    bundle = world_bundle(world)  # loaded once per version of the tables
    if bundle is None:
        raise MieSkyError(f"the tables of world {world.name!r} are not on this machine")
    before = set(world_images(world))
    build_sky_view_world(bundle, world, group["mie_sky_altitude"], d, group["mie_sky_ground"],
                         atlas=bool(group.get("mie_sky_atlas", False)))
    for img in before - set(world_images(world)):
        if img.users == 0:  # the last frame's anchor images: not kept in memory
            bpy.data.images.remove(img)
    _forget_anchor_frames(world)
    return True


def _forget_anchor_frames(world) -> None:
    """A rebuilt world no longer reads its anchor frames: delete them (they were written
    for the old nodes and, maybe, the old tables)."""
    if anchor_frames.recorded(world) is not None:
        anchor_frames.forget_anchor_frames(world)
        print(f"Mie Sky: world {world.name!r} was rebuilt: its anchor frames were removed "
              "(Bake Sun Animation writes them again)")


#: The tier the panel's bake shows first while a finer one bakes (a few seconds).
PREVIEW_TIER = "preview"


def bake_plan(scene, world, preview_first: bool = True, verify: bool = False) -> list:
    """What the panel's bake of ``world.mie_sky`` would bake, in order: (tier, settings,
    bundle path, spec) for the preview tier first (with ``preview_first``, when the panel's
    tier is another and the preview's bundle is not there yet), then the panel's tier;
    empty when its bundle is there (``verify``: and passes verification, which reads every
    file; else its metadata is there, cheap enough for the panel's draw). Raises
    :class:`MieSkyError` for a bad request."""
    from mie_core.atmosphere.settings import resolve_settings

    s = world.mie_sky
    req = request_from_world(world, scene)  # with the camera height, as the build
    req.sun()  # a bad place or time: say so before baking
    spec = apply_overrides(load_preset(s.preset), req.overrides)
    plan = []
    tiers = [PREVIEW_TIER, s.tier] if preview_first and s.tier != PREVIEW_TIER else [s.tier]
    for tier in tiers:
        treq = dataclasses.replace(req, tier=tier)
        settings = resolve_settings(tier, **treq.needs(scene, world).settings)
        path = bundle_path(s.preset, tier, settings, req.overrides)
        if _bundle_there(path, verify):
            if tier == s.tier:
                return []  # the asked-for tables are there: nothing to bake
            continue  # a preview already baked: nothing to show first
        plan.append((tier, settings, path, spec))
    return plan


def _bundle_there(path: Path, verify: bool) -> bool:
    if not verify:
        return (path / "metadata.json").is_file()
    try:
        verify_bundle(path)
        return True
    except MieSkyError:
        return False


def bake_estimate(scene, world) -> tuple[float, float | None] | None:
    """The panel's expected bake time: (total seconds, seconds until the preview shows, or
    None without one), from the cost model (stages in the stage cache cost 0); None when
    nothing is to bake."""
    plan = bake_plan(scene, world)
    if not plan:
        return None
    times = [predicted_seconds(spec, settings, path) for _, settings, path, spec in plan]
    preview = times[0] if len(plan) > 1 else None
    return sum(times), preview


def bake_world(scene, world=None, progress=None, bake_tier: str | None = None):
    """Bake (or reuse) the sky that ``world.mie_sky`` (default: the scene's world)
    describes and build it (from ``bake_tier``'s tables if given, see :func:`build_sky`).
    Needs the add-on registered. Returns the world."""
    check_scene_world(scene, world, "bake_world")
    world = world or scene.world
    if world is None:
        world = bpy.data.worlds.new("Mie Sky")
    if getattr(world, "mie_sky", None) is None:
        raise MieSkyError("the Mie Sky add-on is not registered: use setup_sky()")
    return build_sky(scene, world, request_from_world(world), progress, bake_tier)


def place_and_time(site=None, time=None, *, tz=None, latitude_deg=None, longitude_deg=None,
                   elevation_m=None, body=None, sol=None, ltst_hours=None, mission=None,
                   msd=None, north_offset_deg=0.0) -> place_time.PlaceTime:
    """A :class:`~blender_addon.place_time.PlaceTime` from a named ``site`` (see
    ``presets/sites.toml``) and/or ``latitude_deg``/``longitude_deg``/``elevation_m``, and
    a time: Earth ``time`` as local clock time in ``tz`` (default: the site's zone, else
    UTC; ISO text or datetime); Mars ``sol`` (of ``mission``, default the site's) or
    ``msd`` (Mars Sol Date) with ``ltst_hours`` (local true solar time, default 12), or
    ``time`` on an Earth clock."""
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
        local = local_clock_time(time, p.tz)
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
    observer altitude (of the sky and of the Sun lamp alike).

    Also stores the choices in ``world.mie_sky`` when the add-on is registered, so the panel
    shows them. A failed bake leaves the scene's world as it was.
    """
    check_scene_world(scene)
    if not isinstance(preset, (str, Path)) or not str(preset):
        raise MieSkyError(f"preset must be a preset name or a .toml path, got {preset!r}")
    for name, value in (("sun_elevation_deg", sun_elevation_deg),
                        ("sun_azimuth_deg", sun_azimuth_deg), ("altitude_m", altitude_m),
                        ("north_offset_deg", north_offset_deg)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value):
            raise MieSkyError(f"{name} must be a finite number, got {value!r}")
    if overrides is not None and not isinstance(overrides, dict):
        raise MieSkyError(f"overrides must be a dict of knobs, got {overrides!r}")
    place = None
    if site is not None or latitude_deg is not None or longitude_deg is not None:
        place = place_and_time(site, time, tz=tz, latitude_deg=latitude_deg,
                               longitude_deg=longitude_deg, elevation_m=elevation_m, body=body,
                               sol=sol, ltst_hours=ltst_hours, mission=mission, msd=msd,
                               north_offset_deg=north_offset_deg)
    elif any(v is not None for v in (time, sol, msd, ltst_hours)):
        raise MieSkyError("a time needs a place: pass site=... or latitude_deg/longitude_deg")
    req = SkyRequest(preset=str(preset), tier=tier, altitude_m=float(altitude_m),
                     sun_elevation_deg=float(sun_elevation_deg),
                     sun_azimuth_deg=float(sun_azimuth_deg),
                     north_offset_deg=float(north_offset_deg), place=place,
                     use_site_elevation=use_site_elevation, lut_storage=lut_storage,
                     sun_lamp=sun_lamp, variant=variant, ground=ground,
                     aerial_perspective=aerial_perspective, overrides=dict(overrides or {}),
                     scene_needs=scene_needs, use_camera_height=use_camera_height,
                     fixed_sun=fixed_sun)
    world = scene.world if scene.world is not None else bpy.data.worlds.new("Mie Sky")
    return build_sky(scene, world, req, progress)


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector to the sun (x east, y north, z up) from elevation and azimuth (degrees,
    azimuth from north, clockwise): :func:`place_time.direction` with north along +Y."""
    return place_time.direction(elevation_deg, azimuth_deg)


def set_sun(world, elevation_deg: float, azimuth_deg: float) -> None:
    """Move the sun of a Mie Sky world to manual angles (no re-bake); also the Sun lamp
    and the panel's settings when the add-on is registered. Raises :class:`MieSkyError`
    (changing nothing) for a non-finite or out-of-range angle (elevation −90…90°)."""
    expect_id(world, "World", "set_sun")
    for name, value, lim in (("elevation_deg", elevation_deg, 90.0),
                             ("azimuth_deg", azimuth_deg, 1e6)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or abs(value) > lim:
            raise MieSkyError(f"set_sun: {name} = {value!r} is not allowed: a finite number "
                              f"from {-lim:g} to {lim:g}°")
    s = getattr(world, "mie_sky", None)
    if s is None:
        set_sun_direction(world, sun_direction(elevation_deg, azimuth_deg))
        return
    s.suppress_updates = True
    try:
        s.sun_source = "MANUAL"
        s.sun_elevation = math.radians(elevation_deg)
        s.sun_azimuth = math.radians(((azimuth_deg + 360.0) % 720.0) - 360.0)
    finally:
        s.suppress_updates = False
    sun.apply_sun(scene_of(world), world)


def sun_info(world, frame=None):
    """The sun of a world's settings at ``frame``: (elevation_deg, azimuth_deg, SunInfo or
    None for manual angles). Needs the add-on registered."""
    expect_id(world, "World", "sun_info")
    _, e, a, info = sun_at(world, frame)
    return e, a, info


def bake_sun_animation(scene, frame_start=None, frame_end=None, step: int = 1,
                       anchor_images: bool = True, progress=None) -> int:
    """Write the sun's path over the frame range (default: the scene's) as plain
    keyframes on the world's sun node and the Sun lamp, so the .blend animates on a machine
    without the add-on. With ``anchor_images`` (a sky-view world whose tables are not
    packed), also the anchor images of every keyed frame's sun as image sequences
    (:mod:`.anchor_frames`: about 0.3–0.5 s and 2–3 MB a frame; ``progress(done, total)``
    after each), so each keyed frame renders with the one-lookup sky there too. Returns
    the number of keyed frames."""
    check_scene_world(scene, None, "bake_sun_animation")
    if scene.world is None:
        raise MieSkyError(f"scene {scene.name!r} has no world")
    return sun.bake_sun_path(scene, scene.world, frame_start, frame_end, step,
                             anchor_images=anchor_images, progress=progress)


def clear_sun_animation(scene) -> None:
    """Remove what :func:`bake_sun_animation` wrote: the plain sun keyframes and the anchor
    frames (the world's own anchor images back; only the files the bake wrote deleted)."""
    check_scene_world(scene, None, "clear_sun_animation")
    if scene.world is not None:
        sun.clear_sun_path(scene, scene.world)


def save_preset(world, name: str, description: str = "", overwrite: bool = False) -> Path:
    """Save the world's preset with its knobs (aerosol/dust amount, ground albedo, hematite
    fraction, fog height) as the user preset ``name`` (a small TOML data file in
    :func:`~blender_addon.cache.user_presets_dir`, see
    :func:`mie_core.atmosphere.spec.save_user_preset`), and switch the world to it with the
    knobs back at the preset's values (they are in the preset now). Returns the file.
    Raises :class:`MieSkyError` naming a bad name or an existing preset."""
    expect_id(world, "World", "save_preset")
    s = getattr(world, "mie_sky", None)
    if s is None:
        raise MieSkyError("the Mie Sky add-on is not registered")
    set_user_presets_dir(user_presets_dir())
    path = save_user_preset(name, s.preset, overrides_of(s), description, overwrite)
    forget_preset_items()
    s.preset_name = name
    reset_knobs(s)
    return path

