"""Rendering helpers of the scripting API: an exposure from the sky model, a panorama
camera, Cycles settings for comparable renders, and a still written atomically."""
from __future__ import annotations

import math
import os
from pathlib import Path

import bpy
import numpy as np

from mie_core.errors import MieSkyError
from mie_core.lut.bundle import load_bundle
from mie_core.runtime.evaluate import direction_from_angles, sky_rgb

from .build import sun_direction
from .world_state import expect_id


def auto_exposure(world, sun_elevation_deg: float, sun_azimuth_deg: float,
                  altitude_m: float = 0.0, key: float = 0.3) -> float:
    """A film exposure [EV] that maps the mean sky luminance of the upper hemisphere to
    ``key`` (computed with the numpy evaluator, so it needs no render)."""
    bundle = load_bundle(Path(world["mie_sky_bundle"]))
    zen, az = np.meshgrid(np.radians(np.linspace(2.0, 88.0, 12)),
                          np.radians(np.arange(0.0, 360.0, 30.0)), indexing="ij")
    dirs = direction_from_angles(zen, az)
    rgb = sky_rgb(bundle, dirs, sun_direction(sun_elevation_deg, sun_azimuth_deg), altitude_m)
    y = float(np.mean(rgb @ np.array([0.2126, 0.7152, 0.0722])))
    if not y > 0:
        return 0.0
    return float(np.clip(math.log2(key / y), -20.0, 20.0))


def add_panorama_camera(scene, name: str = "Mie Sky Panorama", latitude_min_deg: float = -90.0):
    """An equirectangular camera at the origin looking north (image centre) with the zenith
    at the image top, covering elevations from ``latitude_min_deg`` to 90°."""
    data = bpy.data.cameras.new(name)
    data.type = "PANO"
    data.panorama_type = "EQUIRECTANGULAR"
    data.latitude_min = math.radians(latitude_min_deg)
    data.latitude_max = math.pi / 2
    cam = bpy.data.objects.new(name, data)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def configure_cycles(scene, width: int = 512, height: int = 256, samples: int = 16) -> None:
    """Cycles on the CPU at a given resolution and sample count (no denoising, so renders
    are deterministic and comparable)."""
    if width < 1 or height < 1 or samples < 1:
        raise MieSkyError(f"resolution {width}x{height} and samples {samples} must be >= 1")
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100


def render_still(scene, path: str | Path) -> Path:
    """Render the scene's camera to ``path`` (format from the suffix: .png or .exr)."""
    expect_id(scene, "Scene", "render_still")
    if not isinstance(path, (str, Path)) or not str(path):
        raise MieSkyError(f"render_still: path must be a file name, got {path!r}")
    path = Path(path).resolve()
    if path.is_dir():
        raise MieSkyError(f"output {str(path)!r} is a folder: give a file name ending in .png "
                          "or .exr")
    settings = scene.render.image_settings
    if path.suffix.lower() == ".exr":
        settings.file_format = "OPEN_EXR"
        settings.color_depth = "32"
    elif path.suffix.lower() == ".png":
        settings.file_format = "PNG"
        settings.color_mode = "RGB"
        settings.color_depth = "8"
    else:
        raise MieSkyError(f"output {str(path)!r}: the file name must end in .png or .exr")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MieSkyError(f"output {str(path)!r}: cannot create its folder: "
                          f"{exc.strerror or exc}") from None
    if not os.access(path.parent, os.W_OK):
        raise MieSkyError(f"output {str(path)!r}: its folder is not writable")
    # Render to a temporary name and rename, so a failed render never leaves a half file.
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    scene.render.filepath = str(tmp)
    try:
        try:
            bpy.ops.render.render(write_still=True, scene=scene.name)
        except RuntimeError as exc:  # e.g. "cannot save" into a folder it may not write
            why = " ".join(str(exc).split())
            raise MieSkyError(f"rendering {str(path)!r} failed: {why}") from None
        if not tmp.is_file():
            raise MieSkyError(f"Blender did not write {path}")
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise MieSkyError(f"output {str(path)!r}: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path
