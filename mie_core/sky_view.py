"""The sky seen from one altitude, pre-sliced for the fast world shader ("sky view").

The 4D tables serve any observer, at the price of four filtered lookups per table and a
long chain of parametrisation maths per ray. A shot whose camera stays at one altitude (the
assumption of Blender's own Sky Texture) needs much less: at a fixed observer radius r the
sky is a function of the view direction and the sun's zenith cosine only. This module
resamples the bundle's tables, through the numpy evaluator, onto

- the azimuth Δφ ∈ [0, π] of the view ray from the sun's vertical plane (the sky is
  symmetric about it), linear;
- the view-zenith angle θ, measured from the horizon's angle θ_h at r and square-rooted
  (Hillaire 2020's sky-view mapping: dense at the horizon, where the sky changes fastest,
  yet a third of the texels for the upper sky, which Bruneton's distance mapping squeezes
  into a few texels), rays that hit the ground and rays that do not in separate halves, so
  the filter never crosses the horizon;
- tiles over the sun's μ_s unit coordinate (:func:`mie_core.geometry.mu_s_unit`), stacked
  vertically in the image and blended by hand.

Everything that varies smoothly with direction (molecular and multiple scattering with the
Rayleigh phase function, and the lit ground) goes into one image, :data:`BASE`; each particle
constituent's single scattering goes into its own image *without* its phase function, which
is applied at render time from the bundle's 1 × T phase table: the aureole stays as sharp
as the phase table, whatever the sky-view resolution (the reason Bruneton stores Rayleigh
and Mie single scattering apart).

Tiles lie at the bundle's μ_s texels, so blending two of them reproduces the tables'
own interpolation over μ_s, plus one tile exactly at the shot's sun (the anchor). The blend
factor depends on the sun alone, so Cycles folds it to a constant; at the anchor it is
exactly 0 and the blend with the next tile disappears from the compiled shader: each image
then costs one lookup. A moving sun (an animation) blends two tiles.

Run-time formulas (:func:`sky_view_radiance`) are written once for numpy and shader nodes,
as in :mod:`mie_core.evaluate`; radiance in Blender RGB units.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mie_core import geometry as geo
from mie_core.bundle import Bundle, read_exr, sha256_file, write_exr
from mie_core.errors import BundleError, MieSkyError
from mie_core.evaluate import (GROUND_MODES, SkyModel, bundle_shape, ground_light, lookup_4d,
                               observer_radius, particle_phase)
from mie_core.geometry import NumpyOps, TableShape

#: Image of everything but the particles' single scattering (phase functions applied).
BASE = "skyview_base"
#: Tiles within this fraction of a tile of the sun snap onto it (see :func:`tile_blend`).
SNAP = 1e-3
#: Sky-view files kept per bundle folder (older anchors are deleted first).
KEEP = 8
#: Changing how the images are computed changes this, so old files are never reused.
FORMAT = 1


@dataclass(frozen=True)
class SkyViewLayout:
    """Where the sky-view images lie, and the constants of their lookup.

    altitude : float
        Observer altitude [m] above the ground (at most the top of the atmosphere).
    n_azimuth, n_view : int
        Texels over Δφ and over μ (half of them for rays that hit the ground) per tile.
    n_tiles : int
        Tiles over μ_s, stacked bottom to top: one per μ_s texel of the bundle, plus the
        anchor's.
    anchor : float
        Fractional μ_s texel index of the anchor tile's sun; −1 when the anchor sun is on a
        texel (no extra tile).
    particles : tuple
        (sky-view image, bundle phase image, phase samples) per particle constituent.
    ground : str
        One of :data:`mie_core.evaluate.GROUND_MODES`.
    """

    shape: TableShape
    altitude: float
    n_azimuth: int
    n_view: int
    n_tiles: int
    anchor: float
    particles: tuple
    ground: str

    @property
    def radius(self) -> float:
        return observer_radius(self.shape, self.altitude)

    def image_names(self) -> list[str]:
        """Sky-view images, then the bundle's phase tables the lookup also reads."""
        return [BASE] + [p[0] for p in self.particles] + [p[1] for p in self.particles]

    def tile_mu_s(self) -> np.ndarray:
        """μ_s of every tile, bottom to top."""
        n = self.shape.scattering[2]
        t = np.arange(n, dtype=float)
        if self.anchor >= 0:
            t = np.insert(t, math.floor(self.anchor) + 1, self.anchor)
        return geo.mu_s_from_unit(self.shape, t / (n - 1))

    def to_json(self) -> dict:
        d = asdict(self)
        d["shape"] = asdict(self.shape)
        return d

    @classmethod
    def from_json(cls, d: dict) -> "SkyViewLayout":
        s = dict(d["shape"])
        shape = TableShape(s["bottom_radius"], s["top_radius"], s["mu_s_min"],
                           tuple(s["transmittance"]), tuple(s["scattering"]),
                           tuple(s["irradiance"]),
                           tuple(s["rho_range"]) if s.get("rho_range") else None)
        particles = tuple(tuple(p) for p in d["particles"])
        return cls(shape, float(d["altitude"]), int(d["n_azimuth"]), int(d["n_view"]),
                   int(d["n_tiles"]), float(d["anchor"]), particles, d["ground"])


def plan_layout(bundle: Bundle, altitude: float, ground: str = "lit", sun_mu_s: float = 1.0,
                n_azimuth: int = 128, n_view: int | None = None) -> SkyViewLayout:
    """The layout of a sky view of ``bundle`` for an observer at ``altitude`` [m], anchored
    at a sun of zenith cosine ``sun_mu_s``.

    ``n_view`` defaults to twice the bundle's μ resolution (the bundle's texels are laid
    out for a whole range of altitudes; at one altitude and with the upper sky given more
    of them, this keeps the resampling within 0.7 % of the tables, see the tests). Raises :class:`MieSkyError` for an
    observer above the atmosphere (seen from space, the sky is a thin limb that this
    parametrisation does not resolve: use the full node sky) or a bad size.
    """
    shape = bundle_shape(bundle)
    if ground not in GROUND_MODES:
        raise MieSkyError(f"ground mode {ground!r}: allowed {', '.join(GROUND_MODES)}")
    r = observer_radius(shape, altitude)
    top = shape.top_radius - shape.bottom_radius
    if r > shape.top_radius:
        raise MieSkyError(f"observer altitude {altitude:g} m: the sky view needs an observer "
                          f"inside the atmosphere (0 to {top:g} m); use the 'nodes' sky")
    n_view = int(n_view or 2 * shape.scattering[1])
    for name, value, lo in (("n_azimuth", n_azimuth, 2), ("n_view", n_view, 4)):
        if int(value) != value or value < lo:
            raise MieSkyError(f"{name} = {value!r}: allowed an integer >= {lo}")
    if n_view % 2:
        raise MieSkyError(f"n_view = {n_view}: allowed an even number (half for ground rays)")
    if not np.isfinite(sun_mu_s) or abs(sun_mu_s) > 1:
        raise MieSkyError(f"sun_mu_s = {sun_mu_s!r}: allowed a cosine in [-1, 1]")
    n = shape.scattering[2]
    anchor = float(geo.mu_s_unit(shape, np.array(sun_mu_s))) * (n - 1)
    if min(anchor - math.floor(anchor), math.ceil(anchor) - anchor) < SNAP:
        anchor = -1.0  # the sun is on a texel: no extra tile needed
    m = bundle.metadata
    particles = tuple((f"skyview_{p['single']}", p["phase"], bundle.image(p["phase"]).shape[1])
                      for p in m.get("particles", []))
    return SkyViewLayout(shape, float(altitude), int(n_azimuth), n_view, n + (anchor >= 0),
                         anchor, particles, ground)


def tile_blend(layout: SkyViewLayout, ops, mu_s):
    """(tile index i, blend factor f towards tile i + 1) for a sun of zenith cosine μ_s.

    Tiles lie at the bundle's μ_s texels, plus one at the anchor between texels j and j + 1
    (j = ⌊a⌋ for the anchor's fractional texel index a). The bundle's tables are linear in
    the μ_s coordinate between texels, so blending the two tiles around the sun reproduces
    them, and a sun at the anchor (or within :data:`SNAP` of it: the renderer computes the
    coordinate in single precision) has f exactly 0.
    """
    n = layout.shape.scattering[2]
    t = ops.clamp(geo.mu_s_unit(layout.shape, mu_s, ops) * (n - 1), 0.0, n - 1.0)
    a = layout.anchor
    if a >= 0:
        j = math.floor(a)
        fa = a - j
        past = ops.less(j + 1.0, t)  # beyond texel j + 1: one tile further up
        inside = (1.0 - ops.less(t, float(j))) * (1.0 - past)  # j ≤ t ≤ j + 1
        local = ops.select(ops.less(t, a), j + (t - j) / fa, j + 1.0 + (t - a) / (1.0 - fa))
        local = ops.select(ops.less(ops.maximum(t - a, a - t), SNAP), j + 1.0, local)
        t = ops.select(inside, local, t + past)
    i = ops.clamp(ops.floor(t), 0.0, max(layout.n_tiles - 2.0, 0.0))
    return i, ops.clamp(t - i, 0.0, 1.0)


def horizon_zenith(shape: TableShape, r: float) -> float:
    """Zenith angle θ_h [rad] of the horizon seen from radius ``r`` [m] (≥ π/2)."""
    return math.pi - math.asin(min(shape.bottom_radius / r, 1.0))


def view_coord(layout: SkyViewLayout, ops, mu, hits):
    """Coordinate v within a tile of view rays of cosine μ (``hits``: 1 for rays that hit
    the ground): √(1 − θ/θ_h) over the sky half, √((θ − θ_h)/(π − θ_h)) over the ground
    half, each on its own texel centres."""
    half = layout.n_view / 2
    th = horizon_zenith(layout.shape, layout.radius)
    theta = ops.arccos(mu)
    x_sky = ops.sqrt(ops.maximum(1.0 - theta / th, 0.0))
    x_ground = ops.sqrt(ops.maximum((theta - th) / (math.pi - th), 0.0))
    return ops.select(hits, 0.5 - 0.5 * geo.tex_coord(x_ground, half),
                      0.5 + 0.5 * geo.tex_coord(x_sky, half))


def view_mu(layout: SkyViewLayout, v):
    """Inverse of :func:`view_coord` (numpy): (μ, hits) at tile coordinates ``v``."""
    half = layout.n_view / 2
    th = horizon_zenith(layout.shape, layout.radius)
    v = np.asarray(v, float)
    hits = v < 0.5
    x = geo.unit_range(np.where(hits, 1.0 - 2.0 * v, 2.0 * v - 1.0), half)
    theta = np.where(hits, th + x * x * (math.pi - th), th * (1.0 - x * x))
    return np.cos(theta), hits


def view_coords(layout: SkyViewLayout, ops, mu, mu_s, nu):
    """(u over Δφ, v within a tile) of view rays (μ, μ_s, ν) at the layout's observer."""
    shape, r = layout.shape, layout.radius
    hits = geo.ray_hits_ground(shape, r, mu, ops)
    v = view_coord(layout, ops, mu, hits)
    # cos Δφ = (ν − μ μ_s) / (sin θ sin θ_s); 0/0 at the zenith or a sun at the zenith,
    # where every azimuth is the same ray (safe division gives Δφ = π/2).
    sines = ops.sqrt((1.0 - mu * mu) * (1.0 - mu_s * mu_s))
    cos_phi = ops.clamp(ops.div(nu - mu * mu_s, sines), -1.0, 1.0)
    u = geo.tex_coord(ops.arccos(cos_phi) / np.pi, layout.n_azimuth)
    return u, v


def sky_view_radiance(layout: SkyViewLayout, ops, mu, mu_s, nu):
    """Sky radiance (Blender RGB) along view rays (μ, μ_s, ν) from the sky-view images:
    base + Σ particle single scattering × phase(θ), each a blend of two μ_s tiles."""
    u, v = view_coords(layout, ops, mu, mu_s, nu)
    i, f = tile_blend(layout, ops, mu_s)
    k = layout.n_tiles
    v0 = (i + v) / k

    def tiles(name):
        return ops.cblend(ops.texture(name, u, v0), ops.texture(name, u, v0 + 1.0 / k), f)

    color = tiles(BASE)
    if layout.particles:
        theta = ops.arccos(nu)
        for image, phase, samples in layout.particles:
            color = ops.cadd(color, ops.cmul(tiles(image), particle_phase(ops, phase, samples, theta)))
    return color


def compute_sky_view(bundle: Bundle, layout: SkyViewLayout) -> dict[str, np.ndarray]:
    """The sky-view images of ``layout`` from the bundle's tables (numpy evaluator at every
    texel centre): name → (n_tiles · n_view, n_azimuth, 3) float32, row 0 at the bottom."""
    model = SkyModel.from_bundle(bundle)
    shape, r = layout.shape, layout.radius
    ops = NumpyOps({n: bundle.image(n) for n in model.table_names()})
    phi = np.pi * geo.unit_range((np.arange(layout.n_azimuth) + 0.5) / layout.n_azimuth,
                                 layout.n_azimuth)
    mu, hits = view_mu(layout, (np.arange(layout.n_view) + 0.5) / layout.n_view)
    mu, phi = np.meshgrid(mu, phi, indexing="ij")  # (n_view, n_azimuth)
    hits = np.broadcast_to(hits[:, None], mu.shape).astype(float)
    out = {name: [] for name in [BASE] + [p[0] for p in layout.particles]}
    for mu_s in layout.tile_mu_s():
        nu = np.clip(mu * mu_s + np.sqrt((1 - mu * mu) * (1 - mu_s * mu_s)) * np.cos(phi), -1, 1)
        mu_s_ = np.full_like(mu, mu_s)
        base = ops.cscale(lookup_4d(ops, shape, "scattering", r, mu, mu_s_, nu, hits),
                          geo.rayleigh_phase(nu))
        if layout.ground == "lit" and model.ground_albedo > 0:
            base = base + hits[..., None] * ground_light(model, ops, r, mu, mu_s_, nu)
        out[BASE].append(base)
        for (image, _, _), (single, _, _) in zip(layout.particles, model.particles):
            out[image].append(lookup_4d(ops, shape, single, r, mu, mu_s_, nu, hits))
    return {name: np.concatenate(tiles).astype(np.float32) for name, tiles in out.items()}


def _key(bundle: Bundle, layout: SkyViewLayout) -> str:
    images = {n: i["sha256"] for n, i in sorted(bundle.metadata["images"].items())}
    text = json.dumps({"format": FORMAT, "images": images, "layout": layout.to_json()},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def ensure_sky_view(bundle: Bundle, layout: SkyViewLayout) -> dict[str, Path]:
    """The sky-view images of ``layout``, computed and written into the bundle folder if
    they are not already there (``skyview-<key>-<name>.exr`` plus ``skyview-<key>.json``
    with their SHA-256; each file written under a temporary name and renamed, so a crash
    leaves no half file). Returns image name → path (sky-view images only)."""
    folder = Path(bundle.path)
    key = _key(bundle, layout)
    meta_path = folder / f"skyview-{key}.json"
    names = [BASE] + [p[0] for p in layout.particles]
    paths = {n: folder / f"skyview-{key}-{n}.exr" for n in names}
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        if all(sha256_file(paths[n]) == meta["sha256"][n] for n in names):
            os.utime(meta_path)  # recently used: kept by the clean-up below
            return paths
    except (OSError, ValueError, KeyError):
        pass
    images = compute_sky_view(bundle, layout)
    tag = uuid.uuid4().hex[:8]
    sha = {}
    for name, image in images.items():
        tmp = folder / f".{paths[name].name}.tmp-{tag}"
        try:
            write_exr(tmp, {"RGB": image})
            sha[name] = sha256_file(tmp)
            os.replace(tmp, paths[name])
        finally:
            tmp.unlink(missing_ok=True)
    tmp = folder / f".{meta_path.name}.tmp-{tag}"
    tmp.write_text(json.dumps({"layout": layout.to_json(), "sha256": sha}, indent=1),
                   encoding="utf-8")
    os.replace(tmp, meta_path)
    _clean(folder, keep=KEEP)
    return paths


def _clean(folder: Path, keep: int) -> None:
    """Delete all but the ``keep`` most recently used sky views of a bundle folder."""
    metas = sorted(folder.glob("skyview-*.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for meta in metas[keep:]:
        key = meta.stem[len("skyview-"):]
        for f in folder.glob(f"skyview-{key}-*.exr"):
            f.unlink(missing_ok=True)
        meta.unlink(missing_ok=True)


def load_sky_view(paths: dict[str, Path]) -> dict[str, np.ndarray]:
    """Read sky-view images written by :func:`ensure_sky_view` (name → (H, W, 3))."""
    out = {}
    for name, path in paths.items():
        channels = read_exr(path)
        if "RGB" not in channels:
            raise BundleError(f"sky-view image {path} has no RGB channels")
        out[name] = channels["RGB"]
    return out


def sky_view_rgb(bundle: Bundle, layout: SkyViewLayout, images: dict, view_dirs, sun_dir):
    """Numpy reference of the sky-view world: radiance (..., 3) along ``view_dirs`` (unit
    vectors, x east, y north, z up) for a sun along ``sun_dir``."""
    v = np.asarray(view_dirs, float)
    s = np.asarray(sun_dir, float)
    textures = dict(images)
    for _, phase, _ in layout.particles:
        textures[phase] = bundle.image(phase)
    ops = NumpyOps(textures)
    mu = v[..., 2]
    return sky_view_radiance(layout, ops, mu, float(s[2]), np.clip(v @ s, -1.0, 1.0))
