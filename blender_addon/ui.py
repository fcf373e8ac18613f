"""The World-properties panel of Mie Sky (the only UI of the project)."""
import bpy

from mie_core.atmosphere.spec import load_preset

from . import anchor_frames, sun
from .build import bake_estimate
from .world_state import eevee_warning, is_sun_animated


class WORLD_PT_mie_sky(bpy.types.Panel):
    bl_label = "Mie Sky"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "world"

    @classmethod
    def poll(cls, context):
        return context.world is not None

    def draw_header(self, context):
        self.layout.prop(context.world.mie_sky, "enabled", text="")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = True  # keyframe dots: place and time animate
        s = context.world.mie_sky

        col = layout.column()
        row = col.row(align=True)
        row.prop(s, "preset")
        row.operator("world.mie_sky_save_preset", text="", icon="ADD")
        col.prop(s, "tier")
        col.prop(s, "particle_amount")
        for use, value in (("use_ground_albedo", "ground_albedo"),
                           ("use_inclusion_fraction", "inclusion_fraction"),
                           ("use_layer_top", "layer_top"),
                           ("use_optical_depth", "optical_depth")):
            heading = s.bl_rna.properties[use].name
            if value == "optical_depth":
                heading = optical_depth_label(s.preset)
            row = col.row(heading=heading)
            row.prop(s, use, text="")
            sub = row.row()
            sub.active = getattr(s, use)
            sub.prop(s, value, text="")

        box = layout.box()
        box.row().prop(s, "sun_source", expand=True)
        col = box.column()
        if s.sun_source == "MANUAL":
            sub = col.column(align=True)
            sub.prop(s, "sun_elevation")
            sub.prop(s, "sun_azimuth")
        else:
            col.row().prop(s, "body", expand=True)
            col.prop(s, "site")
            sub = col.column(align=True)
            sub.prop(s, "latitude")
            sub.prop(s, "longitude")
            sub.prop(s, "elevation")
            if s.body == "mars":
                col.prop(s, "mars_mode")
            if s.body == "earth" or s.mars_mode == "UTC":
                sub = col.column(align=True)
                sub.prop(s, "year")
                sub.prop(s, "month")
                sub.prop(s, "day")
                col.prop(s, "time_of_day")
                col.prop(s, "timezone")
            else:
                if s.mars_mode == "SOL":
                    col.prop(s, "mission")
                col.prop(s, "sol", text="Sol" if s.mars_mode == "SOL" else "Mars Sol Date")
                col.prop(s, "ltst")
        col.prop(s, "north_offset")
        if s.sun_status:
            box.label(text=s.sun_status, icon="ERROR" if s.sun_error else "LIGHT_SUN")

        col = layout.column()
        col.prop(s, "use_sun_lamp")
        col.prop(s, "altitude")
        col.prop(s, "use_camera_height")
        col.prop(s, "ground")
        col.prop(s, "sky_variant")
        col.prop(s, "use_aerial_perspective")
        col.prop(s, "use_scene_needs")
        if s.use_scene_needs and s.needs_report and not s.stale:
            col.label(text=s.needs_report, icon="INFO")
        if s.sun_source == "PLACE_TIME":
            col.prop(s, "use_site_elevation")
        try:
            if s.sun_source == "PLACE_TIME" and load_preset(s.preset).body != s.body:
                layout.label(text=f"The preset is for {load_preset(s.preset).body.capitalize()}, "
                             f"the place on {s.body.capitalize()}", icon="INFO")
        except Exception:
            pass

        warning = eevee_warning(context.scene, context.world) if s.bundle else ""
        if warning:
            layout.label(text=warning, icon="ERROR")
        row = layout.row()
        row.scale_y = 1.4
        row.operator("world.mie_sky_bake", icon="WORLD")
        if s.stale or not s.bundle:
            line = bake_time_line(context.scene, context.world)
            if line:
                layout.label(text=line, icon="TIME")
        if s.stale:
            layout.label(text="Settings changed: bake to update the sky", icon="ERROR")
        elif s.bundle:
            layout.label(text=f"Tables: {bpy.path.basename(s.bundle.rstrip('/'))}",
                         icon="CHECKMARK")
        if s.bundle:
            layout.operator("world.mie_sky_auto_exposure", icon="LIGHT_SUN")

        col = layout.column(heading="Animation")
        state = sun.sun_path_state(context.scene, context.world)
        row = col.row(align=True)
        row.operator("world.mie_sky_bake_sun_animation", icon="KEYFRAME")
        row.operator("world.mie_sky_clear_sun_animation", text="", icon="X")
        if state == "current":
            info = context.world[sun.SUN_PATH_PROPERTY]
            col.label(text=f"Sun keyed on frames {info['start']}–{info['end']}", icon="CHECKMARK")
        elif state == "stale":
            col.label(text="Sun keys are out of date (refreshed on save)", icon="ERROR")
        elif is_sun_animated(context.world):
            col.label(text="Time is animated: sun keys are written on save", icon="INFO")
        frames = anchor_frames.anchor_frames_state(context.world)
        if frames != "none":
            info = anchor_frames.recorded(context.world)
            text = {"current": f"Anchor frames: {len(info['frames'])}, "
                               f"{info['bytes'] / 1e6:.0f} MB",
                    "stale": "Anchor frames out of date (written again on render)",
                    "missing": "Anchor frames missing (written again on render)"}[frames]
            col.label(text=text, icon="CHECKMARK" if frames == "current" else "ERROR")

        col = layout.column()
        col.prop(s, "lut_storage")
        row = col.row(align=True)
        op = row.operator("world.mie_sky_make_portable", icon="PACKAGE")
        op.mode = s.lut_storage if s.lut_storage != "CACHE" else "PACKED"


def bake_time_line(scene, world) -> str:
    """The panel's "Bake: about N s" before Bake is pressed (:func:`.build.bake_estimate`:
    what would run, stages in the cache at 0); empty when there is nothing to bake or the
    settings cannot be baked (the bake itself then says why)."""
    try:
        estimate = bake_estimate(scene, world)
    except Exception:  # a bad setting must not break the panel; Bake reports it
        return ""
    if estimate is None:
        return ""
    total, preview = estimate
    line = f"Bake: about {_seconds(total)}"
    if preview is not None:
        line += f", preview first (about {_seconds(preview)})"
    return line


def _seconds(t: float) -> str:
    if t < 10:
        return f"{t:.1f} s"
    return f"{t:.0f} s" if t < 90 else f"{t / 60:.1f} min"


def optical_depth_label(preset: str) -> str:
    """The optical-depth knob's name in the units of the preset's body."""
    try:
        body = load_preset(preset).body
    except Exception:
        return "Optical Depth τ"
    return "Dust Optical Depth τ (880 nm)" if body == "mars" else "Aerosol Optical Depth (550 nm)"


CLASSES = (WORLD_PT_mie_sky,)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
