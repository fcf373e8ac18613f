"""Properties of a Mie Sky world (``world.mie_sky``), undo-safe and animatable, and the
add-on's preferences.

Angles are stored in radians with ``subtype="ANGLE"``, so the UI shows degrees and follows
the scene's unit settings. Changing what the tables (or the node group) depend on marks the
bake stale; moving the sun — manual angles, place or time — only updates the world's
sun-direction node and the Sun lamp (no re-bake). Keyframed place and time properties move
the sun on frame change (see :mod:`.sun`).
"""
import math
from pathlib import Path

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from mie_core.atmosphere.settings import DEFAULT_TIER, TIERS
from mie_core.atmosphere.spec import DEFAULT_PRESET, list_presets, load_preset
from mie_core.ephemeris.sites import get_site, load_sites, missions_with_sol_epochs

from . import sun
from .cache import ADDON_PACKAGE, preset_items
from .world_state import sun_covered

__all__ = ["MieSkyWorldSettings", "MieSkyPreferences", "preference", "upgrade_preset_index",
           "register", "unregister"]

_TIER_HELP = {
    "preview": "3 wavelengths, small tables: seconds",
    "production": "15 wavelengths, the default",
    "reference": "the paper's table sizes: slow, for comparisons",
}

# --- the preset: an enum over a stored name (preset_name), so that adding, removing or
# renaming user presets never changes another world's preset (an enum stores an index) ---

def _preset_items(self, context):
    items = preset_items()
    name = getattr(self, "preset_name", "") if self is not None else ""
    if name and all(item[0] != name for item in items):  # deleted, renamed, or a path
        missing = Path(name).suffix == ".toml" and Path(name).is_file()
        items = items + [(name, f"{Path(name).stem} (file)" if missing else f"{name} (missing)",
                          f"The preset file {name}" if missing else
                          f"Preset {name!r} is not in presets/ nor in your user presets: "
                          "restore it or pick another", len(items))]
    _preset_items.cache = items  # Blender needs the strings to stay alive
    return items


def _get_preset(self):
    for item in _preset_items(self, None):
        if item[0] == self.preset_name:
            return item[3]
    return 0


def _set_preset(self, value):
    for item in _preset_items(self, None):
        if item[3] == value:
            self.preset_name = item[0]
            return


# --- sites and missions: enums over a stored name, so the choice survives list changes ---

def _site_list(body):
    try:
        return load_sites().get(body, [])
    except Exception:  # a broken site list must not break the panel
        return []


def _site_items(self, context):
    items = [("CUSTOM", "Custom Location", "Latitude, longitude and elevation typed in", 0)]
    for i, site in enumerate(_site_list(self.body), start=1):
        extra = f", elevation {site.elevation_m:g} m" if site.elevation_m is not None else ""
        tz = f", {site.tz}" if site.tz else ""
        items.append((site.name, site.name,
                      f"{site.latitude_deg:.4f}° N, {site.longitude_deg:.4f}° E{extra}{tz}", i))
    _site_items.cache = items
    return items


def _get_site(self):
    if not self.site_name:
        return 0
    for i, site in enumerate(_site_list(self.body), start=1):
        if site.name == self.site_name:
            return i
    return 0


def _set_site(self, value):
    sites = _site_list(self.body)
    self.site_name = sites[value - 1].name if 1 <= value <= len(sites) else ""


def _site_update(self, context):
    if self.suppress_updates or not self.site_name:
        return
    try:
        site = get_site(self.site_name, self.body)
    except Exception:
        return
    self.suppress_updates = True
    try:
        self.latitude = math.radians(site.latitude_deg)
        self.longitude = math.radians(site.longitude_deg)
        self.elevation = site.elevation_m or 0.0
        if site.tz:
            self.timezone = site.tz
        if site.has_sol_epoch:
            self.mission_name = site.name
    finally:
        self.suppress_updates = False
    self.stale = True  # the site's elevation is part of the observer altitude
    _move_sun(self, context)


def _mission_items(self, context):
    try:
        names = missions_with_sol_epochs()
    except Exception:
        names = []
    items = [(n, n, f"Sols counted by {n} from its landing", i) for i, n in enumerate(names)]
    _mission_items.cache = items or [("NONE", "None", "No mission with a sol epoch", 0)]
    return _mission_items.cache


def _get_mission(self):
    for i, item in enumerate(_mission_items(self, None)):
        if item[0] == self.mission_name:
            return i
    return 0


def _set_mission(self, value):
    items = _mission_items(self, None)
    if 0 <= value < len(items):
        self.mission_name = items[value][0]


# --- update callbacks --------------------------------------------------------------------

def _mark_stale(self, context):
    if not self.suppress_updates:
        self.stale = True
        self.enabled = True


def _move_sun(self, context):
    if self.suppress_updates:
        return
    self.enabled = True
    sun.apply_sun(context.scene if context else None, self.id_data)
    # A bake narrowed to a high sun does not hold a sun moved below it: say so in the panel.
    if self.bundle and not sun_covered(self.id_data):
        self.stale = True


def _custom_place(self, context):
    """Typing a latitude or longitude leaves the named site."""
    if self.suppress_updates:
        return
    self.site_name = ""
    _move_sun(self, context)


def _elevation_update(self, context):
    if self.suppress_updates:
        return
    self.site_name = ""
    if self.use_site_elevation:
        self.stale = True
    _move_sun(self, context)


def _preset_update(self, context):
    if self.suppress_updates:
        return
    self.stale = True
    try:
        body = load_preset(self.preset).body
    except Exception:
        return
    if body in ("earth", "mars") and body != self.body:
        self.body = body  # a Mars preset wants a Mars place


def _body_update(self, context):
    if self.suppress_updates:
        return
    sites = [s.name for s in _site_list(self.body)]
    preferred = {"earth": "Golden (NREL SRRL)", "mars": "Curiosity"}.get(self.body)
    self.site_name = preferred if preferred in sites else (sites[0] if sites else "")
    _site_update(self, context)
    self.stale = True


def _source_update(self, context):
    if self.suppress_updates:
        return
    self.stale = True  # the site elevation counts only with a place
    _move_sun(self, context)


_PI = 3.141592653589793


class MieSkyWorldSettings(bpy.types.PropertyGroup):
    # --- atmosphere and bake ---
    enabled: BoolProperty(
        name="Mie Sky", description="This world is a Mie Sky: a render bakes it first when "
        "its tables are stale or missing (see the add-on's preferences)", default=False)
    preset: EnumProperty(name="Preset", description="Atmosphere preset (presets/*.toml, "
                         "then your own); stored by name", items=_preset_items,
                         get=_get_preset, set=_set_preset, update=_preset_update)
    preset_name: StringProperty(name="Preset Name", description="Name of the chosen preset "
                                "(or the path of a preset file)", default=DEFAULT_PRESET,
                                options={"HIDDEN"})
    tier: EnumProperty(
        name="Quality", description="Bake quality tier: resolution, wavelengths and orders",
        items=[(k, k.capitalize(), _TIER_HELP.get(k, k)) for k in TIERS],
        default=DEFAULT_TIER, update=_mark_stale)
    altitude: FloatProperty(
        name="Observer Altitude",
        description="Camera height above the ground in metres (added to the site's "
                    "elevation when Use Site Elevation is on)",
        subtype="DISTANCE", unit="LENGTH", default=0.0, min=0.0, soft_max=100000.0,
        update=_mark_stale)
    bundle: StringProperty(name="Bundle", description="Folder of the baked tables in use",
                           subtype="DIR_PATH")
    stale: BoolProperty(name="Stale", description="Settings changed since the last bake",
                        default=True)
    use_sun_lamp: BoolProperty(
        name="Sun Lamp", description="Light the scene with a Sun lamp (\"Mie Sky Sun Lamp\") "
        "whose direction, colour, strength [W/m²] and size come from the model; the world "
        "holds the sky without the sun's disc", default=True, update=_mark_stale)
    # --- the artist's knobs (mie_core.atmosphere.spec.apply_overrides) ---
    particle_amount: FloatProperty(
        name="Aerosol / Dust Amount", description="Multiplies the number density of the "
        "preset's particles (haze, dust, fog, rain); 1 = as the preset gives it",
        default=1.0, min=0.0, soft_max=20.0, update=_mark_stale)
    use_ground_albedo: BoolProperty(
        name="Custom Ground Albedo", description="Use your own ground albedo instead of the "
        "preset's", default=False, update=_mark_stale)
    ground_albedo: FloatProperty(
        name="Ground Albedo", description="Lambertian reflectance of the ground, 0–1",
        default=0.1, min=0.0, max=1.0, subtype="FACTOR", update=_mark_stale)
    use_inclusion_fraction: BoolProperty(
        name="Custom Hematite Fraction", description="Change the volume fraction of the dust's "
        "hematite inclusions (presets with inclusions only)", default=False, update=_mark_stale)
    inclusion_fraction: FloatProperty(
        name="Hematite Fraction", description="Volume fraction of hematite in the dust "
        "grains, 0–1 (Maxwell-Garnett mixing)", default=0.03, min=0.0, max=1.0,
        subtype="FACTOR", update=_mark_stale)
    use_layer_top: BoolProperty(
        name="Custom Fog Height", description="Change the height of the preset's fog layer "
        "(presets with one only)", default=False, update=_mark_stale)
    layer_top: FloatProperty(
        name="Fog Height", description="Top of the constant-density fog layer, in metres",
        default=700.0, min=0.0, soft_max=5000.0, subtype="DISTANCE", unit="LENGTH",
        update=_mark_stale)
    use_optical_depth: BoolProperty(
        name="Custom Optical Depth", description="Set the column optical depth τ of the "
        "preset's dust (Mars, at 880 nm) or aerosol (Earth, AOD at 550 nm) instead of the "
        "amount", default=False, update=_mark_stale)
    optical_depth: FloatProperty(
        name="Optical Depth τ", description="Vertical optical depth of the preset's dust at "
        "880 nm on Mars, as Pancam and Mastcam report it (0.3–1 typical, 2–10 in storms), or "
        "of its aerosol at 550 nm on Earth (AOD); the number density follows from it and "
        "replaces the amount", default=0.5, min=0.0, soft_max=10.0, update=_mark_stale)
    use_camera_height: BoolProperty(
        name="Add Camera Height", description="Add the scene camera's height above the "
        "origin (metres) to the observer altitude; a render re-bakes when the camera has "
        "moved up or down", default=False, update=_mark_stale)
    use_scene_needs: BoolProperty(
        name="Only What the Scene Needs", description="Read the scene before baking and "
        "leave out what it cannot show (e.g. other altitudes when no material uses aerial "
        "perspective); the panel says what was skipped", default=True, update=_mark_stale)
    needs_report: StringProperty(name="Skipped", description="What the last bake left out "
                                 "for this scene, and about how long that saved")
    sky_variant: EnumProperty(
        name="Shader", description="How the world looks the tables up",
        items=[("SKY_VIEW", "Sky View", "Built-in nodes on the sky pre-sliced at the camera's "
                "altitude (default): the fastest, within 1 % of the full tables and closer to "
                "the truth in twilight (the sun between their texels blended by a cubic of the "
                "log); Cycles CPU and GPU, EEVEE, renders without the add-on; observers inside "
                "the atmosphere", 2),
               ("NODES", "Nodes", "Built-in nodes on the full 4D tables: any observer altitude, "
                "from the ground to space; Cycles CPU and GPU, EEVEE, renders without the "
                "add-on", 0),
               ("OSL", "OSL", "An OSL script: Cycles on the CPU or OptiX only; its table files "
                "must stay where they are (they cannot be packed)", 1)],
        default="SKY_VIEW", update=_mark_stale)
    ground: EnumProperty(
        name="Ground", description="What rays below the horizon see",
        items=[("LIT", "Lit", "The planet's surface, lit by sun and sky with the preset's "
                "ground albedo", 0),
               ("TRANSPARENT", "Transparent", "Only the haze in front of it: for scenes "
                "with their own terrain", 1)],
        default="LIT", update=_mark_stale)
    use_aerial_perspective: BoolProperty(
        name="Aerial Perspective", description="Fade every material of the scene into the "
        "haze with distance (adds a node group to each material, and AOVs "
        "mie_transmittance and mie_inscatter)", default=False, update=_mark_stale)
    lut_storage: EnumProperty(
        name="Tables",
        description="Where the world's baked tables (EXR images) live",
        items=[("CACHE", "Cache", "In the add-on's cache folder on this machine (default); "
                "a render farm needs the tables packed or next to the .blend", 0),
               ("BLEND_DIR", "Next to .blend", "Copied into a mie_sky_luts folder beside the "
                "saved .blend and referenced with //-relative paths (with the anchor frames "
                "of a baked sun animation)", 1),
               ("PACKED", "Packed", "Packed into the .blend (largest file, always portable; "
                "Blender cannot pack image sequences, so a moving sun gets no anchor frames "
                "and renders with the tiles)", 2)],
        default="CACHE")

    # --- sun: manual angles ---
    sun_source: EnumProperty(
        name="Sun From", description="How the sun's position is given",
        items=[("MANUAL", "Angles", "Sun elevation and azimuth typed in", 0),
               ("PLACE_TIME", "Place & Time", "Computed from a place and a date and time "
                "(NREL SPA on Earth, Mars24 on Mars)", 1)],
        default="MANUAL", update=_source_update)
    sun_elevation: FloatProperty(
        name="Sun Elevation", description="Angle of the sun above the horizon (degrees in the UI)",
        subtype="ANGLE", unit="ROTATION", default=0.5235987755982988,
        min=-_PI / 2, max=_PI / 2, update=_move_sun)
    sun_azimuth: FloatProperty(
        name="Sun Azimuth",
        description="Direction of the sun, from north (+Y) towards east (+X), degrees in the UI",
        subtype="ANGLE", unit="ROTATION", default=_PI, min=-2 * _PI, max=2 * _PI,
        update=_move_sun)
    north_offset: FloatProperty(
        name="North Offset",
        description="Rotation of north away from the +Y axis, counter-clockwise seen from "
                    "above (degrees in the UI)",
        subtype="ANGLE", unit="ROTATION", default=0.0, min=-2 * _PI, max=2 * _PI,
        update=_move_sun)

    # --- place ---
    body: EnumProperty(
        name="Body", description="Planet of the place (the preset's planet by default)",
        items=[("earth", "Earth", "Sun position by NREL SPA (with refraction)", 0),
               ("mars", "Mars", "Sun position by NASA GISS Mars24", 1)],
        default="earth", update=_body_update)
    site: EnumProperty(name="Site", description="Named place (presets/sites.toml) or a "
                       "custom latitude and longitude", items=_site_items, get=_get_site,
                       set=_set_site, update=_site_update)
    site_name: StringProperty(name="Site Name", description="Name of the chosen site; empty "
                              "for a custom location", default="Golden (NREL SRRL)",
                              options={"HIDDEN"})
    latitude: FloatProperty(
        name="Latitude", description="Latitude of the observer, north positive (degrees in the "
        "UI; planetocentric on Mars)", subtype="ANGLE", unit="ROTATION", precision=4,
        default=0.6936306372, min=-_PI / 2, max=_PI / 2, update=_custom_place)
    longitude: FloatProperty(
        name="Longitude", description="Longitude of the observer, east positive (degrees in "
        "the UI)", subtype="ANGLE", unit="ROTATION", default=-1.8357057845, precision=4,
        min=-_PI, max=2 * _PI, update=_custom_place)
    elevation: FloatProperty(
        name="Site Elevation", description="Height of the site above sea level (Earth) or "
        "the areoid (Mars), in metres. Below the atmosphere model's ground (e.g. Gale "
        "crater) the observer stays on that ground",
        subtype="DISTANCE", unit="LENGTH", default=1830.14, min=-11000.0, max=30000.0,
        update=_elevation_update)
    use_site_elevation: BoolProperty(
        name="Use Site Elevation", description="Add the site's elevation to the observer "
        "altitude (thinner air above high sites)", default=True, update=_mark_stale)

    # --- time: Earth clock (also Mars in UTC mode) ---
    year: IntProperty(name="Year", description="Calendar year (Gregorian)", default=2024,
                      min=-2000, max=6000, update=_move_sun)
    month: IntProperty(name="Month", description="Month, 1–12", default=6, min=1, max=12,
                       update=_move_sun)
    day: IntProperty(name="Day", description="Day of the month, 1–31", default=21, min=1,
                     max=31, update=_move_sun)
    time_of_day: FloatProperty(
        name="Time", description="Local clock time in hours (13.5 = 13:30) in the time zone; "
        "values past 24 or below 0 run into the next or previous day (for animation)",
        default=12.0, soft_min=0.0, soft_max=24.0, min=-240.0, max=264.0, step=10,
        precision=3, update=_move_sun)
    timezone: StringProperty(
        name="Time Zone", description="Time zone of the clock time: 'UTC', an offset such as "
        "'+05:30' or '-7' (hours), or an IANA name such as 'Europe/Berlin' (with daylight "
        "saving time)", default="America/Denver", update=_move_sun)

    # --- time: Mars ---
    mars_mode: EnumProperty(
        name="Mars Time", description="How the time on Mars is given",
        items=[("SOL", "Mission Sol", "A mission's sol number and local true solar time", 0),
               ("MSD", "Mars Sol Date", "Mars Sol Date (sols since 1873) and local true "
                "solar time", 1),
               ("UTC", "Earth Clock", "A date and time on an Earth clock (UTC or a time zone)",
                2)],
        default="SOL", update=_move_sun)
    mission: EnumProperty(name="Mission", description="Mission whose sols are counted "
                          "(landing sol epoch from presets/sites.toml)", items=_mission_items,
                          get=_get_mission, set=_set_mission, update=_move_sun)
    mission_name: StringProperty(name="Mission Name", default="Curiosity", options={"HIDDEN"})
    sol: IntProperty(name="Sol", description="Sol number of the mission (or the Mars Sol "
                     "Date), in Mars solar days", default=100, min=0, max=10000000,
                     update=_move_sun)
    ltst: FloatProperty(
        name="Local Solar Time", description="Local true solar time at the site in Mars hours "
        "(1/24 sol; 12 = the sun crosses the meridian); past 24 runs into the next sol",
        default=12.0, soft_min=0.0, soft_max=24.0, min=-240.0, max=264.0, step=10,
        precision=3, update=_move_sun)

    # --- state ---
    sun_status: StringProperty(name="Sun", description="The computed sun position, or why "
                               "it could not be computed", options={"SKIP_SAVE"})
    sun_error: BoolProperty(options={"HIDDEN", "SKIP_SAVE"}, default=False)
    suppress_updates: BoolProperty(options={"HIDDEN", "SKIP_SAVE"}, default=False)


# --- the add-on's preferences ---------------------------------------------------------------

class MieSkyPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    bake_before_render: BoolProperty(
        name="Bake Before Render", description="A render of a Mie Sky world whose tables are "
        "stale or missing bakes them first (synchronously)", default=True)
    reanchor_animation: BoolProperty(
        name="Re-anchor Animated Suns", description="While an animation with a keyframed sun "
        "renders, rebuild the sky view's anchor images for each frame's sun (about 0.3 s a "
        "frame at the production tier, no bake): every frame then renders as fast as a "
        "still, instead of blending tiles (about 1.5x the sky's cost)", default=True)
    sun_keys_on_save: BoolProperty(
        name="Sun Keyframes on Save", description="When the place or time is animated, write "
        "(or refresh) the sun's path as plain keyframes before saving, so the .blend "
        "animates on machines without the add-on", default=True)

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "bake_before_render")
        col.prop(self, "reanchor_animation")
        col.prop(self, "sun_keys_on_save")


def upgrade_preset_index(s) -> bool:
    """A world saved before presets were stored by name holds the enum's index under
    ``preset``: map it to the name it had then (the list's order at the time: shipped
    presets first, then the user's). Returns whether it changed anything."""
    raw = s.get("preset")
    if not isinstance(raw, int) or s.get("preset_name") is not None:
        return False
    names = list_presets()
    s.suppress_updates = True
    try:
        if 0 <= raw < len(names):
            s.preset_name = names[raw]
        del s["preset"]
    finally:
        s.suppress_updates = False
    return True


def preference(name: str) -> bool:
    """A preference of the add-on; its default when the add-on was registered directly
    (``blender_addon.register()``) rather than enabled in the preferences."""
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    if addon is not None and addon.preferences is not None:
        return bool(getattr(addon.preferences, name))
    return bool(MieSkyPreferences.__annotations__[name].keywords["default"])


CLASSES = (MieSkyWorldSettings, MieSkyPreferences)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.World.mie_sky = PointerProperty(type=MieSkyWorldSettings)


def unregister():
    del bpy.types.World.mie_sky
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
