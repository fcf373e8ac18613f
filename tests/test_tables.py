"""Tables, parametrisation and bundles of the skeleton bake.

References: analytic optical lengths of an exponential atmosphere; inverse-pair identities
of Bruneton's parametrisation; Cycles' documented bilinear filtering (texel centres at
(i + 0.5)/N)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere import precompute
from mie_core.lut.bundle import load_bundle, write_bundle
from mie_core.errors import BundleError, MieSkyError
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import load_preset
from mie_core.lut.texture import (lerp_geometric, pack_4d, sample_4d, sample_4d_directions,
                                  sample_bilinear, unpack_4d)


@pytest.fixture(scope="module")
def atm():
    return precompute.build_optics(load_preset("earth-rayleigh"), resolve_settings("preview"))


def test_vertical_optical_length_is_analytic(atm):
    # ∫_0^Z exp(−h/H) dh = H (1 − exp(−Z/H)) for a vertical ray from the ground; the
    # trapezoid rule's relative error is about (Δh)²/(12 H²) = 1.2e-6 for Δh = 30 m.
    shape = atm.shape
    z = shape.top_radius - shape.bottom_radius
    got = precompute.optical_length_to_top(shape, atm.densities, shape.bottom_radius, 1.0, 2000)
    assert got[0] == pytest.approx(8000.0 * (1 - np.exp(-z / 8000.0)), rel=1.5e-6)


def test_horizontal_optical_length_matches_fine_quadrature(atm):
    # Chapman-like horizontal path: brute-force midpoint rule with 200 000 steps.
    shape = atm.shape
    r = shape.bottom_radius + 1000.0
    d = float(geo.distance_to_top(shape, r, 0.0))
    s = (np.arange(200000) + 0.5) * d / 200000
    h = np.sqrt(s * s + r * r) - shape.bottom_radius
    ref = np.exp(-h / 8000.0).sum() * d / 200000
    got = precompute.optical_length_to_top(shape, atm.densities, r, 0.0, 500)[0]
    assert got == pytest.approx(ref, rel=1e-4)


def test_transmittance_uv_round_trip(atm):
    shape = atm.shape
    w, h = shape.transmittance
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    r, mu = precompute.transmittance_r_mu(shape, u[None, :], v[:, None])
    u2, v2 = geo.transmittance_uv(shape, r, mu)
    assert np.allclose(u2, u[None, :], atol=1e-9) and np.allclose(v2, v[:, None], atol=1e-9)


def test_scattering_uvwz_round_trip(atm):
    shape = atm.shape
    r, mu, mu_s, nu, ground = precompute.scattering_coordinates(shape)
    uvwz = geo.scattering_uvwz(shape, r, mu, mu_s, nu, ground.astype(float))
    n_r, n_mu, n_mu_s, _ = shape.scattering
    expect_r = ((np.arange(n_r) + 0.5) / n_r)[:, None, None, None]
    expect_mu = ((np.arange(n_mu) + 0.5) / n_mu)[None, :, None, None]
    expect_mu_s = ((np.arange(n_mu_s) + 0.5) / n_mu_s)[None, None, :, None]
    assert np.allclose(uvwz[3], expect_r, atol=1e-9)
    # At r = bottom radius (first slice) every ground ray has length 0 and maps to one
    # texel (Bruneton's d_max == d_min case); all other texels map back onto themselves.
    assert np.allclose(uvwz[2][1:], np.broadcast_to(expect_mu, uvwz[2].shape)[1:], atol=1e-6)
    assert np.allclose(uvwz[2][0, n_mu // 2:], np.broadcast_to(expect_mu, uvwz[2].shape)[0, n_mu // 2:],
                       atol=1e-6)
    assert np.allclose(uvwz[1], expect_mu_s, atol=1e-6)


def test_bilinear_returns_texels_at_centres_and_blends_between():
    rng = np.random.default_rng(1)
    img = rng.random((5, 7, 3))
    u = (np.arange(7) + 0.5) / 7
    v = (np.arange(5) + 0.5) / 5
    assert np.allclose(sample_bilinear(img, u[None, :], v[:, None]), img)
    mid = sample_bilinear(img, 1.0 / 7, 0.5 / 5)  # halfway between texels 0 and 1 of row 0
    assert np.allclose(mid, 0.5 * (img[0, 0] + img[0, 1]))
    assert np.allclose(sample_bilinear(img, -1.0, 2.0), img[-1, 0])  # Extend


def test_geometric_mu_s_is_exact_for_an_exponential_and_linear_elsewhere():
    # Analytic limit: a table exponential in the μ_s texel index, f = e^{-a i}, is
    # reproduced exactly between the texels by the log-linear filter (the linear filter
    # overestimates its midpoint by cosh(a/2) − 1), and the other axes stay linear.
    n_r, n_mu, n_mu_s, n_nu = 3, 4, 6, 5
    a = 2.0
    i_s = np.arange(n_mu_s)
    lin_r = 1.0 + np.arange(n_r)
    t = (lin_r[:, None, None, None] * np.exp(-a * i_s)[None, None, :, None]
         * np.ones((n_r, n_mu, n_mu_s, n_nu)))[..., None]
    x = np.array([0.25, 1.5, 3.75])             # μ_s in texel units
    u_s = (x + 0.5) / n_mu_s
    u_r = np.full_like(x, (0.5 + 0.5) / n_r)    # halfway between r texels 0 and 1
    uvwz = (np.full_like(x, 0.3), u_s, np.full_like(x, 0.5), u_r)
    geometric = sample_4d(t, uvwz, geometric_mu_s=True)[:, 0]
    assert np.allclose(geometric, 1.5 * np.exp(-a * x), rtol=1e-12)
    linear = sample_4d(t, uvwz)[:, 0]
    assert np.allclose(linear[1], 1.5 * np.exp(-a * 1.5) * np.cosh(a / 2), rtol=1e-12)
    # Where an end is zero or negative the filter is the linear one (no log of 0).
    assert np.allclose(lerp_geometric(np.array([0.0, -1.0, 2.0]), np.array([4.0, 3.0, 8.0]), 0.5),
                       [2.0, 1.0, 4.0])


def test_log_cubic_mu_s_follows_the_twilight_fall():
    # Analytic limits for the run time's μ_s blend (sample_4d_log_mu_s, log_cubic_blend):
    # an exponential in the μ_s texel index, e^{-a i}, is exact (ln is linear, so every
    # PCHIP slope is the common difference); a Gaussian fall, e^{-b i²} (ln concave, as the
    # twilight sky's once the planet's shadow rises), within 2 % where the linear blend is
    # 31 % off and the log-linear one 3.7 %.
    from mie_core.lut.texture import log_cubic_blend, sample_4d_log_mu_s

    n_r, n_mu, n_mu_s, n_nu = 2, 3, 8, 4
    x = np.array([1.25, 2.5, 4.75, 5.5])              # μ_s in texel units
    uvwz = (np.full_like(x, 0.3), (x + 0.5) / n_mu_s, np.full_like(x, 0.5),
            np.full_like(x, 0.25))
    i_s = np.arange(n_mu_s, dtype=float)
    ones = np.ones((n_r, n_mu, n_mu_s, n_nu, 1))
    exp_table = np.exp(-1.5 * i_s)[None, None, :, None, None] * ones
    got = sample_4d_log_mu_s(exp_table, uvwz)[:, 0]
    assert np.allclose(got, np.exp(-1.5 * x), rtol=0.02)   # ε = 1 % of the largest texel
    exact = log_cubic_blend([np.exp(-1.5 * (np.floor(x) + k)) for k in (-1, 0, 1, 2)],
                            x - np.floor(x), floor=0.0)
    assert np.allclose(exact, np.exp(-1.5 * x), rtol=1e-12)
    gauss = np.exp(-0.15 * i_s ** 2)[None, None, :, None, None] * ones
    want = np.exp(-0.15 * x ** 2)
    cubic = sample_4d_log_mu_s(gauss, uvwz)[:, 0] / want - 1
    linear = sample_4d(gauss, uvwz)[:, 0] / want - 1
    loglin = sample_4d(gauss, uvwz, geometric_mu_s=True)[:, 0] / want - 1
    assert np.abs(cubic).max() < 0.02 < 0.1 < np.abs(linear).max()
    assert np.abs(cubic).max() < 0.5 * np.abs(loglin).max()   # 1.5 % against 3.7 %
    # Continuous as a texel goes to 0 (a shadow edge), between the middle two, linear on a
    # negative channel.
    lows = np.array([0.0, 1e-300, 1e-30, 1e-12])
    near = log_cubic_blend([lows, lows, np.full(4, 0.4), np.full(4, 0.5)], 0.55)
    assert np.allclose(near, near[0], rtol=1e-9) and 0 < near[0] < 0.55 * 0.4
    assert log_cubic_blend([-1.0, -1.0, 3.0, 3.0], 0.25) == pytest.approx(0.0)
    assert log_cubic_blend([0.0, 0.0, 0.0, 0.0], 0.5) == 0.0


def test_sample_4d_directions_is_sample_4d():
    # The multiple scattering's lookup of an order over the directions of each point
    # (its (r, μ_s) filter shared, the in-place lerps) against the plain quadrilinear
    # filter at every (point, direction), edges and clamping included.
    rng = np.random.default_rng(7)
    table = rng.random((5, 7, 6, 9, 4)).astype(np.float32)
    n_p, n_q = 70, 11                                # more points than one chunk (64)
    u_r, u_s = rng.uniform(-0.1, 1.1, (2, n_p, 1))
    u_nu, u_mu = rng.uniform(-0.1, 1.1, (2, n_p, n_q))
    got = sample_4d_directions(table, (u_nu, u_s, u_mu, u_r))
    want = sample_4d(table.astype(float), (u_nu, np.broadcast_to(u_s, (n_p, n_q)), u_mu,
                                           np.broadcast_to(u_r, (n_p, n_q))))
    assert got.shape == (n_p, n_q, 4)
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=2e-7)


def test_pack_unpack_round_trip():
    t = np.random.default_rng(2).random((3, 4, 5, 6, 3))
    packed = pack_4d(t)
    assert packed.shape == (12, 30, 3)
    assert np.array_equal(unpack_4d(packed, 3, 4, 5, 6), t)
    # Tile (i_nu = 2, i_r = 1) holds the (mu_s, mu) slice.
    assert np.array_equal(packed[4:8, 10:15], t[1, :, :, 2].reshape(4, 5, 3))


def test_single_scattering_positive_finite_and_dark_at_night(preview_bundle):
    from mie_core.runtime.evaluate import direction_from_angles, sky_rgb

    img = preview_bundle.image("scattering")
    assert np.all(np.isfinite(img)) and img.min() >= 0
    view = direction_from_angles(np.radians([0, 45, 80]), 0.0)
    day = sky_rgb(preview_bundle, view, direction_from_angles(np.radians(60), 0.0))
    night = sky_rgb(preview_bundle, view, direction_from_angles(np.radians(100), 0.0))
    assert np.all(night < 1e-2 * day)
    # The sky fades monotonically as the sun sinks from the horizon to 10° below it.
    zeniths = np.radians(np.linspace(90, 100, 21))
    fade = np.array([sky_rgb(preview_bundle, view, direction_from_angles(z, 0.0)) for z in zeniths])
    assert np.all(np.diff(fade, axis=0) <= 1e-12)


def test_bundle_verification_detects_corruption(tmp_path, preview_bundle):
    path = tmp_path / "b"
    write_bundle(path, {"x": 1}, {"t": {"RGB": np.ones((4, 5, 3))}})
    assert load_bundle(path).image("t").shape == (4, 5, 3)
    data = bytearray((path / "t.exr").read_bytes())
    data[-10] ^= 0xFF
    (path / "t.exr").write_bytes(bytes(data))
    with pytest.raises(BundleError, match="does not match its hash"):
        load_bundle(path)
    (path / "t.exr").unlink()
    with pytest.raises(BundleError, match="missing t.exr"):
        load_bundle(path)
    (path / "metadata.json").write_text("{not json")
    with pytest.raises(BundleError, match="corrupt bundle metadata"):
        load_bundle(path)


def test_failed_write_keeps_previous_bundle(tmp_path):
    path = tmp_path / "b"
    write_bundle(path, {"version": "good"}, {"t": {"RGB": np.ones((2, 2, 3))}})
    with pytest.raises(Exception):
        write_bundle(path, {"version": "bad"}, {"t": {"RGB": object()}})
    assert json.loads((path / "metadata.json").read_text())["version"] == "good"
    assert [p.name for p in tmp_path.iterdir()] == ["b"]  # no temporary leftovers


def test_bad_settings_are_named():
    with pytest.raises(MieSkyError, match="unknown quality tier 'fast'"):
        resolve_settings("fast")
    with pytest.raises(MieSkyError, match="scattering_size"):
        resolve_settings("preview", scattering_size=(8, 0, 16, 8))
    with pytest.raises(MieSkyError, match="within 360–830 nm"):
        resolve_settings("preview", wavelengths_nm=(300.0,))


def test_pchip_is_scipys_monotone_cubic():
    """mie_core's PCHIP (used on ln J in the multiple scattering) against the independent
    scipy.interpolate.PchipInterpolator (Fritsch & Carlson 1980): monotone data with
    plateaus and sign changes of the slope, unequal node spacing, the end intervals."""
    from scipy.interpolate import PchipInterpolator

    from mie_core.atmosphere.multiple_scattering import pchip

    rng = np.random.default_rng(7)
    x = np.sort(rng.random(12)) * 3.0
    y = np.cumsum(rng.normal(size=(12, 5, 3)), axis=0)
    y[4:6] = y[4]                                        # a plateau: derivative 0 there
    xi = np.linspace(x[0], x[-1], 101)
    np.testing.assert_allclose(pchip(x, y, xi), PchipInterpolator(x, y, axis=0)(xi),
                               rtol=0, atol=1e-12)
    two = rng.normal(size=(2, 4))                        # two nodes: a straight line
    np.testing.assert_allclose(pchip(x[:2], two, xi[:5] * 0 + x[:2].mean()),
                               np.broadcast_to(two.mean(axis=0), (5, 4)), atol=1e-12)


def test_mu_s_axis_gathers_texels_at_the_horizon():
    """The production μ_s axis with its horizon term (``mu_s_horizon_weight``): increasing
    from μ_s,min (0) to the zenith (1), its inverse exact at the texels, and within ±0.5° of
    the horizon more than twice the texels per degree of the same axis without the term
    (where a setting sun's single scattering changes fastest); the orders ≥ 2's coarse grid
    keeps the plain axis."""
    import dataclasses

    from mie_core.atmosphere.multiple_scattering import coarse_optics

    settings = resolve_settings("production")
    shape = precompute.table_shape(load_preset("earth-clear"), settings)
    assert shape.mu_s_horizon_weight == settings.mu_s_horizon_weight > 0
    plain = dataclasses.replace(shape, mu_s_horizon_weight=0.0)
    mu_s = np.cos(np.linspace(np.arccos(shape.mu_s_min), 0.0, 20001))
    x = geo.mu_s_unit(shape, mu_s)
    assert x[0] == pytest.approx(0.0, abs=1e-12) and x[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(x) > 0)
    n = shape.scattering[2]
    texels = np.arange(n) / (n - 1)
    assert np.allclose(geo.mu_s_unit(shape, geo.mu_s_from_unit(shape, texels)), texels,
                       atol=1e-9)
    # Texels per degree of sun elevation within ±0.5° of the horizon.
    band = np.sin(np.radians([-0.5, 0.5]))
    with_term = np.diff(geo.mu_s_unit(shape, band))[0] * (n - 1)
    without = np.diff(geo.mu_s_unit(plain, band))[0] * (n - 1)
    assert with_term > 2.0 * without, (with_term, without)
    preview = resolve_settings("preview", wavelengths_nm=(550.0,))
    atm = precompute.build_optics(load_preset("earth-clear"), preview)
    assert atm.shape.mu_s_horizon_weight > 0
    assert coarse_optics(atm, preview).shape.mu_s_horizon_weight == 0.0
