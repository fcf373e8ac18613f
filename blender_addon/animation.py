"""The sun of a Mie Sky world: from the panel's settings to the world's sun-direction node
and the Sun lamp, live (on property change and frame change) and as plain keyframes.

Keyframing place or time (``world.mie_sky.time_of_day``, ``sol``, ``ltst``, …) moves the
sun without a re-bake: a frame-change handler evaluates the keyframes and sets the sun.
Handlers do not run on a render-farm worker without the add-on, so
:func:`bake_sun_path` also writes the sun's motion as plain keyframes on the inputs of the
world's "Mie Sky Sun" node (and on the Sun lamp's rotation): a saved .blend animates
anywhere. The save handler refreshes those keyframes when the timing keys changed.
"""
from __future__ import annotations

import hashlib
import json
import math

import bpy
import numpy as np

from mie_core.errors import MieSkyError

from . import place_time
from .properties import SUN_PROPERTIES

SUN_NODE = "Mie Sky Sun"
SUN_LAMP_NAME = "Mie Sky Sun Lamp"
SUN_LAMP_PROPERTY = "mie_sky_sun_lamp"
SUN_PATH_PROPERTY = "mie_sky_sun_path"
_LAMP_PATHS = ("rotation_euler", "energy", "color")


# --- F-curves across Blender versions (4.2: Action.fcurves; 4.4+: layered actions) --------

def fcurves(id_data):
    """The F-curves animating ``id_data`` (empty when it has no action)."""
    ad = getattr(id_data, "animation_data", None)
    action = ad.action if ad is not None else None
    if action is None:
        return []
    if hasattr(action, "layers") and getattr(ad, "action_slot", None) is not None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(getattr(action, "fcurves", []))


def _remove_fcurves(id_data, keep) -> None:
    """Remove the F-curves of ``id_data`` for which ``keep(fcurve)`` is false."""
    ad = getattr(id_data, "animation_data", None)
    action = ad.action if ad is not None else None
    if action is None:
        return
    if hasattr(action, "layers") and getattr(ad, "action_slot", None) is not None:
        from bpy_extras import anim_utils

        collection = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        if collection is None:
            return
        collection = collection.fcurves
    else:
        collection = action.fcurves
    for fc in [f for f in collection if not keep(f)]:
        collection.remove(fc)


def _sun_fcurves(world) -> dict:
    out = {}
    for fc in fcurves(world):
        if fc.data_path.startswith("mie_sky."):
            name = fc.data_path[len("mie_sky."):]
            if name in SUN_PROPERTIES:
                out[name] = fc
    return out


def is_sun_animated(world) -> bool:
    """Whether any property that moves the sun is keyframed."""
    return bool(_sun_fcurves(world))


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


# --- settings → place and time → direction ----------------------------------------------

def _values(world, frame=None) -> dict:
    """The sun-moving properties of ``world.mie_sky``, evaluated at ``frame`` from their
    F-curves where keyframed (the stored values otherwise)."""
    s = world.mie_sky
    values = {name: getattr(s, name) for name in SUN_PROPERTIES}
    if frame is not None:
        for name, fc in _sun_fcurves(world).items():
            v = fc.evaluate(frame)
            values[name] = int(math.floor(v + 0.5)) if isinstance(values[name], int) else v
    return values


def place_time_of(world, frame=None) -> place_time.PlaceTime:
    s, v = world.mie_sky, _values(world, frame)
    return place_time.PlaceTime(
        body=s.body, latitude_deg=math.degrees(v["latitude"]),
        longitude_deg=math.degrees(v["longitude"]), elevation_m=v["elevation"],
        year=v["year"], month=v["month"], day=v["day"], hours=v["time_of_day"],
        tz=s.timezone, mars_mode=s.mars_mode, mission=s.mission_name, sol=v["sol"],
        ltst_hours=v["ltst"], north_offset_deg=math.degrees(v["north_offset"]),
        site_name=s.site_name)


def sun_at(world, frame=None, strict: bool = True):
    """(direction, elevation_deg, azimuth_deg, SunInfo or None) of the world's sun."""
    s = world.mie_sky
    if s.sun_source == "PLACE_TIME":
        pt = place_time_of(world, frame)
        info = place_time.sun_info(pt, strict=strict)
        elev, az, north = info.elevation_deg, info.azimuth_deg, pt.north_offset_deg
    else:
        v = _values(world, frame)
        elev, az = math.degrees(v["sun_elevation"]), math.degrees(v["sun_azimuth"])
        north, info = math.degrees(v["north_offset"]), None
    return place_time.direction(elev, az, north), elev, az, info


def observer_altitude(world) -> float:
    """Camera altitude plus (with a place) the site's elevation, never below the ground."""
    s = world.mie_sky
    alt = s.altitude
    if s.sun_source == "PLACE_TIME" and s.use_site_elevation:
        alt += s.elevation
    return max(0.0, alt)


def describe(elev, az, info) -> str:
    text = f"elevation {elev:.2f}°, azimuth {az:.2f}°"
    if info is not None:
        text += f" · {info.utc_text}"
        if info.ltst_hours is not None:
            minutes = int(round(info.ltst_hours * 60.0)) % 1440
            text += f" · LTST {minutes // 60:02d}:{minutes % 60:02d}, Ls {info.ls_deg:.1f}°"
    return text


# --- writing the sun -------------------------------------------------------------------

def find_sun_lamp(scene):
    """The scene's Mie Sky Sun lamp: a Sun light object marked with the custom property
    ``mie_sky_sun_lamp`` (on the object or its light data) or named "Mie Sky Sun Lamp"."""
    if scene is None:
        return None
    for obj in scene.objects:
        if obj.type != "LIGHT" or obj.data.type != "SUN":
            continue
        if obj.get(SUN_LAMP_PROPERTY) or obj.data.get(SUN_LAMP_PROPERTY) \
                or obj.name.startswith(SUN_LAMP_NAME):
            return obj
    return None


def _sun_node(world):
    tree = world.node_tree
    return tree.nodes.get(SUN_NODE) if tree is not None else None


_BUNDLES: dict = {}


def world_bundle(world):
    """The loaded bundle the world was built from (cached per folder and metadata mtime);
    None when its files are not on this machine (e.g. a packed .blend from elsewhere)."""
    import os

    from mie_core.lut.bundle import load_bundle
    from mie_core.errors import BundleError

    path = world.get("mie_sky_bundle") or ""
    if not path:
        return None
    try:
        key = (path, os.stat(os.path.join(path, "metadata.json")).st_mtime_ns)
    except OSError:
        return None
    if key not in _BUNDLES:
        try:
            bundle = load_bundle(path)
        except BundleError:
            return None
        _BUNDLES.clear()
        _BUNDLES[key] = bundle
    return _BUNDLES[key]


def observer_altitude_of(world) -> float:
    s = getattr(world, "mie_sky", None)
    if s is None:
        return 0.0
    return observer_altitude(world)


def write_sun(scene, world, direction, create_lamp: bool = False):
    """Set the world's sun-direction node and the Sun lamp to ``direction``: the lamp's
    strength, colour and size come from the model (:mod:`shader_nodes.sun_lamp`) when the
    world's tables are available. ``create_lamp`` adds the lamp if the scene has none.
    Returns the lamp object or None."""
    node = _sun_node(world)
    if node is not None:
        for i in range(3):
            node.inputs[i].default_value = float(direction[i])
    try:
        from shader_nodes.aerial import set_aerial_sun
    except ImportError:  # a farm without the add-on never gets here
        set_aerial_sun = None
    if set_aerial_sun is not None:
        set_aerial_sun(direction)
    lamp = find_sun_lamp(scene)
    if scene is not None and (lamp is not None or create_lamp):
        bundle = world_bundle(world)
        try:
            from shader_nodes.sun_lamp import update_sun_lamp
        except ImportError:
            update_sun_lamp = None
        if bundle is not None and update_sun_lamp is not None:
            lamp = update_sun_lamp(scene, bundle, np.asarray(direction, float),
                                   observer_altitude_of(world))
    if lamp is not None:
        lamp.rotation_mode = "XYZ"
        lamp.rotation_euler = place_time.lamp_rotation(direction)
    return lamp


def apply_sun(scene, world, frame=None, strict: bool = True):
    """Compute the world's sun (at ``frame``) and write it; records the result or the error
    in ``world.mie_sky.sun_status``. Returns the direction or None on error."""
    s = world.mie_sky
    try:
        d, elev, az, info = sun_at(world, frame, strict)
    except MieSkyError as exc:
        s.sun_status, s.sun_error = str(exc), True
        return None
    s.sun_status, s.sun_error = describe(elev, az, info), False
    write_sun(scene, world, d)
    return d


# --- plain keyframes ---------------------------------------------------------------------

def _path_hash(world, frame_start, frame_end, step) -> str:
    """Hash of everything the sun path depends on (keys included)."""
    s = world.mie_sky
    animated = _sun_fcurves(world)
    # keyed properties count by their keys (their current value changes with the frame)
    state = {n: getattr(s, n) for n in SUN_PROPERTIES if n not in animated}
    state.update(source=s.sun_source, body=s.body, tz=s.timezone, mode=s.mars_mode,
                 mission=s.mission_name, range=[frame_start, frame_end, step])
    keys = {}
    for name, fc in sorted(animated.items()):
        keys[name] = [(tuple(k.co), k.interpolation, tuple(k.handle_left), tuple(k.handle_right))
                      for k in fc.keyframe_points]
        keys[name + ".extrapolation"] = fc.extrapolation
    state["keys"] = keys
    return hashlib.sha256(json.dumps(state, sort_keys=True, default=str).encode()).hexdigest()[:16]


def sun_path_state(scene, world) -> str:
    """"none", "current" or "stale": whether the plain sun keyframes match the settings."""
    info = world.get(SUN_PATH_PROPERTY)
    if not info:
        return "none"
    try:
        h = _path_hash(world, int(info["start"]), int(info["end"]), int(info["step"]))
    except (KeyError, TypeError):
        return "stale"
    return "current" if h == info.get("hash") else "stale"


def clear_sun_path(scene, world) -> None:
    """Remove the plain sun keyframes (node inputs and lamp rotation)."""
    tree = world.node_tree
    if tree is not None:
        prefix = f'nodes["{SUN_NODE}"].inputs'
        _remove_fcurves(tree, lambda fc: not fc.data_path.startswith(prefix))
    lamp = find_sun_lamp(scene)
    if lamp is not None:
        _remove_fcurves(lamp, lambda fc: fc.data_path not in _LAMP_PATHS)
        _remove_fcurves(lamp.data, lambda fc: fc.data_path not in _LAMP_PATHS)
    if SUN_PATH_PROPERTY in world:
        del world[SUN_PATH_PROPERTY]


def bake_sun_path(scene, world, frame_start=None, frame_end=None, step: int = 1) -> int:
    """Write the sun's direction for every ``step``-th frame of ``frame_start``…``frame_end``
    (default: the scene's range) as linear keyframes on the world's sun node (and on the Sun
    lamp's rotation). Returns the number of frames written.

    Raises :class:`MieSkyError` for an empty range or a frame whose time is invalid.
    """
    frame_start = scene.frame_start if frame_start is None else int(frame_start)
    frame_end = scene.frame_end if frame_end is None else int(frame_end)
    if step < 1 or frame_end < frame_start:
        raise MieSkyError(f"frame range {frame_start}…{frame_end} step {step} is empty")
    node = _sun_node(world)
    if node is None:
        raise MieSkyError(f"world {world.name!r} has no Mie Sky sun node: bake the sky first")
    frames = list(range(frame_start, frame_end + 1, step))
    if frames[-1] != frame_end:
        frames.append(frame_end)
    dirs = np.array([sun_at(world, f, strict=False)[0] for f in frames])
    clear_sun_path(scene, world)
    aerial = bpy.data.node_groups.get("Mie Sky Aerial Perspective")
    aerial_node = aerial.nodes.get(SUN_NODE) if aerial is not None else None
    for f, d in zip(frames, dirs):
        for target in (node, aerial_node):
            if target is None:
                continue
            for i in range(3):
                target.inputs[i].default_value = float(d[i])
                target.inputs[i].keyframe_insert("default_value", frame=f)
    lamp = find_sun_lamp(scene)
    if lamp is not None:
        rot = np.array([place_time.lamp_rotation(d) for d in dirs])
        rot[:, 2] = np.unwrap(rot[:, 2])  # no 360° spins between keys
        for f, d, r in zip(frames, dirs, rot):
            write_sun(scene, world, d)  # the model's strength and colour at this sun
            lamp.rotation_euler = tuple(float(v) for v in r)
            lamp.keyframe_insert("rotation_euler", frame=f)
            lamp.data.keyframe_insert("energy", frame=f)
            lamp.data.keyframe_insert("color", frame=f)
    for id_data in (world.node_tree, lamp, lamp.data if lamp is not None else None):
        for fc in fcurves(id_data) if id_data is not None else []:
            if fc.data_path.startswith(f'nodes["{SUN_NODE}"]') or \
                    fc.data_path in _LAMP_PATHS:
                for k in fc.keyframe_points:
                    k.interpolation = "LINEAR"
    world[SUN_PATH_PROPERTY] = {"start": frame_start, "end": frame_end, "step": step,
                                "hash": _path_hash(world, frame_start, frame_end, step)}
    apply_sun(scene, world, scene.frame_current, strict=False)
    return len(frames)


def refresh_sun_path(scene, world) -> bool:
    """Re-bake the plain sun keyframes if they are out of date. Returns whether it did."""
    if sun_path_state(scene, world) != "stale":
        return False
    info = world[SUN_PATH_PROPERTY]
    bake_sun_path(scene, world, int(info["start"]), int(info["end"]), int(info["step"]))
    return True
