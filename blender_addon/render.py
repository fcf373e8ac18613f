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
from mie_core.frames import direction_from_angles
from mie_core.runtime.evaluate import sky_rgb

from .build import sun_direction
from .world_state import expect_id


#: Linear luminance the glow 1.5–2.5° from the sun is exposed to at most (before the view
#: transform): Khronos PBR Neutral keeps its hue there (it maps 4 to 0.98 and blends only
#: ~30 % towards white), where Standard clips every channel above 1 to white.
AUREOLE_KEY = 4.0
#: View transforms that keep the hue of highlights, best first (Blender 4.2 and 5.0 have
#: all; the last is the fallback of any Blender).
HUE_KEEPING_VIEW_TRANSFORMS = ("Khronos PBR Neutral", "AgX", "Standard")


def default_view_transform(scene) -> str:
    """The view transform the ``render`` command and the panel's **Auto Exposure** use: the
    first of :data:`HUE_KEEPING_VIEW_TRANSFORMS` this Blender offers (its list is dynamic,
    so each is tried on the scene and the scene's own is put back)."""
    old = scene.view_settings.view_transform
    try:
        for name in HUE_KEEPING_VIEW_TRANSFORMS:
            try:
                scene.view_settings.view_transform = name
                return name
            except TypeError:
                continue
    finally:
        scene.view_settings.view_transform = old
    return "Standard"


def aureole_luminance(bundle, sun_elevation_deg: float, sun_azimuth_deg: float,
                      altitude_m: float = 0.0) -> float:
    """Mean sky luminance (linear RGB units) on rings 1.5, 2 and 2.5° from the sun, above
    the horizon (numpy evaluator); 0 where none of the ring is above it."""
    sun = sun_direction(sun_elevation_deg, sun_azimuth_deg)
    up = np.array([0.0, 0.0, 1.0])
    e1 = np.cross(up, sun) if abs(sun[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(sun, e1)
    rho, phi = np.meshgrid(np.radians([1.5, 2.0, 2.5]), np.radians(np.arange(0, 360, 15.0)))
    d = (np.cos(rho)[..., None] * sun + np.sin(rho)[..., None]
         * (np.cos(phi)[..., None] * e1 + np.sin(phi)[..., None] * e2)).reshape(-1, 3)
    d = d[d[:, 2] > 0.0]
    if not len(d):
        return 0.0
    rgb = sky_rgb(bundle, d, sun, altitude_m)
    return float(np.mean(np.asarray(rgb) @ np.array([0.2126, 0.7152, 0.0722])))


def auto_exposure(world, sun_elevation_deg: float, sun_azimuth_deg: float,
                  altitude_m: float = 0.0, key: float = 0.3,
                  aureole_key: float | None = AUREOLE_KEY) -> float:
    """A film exposure [EV] that maps the mean sky luminance of the upper hemisphere to
    ``key``, but no brighter than maps the glow around the sun (:func:`aureole_luminance`)
    to ``aureole_key`` (None: the sky's mean only), so that the glow keeps its colour under
    :func:`default_view_transform` (Martian dust's blue aureole at sunset). Computed with
    the numpy evaluator, so it needs no render."""
    bundle = load_bundle(Path(world["mie_sky_bundle"]))
    zen, az = np.meshgrid(np.radians(np.linspace(2.0, 88.0, 12)),
                          np.radians(np.arange(0.0, 360.0, 30.0)), indexing="ij")
    dirs = direction_from_angles(zen, az)
    rgb = sky_rgb(bundle, dirs, sun_direction(sun_elevation_deg, sun_azimuth_deg), altitude_m)
    y = float(np.mean(rgb @ np.array([0.2126, 0.7152, 0.0722])))
    if not y > 0:
        return 0.0
    ev = math.log2(key / y)
    if aureole_key is not None:
        ya = aureole_luminance(bundle, sun_elevation_deg, sun_azimuth_deg, altitude_m)
        if ya > 0:
            ev = min(ev, math.log2(aureole_key / ya))
    return float(np.clip(ev, -20.0, 20.0))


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


def add_fisheye_camera(scene, name: str = "Mie Sky Fisheye", fov_deg: float = 180.0):
    """An equidistant fisheye camera at the origin looking at the zenith (the whole sky
    dome in a circle, as the paper's Fig. 13); a sun in the east appears on the right."""
    data = bpy.data.cameras.new(name)
    data.type = "PANO"
    if hasattr(data, "panorama_type"):
        data.panorama_type = "FISHEYE_EQUIDISTANT"
        data.fisheye_fov = math.radians(fov_deg)
    else:  # Blender < 4.0 kept it in Cycles' camera settings
        data.cycles.panorama_type = "FISHEYE_EQUIDISTANT"
        data.cycles.fisheye_fov = math.radians(fov_deg)
    cam = bpy.data.objects.new(name, data)
    cam.rotation_euler = (math.pi, 0.0, 0.0)  # a camera looks along −z: turn it to look up
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def paper_tonemap(rgb: np.ndarray, exposure_ev: float) -> np.ndarray:
    """The paper's tone mapping: linear RGB × 2^EV (luminance times a constant), clipped to
    [0, 1], then γ 1/2.2 (display values in [0, 1])."""
    return np.clip(np.asarray(rgb, float) * 2.0 ** exposure_ev, 0.0, 1.0) ** (1.0 / 2.2)


def render_paper_tonemapped(scene, path: str | Path, exposure_ev: float) -> Path:
    """Render to a linear EXR, tone-map it with :func:`paper_tonemap` and write an 8-bit
    PNG at ``path`` (no view transform: the curve is the whole display mapping)."""
    from mie_core.lut.bundle import read_exr

    path = Path(path).resolve()
    if path.suffix.lower() != ".png":
        raise MieSkyError(f"output {str(path)!r}: --tonemap paper writes a .png")
    exr = path.with_name(f".{path.stem}.linear-{os.getpid()}.exr")
    view, image_settings = scene.view_settings, scene.render.image_settings
    saved = view.view_transform, view.look, view.exposure, image_settings.exr_codec
    try:
        view.view_transform, view.look, view.exposure = "Standard", "None", 0.0
        image_settings.exr_codec = "ZIP"  # a codec mie_core.lut.exr reads (not PIZ, DWA, ...)
        render_still(scene, exr)
        channels = read_exr(exr)
        rgb = channels.get("RGBA", channels.get("RGB"))[..., :3]  # row 0 at the bottom
    finally:
        view.view_transform, view.look, view.exposure, image_settings.exr_codec = saved
        exr.unlink(missing_ok=True)
    out = paper_tonemap(rgb, exposure_ev)
    h, w, _ = out.shape
    img = bpy.data.images.new(f"mie-sky-{os.getpid()}", w, h, alpha=True)
    try:
        img.colorspace_settings.name = "Non-Color"
        px = np.ones((h, w, 4), np.float32)
        px[..., :3] = out
        img.pixels.foreach_set(px.ravel())
        img.filepath_raw = str(path)
        img.file_format = "PNG"
        tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}.png")
        img.filepath_raw = str(tmp)
        img.save()
        os.replace(tmp, path)
    finally:
        bpy.data.images.remove(img)
    return path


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
