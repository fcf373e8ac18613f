"""The sky view (issue 5's fast world): the sky pre-sliced at one altitude.

Reference: the numpy evaluator (mie_core.runtime.evaluate.sky_rgb, with the μ_s texels and r slices
blended by the cubic of the log as the sky view's images are made), which reads the 4D tables the sky view is
resampled from; the sky view may differ from it only by its resampling. The
render test (Cycles vs this numpy reference) is in test_render_sky.py.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from mie_core.runtime import sky_view as sv
from mie_core.errors import MieSkyError
from mie_core.runtime.evaluate import direction_from_angles, sky_rgb
from mie_core.ops import NUMPY

ALTITUDE = 200.0


def _sphere(n=6000, seed=3):
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1.0, 1.0, n)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.sin(a), s * np.cos(a), z], -1)


def _sun(elevation_deg, azimuth_deg=30.0):
    return direction_from_angles(math.radians(90.0 - elevation_deg), math.radians(azimuth_deg))


def _sun_mu(mu_s):
    """A sun of zenith cosine ``mu_s`` (in the east)."""
    return np.array([math.sqrt(1.0 - mu_s * mu_s), 0.0, mu_s])


@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
@pytest.mark.parametrize("elevation", [60.0, 10.0, 1.0, -4.0])
def test_sky_view_matches_the_tables(bundles, preset, elevation):
    """At the anchor sun (the anchor images) and at suns moved off it (an animation: two
    tiles blended), every direction away from the horizon (±6°) and the sun (10°) is
    within 2 % of the evaluator, and the whole sphere's 99th percentile too; the anchor
    images within 1 %. The evaluator blends the tables' μ_s texels and r slices by the cubic of the log,
    as the images are made; at a moved sun it is the renderer's linear blend of the
    evaluator at the two tiles' suns (``tile_blend_reference``), so that only the
    resampling over (μ, ν) is tested, not the tiles' spacing in μ_s."""
    from tests.render_helpers import tile_blend_reference

    bundle = bundles[preset]
    sun = _sun(elevation)
    layout = sv.plan_layout(bundle, ALTITUDE, "lit", sun)
    images = sv.compute_sky_view(bundle, layout)
    dirs = _sphere()
    for s in (sun, _sun(elevation - 0.37), _sun(elevation + 2.9)):
        got = sv.sky_view_rgb(bundle, layout, images, dirs, s)
        ref = (sky_rgb(bundle, dirs, s, ALTITUDE, ground="lit", log_cubic=True) if s is sun
               else tile_blend_reference(bundle, layout, dirs, s))
        assert np.all(np.isfinite(got)) and got.min() >= 0
        rel = np.abs(got - ref) / np.maximum(ref, 1e-12)
        keep = (np.abs(dirs[:, 2]) > math.sin(math.radians(6))) & (dirs @ s < math.cos(math.radians(10)))
        assert rel[keep].max() < (0.01 if s is sun else 0.02), (preset, elevation, s, rel[keep].max())
        assert np.percentile(rel, 99) < (0.01 if s is sun else 0.02)


def test_transparent_ground_and_the_ground_observer(bundles):
    """Transparent ground: rays below the horizon carry the haze only (darker than the lit
    ground, still as the evaluator says); an observer on the ground (0 m) works too."""
    bundle = bundles["earth-clear"]
    sun = _sun(25.0)
    dirs = _sphere(3000)
    for altitude, ground in ((ALTITUDE, "transparent"), (0.0, "lit")):
        layout = sv.plan_layout(bundle, altitude, ground, sun)
        got = sv.sky_view_rgb(bundle, layout, sv.compute_sky_view(bundle, layout), dirs, sun)
        ref = sky_rgb(bundle, dirs, sun, altitude, ground=ground, log_cubic=True)
        keep = (np.abs(dirs[:, 2]) > math.sin(math.radians(6))) & (dirs @ sun < math.cos(math.radians(10)))
        rel = np.abs(got - ref)[keep] / np.maximum(ref[keep], 1e-12)
        assert rel.max() < 0.02, (altitude, ground, rel.max())


def test_tiles_sit_on_the_table_texels_whatever_the_anchor(bundles):
    """Tiles on a grid of 3 per μ_s texel interval of the bundle, the same for every anchor
    sun (so a re-anchored sky reuses them); a sun on a grid point reads that tile alone,
    a sun between two grid points blends them."""
    from mie_core.atmosphere import parametrisation as geo
    from mie_core.runtime.evaluate import bundle_shape

    bundle = bundles["mars-dust"]
    shape = bundle_shape(bundle)
    # The bundle keeps its μ_s axis's horizon term (the texels' positions depend on it).
    assert shape.mu_s_horizon_weight == bundle.metadata["settings"]["mu_s_horizon_weight"] > 0
    n = shape.scattering[2]
    layout = sv.plan_layout(bundle, ALTITUDE, "lit", _sun_mu(math.sin(math.radians(12.3))))
    assert layout.grid_size == 3 * (n - 1) + 1 == layout.n_tiles
    other = sv.plan_layout(bundle, ALTITUDE, "lit", _sun_mu(0.9))
    assert np.array_equal(layout.tile_mu_s(), other.tile_mu_s())
    assert sv._keys(bundle, layout)[0] == sv._keys(bundle, other)[0]  # same tiles' files
    assert sv._keys(bundle, layout)[1] != sv._keys(bundle, other)[1]
    tiles = layout.tile_mu_s()
    texels = geo.mu_s_from_unit(shape, np.arange(n) / (n - 1))
    assert np.allclose(tiles[::3], texels) and np.all(np.diff(tiles) > 0)
    k = 7
    i, f = sv.tile_blend(layout, NUMPY, np.array(tiles[k]))
    assert (int(i) == k and float(f) < 1e-9) or (int(i) == k - 1 and float(f) > 1 - 1e-9)
    i2, f2 = sv.tile_blend(layout, NUMPY, np.array(0.5 * (tiles[k] + tiles[k + 1])))
    assert int(i2) == k and 0.0 < float(f2) < 1.0


def test_bad_input_is_named(bundles):
    bundle = bundles["earth-clear"]
    with pytest.raises(MieSkyError, match="observer altitude 200000 m: the sky view needs"):
        sv.plan_layout(bundle, 200_000.0)
    with pytest.raises(MieSkyError, match="ground mode 'wet'"):
        sv.plan_layout(bundle, 0.0, "wet")
    with pytest.raises(MieSkyError, match="n_view = 63"):
        sv.plan_layout(bundle, 0.0, n_view=63)
    with pytest.raises(MieSkyError, match=r"sun direction \(0.0, 0.0, 2.0\)"):
        sv.plan_layout(bundle, 0.0, sun_direction=(0.0, 0.0, 2.0))
    with pytest.raises(MieSkyError, match="anchor_size"):
        sv.plan_layout(bundle, 0.0, anchor_size=(64, 33))
    with pytest.raises(MieSkyError, match="n_nu = 1"):
        sv.plan_layout(bundle, 0.0, n_nu=1)


def test_files_are_reused_verified_and_cleaned(bundles, tmp_path):
    """Written once into the bundle folder and reused; a damaged file is recomputed; only
    the most recently used sky views are kept."""
    import shutil

    from mie_core.lut.bundle import load_bundle

    shutil.copytree(bundles["earth-clear"].path, tmp_path / "b")
    bundle = load_bundle(tmp_path / "b")
    layout = sv.plan_layout(bundle, ALTITUDE, "lit", _sun_mu(0.5))
    paths = sv.ensure_sky_view(bundle, layout)
    stamp = {n: p.stat().st_mtime_ns for n, p in paths.items()}
    assert sv.ensure_sky_view(bundle, layout) == paths
    assert {n: p.stat().st_mtime_ns for n, p in paths.items()} == stamp
    images = sv.load_sky_view(paths)
    assert np.array_equal(images[sv.BASE], sv.compute_sky_view(bundle, layout)[sv.BASE])
    damaged = paths[sv.BASE]
    damaged.write_bytes(damaged.read_bytes()[:100])
    sv.ensure_sky_view(bundle, layout)
    assert np.array_equal(sv.load_sky_view(paths)[sv.BASE], images[sv.BASE])
    for k in range(sv.KEEP + 2):
        sv.ensure_sky_view(bundle, sv.plan_layout(bundle, ALTITUDE, "lit", _sun_mu(0.1 + 0.07 * k),
                                                  n_nu=8, n_view=8, anchor_size=(8, 8)))
    assert len(list((tmp_path / "b").glob("skyview-*.json"))) == sv.KEEP
    assert not any(p.name.startswith(".") for p in (tmp_path / "b").iterdir())  # no temp files
    assert os.path.isfile(tmp_path / "b" / "metadata.json")
    load_bundle(tmp_path / "b")  # the bundle itself still verifies


@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
def test_hard_cases_stay_finite(bundles, preset):
    """The observer at the top of the atmosphere, the sun at the zenith, at the horizon and
    at the nadir, view rays exactly at the horizon and the poles: finite and non-negative."""
    from mie_core.runtime.evaluate import bundle_shape

    bundle = bundles[preset]
    shape = bundle_shape(bundle)
    top = shape.top_radius - shape.bottom_radius
    dirs = np.concatenate([_sphere(500), [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0]]])
    for altitude in (0.0, top):
        for sun in ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), tuple(_sun(-9.99))):
            layout = sv.plan_layout(bundle, altitude, "lit", sun, n_nu=16, n_view=16,
                                    anchor_size=(16, 16))
            images = sv.compute_sky_view(bundle, layout)
            assert all(np.all(np.isfinite(i)) and i.min() >= 0 for i in images.values())
            horizon = np.array([[math.sqrt(1 - layout.horizon_mu ** 2), 0.0, layout.horizon_mu]])
            for s in (np.asarray(sun), _sun(45.0)):
                got = sv.sky_view_rgb(bundle, layout, images, np.concatenate([dirs, horizon]), s)
                assert np.all(np.isfinite(got)) and got.min() >= 0, (altitude, sun, s)


def _fibonacci_sphere(n=40000):
    """n nearly uniform unit vectors (a Fibonacci lattice): each stands for 4π/n sr."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    a = np.pi * (1.0 + math.sqrt(5.0)) * k
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(a), s * np.sin(a), z], -1)


@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
@pytest.mark.parametrize("elevation", [60.0, 10.0, 1.0, -4.0])
def test_lighting_image_lights_the_scene_as_the_tables_do(bundles, preset, elevation):
    """The rays that light the scene read one image with the phase functions folded in. Its
    irradiance on a horizontal plane and on vertical planes facing towards and away from
    the sun is the evaluator's within 0.5 % (both summed over the same 40 000 directions,
    so only the resampling differs); away from the sun (10°) and the horizon (6°) every
    direction is within 3 % (the sharp images hold 2 %; these rays are only ever
    integrated). At a moved sun the lighting rays read the tiles, as every
    other ray does."""
    bundle = bundles[preset]
    sun = _sun(elevation)
    layout = sv.plan_layout(bundle, ALTITUDE, "lit", sun)
    images = sv.compute_sky_view(bundle, layout)
    assert sv.ANCHOR + sv.LIGHTING in images
    dirs = _fibonacci_sphere()
    got = sv.sky_view_rgb(bundle, layout, images, dirs, sun, lighting=True)
    ref = sky_rgb(bundle, dirs, sun, ALTITUDE, ground="lit", log_cubic=True)
    toward = np.array([sun[0], sun[1], 0.0]) / math.hypot(sun[0], sun[1])
    for normal in ((0.0, 0.0, 1.0), tuple(toward), tuple(-toward)):
        w = np.maximum(dirs @ np.asarray(normal), 0.0)[:, None]
        e_got, e_ref = (w * got).sum(0), (w * ref).sum(0)
        assert np.allclose(e_got, e_ref, rtol=0.005), (normal, e_got / e_ref - 1)
    keep = (np.abs(dirs[:, 2]) > math.sin(math.radians(6))) & (dirs @ sun < math.cos(math.radians(10)))
    rel = np.abs(got - ref)[keep] / np.maximum(ref[keep], 1e-12)
    assert rel.max() < 0.03, rel.max()
    moved = _sun(elevation - 0.37)
    assert np.array_equal(sv.sky_view_rgb(bundle, layout, images, dirs[:500], moved, lighting=True),
                          sv.sky_view_rgb(bundle, layout, images, dirs[:500], moved))


@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
def test_atlas_reads_as_the_separate_images(bundles, tmp_path, preset):
    """Every sky-view image read through the atlas (EEVEE) gives the separate
    image's bilinear Extend lookup anywhere in [0, 1]², its edges and corners included, and
    the whole sky (anchor sun, lighting rays, a moved sun) is the normal world's to float
    rounding. Reused when there, rewritten when damaged, old atlases cleaned."""
    import shutil

    from mie_core.lut.atlas import ATLAS, KEEP, AtlasOps, ensure_atlas
    from mie_core.lut.bundle import load_bundle, read_exr
    from mie_core.ops import NumpyOps

    shutil.copytree(bundles[preset].path, tmp_path / "b")
    bundle = load_bundle(tmp_path / "b")
    sun = _sun(20.0)
    layout = sv.plan_layout(bundle, ALTITUDE, "lit", sun)
    paths = sv.ensure_sky_view(bundle, layout)
    images = sv.load_sky_view(paths)
    path, atlas_layout, sha = ensure_atlas(bundle.path, paths, sv.sky_view_hashes(paths))
    atlas = {ATLAS: read_exr(path)["RGB"]}
    assert max(atlas_layout.size) <= 4096
    rng = np.random.default_rng(5)
    u, v = rng.random(20000), rng.random(20000)
    u[:200], v[200:400], u[400:600], v[600:800] = 0.0, 0.0, 1.0, 1.0
    u[800:804], v[800:804] = [0, 0, 1, 1], [0, 1, 0, 1]
    ops, separate = AtlasOps(NumpyOps(atlas), atlas_layout), NumpyOps(images)
    for name in images:
        a, b = ops.texture(name, u, v), separate.texture(name, u, v)
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max(), name
    dirs = _sphere()
    for s, lighting in ((sun, False), (sun, True), (_sun(19.6), False)):
        a = sv.sky_view_rgb(bundle, layout, atlas, dirs, s, lighting, atlas=atlas_layout)
        b = sv.sky_view_rgb(bundle, layout, images, dirs, s, lighting)
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max()

    stamp = path.stat().st_mtime_ns
    assert ensure_atlas(bundle.path, paths, sv.sky_view_hashes(paths))[0] == path
    assert path.stat().st_mtime_ns == stamp
    path.write_bytes(path.read_bytes()[:100])
    assert ensure_atlas(bundle.path, paths, sv.sky_view_hashes(paths))[2] == sha
    for k in range(KEEP + 2):
        ensure_atlas(bundle.path, {"t": lambda k=k: np.full((3, 5, 3), float(k))}, {"t": str(k)})
    assert len(list((tmp_path / "b").glob("atlas-*.json"))) == KEEP
    assert len(list((tmp_path / "b").glob("atlas-*.exr"))) == KEEP
    assert not any(p.name.startswith(".") for p in (tmp_path / "b").iterdir())
    load_bundle(tmp_path / "b")  # the bundle itself still verifies


def test_atlas_tiles_do_not_bleed_into_each_other():
    """A dim table beside a table 10⁶ times brighter reads only itself at its edges and
    corners (u, v = 0 or 1: half a texel beyond the edge texels' centres, where an unpadded
    atlas would mix the neighbour in by half) and just inside them; a transposed table
    (taller than wide) reads as itself; a too large atlas is refused."""
    from mie_core.lut.atlas import ATLAS, AtlasOps, pack_atlas, plan_atlas
    from mie_core.ops import NumpyOps

    tables = {"dim": np.ones((8, 8, 3)), "bright": np.full((8, 8, 3), 1e6),
              "tall": np.arange(64.0 * 3).reshape(32, 2, 3)}
    layout = plan_atlas({n: t.shape[:2] for n, t in tables.items()})
    assert layout.places["tall"][4] and not layout.places["dim"][4]
    atlas = pack_atlas(layout, tables)
    ops = AtlasOps(NumpyOps({ATLAS: atlas}), layout)
    edge = np.array([0.0, 1e-7, 0.5 / 8 * (1 + 1 / 256), 1 - 1e-7, 1.0])
    uu, vv = np.meshgrid(edge, edge)
    assert np.array_equal(ops.texture("dim", uu, vv), np.ones(uu.shape + (3,)))
    t = np.linspace(0, 1, 57)
    assert np.allclose(ops.texture("tall", t, t), NumpyOps(tables).texture("tall", t, t))
    with pytest.raises(MieSkyError, match="16384 texels a side"):
        plan_atlas({"a": (20000, 4)})
