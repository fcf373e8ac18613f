"""The state of a Mie Sky world: what ``world.mie_sky`` says, and whether its sky is current.

- :class:`SkyRequest` is one sky (preset, tier, sun, place and time, options);
  :func:`request_from_world` and :func:`store_request` map it to and from the panel's
  properties through **one table of fields** (:data:`REQUEST_FIELDS`, :data:`SUN_FIELDS`,
  :data:`PLACE_FIELDS`, :data:`KNOBS`), so a new option is one line here.
- :meth:`SkyRequest.observer_altitude` is the one home of the observer altitude (panel
  altitude + site elevation + camera height); :func:`observer_altitude` gives it for a
  world, so the sky and its Sun lamp are computed for the same altitude.
- :func:`sun_at` is the world's sun at a frame (keyframed place and time evaluated).
- The staleness checks: :func:`needs_bake`, :func:`sun_covered`, :func:`needs_reanchor`,
  :func:`eevee_warning`; the sky's node group: :func:`sky_group`, :func:`world_images`.

Nothing here writes the world's nodes or the Sun lamp (:mod:`.sun`, :mod:`.build` do).
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Callable

import bpy
import numpy as np
from bpy_extras import anim_utils

from mie_core.atmosphere.settings import DEFAULT_TIER
from mie_core.atmosphere.spec import DEFAULT_PRESET
from mie_core.errors import BundleError, MieSkyError
from mie_core.lut.atlas import verify_atlas_file
from mie_core.lut.bundle import verify_bundle
from mie_core.runtime.sky_view import AT_ANCHOR, verify_sky_view_file
from shader_nodes.world import SUN_NODE, needs_atlas  # SUN_NODE: holds the sun direction

from . import place_time
from .scene_needs import SceneNeeds, covers_sun, scene_needs

#: Properties that move the sun (animating them animates the sun without a re-bake).
SUN_PROPERTIES = ("sun_elevation", "sun_azimuth", "north_offset", "latitude", "longitude",
                  "elevation", "year", "month", "day", "time_of_day", "sol", "ltst")


# --- the one table: SkyRequest / PlaceTime attribute <-> world.mie_sky property ----------

def _same(v):
    return v


def _azimuth_rad(deg: float) -> float:
    """An azimuth [deg] as the property stores it: radians within ±360°."""
    return math.radians(((deg + 360.0) % 720.0) - 360.0)


@dataclasses.dataclass(frozen=True)
class Field:
    """One attribute of a request (``attr``) and the property of ``world.mie_sky`` that
    holds it (``prop``), with the conversions each way. ``mars_only`` fields are written
    only for a place on Mars; ``read_only`` ones are read but written by another field."""

    attr: str
    prop: str
    to_prop: Callable[[Any], Any] = _same
    from_prop: Callable[[Any], Any] = _same
    mars_only: bool = False
    read_only: bool = False


#: The request's own options, in the order they are written.
REQUEST_FIELDS = (
    Field("preset", "preset_name", str),  # by name (or path), never an enum index
    Field("tier", "tier"),
    Field("altitude_m", "altitude"),
    Field("north_offset_deg", "north_offset", math.radians, math.degrees),
    Field("use_site_elevation", "use_site_elevation"),
    Field("lut_storage", "lut_storage"),
    Field("sun_lamp", "use_sun_lamp"),
    Field("variant", "sky_variant", str.upper, str.lower),
    Field("ground", "ground", str.upper, str.lower),
    Field("aerial_perspective", "use_aerial_perspective"),
    Field("scene_needs", "use_scene_needs"),
    Field("use_camera_height", "use_camera_height"),
)

#: Manual sun angles (written for a manual sun only).
SUN_FIELDS = (
    Field("sun_elevation_deg", "sun_elevation", math.radians, math.degrees),
    Field("sun_azimuth_deg", "sun_azimuth", _azimuth_rad, math.degrees),
)

#: A place and time (:class:`~blender_addon.place_time.PlaceTime`), in the order written.
PLACE_FIELDS = (
    Field("body", "body"),
    Field("latitude_deg", "latitude", math.radians, math.degrees),
    Field("longitude_deg", "longitude", math.radians, math.degrees),
    Field("elevation_m", "elevation"),
    Field("site_name", "site_name"),
    Field("year", "year"),
    Field("month", "month"),
    Field("day", "day"),
    Field("hours", "time_of_day"),
    Field("tz", "timezone", str),
    Field("mars_mode", "mars_mode", mars_only=True),
    Field("mission", "mission_name", mars_only=True),
    Field("sol", "sol", int),
    Field("ltst_hours", "ltst"),
    Field("north_offset_deg", "north_offset", math.radians, math.degrees, read_only=True),
)

#: The artist's knobs: (override key, switch property or None, value when off).
KNOBS = (
    ("particle_amount", None, 1.0),
    ("ground_albedo", "use_ground_albedo", None),
    ("inclusion_fraction", "use_inclusion_fraction", None),
    ("layer_top", "use_layer_top", None),
    ("optical_depth", "use_optical_depth", None),
)


def overrides_of(s) -> dict:
    """The artist's knobs of ``world.mie_sky`` as :func:`mie_core.atmosphere.spec.apply_overrides`
    takes them (only those switched on)."""
    out = {}
    for key, switch, neutral in KNOBS:
        value = getattr(s, key)
        if (switch is None and value != neutral) or (switch is not None and getattr(s, switch)):
            out[key] = value
    return out


def _store_knobs(s, overrides: dict) -> None:
    for key, switch, neutral in KNOBS:
        if switch is None:
            setattr(s, key, overrides.get(key, neutral))
        else:
            setattr(s, switch, key in overrides)
            setattr(s, key, overrides.get(key, getattr(s, key)))


def reset_knobs(s) -> None:
    """All knobs back to the preset's values."""
    _store_knobs(s, {})


# --- what a sky is made of -----------------------------------------------------------------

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
    camera_height_m: float = 0.0  # the scene camera's z [m] (see with_camera)

    def needs(self, scene, world=None) -> SceneNeeds:
        """What the bake may leave out for ``scene`` and its sky ``world`` (default: the
        scene's; see :mod:`blender_addon.scene_needs`)."""
        if not self.scene_needs:
            return SceneNeeds()
        # The sun's elevations over the shot: over the frame range where it is keyframed,
        # or just the current one for a sun that is declared fixed (a batch still). A
        # still's sun otherwise stays free to move without a re-bake.
        elevations = sun_elevations(scene, world or scene.world)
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
        """The observer's altitude above the ground [m]: the camera altitude, plus the
        site's elevation (with a place and ``use_site_elevation``), plus the scene camera's
        height (``camera_height_m``, filled in by :meth:`with_camera` when
        ``use_camera_height``), never below the ground. The sky and the Sun lamp are both
        computed for this altitude."""
        alt = self.altitude_m + self.camera_height_m
        if self.place is not None and self.use_site_elevation:
            alt += self.place.elevation_m
        return max(0.0, alt)

    def with_camera(self, scene) -> "SkyRequest":
        """This request with ``camera_height_m`` from ``scene``'s camera when
        ``use_camera_height`` is on (unchanged otherwise or without a scene)."""
        if not self.use_camera_height or scene is None:
            return self
        return dataclasses.replace(self, camera_height_m=camera_height(scene))


def camera_height(scene) -> float:
    """The scene camera's height above the scene origin [m] (scene units are metres)."""
    cam = scene.camera
    return float(cam.matrix_world.translation.z) if cam is not None else 0.0


def scene_of(world):
    """The first scene whose world is ``world``, or None."""
    return next((sc for sc in bpy.data.scenes if sc.world == world), None)


def request_from_world(world, scene=None) -> SkyRequest:
    """The :class:`SkyRequest` of a world's panel settings (``world.mie_sky``); with a
    ``scene``, its camera height is filled in (when the world adds it)."""
    s = world.mie_sky
    values = {f.attr: f.from_prop(getattr(s, f.prop)) for f in REQUEST_FIELDS + SUN_FIELDS}
    req = SkyRequest(**values, overrides=overrides_of(s),
                     place=place_time_of(world) if s.sun_source == "PLACE_TIME" else None)
    return req.with_camera(scene)


def observer_altitude(world, scene=None) -> float:
    """The observer altitude [m] of a Mie Sky world (:meth:`SkyRequest.observer_altitude`),
    with the camera height of ``scene`` (default: the world's scene) when the world adds
    it; 0 for a world without Mie Sky settings."""
    if getattr(world, "mie_sky", None) is None:
        return 0.0
    return request_from_world(world, scene if scene is not None else scene_of(world)) \
        .observer_altitude()


def expect_id(value, kind: str, what: str) -> None:
    """:class:`MieSkyError` unless ``value`` is a ``bpy.types.<kind>`` (``"World"``,
    ``"Scene"``): an API function given None, 42 or an Object says so in one line."""
    if not isinstance(value, getattr(bpy.types, kind)):
        raise MieSkyError(f"{what}: expected a bpy.types.{kind}, got "
                          f"{type(value).__name__} {value!r}"[:200])


def _finite(name, value, lo, hi, unit=""):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MieSkyError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise MieSkyError(f"{name} = {value!r}{unit} is not allowed: a finite number from "
                          f"{lo:g} to {hi:g}{unit}")
    return v


def _fields_to_write(req: SkyRequest):
    """(field, property value) of every property :func:`store_request` writes for ``req``."""
    for f in REQUEST_FIELDS:
        yield f, f.to_prop(getattr(req, f.attr))
    if req.place is None:
        for f in SUN_FIELDS:
            yield f, f.to_prop(getattr(req, f.attr))
    else:
        for f in PLACE_FIELDS:
            if not f.read_only and (req.place.body == "mars" or not f.mars_only):
                yield f, f.to_prop(getattr(req.place, f.attr))


def check_request(world, req: SkyRequest) -> None:
    """Raise :class:`MieSkyError` before any work unless ``req`` is one the panel can show
    as it is built: finite numbers in range (sun elevation −90…90°, altitude 0…1e9 m, local
    solar time 0…24 h, ...) and, with the add-on registered, every value within its
    property's range (a value the property would clamp is refused, so the panel never shows
    something other than what was built)."""
    _finite("sun_elevation_deg", req.sun_elevation_deg, -90.0, 90.0, "°")
    _finite("sun_azimuth_deg", req.sun_azimuth_deg, -1e6, 1e6, "°")
    _finite("north_offset_deg", req.north_offset_deg, -360.0, 360.0, "°")
    _finite("altitude_m", req.altitude_m, 0.0, 1e9, " m")
    p = req.place
    if p is not None:
        _finite("latitude_deg", p.latitude_deg, -90.0, 90.0, "°")
        _finite("longitude_deg", p.longitude_deg, -180.0, 360.0, "°")
        _finite("elevation_m", p.elevation_m, -11000.0, 30000.0, " m")
        if p.body == "mars" and p.mars_mode != "UTC":
            _finite("ltst_hours", p.ltst_hours, 0.0, 24.0, " h")
            _finite("sol", p.sol, 0, 10_000_000)
    s = getattr(world, "mie_sky", None) if world is not None else None
    if s is None:
        return
    props = s.bl_rna.properties
    for f, value in _fields_to_write(req):
        prop = props[f.prop]
        if prop.type in ("FLOAT", "INT"):
            slack = 1e-6 * max(1.0, abs(prop.hard_min), abs(prop.hard_max)) \
                if prop.type == "FLOAT" else 0  # the limits are single precision
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or \
                    not prop.hard_min - slack <= value <= prop.hard_max + slack:
                lo, hi = prop.hard_min, prop.hard_max
                raise MieSkyError(f"{f.attr} = {value!r} (as stored) is outside what the panel "
                                  f"holds ({lo:g} to {hi:g}): not built")
        elif prop.type == "ENUM" and not prop.is_enum_flag and len(prop.enum_items):
            if value not in prop.enum_items.keys():
                raise MieSkyError(f"{f.attr} = {value!r} is not allowed; allowed: "
                                  f"{', '.join(prop.enum_items.keys())}")


def _snapshot(s) -> dict:
    names = {f.prop for f in REQUEST_FIELDS + SUN_FIELDS + PLACE_FIELDS}
    names |= {"enabled", "sun_source"} | {k for k, _, _ in KNOBS} | \
        {sw for _, sw, _ in KNOBS if sw}
    return {n: getattr(s, n) for n in names}


def restore_snapshot(s, snap: dict) -> None:
    """Put back the properties :func:`_snapshot` took (a failed build)."""
    s.suppress_updates = True
    try:
        for name, value in snap.items():
            try:
                setattr(s, name, value)
            except (TypeError, ValueError, OverflowError):
                pass
    finally:
        s.suppress_updates = False


def panel_snapshot(world) -> dict | None:
    """The panel's settings of ``world`` (to put back with :func:`restore_snapshot`)."""
    s = getattr(world, "mie_sky", None)
    return _snapshot(s) if s is not None else None


def store_request(world, req: SkyRequest) -> None:
    """Write a request into ``world.mie_sky`` (when the add-on is registered): all of it or,
    should a value fail, nothing (the properties are put back)."""
    s = getattr(world, "mie_sky", None)
    if s is None:
        return
    check_request(world, req)
    snap = _snapshot(s)
    s.suppress_updates = True
    try:
        s.enabled = True
        for f in REQUEST_FIELDS:
            setattr(s, f.prop, f.to_prop(getattr(req, f.attr)))
        _store_knobs(s, req.overrides)
        p = req.place
        if p is None:
            s.sun_source = "MANUAL"
            for f in SUN_FIELDS:
                setattr(s, f.prop, f.to_prop(getattr(req, f.attr)))
        else:
            s.sun_source = "PLACE_TIME"
            for f in PLACE_FIELDS:
                if not f.read_only and (p.body == "mars" or not f.mars_only):
                    setattr(s, f.prop, f.to_prop(getattr(p, f.attr)))
    except BaseException:
        s.suppress_updates = False
        restore_snapshot(s, snap)
        raise
    finally:
        s.suppress_updates = False


# --- the sun over time: keyframed place and time -------------------------------------------

def fcurves(id_data):
    """The F-curves animating ``id_data`` (empty when it has no action; 4.2: Action.fcurves;
    4.4+: layered actions)."""
    ad = getattr(id_data, "animation_data", None)
    action = ad.action if ad is not None else None
    if action is None:
        return []
    if hasattr(action, "layers") and getattr(ad, "action_slot", None) is not None:
        bag = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(getattr(action, "fcurves", []))


def sun_fcurves(world) -> dict:
    """The F-curves of the world's sun-moving properties, by property name."""
    out = {}
    for fc in fcurves(world):
        if fc.data_path.startswith("mie_sky."):
            name = fc.data_path[len("mie_sky."):]
            if name in SUN_PROPERTIES:
                out[name] = fc
    return out


def is_sun_animated(world) -> bool:
    """Whether any property that moves the sun is keyframed."""
    return bool(sun_fcurves(world))


def sun_values(world, frame=None) -> dict:
    """The sun-moving properties of ``world.mie_sky``, evaluated at ``frame`` from their
    F-curves where keyframed (the stored values otherwise)."""
    s = world.mie_sky
    values = {name: getattr(s, name) for name in SUN_PROPERTIES}
    if frame is not None:
        for name, fc in sun_fcurves(world).items():
            v = fc.evaluate(frame)
            values[name] = int(math.floor(v + 0.5)) if isinstance(values[name], int) else v
    return values


def place_time_of(world, frame=None) -> place_time.PlaceTime:
    """The world's place and time (at ``frame``, keyframes evaluated)."""
    s, v = world.mie_sky, sun_values(world, frame)
    return place_time.PlaceTime(**{
        f.attr: f.from_prop(v[f.prop] if f.prop in v else getattr(s, f.prop))
        for f in PLACE_FIELDS})


def sun_at(world, frame=None, strict: bool = True):
    """(direction, elevation_deg, azimuth_deg, SunInfo or None) of the world's sun."""
    s = world.mie_sky
    if s.sun_source == "PLACE_TIME":
        pt = place_time_of(world, frame)
        info = place_time.sun_info(pt, strict=strict)
        elev, az, north = info.elevation_deg, info.azimuth_deg, pt.north_offset_deg
    else:
        v = sun_values(world, frame)
        elev, az = math.degrees(v["sun_elevation"]), math.degrees(v["sun_azimuth"])
        north, info = math.degrees(v["north_offset"]), None
    return place_time.direction(elev, az, north), elev, az, info


def sun_elevations(scene, world, max_samples: int = 250) -> list[float]:
    """Sun elevations [deg] of a Mie Sky world over the scene's frame range, where its sun
    is keyframed (at most ``max_samples`` frames, always the first and last); [] where it
    is not, or where a frame's place or time is invalid."""
    if getattr(world, "mie_sky", None) is None or not is_sun_animated(world):
        return []
    first, last = scene.frame_start, scene.frame_end
    step = max(1, (last - first) // max(1, max_samples - 1))
    frames = sorted(set(range(first, last + 1, step)) | {last})
    try:
        return [sun_at(world, f, strict=False)[1] for f in frames]
    except Exception:  # an invalid frame: no narrowing rather than a failed bake
        return []


# --- the world's sky -----------------------------------------------------------------------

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


# --- is the sky current? -------------------------------------------------------------------

_VERIFIED: dict = {}
_METADATA: dict = {}  # bundle metadata.json by (path, mtime)


def forget_verified() -> None:
    """Drop the cached verification results (the add-on was unregistered)."""
    _VERIFIED.clear()


def _bundle_ok(path: str) -> bool:
    """Whether a bundle folder verifies (cached per metadata file's mtime)."""
    try:  # any file rewritten, truncated or removed changes the key
        key = (path, tuple(sorted((f.name, f.stat().st_size, f.stat().st_mtime_ns)
                                  for f in Path(path).iterdir() if f.is_file())))
    except OSError:
        return False
    if key not in _VERIFIED:
        try:
            verify_bundle(Path(path))
            _VERIFIED[key] = True
        except BundleError:
            _VERIFIED[key] = False
    return _VERIFIED[key]


def _derived_ok(file) -> bool:
    """Whether a sky-view or atlas image made from the bundle matches its recorded hash
    (cached per size and mtime)."""
    try:
        st = file.stat()
    except OSError:
        return False
    key = (str(file), st.st_size, st.st_mtime_ns)
    if key not in _VERIFIED:
        verify = verify_atlas_file if file.name.startswith("atlas-") else verify_sky_view_file
        _VERIFIED[key] = verify(file)
    return _VERIFIED[key]


def needs_bake(world) -> bool:
    """Whether a Mie Sky world's sky is stale, missing, or built on missing/corrupt tables."""
    s = world.mie_sky
    if not s.enabled:
        return False
    if s.stale or world.node_tree is None or SUN_NODE not in world.node_tree.nodes:
        return True
    if s.use_camera_height:  # the sky is built for one observer height: has the camera moved?
        scene = scene_of(world)
        group = sky_group(world)
        if scene is not None and group is not None:
            if abs(observer_altitude(world, scene) - group["mie_sky_altitude"]) > 0.5:
                return True
    if not sun_covered(world):
        return True
    images = world_images(world)
    if not images:
        return True
    for img in images:
        if img.packed_file:
            continue
        if img.source == "SEQUENCE":
            # anchor frames (:mod:`.anchor_frames`): <bundle>/anchor-sequences/seq-<key>/,
            # made from the tables, checked on their own (anchor_frames_state)
            if not _bundle_ok(str(Path(bpy.path.abspath(img.filepath)).parent.parent.parent)):
                return True
            continue
        file = Path(bpy.path.abspath(img.filepath))
        if not file.is_file():
            return True
        if not _bundle_ok(str(file.parent)):
            return True
        if file.name.startswith(("skyview-", "atlas-")) and not _derived_ok(file):
            return True
    return False


def sun_covered(world) -> bool:
    """Whether the world's bundle holds the light of its sun, now and over the frame range
    where the sun is keyframed (a bake narrowed to a high sun does not hold twilight)."""
    path = Path(world.mie_sky.bundle) / "metadata.json"
    try:  # read once per version of the file: the panel calls this on every sun change
        key = (str(path), path.stat().st_mtime_ns)
        if key not in _METADATA:
            _METADATA.clear()
            _METADATA[key] = json.loads(path.read_text(encoding="utf-8"))
        meta = _METADATA[key]
    except (OSError, ValueError):
        return True  # no metadata to go by: the bundle checks decide
    if meta.get("settings", {}).get("min_sun_elevation") is None:
        return True
    scene = scene_of(world)
    try:
        elevations = [sun_at(world, strict=False)[1]]
    except MieSkyError:
        return True  # a bad place or time is reported where the sun is set
    if scene is not None:
        elevations += sun_elevations(scene, world, max_samples=100)
    return covers_sun(meta, elevations)


def needs_reanchor(world) -> bool:
    """Whether a sky-view world would render faster rebuilt: its sun has moved away from
    the sun its anchor images were made for and does not move during the shot (no
    keyframes), so one rebuild (a second or two, no re-bake) brings the one-lookup sky
    back (:mod:`mie_core.runtime.sky_view`)."""
    tree = world.node_tree
    group = sky_group(world, "mie_sky_anchor")
    sun = tree.nodes.get(SUN_NODE) if tree is not None else None
    if group is None or sun is None or is_sun_animated(world) \
            or any(fc.data_path.startswith(f'nodes["{SUN_NODE}"]') for fc in fcurves(tree)):
        return False
    current = np.array([sun.inputs[i].default_value for i in range(3)])
    if float(np.linalg.norm(current - np.array(group["mie_sky_anchor"]))) < AT_ANCHOR:
        return False
    try:  # rebuild only when the panel's sun is the one shown (not one set by a script)
        panel = request_from_world(world).sun()[0]
    except MieSkyError:
        return False
    return float(np.linalg.norm(current - np.asarray(panel))) < 1e-4


#: Images a world shader can sample in EEVEE Next before Blender 4.5 (measured on 4.2.0:
#: with a fifth, shader validation fails on overlapping samplers and the world renders
#: black; 4.5.3 renders 8 and more). Node worlds built for such a scene read one atlas
#: image (:func:`shader_nodes.world.needs_atlas`).
EEVEE_WORLD_IMAGES = 4


def eevee_warning(scene, world) -> str:
    """Why this world will render black in the scene's EEVEE, or "" when it will not."""
    if not scene.render.engine.startswith("BLENDER_EEVEE") or bpy.app.version >= (4, 5, 0):
        return ""
    n = len(world_images(world))
    if n <= EEVEE_WORLD_IMAGES:
        return ""
    return (f"EEVEE in Blender {bpy.app.version_string} samples at most {EEVEE_WORLD_IMAGES} "
            f"images in a world and this sky uses {n}: it renders black. Bake again (or "
            "render: Bake Before Render rebuilds it) to read its tables from one image")


def needs_engine_rebuild(scene, world) -> bool:
    """Whether the world's node sky was built for another kind of render engine than the
    scene's: an atlas (EEVEE) or not (:func:`shader_nodes.world.needs_atlas`).
    False for a world without a node sky (OSL, or not Mie Sky's)."""
    group = sky_group(world)
    if group is None:
        return False
    return bool(group.get("mie_sky_atlas", False)) != needs_atlas(scene.render.engine)
