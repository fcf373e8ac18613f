"""Operators of Mie Sky, with stable names for scripts:

- ``bpy.ops.world.mie_sky_bake``: bake (cached) and build the world from ``world.mie_sky``;
  in the UI a background thread with progress in the status bar that shows the preview
  tier first and then the chosen tier (:class:`BakeJob`; Esc cancels, what the world shows
  stays), synchronous in background mode and from the bpy module;
- ``bpy.ops.world.mie_sky_bake_sun_animation``: write the sun's path over the frame range as
  plain keyframes (so a .blend animates without the add-on), and the sky view's anchor
  images for each keyed frame (so it renders as fast as a still there too);
- ``bpy.ops.world.mie_sky_clear_sun_animation``: remove those keyframes and anchor frames;
- ``bpy.ops.world.mie_sky_make_portable``: pack the tables or copy them next to the .blend;
- ``bpy.ops.world.mie_sky_save_preset``: save the preset with its knobs as a user preset;
- ``bpy.ops.world.mie_sky_auto_exposure``: the scene's exposure and view transform for this
  sky, as the ``render`` command picks them (the glow around the sun kept in colour).
"""
import functools
import threading

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from mie_core.atmosphere.bake import BakeCancelled
from mie_core.errors import BundleError, MieSkyError

from .anchor_frames import recorded as anchor_frames_of
from .build import (PREVIEW_TIER, bake_plan, bake_sun_animation, bake_world,
                    clear_sun_animation, save_preset)
from .cache import bake_locked
from .portable import make_portable
from .render import auto_exposure, default_view_transform
from .world_state import observer_altitude, sun_at


def _reports_errors(method):
    """An operator's ``execute`` or ``invoke`` that reports a :class:`MieSkyError` (one
    line, in the status bar and the info log) and cancels instead of raising it. (Blender
    checks the number of arguments of these methods: the wrapper keeps it.)"""
    def call(self, *args):
        try:
            return method(self, *args)
        except MieSkyError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}

    if method.__code__.co_argcount == 3:  # invoke(self, context, event)
        @functools.wraps(method)
        def wrapper(self, context, event):
            return call(self, context, event)
    else:  # execute(self, context)
        @functools.wraps(method)
        def wrapper(self, context):
            return call(self, context)
    return wrapper


def _world(context):
    scene = context.scene
    if scene.world is None:
        scene.world = bpy.data.worlds.new("Mie Sky")
    return scene.world


class BakeJob:
    """The panel's bake: the tables of ``world.mie_sky`` baked in a background thread
    (numpy only, no bpy there), the world built on the main thread by :meth:`step`.

    With ``preview_first`` and a tier other than the preview's, the preview tier is baked
    first and the world built from it as soon as it is ready (:meth:`step`), then rebuilt
    from the asked-for tier when that is done (:meth:`finish`). A cancel or a failure of
    the second bake keeps what the world shows (the preview, or the previous sky), marked
    stale; the stage cache keeps every finished stage for the next try.

    Attributes
    ----------
    built : list of str
        The bundles the world was built from, in order (the preview's, then the tier's).
    state : dict
        ``phase`` ("preview" or the tier), ``stage``, ``fraction``, ``error``, ``done``.
    """

    def __init__(self, scene, world, preview_first: bool = True):
        self.scene, self.world = scene, world
        self.tier = world.mie_sky.tier
        self.jobs = bake_plan(scene, world, preview_first, verify=True)
        self.built: list[str] = []
        self._cancel = threading.Event()
        self._thread = None
        self._preview_ready = False
        self.state = {"phase": self.tier, "stage": "starting", "fraction": 0.0,
                      "error": None, "done": False}

    @property
    def needs_baking(self) -> bool:
        """Whether there is anything to bake (else build at once)."""
        return bool(self.jobs)

    def start(self) -> None:
        """Bake in a background thread."""
        def progress(stage, fraction):
            if self._cancel.is_set():
                raise BakeCancelled()
            self.state.update(stage=stage, fraction=fraction)

        def work():
            try:
                for tier, settings, path, spec in self.jobs:
                    self.state["phase"] = tier
                    bake_locked(spec, settings, path, progress)
                    if tier != self.tier:
                        self._preview_ready = True
            except BakeCancelled:
                self.state["error"] = "cancelled"
            except Exception as exc:  # reported on the main thread
                self.state["error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            finally:
                self.state["done"] = True

        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()

    def cancel(self) -> None:
        """Ask the bake to stop at its next progress report."""
        self._cancel.set()

    def step(self) -> bool:
        """On the main thread: build the preview once it is baked; whether the bake is done."""
        if self._preview_ready and not self.built:
            self._preview_ready = False
            try:
                bake_world(self.scene, self.world, bake_tier=PREVIEW_TIER)
                self.built.append(self.world.mie_sky.bundle)
            except MieSkyError as exc:  # the finer tables may still come: say so, go on
                print(f"Mie Sky: the preview could not be shown: {exc}")
        return self.state["done"]

    def finish(self) -> str:
        """After :meth:`step` said done: build the world from the tier's tables.

        Returns
        -------
        str
            ``"finished"``, ``"cancelled"`` or the error's line.
        """
        self.step()  # a preview that finished with the last timer tick still shows first
        if self.state["error"]:
            return self.state["error"]
        bake_world(self.scene, self.world)
        self.built.append(self.world.mie_sky.bundle)
        return "finished"


class WORLD_OT_mie_sky_bake(bpy.types.Operator):
    """Bake the atmosphere's tables (cached) and build the Mie Sky world"""

    bl_idname = "world.mie_sky_bake"
    bl_label = "Bake Mie Sky"
    bl_options = {"REGISTER", "UNDO"}

    preview_first: BoolProperty(
        name="Preview First", description="In the panel, bake and show the preview tier "
        "first (a few seconds), then replace it with the chosen tier when that is done",
        default=True)

    _timer = None
    _job = None

    @_reports_errors
    def execute(self, context):
        # Synchronous path: background mode, the bpy module, scripts.
        world = _world(context)
        bake_world(context.scene, world)
        self.report({"INFO"}, f"Mie Sky: baked {world.mie_sky.preset} ({world.mie_sky.tier})")
        return {"FINISHED"}

    @_reports_errors
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._job = BakeJob(context.scene, _world(context), self.preview_first)
        if not self._job.needs_baking:
            return self.execute(context)  # cached: nothing to bake
        self._job.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        st = job.state
        wm = context.window_manager
        wm.progress_update(int(100 * st["fraction"]))
        phase = "preview" if st["phase"] != job.tier else st["phase"]
        shown = " (preview shown)" if job.built else ""
        context.workspace.status_text_set(
            f"Mie Sky: baking {phase}: {st['stage']} {100 * st['fraction']:.0f} %{shown} "
            "(Esc to cancel)")
        if not job.step():
            return {"PASS_THROUGH"}
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        try:
            result = job.finish()
        except MieSkyError as exc:
            result = str(exc)
        # The world changed if the preview was built: FINISHED makes that an undo step.
        changed = {"FINISHED"} if job.built else {"CANCELLED"}
        kept = "the preview is kept" if job.built else "the previous sky is kept"
        if result == "cancelled":
            self.report({"WARNING"}, f"Mie Sky: bake cancelled; {kept}")
            return changed
        if result != "finished":
            self.report({"ERROR"}, f"Mie Sky: bake failed: {result}; {kept}")
            return changed
        s = job.world.mie_sky
        self.report({"INFO"}, f"Mie Sky: baked {s.preset} ({s.tier})")
        return {"FINISHED"}


class WORLD_OT_mie_sky_bake_sun_animation(bpy.types.Operator):
    """Write the sun's path over the frame range as plain keyframes on the world's sun node
    and the Sun lamp, so the .blend animates on a machine without the add-on"""

    bl_idname = "world.mie_sky_bake_sun_animation"
    bl_label = "Bake Sun Animation"
    bl_options = {"REGISTER", "UNDO"}

    frame_start: IntProperty(name="Start", description="First frame (default: the scene's)",
                             default=-1)
    frame_end: IntProperty(name="End", description="Last frame (default: the scene's)",
                           default=-1)
    step: IntProperty(name="Step", description="Frames between keys (linear in between)",
                      default=1, min=1)
    anchor_images: BoolProperty(
        name="Anchor Frames", default=True,
        description="Also write the sky view's anchor images for every keyed frame (image "
        "sequences, about 2-3 MB a frame, not in a packed .blend), so each keyed frame "
        "renders as fast as a still on machines without the add-on")

    @_reports_errors
    def execute(self, context):
        scene = context.scene
        start = self.frame_start if self.frame_start >= 0 else scene.frame_start
        end = self.frame_end if self.frame_end >= 0 else scene.frame_end
        wm = context.window_manager
        wm.progress_begin(0, 1)
        try:
            n = bake_sun_animation(scene, start, end, self.step, self.anchor_images,
                                   progress=lambda done, total: wm.progress_update(done / total))
        finally:
            wm.progress_end()
        text = f"Mie Sky: sun keyed on {n} frames ({start}–{end})"
        info = anchor_frames_of(scene.world) if self.anchor_images else None
        if info is not None:
            text += f", anchor frames {info['bytes'] / 1e6:.0f} MB"
        self.report({"INFO"}, text)
        return {"FINISHED"}


class WORLD_OT_mie_sky_clear_sun_animation(bpy.types.Operator):
    """Remove the plain sun keyframes and the anchor frames written by Bake Sun Animation"""

    bl_idname = "world.mie_sky_clear_sun_animation"
    bl_label = "Clear Sun Animation"
    bl_options = {"REGISTER", "UNDO"}

    @_reports_errors
    def execute(self, context):
        if context.scene.world is None:
            return {"CANCELLED"}
        clear_sun_animation(context.scene)
        return {"FINISHED"}


class WORLD_OT_mie_sky_make_portable(bpy.types.Operator):
    """Make the sky's tables travel with the .blend (packed, or next to it), so it renders
    the same on a machine without the add-on or its cache"""

    bl_idname = "world.mie_sky_make_portable"
    bl_label = "Make Portable"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(
        name="Mode", items=[("PACKED", "Pack into .blend", "Pack the EXR tables into the .blend"),
                            ("BLEND_DIR", "Next to .blend", "Copy the tables into mie_sky_luts/ "
                             "beside the saved .blend (//-relative paths)"),
                            ("CACHE", "Use Cache", "Unpack: use the cache files on this machine")],
        default="PACKED")

    @_reports_errors
    def execute(self, context):
        world = context.scene.world
        if world is None:
            raise MieSkyError("the scene has no world")
        images = make_portable(world, self.mode)
        self.report({"INFO"}, f"Mie Sky: {len(images)} tables {self.mode.lower()}")
        return {"FINISHED"}


class WORLD_OT_mie_sky_save_preset(bpy.types.Operator):
    """Save this preset with its knobs (amounts, albedo, hematite, fog height) as your own
    preset: a small TOML data file in the add-on's user folder, listed with the others"""

    bl_idname = "world.mie_sky_save_preset"
    bl_label = "Save as Preset"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", description="Lower-case letters, digits, '-' and '_', "
                         "starting with a letter", default="my-sky")
    description: StringProperty(name="Description", description="Shown as the preset's "
                                "tooltip (empty: the base preset's, marked custom)")
    overwrite: BoolProperty(name="Overwrite", description="Replace a user preset of this name",
                            default=False)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    @_reports_errors
    def execute(self, context):
        path = save_preset(_world(context), self.name, self.description, self.overwrite)
        self.report({"INFO"}, f"Mie Sky: saved preset {self.name!r} to {path}")
        return {"FINISHED"}


class WORLD_OT_mie_sky_auto_exposure(bpy.types.Operator):
    """Set the scene's film exposure from the baked sky (its mean luminance, but no brighter
    than keeps the glow around the sun in colour) and a view transform that keeps the hue of
    highlights (Khronos PBR Neutral)"""

    bl_idname = "world.mie_sky_auto_exposure"
    bl_label = "Auto Exposure"
    bl_options = {"REGISTER", "UNDO"}

    @_reports_errors
    def execute(self, context):
        scene, world = context.scene, context.scene.world
        if world is None or not world.get("mie_sky_bundle"):
            raise MieSkyError("bake the sky first: auto exposure reads its tables")
        _, elev, az, _ = sun_at(world, strict=False)
        try:
            ev = auto_exposure(world, elev, az, observer_altitude(world, scene))
        except BundleError as exc:
            raise MieSkyError(f"the sky's tables cannot be read ({exc}): bake again") from None
        scene.view_settings.view_transform = default_view_transform(scene)
        scene.view_settings.look = "None"
        scene.view_settings.exposure = ev
        self.report({"INFO"}, f"Mie Sky: exposure {ev:+.2f} EV, view transform "
                              f"{scene.view_settings.view_transform}")
        return {"FINISHED"}


CLASSES = (WORLD_OT_mie_sky_bake, WORLD_OT_mie_sky_auto_exposure, WORLD_OT_mie_sky_bake_sun_animation,
           WORLD_OT_mie_sky_clear_sun_animation, WORLD_OT_mie_sky_make_portable,
           WORLD_OT_mie_sky_save_preset)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
