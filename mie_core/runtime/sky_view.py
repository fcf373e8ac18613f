"""The sky seen from one altitude, pre-sliced for the fast world shader ("sky view").

The 4D tables serve any observer, at the price of four filtered lookups per table and a
long chain of parametrisation maths per ray. A shot whose camera stays at one altitude (the
assumption of Blender's own Sky Texture) needs much less: at a fixed observer radius r the
sky is a function of the view direction and the sun's zenith cosine only. This module
resamples the bundle's tables, through the numpy evaluator, onto

- the cosine ν of the angle between the view ray and the sun, linear over [−1, 1] as in
  Bruneton's tables (values beyond what a ray at that μ, μ_s can have are the tables' own,
  or the analytic continuation of the ground's light, and only ever blended in at the
  edge of the possible range);
- the view-zenith angle θ, measured from the horizon's angle θ_h at r and square-rooted
  (Hillaire 2020's sky-view mapping: dense at the horizon, where the sky changes fastest,
  yet a third of the texels for the upper sky, which Bruneton's distance mapping squeezes
  into a few texels), rays that hit the ground and rays that do not in separate halves, so
  the filter never crosses the horizon;
- tiles over the sun's μ_s unit coordinate (:func:`mie_core.atmosphere.parametrisation.mu_s_unit`), laid out
  about square in one image and blended by hand.

Everything that varies smoothly with direction (molecular and multiple scattering with the
Rayleigh phase function, and the lit ground) goes into one image, :data:`BASE`; each particle
constituent's single scattering goes into its own image *without* its phase function, which
is applied at render time from the bundle's phase table (resampled finely): the aureole
stays as sharp as the phase table, whatever the sky-view resolution (the reason Bruneton
stores Rayleigh and Mie single scattering apart).

Tiles lie on the bundle's μ_s texels and at two points between each two. Every image
blends the tables' μ_s texels by the monotone cubic of the log
(:func:`~mie_core.runtime.evaluate.lookup_4d` with ``log_cubic``), which the twilight
sky's exponential fall with the sinking sun needs (the observer's r slices likewise, for
the sky's exponential fall with altitude); the renderer's linear blend of two tiles
then follows that curve on thirds of each texel interval. The blend factor depends on the sun
alone, so Cycles folds it to a constant. A moving sun (an animation) blends two tiles.
The tiles do not depend on the sun, so one set serves every anchor (files keyed apart).

For the anchor sun itself (a still, or any frame whose sun is where the world was built)
there is a second, cheaper set of images, the *anchor images*: the same light at that sun
over all directions in world axes, laid out for the Image Texture node's own Sphere
projection (Cycles' map_to_sphere: u = ½ − atan2(x, y)/2π, v = 1 − acos(z/|q|)/π) of the
vector q = (x, ±y, k (z − μ_h)). Shifting z by the horizon's cosine μ_h puts the horizon on
the image's middle row boundary, and the stretch k makes the rows k times denser there
(and coarser at the zenith, where the sky is smooth). The renderer then does one Vector
Math node and one lookup per image; the world picks the anchor images or the tiles by a
factor that depends on the sun alone, which Cycles folds, so only one of them is compiled.

Only the rays that show the sky sharply need the phase functions at full resolution: camera
rays and glossy bounces (mirrors and glass included). Every other ray — diffuse bounces, the
light-sampling rays towards the world, volume scattering, the importance map — lights the
scene and sees the sky through a cosine-weighted (or wider) integral. For them one more
anchor image, :data:`LIGHTING`, holds the whole light at the anchor sun, phase functions
included (exact at its texel centres, so its integrals over the sky are the tables' within
the filter's error): one lookup, where Blender's own Sky Texture does one. The world picks
the two by the Light Path node in a Mix Shader, whose zero-weight branch Cycles skips.

Run-time formulas (:func:`sky_view_radiance`) are written once for numpy and shader nodes,
as in :mod:`mie_core.runtime.evaluate`; radiance in Blender RGB units.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mie_core.atmosphere import parametrisation as geo
from mie_core.lut.atlas import AtlasLayout, AtlasOps
from mie_core.lut.bundle import Bundle, read_exr, sha256_file, write_exr
from mie_core.lut.texture import log_cubic_blend
from mie_core.errors import BundleError, MieSkyError
from mie_core.runtime.evaluate import (GROUND_MODES, SkyModel, bundle_shape, ground_light, lookup_4d,
                               observer_radius, particle_phase)
from mie_core.atmosphere.parametrisation import TableShape
from mie_core.ops import NumpyOps

#: Image of everything but the particles' single scattering (phase functions applied).
BASE = "skyview_base"
#: Prefix of the anchor images (:func:`anchor_uv`).
ANCHOR = "anchor_"
#: Anchor image (after :data:`ANCHOR`) of the whole light, phase functions included, for
#: the rays that light the scene (see the module docstring); only with particles.
LIGHTING = "lighting"
#: Prefix of the phase images: a particle phase function over rows of the scattering angle
#: γ, v = 1 − γ/π (:func:`phases`).
PHASE = "phase_"
#: Rows of a phase image per sample of the bundle's phase table (the table's own linear
#: interpolation, resampled finely enough to keep its full angular resolution). Read at
#: u = v = 1 − γ/π (the image's two columns are equal): the node world passes one value
#: as the lookup vector, no Combine XYZ node.
PHASE_OVERSAMPLING = 4
#: Stretch k of the anchor images' zenith axis at the horizon.
STRETCH = 4.0
#: Fewest texels over μ of a tile: the tiles resample the tables' piecewise-linear μ
#: dependence off its texels, and a coarse bundle's twilight needs more of them than twice
#: its μ texels (preview μ 40: the moved sun 4° after sunset 4.3 / 2.2 / 1.5 % off the
#: tile-blend reference with 80 / 128 / 192 texels; production's 2 × 96 = 192).
MIN_VIEW_TEXELS = 192
#: A sun this close (|Δs|, unit vectors) to the anchor uses the anchor images.
AT_ANCHOR = 1e-5
#: Sky-view files kept per bundle folder (older anchors are deleted first).
KEEP = 8
#: The layout's fields that only the anchor images depend on.
ANCHOR_FIELDS = ("anchor_sun", "anchor_size", "flip_y")
#: Changing how the images are computed changes this, so old files are never reused.
#: 7: the r slices blended by a cubic of the log too; 6: μ_s blended by a cubic of the log; 5: the μ axis with a zenith-angle term; 4: ν crowded
#: towards the sun.
FORMAT = 7


@dataclass(frozen=True)
class SkyViewLayout:
    """Where the sky-view images lie, and the constants of their lookup.

    Attributes
    ----------
    shape : TableShape
        The bundle's table shape.
    altitude : float
        Observer altitude [m] above the ground (at most the top of the atmosphere).
    n_nu, n_view : int
        Texels over ν and over μ (half of them for rays that hit the ground) per tile.
    n_tiles : int
        Tiles over μ_s, stacked bottom to top, on a regular grid over the μ_s coordinate.
    steps : int
        Tiles per μ_s texel interval of the bundle (the tiles' grid: ``steps`` · (n_μs − 1)
        + 1 points).
    particles : tuple
        (sky-view image, bundle phase image, phase samples) per particle constituent.
    ground : str
        One of :data:`mie_core.runtime.evaluate.GROUND_MODES`.
    anchor_sun : tuple
        Unit direction (x east, y north, z up) of the sun the anchor images are made for.
    anchor_size : (int, int)
        (width, height) of the anchor images (height even: the horizon on a row boundary).
    flip_y : float
        ±1: the sign of y in the anchor mapping, chosen so that the image's seam (q along
        −y) lies on the side away from the sun.
    """

    shape: TableShape
    altitude: float
    n_nu: int
    n_view: int
    n_tiles: int
    steps: int
    particles: tuple
    ground: str
    anchor_sun: tuple = (0.0, 0.0, 1.0)
    # 384 columns (0.94° of azimuth): the tables' linear filter puts kinks in the sky at
    # their ν texels; 256 columns left the anchor images 1.03 % off the tables next to one.
    anchor_size: tuple = (384, 512)
    flip_y: float = 1.0

    @property
    def radius(self) -> float:
        return observer_radius(self.shape, self.altitude)

    def image_names(self) -> list[str]:
        """The images :func:`ensure_sky_view` writes: tiles, anchor images (and the
        lighting image, when there are particles), phase images."""
        tiles = [BASE] + [p[0] for p in self.particles]
        lighting = [ANCHOR + LIGHTING] if self.particles else []
        return (tiles + [ANCHOR + n for n in tiles] + lighting
                + [PHASE + p[1] for p in self.particles])

    @property
    def horizon_mu(self) -> float:
        """Cosine μ_h of the horizon's zenith angle at the observer."""
        return math.cos(horizon_zenith(self.shape, self.radius))

    def anchor_vector(self) -> tuple:
        """(scale, offset) of the Vector Math Multiply Add that turns a unit view vector
        into the Sphere projection's input (q + 1)/2, q = (x, ±y, k (z − μ_h))."""
        k = STRETCH
        return ((0.5, 0.5 * self.flip_y, 0.5 * k), (0.5, 0.5, 0.5 - 0.5 * k * self.horizon_mu))

    @property
    def tile_grid(self) -> tuple[int, int]:
        """(columns, rows) of tiles in the image, about square (GPU textures are limited
        to 16384 texels a side; a column of 64 tiles would reach it)."""
        columns = max(1, math.ceil(math.sqrt(self.n_tiles * self.n_view / self.n_nu)))
        return columns, math.ceil(self.n_tiles / columns)

    @property
    def grid_size(self) -> int:
        """Points of the tiles' regular grid over the μ_s coordinate."""
        return self.steps * (self.shape.scattering[2] - 1) + 1

    def tile_mu_s(self) -> np.ndarray:
        """μ_s of every tile, bottom to top."""
        return geo.mu_s_from_unit(self.shape, np.arange(self.grid_size) / (self.grid_size - 1))

    def tiles_json(self) -> dict:
        """What the tiles (and phase images) depend on: all but the anchor."""
        d = self.to_json()
        for name in ANCHOR_FIELDS:
            d.pop(name)
        return d

    def to_json(self) -> dict:
        d = asdict(self)
        d["shape"] = asdict(self.shape)
        return d

    @classmethod
    def from_json(cls, d: dict) -> "SkyViewLayout":
        """The layout from :meth:`to_json`'s dict.

        Parameters
        ----------
        d : dict
            As :meth:`to_json` returns it.

        Returns
        -------
        SkyViewLayout
        """
        shape = TableShape.from_dict(d["shape"])
        particles = tuple(tuple(p) for p in d["particles"])
        return cls(shape, float(d["altitude"]), int(d["n_nu"]), int(d["n_view"]),
                   int(d["n_tiles"]), int(d["steps"]), particles, d["ground"],
                   tuple(d["anchor_sun"]), tuple(d["anchor_size"]), float(d["flip_y"]))


def plan_layout(bundle: Bundle, altitude: float, ground: str = "lit",
                sun_direction=(0.0, 0.0, 1.0), n_nu: int = 128, n_view: int | None = None,
                anchor_size=(384, 512), tiles_per_texel: int = 3) -> SkyViewLayout:
    """The layout of a sky view of ``bundle`` for an observer at ``altitude`` [m], anchored
    at the sun ``sun_direction``.

    Parameters
    ----------
    bundle : Bundle
        The LUT bundle.
    altitude : float
        Observer altitude [m] above the ground.
    ground : str
        One of :data:`mie_core.runtime.evaluate.GROUND_MODES`.
    sun_direction : sequence of 3 float
        Unit vector (x east, y north, z up) of the anchor sun.
    n_nu : int
        Texels over ν per tile, ≥ 2.
    n_view : int, optional
        Texels over μ per tile, even, ≥ 4. Defaults to twice the bundle's μ resolution, at
        least :data:`MIN_VIEW_TEXELS` (the bundle's texels are laid out for a whole range of
        altitudes; at one altitude and with the upper sky given more of them, this keeps
        the resampling within 0.7 % of the tables, see the tests).
    anchor_size : (int, int)
        (width, height) of the anchor images, ≥ 4, the height even.
    tiles_per_texel : int
        Tiles per μ_s texel interval of the bundle, ≥ 1.

    Returns
    -------
    SkyViewLayout

    Raises
    ------
    MieSkyError
        An observer above the atmosphere (seen from space, the sky is a thin limb that this
        parametrisation does not resolve: use the full node sky), a bad size, an unknown
        ground mode or a sun direction that is not a unit vector.
    """
    shape = bundle_shape(bundle)
    if ground not in GROUND_MODES:
        raise MieSkyError(f"ground mode {ground!r}: allowed {', '.join(GROUND_MODES)}")
    r = observer_radius(shape, altitude)
    top = shape.top_radius - shape.bottom_radius
    if r > shape.top_radius:
        raise MieSkyError(f"observer altitude {altitude:g} m: the sky view needs an observer "
                          f"inside the atmosphere (0 to {top:g} m); use the 'nodes' sky")
    n_view = int(n_view or max(2 * shape.scattering[1], MIN_VIEW_TEXELS))
    for name, value, lo in (("n_nu", n_nu, 2), ("n_view", n_view, 4),
                            ("tiles_per_texel", tiles_per_texel, 1)):
        if int(value) != value or value < lo:
            raise MieSkyError(f"{name} = {value!r}: allowed an integer >= {lo}")
    if n_view % 2:
        raise MieSkyError(f"n_view = {n_view}: allowed an even number (half for ground rays)")
    sun = _unit_sun(sun_direction)
    width, height = (int(v) for v in anchor_size)
    if width < 4 or height < 4 or height % 2:
        raise MieSkyError(f"anchor_size = {tuple(anchor_size)!r}: allowed (width, height) "
                          ">= 4 with an even height")
    grid = int(tiles_per_texel) * (shape.scattering[2] - 1) + 1
    m = bundle.metadata
    particles = tuple((f"skyview_{p['single']}", p["phase"], bundle.image(p["phase"]).shape[1])
                      for p in m.get("particles", []))
    return SkyViewLayout(shape, float(altitude), int(n_nu), n_view, grid,
                         int(tiles_per_texel), particles, ground, tuple(float(c) for c in sun),
                         (width, height), _flip_y(sun))


def _unit_sun(sun_direction) -> np.ndarray:
    sun = np.asarray(sun_direction, float)
    if sun.shape != (3,) or not np.all(np.isfinite(sun)) or abs(np.linalg.norm(sun) - 1) > 1e-6:
        raise MieSkyError(f"sun direction {tuple(np.ravel(sun_direction))!r}: allowed a unit "
                          "vector (x, y, z)")
    return sun


def _flip_y(sun) -> float:
    """The anchor mapping's sign of y: the image's seam (q along −y) away from the sun."""
    return 1.0 if sun[1] >= 0 else -1.0


def anchored_layout(layout: SkyViewLayout, sun_direction) -> SkyViewLayout:
    """``layout`` anchored at another sun: the same tiles, the anchor fields
    (:data:`ANCHOR_FIELDS`) of :func:`plan_layout` for ``sun_direction``.

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    sun_direction : sequence of 3 float
        Unit vector (x east, y north, z up) of the new anchor sun.

    Returns
    -------
    SkyViewLayout

    Raises
    ------
    MieSkyError
        A sun direction that is not a unit vector.
    """
    sun = _unit_sun(sun_direction)
    return dataclasses.replace(layout, anchor_sun=tuple(float(c) for c in sun),
                               flip_y=_flip_y(sun))


def tile_blend(layout: SkyViewLayout, ops, mu_s):
    """(tile index i, blend factor f towards tile i + 1) for a sun of zenith cosine μ_s.

    Tiles lie on a regular grid over the μ_s coordinate, ``steps`` per texel of the
    bundle; each holds the tables' light at its own μ_s (their texels blended by the cubic
    of the log), and the renderer blends the two around the sun linearly: the twilight's
    exponential fall followed on thirds of each texel interval (and the lit ground, whose
    light is computed per ray and changes fast at twilight). Both depend on the sun alone:
    Cycles folds them per frame.

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    ops : ops back end
        :mod:`mie_core.ops` back end the values belong to.
    mu_s : float or ops value
        Cosine of the sun's zenith angle.

    Returns
    -------
    i, f : ops value
        Tile index and blend factor towards tile i + 1.
    """
    last = layout.grid_size - 1.0
    t = ops.clamp(geo.mu_s_unit(layout.shape, mu_s, ops) * last, 0.0, last)
    i = ops.clamp(ops.floor(t), 0.0, max(layout.n_tiles - 2.0, 0.0))
    return i, ops.clamp(t - i, 0.0, 1.0)


def horizon_zenith(shape: TableShape, r: float) -> float:
    """Zenith angle θ_h [rad] of the horizon seen from radius ``r`` [m] (≥ π/2).

    Parameters
    ----------
    shape : TableShape
        Its ``bottom_radius`` [m] is the ground's.
    r : float
        Radius of the observer [m].

    Returns
    -------
    float
        θ_h [rad].
    """
    return math.pi - math.asin(min(shape.bottom_radius / r, 1.0))


def view_coord(layout: SkyViewLayout, ops, mu, hits):
    """Coordinate v within a tile of view rays of cosine μ.

    √(1 − θ/θ_h) over the sky half, √((θ − θ_h)/(π − θ_h)) over the ground half, each on
    its own texel centres.

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    ops : ops back end
        :mod:`mie_core.ops` back end.
    mu : ops value
        Cosine of the view ray's zenith angle.
    hits : ops value
        1 for rays that hit the ground.

    Returns
    -------
    ops value
        v in [0, 1].
    """
    half = layout.n_view / 2
    th = horizon_zenith(layout.shape, layout.radius)
    theta = ops.arccos(mu)
    x_sky = ops.sqrt(ops.maximum(1.0 - theta / th, 0.0))
    x_ground = ops.sqrt(ops.maximum((theta - th) / (math.pi - th), 0.0))
    return ops.select(hits, 0.5 - 0.5 * geo.tex_coord(x_ground, half),
                      0.5 + 0.5 * geo.tex_coord(x_sky, half))


def view_mu(layout: SkyViewLayout, v):
    """Inverse of :func:`view_coord` (numpy).

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    v : array_like
        Tile coordinates.

    Returns
    -------
    mu : ndarray
        Cosine of the view zenith angle.
    hits : ndarray of bool
        Whether the ray hits the ground.
    """
    half = layout.n_view / 2
    th = horizon_zenith(layout.shape, layout.radius)
    v = np.asarray(v, float)
    hits = v < 0.5
    x = geo.unit_range(np.where(hits, 1.0 - 2.0 * v, 2.0 * v - 1.0), half)
    theta = np.where(hits, th + x * x * (math.pi - th), th * (1.0 - x * x))
    return np.cos(theta), hits


def view_coords(layout: SkyViewLayout, ops, mu, mu_s, nu):
    """(u over ν, v within a tile) of view rays (μ, μ_s, ν) at the layout's observer.

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    ops : ops back end
        :mod:`mie_core.ops` back end.
    mu, mu_s, nu : ops value
        Cosines of the view zenith angle, of the sun zenith angle and of the angle between
        view and sun.

    Returns
    -------
    u, v : ops value
        Texture coordinates within a tile.
    """
    shape, r = layout.shape, layout.radius
    hits = geo.ray_hits_ground(shape, r, mu, ops)
    v = view_coord(layout, ops, mu, hits)
    # ν on the tables' own axis (crowded towards the sun, :func:`geo.nu_unit`).
    return geo.tex_coord(geo.nu_unit(nu, ops), layout.n_nu), v


def phases(layout: SkyViewLayout, ops, nu) -> list:
    """Each particle constituent's RGB phase function at the rays' scattering angle.

    Read from its phase image (rows v = 1 − γ/π, read at u = v: its two columns are equal).

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    ops : ops back end
        :mod:`mie_core.ops` back end.
    nu : ops value
        Cosine of the scattering angle.

    Returns
    -------
    list
        One RGB phase function [1/sr] per particle constituent.
    """
    if not layout.particles:
        return []
    v = ops.arccos(nu) * (-1.0 / np.pi) + 1.0  # one Multiply Add node
    return [ops.texture(PHASE + phase, v, v) for _, phase, _ in layout.particles]


def sky_view_radiance(layout: SkyViewLayout, ops, mu, mu_s, nu, phase_colors=None):
    """Sky radiance (Blender RGB) along view rays (μ, μ_s, ν) from the sky-view tiles.

    base + Σ particle single scattering × phase(θ), each a blend of two μ_s tiles.

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    ops : ops back end
        :mod:`mie_core.ops` back end whose textures are the sky-view images.
    mu, mu_s, nu : ops value
        Cosines of the view zenith angle, of the sun zenith angle and of the angle between
        view and sun.
    phase_colors : list, optional
        :func:`phases` of the rays, if already computed.

    Returns
    -------
    ops value
        RGB radiance (Blender RGB).
    """
    u, v = view_coords(layout, ops, mu, mu_s, nu)
    i, f = tile_blend(layout, ops, mu_s)
    columns, rows = layout.tile_grid
    corners = []
    for tile in (i, i + 1.0):  # the tile's image coordinates depend on the sun alone
        row = ops.floor(tile / columns)
        corners.append((u / columns + (tile - row * columns) / columns, v / rows + row / rows))
    (u0, v0), (u1, v1) = corners

    def tiles(name):
        return ops.cblend(ops.texture(name, u0, v0), ops.texture(name, u1, v1), f)

    color = tiles(BASE)
    if phase_colors is None:
        phase_colors = phases(layout, ops, nu)
    for (image, _, _), p in zip(layout.particles, phase_colors):
        color = ops.cmuladd(tiles(image), p, color)
    return color


def anchor_uv(layout: SkyViewLayout, view_dirs):
    """(u, v) of unit view vectors in the anchor images (numpy).

    What the Image Texture node's Sphere projection computes from
    :meth:`SkyViewLayout.anchor_vector`.

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.
    view_dirs : array_like, shape (..., 3)
        Unit view vectors (x east, y north, z up).

    Returns
    -------
    u, v : ndarray, shape (...)
        Texture coordinates.
    """
    v = np.asarray(view_dirs, float)
    q = np.stack([v[..., 0], layout.flip_y * v[..., 1],
                  STRETCH * (v[..., 2] - layout.horizon_mu)], -1)
    u = 0.5 - np.arctan2(q[..., 0], q[..., 1]) / (2.0 * np.pi)
    w = 1.0 - np.arccos(np.clip(q[..., 2] / np.linalg.norm(q, axis=-1), -1.0, 1.0)) / np.pi
    return u, w


def anchor_directions(layout: SkyViewLayout) -> np.ndarray:
    """Unit view vectors at the texel centres of the anchor images (inverse of
    :func:`anchor_uv`).

    Parameters
    ----------
    layout : SkyViewLayout
        The sky view.

    Returns
    -------
    ndarray, shape (height, width, 3)
        Unit view vectors (x east, y north, z up).
    """
    width, height = layout.anchor_size
    u = (np.arange(width) + 0.5) / width
    w = (np.arange(height) + 0.5) / height
    phi = (0.5 - u[None, :]) * 2.0 * np.pi
    theta = (1.0 - w[:, None]) * np.pi
    q = np.stack(np.broadcast_arrays(np.sin(theta) * np.sin(phi), np.sin(theta) * np.cos(phi),
                                     np.cos(theta)), -1)
    # The view vector is (λq_x, ±λq_y, λq_z/k + μ_h) for the λ > 0 that makes it unit.
    k, mu_h = STRETCH, layout.horizon_mu
    qa = q[..., 0] ** 2 + q[..., 1] ** 2 + (q[..., 2] / k) ** 2
    qb = 2.0 * q[..., 2] * mu_h / k
    lam = (-qb + np.sqrt(qb * qb - 4.0 * qa * (mu_h * mu_h - 1.0))) / (2.0 * qa)
    d = np.stack([lam * q[..., 0], layout.flip_y * lam * q[..., 1], lam * q[..., 2] / k + mu_h], -1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)  # unit already, up to rounding


def _table_light(model, ops, layout, mu, mu_s, nu, hits) -> dict:
    """The 4D tables' light (per unit phase function) at rays (μ, μ_s, ν) from the layout's
    observer, by table name: their μ_s texels and r slices blended by the monotone cubic of
    the log (:func:`~mie_core.runtime.evaluate.lookup_4d`: the sky falls exponentially
    between them, with the sinking sun and with altitude)."""
    shape, r = layout.shape, layout.radius
    names = ["scattering"] + [single for single, _, _ in model.particles]
    return {name: lookup_4d(ops, shape, name, r, mu, mu_s, nu, hits, log_cubic=True)
            for name in names}


def _light(model, ops, layout, mu, mu_s, nu, hits, tables=None) -> dict:
    """The sky-view images' content at rays (μ, μ_s, ν) from the layout's observer;
    ``tables``: their :func:`_table_light`, when already known."""
    if tables is None:
        tables = _table_light(model, ops, layout, mu, mu_s, nu, hits)
    base = ops.cscale(tables["scattering"], geo.rayleigh_phase(nu))
    if layout.ground == "lit" and model.ground_albedo > 0:
        # Only the rays that hit the ground (a tile's lower half) see its light: looked up
        # there alone, half the lookups of a tile.
        ground = np.asarray(hits) > 0.5
        mu_s = np.broadcast_to(mu_s, np.shape(mu))
        base[ground] += ground_light(model, ops, layout.radius, mu[ground], mu_s[ground],
                                     nu[ground])
    out = {BASE: base}
    for (image, _, _), (single, _, _) in zip(layout.particles, model.particles):
        out[image] = tables[single]
    return out


def _tile_tables(model, ops, layout, mu, nu, hits) -> list:
    """:func:`_table_light` at every tile's μ_s: the tables' own texels (one μ_s texel
    each), and between them (``steps`` − 1 tiles per interval) the monotone cubic of the log of
    the four texels around — what :func:`~mie_core.runtime.evaluate.lookup_4d` gives there,
    for a third of the lookups of the linear tiles and a twelfth of the cubic ones; the
    cubic's logs and slopes once per interval for all its tiles."""
    n_mu_s, steps = layout.shape.scattering[2], layout.steps
    at_texels = [_table_light(model, ops, layout, mu, np.full_like(mu, m), nu, hits)
                 for m in geo.mu_s_from_unit(layout.shape, np.arange(n_mu_s) / (n_mu_s - 1))]
    weights = (np.arange(1, steps) / steps).reshape((-1,) + (1,) * (mu.ndim + 1))
    out = []
    for i in range(n_mu_s):
        out.append(at_texels[i])
        if i == n_mu_s - 1 or steps == 1:
            continue
        around = [at_texels[min(max(i + d, 0), n_mu_s - 1)] for d in (-1, 0, 1, 2)]
        between = {name: log_cubic_blend([t[name] for t in around], weights)
                   for name in around[0]}
        out.extend({name: between[name][k] for name in between} for k in range(steps - 1))
    assert len(out) == layout.n_tiles
    return out


def compute_sky_view(bundle: Bundle, layout: SkyViewLayout, part: str = "all") -> dict[str, np.ndarray]:
    """The sky-view images of ``layout`` from the bundle's tables (numpy evaluator at every
    texel centre).

    Parameters
    ----------
    bundle : Bundle
        The LUT bundle.
    layout : SkyViewLayout
        The sky view.
    part : {"all", "tiles", "anchor"}
        "tiles": the tiles, name → (rows · n_view, columns · n_nu, 3) (tile k at row
        ⌊k / columns⌋, column k mod columns of :attr:`SkyViewLayout.tile_grid`), and phase
        images; "anchor": the anchor images, ``ANCHOR + name`` → (height, width, 3); both
        by default.

    Returns
    -------
    dict of str to ndarray
        The images, float32, row 0 at the bottom.
    """
    model = SkyModel.from_bundle(bundle)
    ops = NumpyOps({n: bundle.image(n) for n in model.table_names()})
    out = {}
    if part in ("all", "tiles"):
        nu = geo.nu_from_unit(geo.unit_range((np.arange(layout.n_nu) + 0.5) / layout.n_nu, layout.n_nu))
        mu, hits = view_mu(layout, (np.arange(layout.n_view) + 0.5) / layout.n_view)
        mu, nu = np.meshgrid(mu, nu, indexing="ij")  # (n_view, n_nu)
        hits = np.broadcast_to(hits[:, None], mu.shape).astype(float)
        tiles = [_light(model, ops, layout, mu, np.full_like(mu, mu_s), nu, hits, tables)
                 for mu_s, tables in zip(layout.tile_mu_s(),
                                         _tile_tables(model, ops, layout, mu, nu, hits))]
        columns, rows = layout.tile_grid
        for name in tiles[0]:
            image = np.zeros((rows * layout.n_view, columns * layout.n_nu, 3))
            for k, t in enumerate(tiles):
                r, c = divmod(k, columns)
                image[r * layout.n_view:(r + 1) * layout.n_view,
                      c * layout.n_nu:(c + 1) * layout.n_nu] = t[name]
            out[name] = image
        for _, phase, samples in layout.particles:
            n = PHASE_OVERSAMPLING * samples
            gamma = np.pi * (1.0 - (np.arange(n) + 0.5) / n)
            p = particle_phase(NumpyOps({phase: bundle.image(phase)}), phase, samples, gamma)
            out[PHASE + phase] = np.repeat(p[:, None, :], 2, axis=1)
    if part in ("all", "anchor"):
        d = anchor_directions(layout)
        sun = np.asarray(layout.anchor_sun)
        mu = d[..., 2]
        hits = geo.ray_hits_ground(layout.shape, layout.radius, mu)
        nu = np.clip(d @ sun, -1, 1)
        anchor = _light(model, ops, layout, mu, np.full_like(mu, sun[2]), nu, hits)
        out.update({ANCHOR + name: image for name, image in anchor.items()})
        if layout.particles:
            # The lighting image: the same light with the particles' phase functions at
            # each texel's own scattering angle (the evaluator's sum, sampled).
            lighting = anchor[BASE]
            for image, phase, samples in layout.particles:
                p = particle_phase(NumpyOps({phase: bundle.image(phase)}), phase, samples,
                                   np.arccos(nu))
                lighting = lighting + anchor[image] * p
            out[ANCHOR + LIGHTING] = lighting
    return {name: image.astype(np.float32) for name, image in out.items()}


def _keys(bundle: Bundle, layout: SkyViewLayout) -> tuple[str, str]:
    """(key of the tiles and phase images, key of the anchor images): the tiles do not
    depend on the anchor, so re-anchoring (a moved sun) recomputes the anchor images only."""
    images = {n: i["sha256"] for n, i in sorted(bundle.metadata["images"].items())}
    tiles = json.dumps({"format": FORMAT, "images": images, "layout": layout.tiles_json()},
                       sort_keys=True)
    tiles_key = hashlib.sha256(tiles.encode()).hexdigest()[:16]
    anchor = json.dumps({"tiles": tiles_key, **{f: getattr(layout, f) for f in ANCHOR_FIELDS}},
                        sort_keys=True)
    return tiles_key, hashlib.sha256(anchor.encode()).hexdigest()[:16]


def anchor_key(bundle: Bundle, layout: SkyViewLayout) -> str:
    """The key of ``layout``'s anchor images: the hash of everything they depend on (the
    bundle's tables, the tiles' layout, the anchor sun and the anchor image size), so equal
    keys mean equal images.

    Parameters
    ----------
    bundle : Bundle
        The LUT bundle.
    layout : SkyViewLayout
        The sky view.

    Returns
    -------
    str
        16 hex digits.
    """
    return _keys(bundle, layout)[1]


def _ensure_part(bundle: Bundle, layout: SkyViewLayout, key: str, part: str,
                 names: list[str]) -> dict[str, Path]:
    """One part's images (``skyview-<key>-<name>.exr`` plus ``skyview-<key>.json`` with
    their SHA-256) in the bundle folder, computed and written unless already there; each
    file written under a temporary name and renamed, so a crash leaves no half file."""
    folder = Path(bundle.path)
    meta_path = folder / f"skyview-{key}.json"
    paths = {n: folder / f"skyview-{key}-{n}.exr" for n in names}
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        if all(sha256_file(paths[n]) == meta["sha256"][n] for n in names):
            os.utime(meta_path)  # recently used: kept by the clean-up
            return paths
    except (OSError, ValueError, KeyError):
        pass
    images = compute_sky_view(bundle, layout, part)
    tag = uuid.uuid4().hex[:8]
    sha = {}
    for name in names:
        tmp = folder / f".{paths[name].name}.tmp-{tag}"
        try:
            sha[name] = write_exr(tmp, {"RGB": images[name]})   # the digest of its bytes
            os.replace(tmp, paths[name])
        finally:
            tmp.unlink(missing_ok=True)
    tmp = folder / f".{meta_path.name}.tmp-{tag}"
    tmp.write_text(json.dumps({"layout": layout.to_json(), "sha256": sha}, indent=1),
                   encoding="utf-8")
    os.replace(tmp, meta_path)
    return paths


def ensure_sky_view(bundle: Bundle, layout: SkyViewLayout) -> dict[str, Path]:
    """The sky-view images of ``layout``, computed and written into the bundle folder where
    they are not already there.

    The tiles and phase images are kept under one key, the anchor images under another
    (:func:`_keys`), so a new anchor reuses the tiles. Keeps the :data:`KEEP` most
    recently used sets.

    Parameters
    ----------
    bundle : Bundle
        The LUT bundle (its folder receives the images).
    layout : SkyViewLayout
        The sky view.

    Returns
    -------
    dict of str to Path
        Image name → path.
    """
    tiles_key, anchor_key = _keys(bundle, layout)
    names = layout.image_names()
    anchors = [n for n in names if n.startswith(ANCHOR)]
    paths = _ensure_part(bundle, layout, tiles_key, "tiles",
                         [n for n in names if n not in anchors])
    paths.update(_ensure_part(bundle, layout, anchor_key, "anchor", anchors))
    _clean(Path(bundle.path), keep=KEEP)
    return {n: paths[n] for n in names}


def _recorded_sha256(path: Path) -> str:
    """The SHA-256 that ``skyview-<key>.json`` records for the image
    ``skyview-<key>-<name>.exr``. Raises OSError, ValueError or KeyError."""
    key, name = path.stem[len("skyview-"):].split("-", 1)
    meta = json.loads((path.parent / f"skyview-{key}.json").read_text(encoding="utf-8"))
    return meta["sha256"][name]


def sky_view_hashes(paths: dict[str, Path]) -> dict[str, str]:
    """SHA-256 recorded for each sky-view image (from its ``skyview-<key>.json``).

    Parameters
    ----------
    paths : dict of str to Path
        Image name → path (as :func:`ensure_sky_view` returns them).

    Returns
    -------
    dict of str to str
        Image name → hex SHA-256.

    Raises
    ------
    OSError, ValueError, KeyError
        A missing or malformed ``skyview-<key>.json``.
    """
    return {name: _recorded_sha256(Path(path)) for name, path in paths.items()}


def verify_sky_view_file(path: Path) -> bool:
    """Whether a sky-view image file matches the SHA-256 its metadata records.

    Parameters
    ----------
    path : Path
        A ``skyview-<key>-<name>.exr`` file.

    Returns
    -------
    bool
        False for a truncated, corrupt or orphaned file.
    """
    try:
        return sha256_file(Path(path)) == _recorded_sha256(Path(path))
    except (OSError, ValueError, KeyError):
        return False


def _clean(folder: Path, keep: int) -> None:
    """Delete all but the ``keep`` most recently used sky views of a bundle folder."""
    metas = sorted(folder.glob("skyview-*.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for meta in metas[keep:]:
        key = meta.stem[len("skyview-"):]
        for f in folder.glob(f"skyview-{key}-*.exr"):
            f.unlink(missing_ok=True)
        meta.unlink(missing_ok=True)


def load_sky_view(paths: dict[str, Path]) -> dict[str, np.ndarray]:
    """Read sky-view images written by :func:`ensure_sky_view`.

    Parameters
    ----------
    paths : dict of str to Path
        Image name → path.

    Returns
    -------
    dict of str to ndarray
        Name → (H, W, 3).

    Raises
    ------
    BundleError
        An image without RGB channels.
    """
    out = {}
    for name, path in paths.items():
        channels = read_exr(path)
        if "RGB" not in channels:
            raise BundleError(f"sky-view image {path} has no RGB channels")
        out[name] = channels["RGB"]
    return out


def sky_view_rgb(bundle: Bundle, layout: SkyViewLayout, images: dict, view_dirs, sun_dir,
                 lighting: bool = False, atlas: AtlasLayout | None = None):
    """Numpy reference of the sky-view world: the anchor images for the anchor sun, the tiles
    for any other.

    Parameters
    ----------
    bundle : Bundle
        The LUT bundle.
    layout : SkyViewLayout
        The sky view.
    images : dict of str to ndarray
        The sky-view images (as :func:`load_sky_view` returns them), or with ``atlas``
        the atlas alone, as :data:`mie_core.lut.atlas.ATLAS`.
    view_dirs : array_like, shape (..., 3)
        Unit view vectors (x east, y north, z up).
    sun_dir : array_like, shape (3,)
        Unit vector towards the sun.
    lighting : bool
        What the rays that light the scene see (diffuse bounces, light sampling): at the
        anchor sun the :data:`LIGHTING` image, at any other the tiles, as for every ray.
    atlas : AtlasLayout, optional
        The atlas's layout, when the images are read from one atlas (the atlas world).

    Returns
    -------
    ndarray, shape (..., 3)
        Radiance (Blender RGB).
    """
    v = np.asarray(view_dirs, float)
    s = np.asarray(sun_dir, float)
    ops = NumpyOps(images) if atlas is None else AtlasOps(NumpyOps(images), atlas)
    nu = np.clip(v @ s, -1.0, 1.0)
    if np.linalg.norm(s - np.asarray(layout.anchor_sun)) >= AT_ANCHOR:
        return sky_view_radiance(layout, ops, v[..., 2], float(s[2]), nu)
    u, w = anchor_uv(layout, v)
    if lighting and layout.particles:
        return ops.texture(ANCHOR + LIGHTING, u, w)
    color = ops.texture(ANCHOR + BASE, u, w)
    for (image, _, _), p in zip(layout.particles, phases(layout, ops, nu)):
        color = color + ops.texture(ANCHOR + image, u, w) * p
    return color
