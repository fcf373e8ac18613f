"""How far EEVEE renders the worlds it gets (the atlas worlds before Blender 4.5, the normal
ones from 4.5) from the normal worlds in Cycles CPU, in background mode.

A 90° camera 20° up, one sample per pixel at the pixel centre (filter 0.01) in both
engines, so that both look along the same directions; relative difference per pixel away
from the sun (10°) and the horizon (6°). From 4.5 the atlas world's figure is printed too.

    python benchmarks/bench_eevee.py [--resolution 96x48] [--tier preview]
    .venv-bpy42/bin/python benchmarks/bench_eevee.py     # Blender 4.2 (tools/test_bpy42.sh)
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="96x48")
    ap.add_argument("--tier", default="preview")
    args = ap.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    os.environ.setdefault("MIE_SKY_CACHE", tempfile.mkdtemp(prefix="bench_eevee_"))
    import bpy

    from blender_addon.api import configure_cycles, ensure_bundle, sun_direction
    from render_helpers import pixel_directions, render_exr
    from shader_nodes import build_world
    from shader_nodes.sky_view import build_sky_view_world
    from shader_nodes.world import needs_atlas

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Blender {bpy.app.version_string}, "
          f"EEVEE (background) vs Cycles CPU, {width}x{height}, {args.tier} tier")
    tmp = Path(tempfile.mkdtemp(prefix="bench_eevee_out_"))
    engines = {e.identifier for e in bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items}
    eevee = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in engines else "BLENDER_EEVEE"
    print("\n| preset | world | sun ° | EEVEE world | EEVEE vs Cycles: mean / max % |")
    print("|---|---|---|---|---|")
    for preset in ("earth-clear", "mars-dust"):
        bundle = ensure_bundle(preset, args.tier)
        for name, build in (("sky view", build_sky_view_world), ("nodes", build_world)):
            for elevation in (30.0, 5.0):
                bpy.ops.wm.read_homefile(use_empty=True)
                scene = bpy.context.scene
                cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
                cam.data.angle = math.radians(90)
                scene.collection.objects.link(cam)
                scene.camera = cam
                cam.rotation_euler = (math.radians(110), 0.0, math.radians(150))
                configure_cycles(scene, width, height, 4)
                scene.cycles.filter_width = 0.01
                sun = sun_direction(elevation, 180.0)
                dirs = pixel_directions(bpy, scene, tmp)
                scene.world = build(bundle, altitude=200.0, sun_direction=sun)
                cycles = render_exr(bpy, scene, tmp / "cycles.exr")
                scene.render.engine = eevee
                scene.eevee.taa_render_samples = 1
                scene.render.filter_size = 0.01
                keep = np.abs(dirs[..., 2]) > math.sin(math.radians(6))
                keep &= dirs @ sun < math.cos(math.radians(10))
                kinds = [True] if needs_atlas(eevee) else [False, True]
                for atlas in kinds:
                    scene.world = build(bundle, altitude=200.0, sun_direction=sun, atlas=atlas)
                    rgb = render_exr(bpy, scene, tmp / "eevee.exr")
                    rel = np.abs(rgb - cycles)[keep] / cycles[keep]
                    print(f"| {preset} | {name} | {elevation:g} | {'atlas' if atlas else 'normal'} "
                          f"| {100 * rel.mean():.2f} / {100 * rel.max():.2f} |")


if __name__ == "__main__":
    main()
