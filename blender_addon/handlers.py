"""Application handlers of Mie Sky (the preferences they follow are in :mod:`.properties`).

- frame change: keyframed place/time moves the sun (no re-bake); while an animation
  renders, the sky view is re-anchored on each frame's sun unless it reads anchor frames;
- render start: a Mie Sky world whose tables are stale or missing is baked first
  (preference "Bake Before Render"); a still whose sun has moved since its sky view was
  built gets it rebuilt for the new sun (the fast one-lookup sky; no re-bake); anchor
  frames (:mod:`.anchor_frames`) that are missing or out of date are written again;
- save: packed tables stay packed after a re-bake, and the plain sun keyframes are
  refreshed when the timing keys changed (preference "Sun Keyframes on Save"), so the saved
  .blend animates without the add-on.

Handlers are registered once and removed by name on unregister (also after a reload of the
module), so unregister/register cycles leak nothing.
"""
import bpy
from bpy.app.handlers import persistent

from mie_core.errors import MieSkyError

from . import anchor_frames, sun
from .build import bake_world, reanchor_sky_view
from .properties import preference, upgrade_preset_index
from .world_state import (eevee_warning, forget_verified, is_sun_animated, needs_bake,
                          needs_engine_rebuild, needs_reanchor, world_images)

def _mie_worlds():
    for scene in bpy.data.scenes:
        world = scene.world
        if world is not None and getattr(world, "mie_sky", None) is not None \
                and world.mie_sky.enabled:
            yield scene, world


#: Whether a render job is running (render_init to render_complete or render_cancel).
_RENDERING = [False]


@persistent
def mie_sky_render_init(*args):
    _RENDERING[0] = True


@persistent
def mie_sky_render_done(*args):
    _RENDERING[0] = False


@persistent
def mie_sky_frame_change(scene, *args):
    world = scene.world
    if world is None or getattr(world, "mie_sky", None) is None or not world.mie_sky.enabled:
        return
    if is_sun_animated(world):
        d = sun.apply_sun(scene, world, scene.frame_current + scene.frame_subframe,
                                strict=False)
        # Rendering an animation (not scrubbing the timeline): each frame's own anchor,
        # unless the world reads anchor frames (written once for every keyed frame).
        if d is not None and _RENDERING[0] and world.mie_sky.lut_storage == "CACHE" \
                and preference("reanchor_animation") \
                and anchor_frames.recorded(world) is None:
            try:
                reanchor_sky_view(world, d)
            except (MieSkyError, OSError, KeyError) as exc:  # the tiles still render it
                print(f"Mie Sky: could not re-anchor the sky view for frame "
                      f"{scene.frame_current}: {exc}")


@persistent
def mie_sky_render_pre(scene, *args):
    world = scene.world
    if world is None or getattr(world, "mie_sky", None) is None:
        return
    if preference("bake_before_render"):
        _bake_before_render(scene, world)
        _refresh_anchor_frames(scene, world)
    warning = eevee_warning(scene, world)
    if warning:
        print(f"Mie Sky: {warning}")


def _bake_before_render(scene, world) -> None:
    """Bake a stale sky, or rebuild one built for another sun or another kind of engine
    (EEVEE reads one atlas image), before the render."""
    stale = needs_bake(world)
    if stale:
        why = "stale or missing: baking before the render"
    elif needs_engine_rebuild(scene, world):
        why = (f"built for another render engine: rebuilding it for {scene.render.engine} "
               "(no re-bake)")
    elif needs_reanchor(world):
        why = "built for another sun: rebuilding its sky view for this one (no re-bake)"
    else:
        return
    print(f"Mie Sky: the sky of world {world.name!r} is {why}")
    try:
        bake_world(scene, world)
    except MieSkyError as exc:  # render the last good sky, and say why
        print(f"Mie Sky: bake before render failed: {exc}")
    if is_sun_animated(world):
        sun.apply_sun(scene, world, scene.frame_current, strict=False)


def _refresh_anchor_frames(scene, world) -> None:
    """Anchor frames whose files went missing, or whose sun keys moved since, are written
    again before the render (their intact, unchanged frames reused)."""
    info = anchor_frames.recorded(world)
    if info is None:
        return
    state = anchor_frames.anchor_frames_state(world)
    if state not in ("stale", "missing"):
        return
    print(f"Mie Sky: the anchor frames of world {world.name!r} are {state}: writing them again")
    try:
        anchor_frames.write_anchor_frames(scene, world, info["frames"])
    except (MieSkyError, OSError) as exc:  # the tiles still render the stale frames
        print(f"Mie Sky: could not write the anchor frames: {exc}")


@persistent
def mie_sky_save_pre(*args):
    for scene, world in _mie_worlds():
        try:
            if world.mie_sky.lut_storage == "PACKED":
                for img in world_images(world):
                    if not img.packed_file and img.filepath and img.source != "SEQUENCE":
                        img.pack()
            if preference("sun_keys_on_save") and is_sun_animated(world):
                state = sun.sun_path_state(scene, world)
                if state == "none":
                    sun.bake_sun_path(scene, world)
                elif state == "stale":
                    sun.refresh_sun_path(scene, world)
        except (MieSkyError, RuntimeError) as exc:
            print(f"Mie Sky: on save: {exc}")


@persistent
def mie_sky_load_post(*args):
    """A .blend saved before presets were stored by name: its worlds' preset index becomes
    the name it stood for."""
    for world in bpy.data.worlds:
        s = getattr(world, "mie_sky", None)
        if s is not None:
            try:
                upgrade_preset_index(s)
            except (TypeError, KeyError, RuntimeError) as exc:
                print(f"Mie Sky: world {world.name!r}: {exc}")


_HANDLERS = (
    ("load_post", mie_sky_load_post),
    ("frame_change_pre", mie_sky_frame_change),
    ("render_init", mie_sky_render_init),
    ("render_complete", mie_sky_render_done),
    ("render_cancel", mie_sky_render_done),
    ("render_pre", mie_sky_render_pre),
    ("save_pre", mie_sky_save_pre),
)


def _remove_ours(handler_list, name):
    for fn in list(handler_list):
        if getattr(fn, "__name__", None) == name and \
                getattr(fn, "__module__", "").endswith(("handlers",)) and \
                "mie_sky" in name:
            handler_list.remove(fn)


def register():
    for kind, fn in _HANDLERS:
        lst = getattr(bpy.app.handlers, kind)
        _remove_ours(lst, fn.__name__)
        lst.append(fn)


def unregister():
    for kind, fn in _HANDLERS:
        _remove_ours(getattr(bpy.app.handlers, kind), fn.__name__)
    forget_verified()
