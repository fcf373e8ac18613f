"""The sun of a Mie Sky world: from the panel's settings (:func:`~blender_addon.world_state.sun_at`)
to the world's sun-direction node and the Sun lamp, live (on property change and frame
change) and as plain keyframes.

Keyframing place or time (``world.mie_sky.time_of_day``, ``sol``, ``ltst``, …) moves the
sun without a re-bake: a frame-change handler evaluates the keyframes and sets the sun.
Handlers do not run on a render-farm worker without the add-on, so
:func:`bake_sun_path` also writes the sun's motion as plain keyframes on the inputs of the
world's "Mie Sky Sun" node (and on the Sun lamp's rotation): a saved .blend animates
anywhere. The save handler refreshes those keyframes when the timing keys changed.
With ``anchor_images`` the bake also writes the sky view's anchor images for every keyed
frame (:mod:`.anchor_frames`), so that each keyed frame renders with the one-lookup sky on
such a worker too.
"""
from __future__ import annotations

import hashlib
import json

import bpy
import numpy as np

from bpy_extras import anim_utils

from mie_core.errors import MieSkyError
from shader_nodes.aerial import set_aerial_sun
from shader_nodes.sun_lamp import update_sun_lamp

from . import anchor_frames, place_time
from .cache import world_bundle
from .world_state import (SUN_NODE, SUN_PROPERTIES, fcurves, observer_altitude, sun_at,
                          sun_fcurves)

SUN_LAMP_NAME = "Mie Sky Sun Lamp"
SUN_LAMP_PROPERTY = "mie_sky_sun_lamp"
SUN_PATH_PROPERTY = "mie_sky_sun_path"
_LAMP_PATHS = ("rotation_euler", "energy", "color")


def _remove_fcurves(id_data, keep) -> None:
    """Remove the F-curves of ``id_data`` for which ``keep(fcurve)`` is false."""
    ad = getattr(id_data, "animation_data", None)
    action = ad.action if ad is not None else None
    if action is None:
        return
    if hasattr(action, "layers") and getattr(ad, "action_slot", None) is not None:
        collection = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        if collection is None:
            return
        collection = collection.fcurves
    else:
        collection = action.fcurves
    for fc in [f for f in collection if not keep(f)]:
        collection.remove(fc)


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


def write_sun(scene, world, direction, create_lamp: bool = False, altitude=None):
    """Set the world's sun-direction node and the Sun lamp to ``direction``: the lamp's
    strength, colour and size come from the model (:mod:`shader_nodes.sun_lamp`) at the
    observer altitude of the sky (``altitude``, default
    :func:`~blender_addon.world_state.observer_altitude`, camera height included) when the
    world's tables are available. ``create_lamp`` adds the lamp if the scene has none.
    Returns the lamp object or None."""
    node = _sun_node(world)
    if node is not None:
        for i in range(3):
            node.inputs[i].default_value = float(direction[i])
    set_aerial_sun(direction)
    lamp = find_sun_lamp(scene)
    if scene is not None and (lamp is not None or create_lamp):
        bundle = world_bundle(world)
        if bundle is not None:
            if altitude is None:
                altitude = observer_altitude(world, scene)
            lamp = update_sun_lamp(scene, bundle, np.asarray(direction, float), altitude)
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
    animated = sun_fcurves(world)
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
    """Remove the plain sun keyframes (node inputs and lamp rotation) and the anchor frames
    written with them (:func:`.anchor_frames.clear_anchor_frames`: the world's own anchor
    images back, the files deleted)."""
    anchor_frames.clear_anchor_frames(world)
    _clear_sun_keys(scene, world)


def _clear_sun_keys(scene, world) -> None:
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


def bake_sun_path(scene, world, frame_start=None, frame_end=None, step: int = 1,
                  anchor_images: bool = False, progress=None) -> int:
    """Write the sun's direction for every ``step``-th frame of ``frame_start``…``frame_end``
    (default: the scene's range) as linear keyframes on the world's sun node (and on the Sun
    lamp's rotation). With ``anchor_images``, also the sky view's anchor images for each of
    those frames (:func:`.anchor_frames.write_anchor_frames`, ``progress(done, total)``
    after each; none for a packed or atlas world, which says why). Returns the number of
    frames written.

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
    _clear_sun_keys(scene, world)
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
    if anchor_images:
        anchor_frames.write_anchor_frames(scene, world, frames, progress=progress)
    apply_sun(scene, world, scene.frame_current, strict=False)
    return len(frames)


def refresh_sun_path(scene, world) -> bool:
    """Re-bake the plain sun keyframes if they are out of date, and the anchor frames with
    them where the world has some (their unchanged frames reused). Returns whether it did."""
    if sun_path_state(scene, world) != "stale":
        return False
    info = world[SUN_PATH_PROPERTY]
    bake_sun_path(scene, world, int(info["start"]), int(info["end"]), int(info["step"]),
                  anchor_images=anchor_frames.recorded(world) is not None)
    return True
