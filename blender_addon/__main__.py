"""``python -m blender_addon render``: bake a preset and render the sky with Cycles CPU.

The main job of the README: with no arguments it bakes the default preset (cached) and
writes ``mie_sky.png``, an equirectangular panorama from 10° below the horizon to the zenith
(north, where the sun is by default, in the middle).
"""
from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    from mie_core.atmosphere.settings import TIERS
    from mie_core.atmosphere.spec import DEFAULT_PRESET

    from mie_core.cli import OneLineParser  # argparse errors as one line, status 2

    p = OneLineParser(prog="python -m blender_addon",
                                description="Mie Sky in Blender: bake and render skies.")
    sub = p.add_subparsers(dest="command", metavar="SUBCOMMAND", title="subcommands")
    r = sub.add_parser("render", help="bake a preset and render a sky image with Cycles CPU")
    r.add_argument("--preset", default=DEFAULT_PRESET, help=f"preset (default {DEFAULT_PRESET})")
    r.add_argument("--tier", default="preview", choices=list(TIERS),
                   help="bake quality tier (default preview)")
    r.add_argument("--sun-elevation", type=float, default=20.0,
                   help="sun elevation above the horizon in degrees (default 20)")
    r.add_argument("--sun-azimuth", type=float, default=0.0,
                   help="sun azimuth from north, clockwise, in degrees (default 0: "
                        "the sun is in the middle of the panorama)")
    r.add_argument("--optical-depth", type=float, default=None, metavar="TAU",
                   help="vertical optical depth of the preset's dust or aerosol: at 880 nm on "
                        "Mars (as Pancam/Mastcam report it), at 550 nm on Earth (AOD)")
    r.add_argument("--altitude", type=float, default=0.0, help="observer altitude in m")
    r.add_argument("--resolution", default="720x200", help="WIDTHxHEIGHT (default 720x200)")
    r.add_argument("--below-horizon", type=float, default=10.0,
                   help="degrees below the horizon the panorama shows (default 10; 90 = full sphere)")
    r.add_argument("--samples", type=int, default=16, help="Cycles samples (default 16)")
    r.add_argument("--exposure", default="auto",
                   help="film exposure in EV, or 'auto' (default): the sky's mean luminance "
                        "to 0.3, but no brighter than keeps the glow around the sun in colour")
    r.add_argument("--view-transform", default="auto",
                   help="Blender view transform, or 'auto' (default): Khronos PBR Neutral, "
                        "which keeps the hue of highlights such as the Martian blue aureole "
                        "(AgX where a Blender lacks it); Standard clips them to white")
    r.add_argument("--look", default="None", help="view transform look (default None)")
    r.add_argument("--camera", default="panorama", choices=["panorama", "fisheye"],
                   help="panorama (default: equirectangular, the sun in the middle) or "
                        "fisheye (equidistant, the whole dome looking up, as the paper's Fig. 13)")
    r.add_argument("--tonemap", default="view", choices=["view", "paper"],
                   help="view (default: Blender's view transform) or paper (the paper's: "
                        "linear RGB x 2^exposure, then gamma 1/2.2; writes a .png)")
    r.add_argument("--shader", default="sky_view", choices=["sky_view", "nodes", "osl"],
                   help="world shader (default sky_view: the sky pre-sliced at the observer's "
                        "altitude; nodes: the full 4D tables, any altitude; osl: Cycles CPU)")
    r.add_argument("--output", "-o", default="mie_sky.png", help="output .png or .exr")
    return p


def _parse_resolution(text: str):
    from mie_core.errors import MieSkyError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise MieSkyError(f"--resolution {text!r}: expected WIDTHxHEIGHT, e.g. 512x256") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise MieSkyError(f"--resolution {text!r}: width and height from 1 to 16384")
    return w, h


def _check_args(args):
    """Every option checked before the bake (none is found bad after minutes of work)."""
    import math
    from pathlib import Path

    from mie_core.errors import MieSkyError

    for name, value, lo, hi in (("--sun-elevation", args.sun_elevation, -90.0, 90.0),
                                ("--sun-azimuth", args.sun_azimuth, -360.0, 360.0),
                                ("--altitude", args.altitude, 0.0, 1e9),
                                ("--below-horizon", args.below_horizon, 0.0, 90.0)):
        if not (math.isfinite(value) and lo <= value <= hi):
            raise MieSkyError(f"{name} {value:g}: allowed {lo:g} to {hi:g}")
    if not 1 <= args.samples <= 1_000_000:
        raise MieSkyError(f"--samples {args.samples}: allowed 1 to 1000000")
    exposure = None
    if args.exposure != "auto":
        try:
            exposure = float(args.exposure)
        except ValueError:
            raise MieSkyError(f"--exposure {args.exposure!r}: a number of EV or 'auto'") from None
        if not (math.isfinite(exposure) and -32.0 <= exposure <= 32.0):
            raise MieSkyError(f"--exposure {args.exposure!r}: allowed -32 to 32 EV or 'auto'")
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".exr"):
        raise MieSkyError(f"--output {args.output!r}: the file name must end in .png or .exr")
    if out.is_dir():
        raise MieSkyError(f"--output {args.output!r} is a folder: give a .png or .exr file")
    for parent in out.resolve().parents:
        if parent.exists():
            if not parent.is_dir():
                raise MieSkyError(f"--output {args.output!r}: {str(parent)!r} is not a folder")
            import os

            if not os.access(parent, os.W_OK):
                raise MieSkyError(f"--output {args.output!r}: {str(parent)!r} is not writable")
            break
    return exposure


_PROGRESS = [False]  # a progress line is open on stderr


def _end_progress():
    if _PROGRESS[0]:
        print(file=sys.stderr)
        _PROGRESS[0] = False


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if args.command != "render":
        build_parser().print_help()
        return 2
    from mie_core.errors import MieSkyError

    try:
        width, height = _parse_resolution(args.resolution)
        exposure = _check_args(args)
        import bpy

        from blender_addon import api

        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        # Cycles before the world is built: the empty scene's EEVEE would get the atlas world
        # (shader_nodes.world.needs_atlas), rebuilt for Cycles at render time.
        scene.render.engine = "CYCLES"

        def progress(stage, fraction):
            _PROGRESS[0] = True
            print(f"\rbaking {stage:<20s} {fraction * 100:5.1f} %", end="", file=sys.stderr,
                  flush=True)

        world = api.setup_sky(scene, args.preset, args.tier, args.sun_elevation,
                              args.sun_azimuth, args.altitude, progress, variant=args.shader,
                              fixed_sun=True,  # one still: tables for its sun only
                              overrides=None if args.optical_depth is None
                              else {"optical_depth": args.optical_depth})
        _end_progress()  # a later error gets a line of its own
        if args.camera == "fisheye":
            api.add_fisheye_camera(scene)
        else:
            api.add_panorama_camera(scene, latitude_min_deg=-args.below_horizon)
        api.configure_cycles(scene, width, height, args.samples)
        if exposure is None:
            exposure = api.auto_exposure(  # the paper's constant: the sky's mean only
                world, args.sun_elevation, args.sun_azimuth, args.altitude,
                aureole_key=None if args.tonemap == "paper" else api.AUREOLE_KEY)
        scene.view_settings.exposure = exposure
        view_transform = args.view_transform
        if view_transform == "auto":
            view_transform = api.default_view_transform(scene)
        try:
            scene.view_settings.view_transform = view_transform
            scene.view_settings.look = args.look
        except TypeError as exc:  # Blender's message lists the allowed names
            raise MieSkyError(f"--view-transform/--look: {exc}") from None
        if args.tonemap == "paper":
            path = api.render_paper_tonemapped(scene, args.output, exposure)
        else:
            path = api.render_still(scene, args.output)
    except MieSkyError as exc:
        _end_progress()
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:
        from mie_core.cli import os_error_line

        _end_progress()
        print(f"error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    mapping = ("the paper's tone mapping" if args.tonemap == "paper" else
               f"view transform {scene.view_settings.view_transform}")
    print(f"wrote {path} (exposure {exposure:+.2f} EV, {mapping})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
