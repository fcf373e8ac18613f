"""Application handlers and preferences of Mie Sky.

- frame change: keyframed place/time moves the sun (no re-bake);
- render start: a Mie Sky world whose tables are stale or missing is baked first
  (preference "Bake Before Render"); a still whose sun has moved since its sky view was
  built gets it rebuilt for the new sun (the fast one-lookup sky; no re-bake);
- save: packed tables stay packed after a re-bake, and the plain sun keyframes are
  refreshed when the timing keys changed (preference "Sun Keyframes on Save"), so the saved
  .blend animates without the add-on.

Handlers are registered once and removed by name on unregister (also after a reload of the
module), so unregister/register cycles leak nothing.
"""
import bpy
from bpy.app.handlers import persistent
from bpy.props import BoolProperty

from mie_core.errors import MieSkyError

from . import animation

_PACKAGE = __package__ or "blender_addon"
_VERIFIED: dict = {}
_METADATA: dict = {}  # bundle metadata.json by (path, mtime)


class MieSkyPreferences(bpy.types.AddonPreferences):
    bl_idname = _PACKAGE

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


def preference(name: str) -> bool:
    """A preference of the add-on; its default when the add-on was registered directly
    (``blender_addon.register()``) rather than enabled in the preferences."""
    addon = bpy.context.preferences.addons.get(_PACKAGE)
    if addon is not None and addon.preferences is not None:
        return bool(getattr(addon.preferences, name))
    return bool(MieSkyPreferences.__annotations__[name].keywords["default"])


def _bundle_ok(path: str) -> bool:
    """Whether a bundle folder verifies (cached per metadata file's mtime)."""
    from pathlib import Path

    from mie_core.lut.bundle import verify_bundle
    from mie_core.errors import BundleError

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


def _sky_view_ok(file) -> bool:
    """Whether a sky-view image matches its recorded hash (cached per size and mtime)."""
    from mie_core.runtime.sky_view import verify_sky_view_file

    try:
        st = file.stat()
    except OSError:
        return False
    key = (str(file), st.st_size, st.st_mtime_ns)
    if key not in _VERIFIED:
        _VERIFIED[key] = verify_sky_view_file(file)
    return _VERIFIED[key]


def needs_bake(world) -> bool:
    """Whether a Mie Sky world's sky is stale, missing, or built on missing/corrupt tables."""
    from pathlib import Path

    from .api import world_images

    s = world.mie_sky
    if not s.enabled:
        return False
    if s.stale or world.node_tree is None or animation.SUN_NODE not in world.node_tree.nodes:
        return True
    if s.use_camera_height:  # the sky is built for one observer height: has the camera moved?
        from .api import camera_height, request_from_world, sky_group

        scene = next((sc for sc in bpy.data.scenes if sc.world == world), None)
        group = sky_group(world)
        if scene is not None and group is not None:
            import dataclasses

            req = dataclasses.replace(request_from_world(world), camera_height_m=camera_height(scene))
            if abs(req.observer_altitude() - group["mie_sky_altitude"]) > 0.5:
                return True
    if not sun_covered(world):
        return True
    images = world_images(world)
    if not images:
        return True
    for img in images:
        if img.packed_file:
            continue
        file = Path(bpy.path.abspath(img.filepath))
        if not file.is_file():
            return True
        if not _bundle_ok(str(file.parent)):
            return True
        if file.name.startswith("skyview-") and not _sky_view_ok(file):
            return True
    return False


def sun_covered(world) -> bool:
    """Whether the world's bundle holds the light of its sun, now and over the frame range
    where the sun is keyframed (a bake narrowed to a high sun does not hold twilight)."""
    import json
    from pathlib import Path

    from .scene_needs import covers_sun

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
    scene = next((sc for sc in bpy.data.scenes if sc.world == world), None)
    try:
        elevations = [animation.sun_at(world, strict=False)[1]]
    except MieSkyError:
        return True  # a bad place or time is reported where the sun is set
    if scene is not None:
        elevations += animation.sun_elevations(scene, world, max_samples=100)
    return covers_sun(meta, elevations)


#: Images a world shader can sample in EEVEE Next before Blender 4.5 (measured on 4.2.0:
#: with a fifth, shader validation fails on overlapping samplers and the world renders
#: black; 4.5.3 renders 8 and more).
EEVEE_WORLD_IMAGES = 4


def eevee_warning(scene, world) -> str:
    """Why this world will render black in the scene's EEVEE, or "" when it will not."""
    from .api import world_images

    if not scene.render.engine.startswith("BLENDER_EEVEE") or bpy.app.version >= (4, 5, 0):
        return ""
    n = len(world_images(world))
    if n <= EEVEE_WORLD_IMAGES:
        return ""
    return (f"EEVEE in Blender {bpy.app.version_string} samples at most {EEVEE_WORLD_IMAGES} "
            f"images in a world and this sky uses {n}: it renders black. Render with Cycles, "
            "or use Blender 4.5 LTS or later")


def needs_reanchor(world) -> bool:
    """Whether a sky-view world would render faster rebuilt: its sun has moved away from
    the sun its anchor images were made for and does not move during the shot (no
    keyframes), so one rebuild (a second or two, no re-bake) brings the one-lookup sky
    back (:mod:`mie_core.runtime.sky_view`)."""
    import numpy as np

    from mie_core.runtime.sky_view import AT_ANCHOR

    from .api import sky_group

    tree = world.node_tree
    group = sky_group(world, "mie_sky_anchor")
    sun = tree.nodes.get(animation.SUN_NODE) if tree is not None else None
    if group is None or sun is None or animation.is_sun_animated(world) \
            or any(fc.data_path.startswith(f'nodes["{animation.SUN_NODE}"]')
                   for fc in animation.fcurves(tree)):
        return False
    current = np.array([sun.inputs[i].default_value for i in range(3)])
    if float(np.linalg.norm(current - np.array(group["mie_sky_anchor"]))) < AT_ANCHOR:
        return False
    from .api import request_from_world

    try:  # rebuild only when the panel's sun is the one shown (not one set by a script)
        panel = request_from_world(world).sun()[0]
    except MieSkyError:
        return False
    return float(np.linalg.norm(current - np.asarray(panel))) < 1e-4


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
    if animation.is_sun_animated(world):
        d = animation.apply_sun(scene, world, scene.frame_current + scene.frame_subframe,
                                strict=False)
        # Rendering an animation (not scrubbing the timeline): each frame's own anchor.
        if d is not None and _RENDERING[0] and world.mie_sky.lut_storage == "CACHE" \
                and preference("reanchor_animation"):
            from . import api

            try:
                api.reanchor_sky_view(world, d)
            except (MieSkyError, OSError, KeyError) as exc:  # the tiles still render it
                print(f"Mie Sky: could not re-anchor the sky view for frame "
                      f"{scene.frame_current}: {exc}")


@persistent
def mie_sky_render_pre(scene, *args):
    world = scene.world
    if world is None or getattr(world, "mie_sky", None) is None:
        return
    warning = eevee_warning(scene, world)
    if warning:
        print(f"Mie Sky: {warning}")
    if not preference("bake_before_render"):
        return
    stale = needs_bake(world)
    if not stale and not needs_reanchor(world):
        return
    from .api import bake_world

    print(f"Mie Sky: the sky of world {world.name!r} is "
          + ("stale or missing: baking before the render" if stale else
             "built for another sun: rebuilding its sky view for this one (no re-bake)"))
    try:
        bake_world(scene, world)
    except MieSkyError as exc:  # render the last good sky, and say why
        print(f"Mie Sky: bake before render failed: {exc}")
    if animation.is_sun_animated(world):
        animation.apply_sun(scene, world, scene.frame_current, strict=False)


@persistent
def mie_sky_save_pre(*args):
    for scene, world in _mie_worlds():
        try:
            if world.mie_sky.lut_storage == "PACKED":
                from .api import world_images

                for img in world_images(world):
                    if not img.packed_file and img.filepath:
                        img.pack()
            if preference("sun_keys_on_save") and animation.is_sun_animated(world):
                state = animation.sun_path_state(scene, world)
                if state == "none":
                    animation.bake_sun_path(scene, world)
                elif state == "stale":
                    animation.refresh_sun_path(scene, world)
        except (MieSkyError, RuntimeError) as exc:
            print(f"Mie Sky: on save: {exc}")


_HANDLERS = (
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
    bpy.utils.register_class(MieSkyPreferences)
    for kind, fn in _HANDLERS:
        lst = getattr(bpy.app.handlers, kind)
        _remove_ours(lst, fn.__name__)
        lst.append(fn)


def unregister():
    for kind, fn in _HANDLERS:
        _remove_ours(getattr(bpy.app.handlers, kind), fn.__name__)
    bpy.utils.unregister_class(MieSkyPreferences)
    _VERIFIED.clear()
