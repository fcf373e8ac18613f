"""Screenshot of the Mie Sky panel in a real Blender window (the README's picture).

The bpy module has no window, so this runs in a Blender program with its UI, under a
virtual X server on a machine without a display; ``tools/panel_screenshot.sh`` does it all
(a user config without the splash screen, Xvfb, Blender):

    tools/panel_screenshot.sh docs/panel.png [--bake]

It registers the add-on from this checkout, sets up a Mars sky at Perseverance's site in
Jezero crater (``--bake`` bakes it, from the scripting API, which needs the core's packages
in Blender's Python; without it the panel shows the settings before the first bake), makes
the largest area a full-window Properties editor on the World tab and saves a screenshot
of the screen (ImageMagick's ``import`` where it exists: Blender's own screenshot reads back
black from Mesa's software OpenGL under Xvfb). Tested with Debian's Blender 4.3.2.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import bpy

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
ARGS = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
OUT = Path(ARGS[0] if ARGS else ROOT / "docs" / "panel.png").resolve()
BAKE = "--bake" in ARGS
STAY = "--stay" in ARGS  # leave Blender open (to take an X screenshot from outside)


def setup():
    import blender_addon
    from blender_addon import api

    blender_addon.register()
    scene = bpy.context.scene
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    s = world.mie_sky
    if BAKE:
        api.setup_sky(scene, "mars-dust", "preview", site="Perseverance", sol=100,
                      ltst_hours=16.5)
    else:  # the panel as a user leaves it before pressing Bake
        s.enabled = True
        s.preset = "mars-dust"
        s.sun_source = "PLACE_TIME"
        s.body = "mars"
        s.site = "Perseverance"
        s.ltst = 16.5


def _area():
    window = bpy.context.window_manager.windows[0]
    return window, max(window.screen.areas, key=lambda a: a.width * a.height)


def to_properties():
    _area()[1].type = "PROPERTIES"  # its tabs exist once it has been drawn
    bpy.app.timers.register(to_world_tab, first_interval=1.0)


def to_world_tab():
    window, area = _area()
    area.spaces.active.context = "WORLD"
    with bpy.context.temp_override(window=window, area=area):
        bpy.ops.screen.screen_full_area()  # the editor fills the window
    window.cursor_warp(4, 4)  # the pointer away from the panel: no tooltip in the picture
    bpy.app.timers.register(shoot, first_interval=1.5)


def shoot():
    OUT.parent.mkdir(parents=True, exist_ok=True)
    if shutil.which("import"):
        subprocess.run(["import", "-window", "root", str(OUT)], check=True)
    else:
        window, area = _area()
        with bpy.context.temp_override(window=window, area=area):
            bpy.ops.screen.screenshot_area(filepath=str(OUT))
    print(f"wrote {OUT}")
    if not STAY:
        bpy.ops.wm.quit_blender()


setup()
bpy.app.timers.register(to_properties, first_interval=2.0)
