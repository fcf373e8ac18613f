"""Bruneton precompute (issue 4): analytic limits, energy conservation, stage caching and
hard cases.

References: Beer–Lambert transmittance of a constant-density path; the optically thin
single-scattering limit L = E β_sca d (per unit phase function); energy conservation of a
conservative atmosphere over a black ground (reflected + transmitted = incident flux,
Chandrasekhar 1950, Radiative Transfer, ch. 1)."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere import precompute
from mie_core.atmosphere.bake import compute_stages, fine_multiple_scattering
from mie_core.atmosphere.multiple_scattering import (OrderTables, direct_irradiance, irradiance_uv,
                                          order_radiance, sphere_quadrature)
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import load_preset, parse_spec
from mie_core.runtime.spectral_sky import SpectralSky
from mie_core.lut.texture import sample_bilinear

ROOT = Path(__file__).resolve().parent.parent
TINY = dict(transmittance_size=(64, 16), scattering_size=(6, 32, 8, 6),
            multiple_scattering_size=(4, 16, 8, 4), irradiance_size=(16, 6), directions=(8, 12),
            theta_samples=256)


def uniform_atmosphere(beta_sca, beta_abs=0.0, albedo=0.0, top=6420000.0):
    """A 60 km shell of constant density with one Rayleigh-phase absorbing/scattering gas."""
    return parse_spec({
        "name": "uniform", "body": "earth",
        "planet": {"bottom_radius": 6360000.0, "top_radius": top, "ground_albedo": albedo,
                   "solar_irradiance": 1.0},
        "constituents": [{"name": "gas", "optics": {
            "model": "manual", "beta_sca": beta_sca, "beta_abs": beta_abs, "phase": "rayleigh"},
            "density": {"kind": "tabulated", "altitudes": [0.0, 1e6], "values": [1.0, 1.0]}}],
    })


def test_constant_density_path_obeys_beer_lambert():
    spec = uniform_atmosphere(1e-5, 2e-6)
    atm = precompute.build_optics(spec, resolve_settings("preview", **TINY))
    shape = atm.shape
    for r, mu in [(shape.bottom_radius, 1.0), (shape.bottom_radius, 0.2), (6.39e6, -0.05)]:
        ell = precompute.optical_length_to_top(shape, atm.densities, r, mu, 200)[0]
        d = float(geo.distance_to_top(shape, r, mu))
        assert ell == pytest.approx(d, rel=1e-9)  # ρ = 1: optical length is the distance
        t = precompute.transmittance_from_optical_length(np.array([ell]), atm.beta_ext)
        assert t == pytest.approx(np.exp(-1.2e-5 * d), rel=1e-9)


def test_optically_thin_single_scattering():
    # L/P = E β_sca d when β d ≪ 1 (here 6e-5): zenith and a slant ray, sun overhead.
    spec = uniform_atmosphere(1e-9)
    settings = resolve_settings("preview", **TINY)
    atm = precompute.build_optics(spec, settings)
    ol = precompute.compute_optical_length_table(atm, 100)
    _, (single,) = precompute.compute_single_scattering(atm, ol, 40)  # 'manual' is a particle model
    r, mu, mu_s, nu, ground = precompute.scattering_coordinates(atm.shape)
    j = atm.shape.scattering[1] // 2  # first sky-half μ texel: μ = 1 at r = R0
    assert mu[0, j, -1, 0] == pytest.approx(1.0) and mu_s[0, 0, -1, 0] == pytest.approx(1.0)
    d = float(geo.distance_to_top(atm.shape, r[0, j, 0, 0], 1.0))
    assert single[0, j, -1, 0, 0] == pytest.approx(1e-9 * d, rel=1e-4)
    k = j + 5
    d = float(geo.distance_to_top(atm.shape, r[0, k, -1, 0], mu[0, k, -1, 0]))
    assert single[0, k, -1, 0, 0] == pytest.approx(1e-9 * d, rel=1e-3)


def _conservative_stages(**overrides):
    """Rayleigh-only Earth, black ground, no absorption."""
    spec = load_preset("earth-rayleigh")
    spec = dataclasses.replace(spec, planet=dataclasses.replace(spec.planet, ground_albedo=0.0))
    settings = resolve_settings("preview", order_threshold=0.0,
                                multiple_scattering_size=(8, 64, 16, 8), directions=(16, 24),
                                **overrides)
    return settings, compute_stages(spec, settings, None)


@pytest.fixture(scope="module")
def conservative():
    """10 orders, no geometric tail."""
    return _conservative_stages(orders=10, geometric_tail=False)


def _energy_balance(settings, stages):
    """(light leaving the top + absorbed by the black ground) / sunlight in, at μ_s = 1, 0.5:
    1 for a conservative atmosphere (no absorption anywhere but the ground)."""
    atm = stages["atm"]
    shape = atm.shape
    multiple = OrderTables(shape, 2, delta_scattering=fine_multiple_scattering(stages, settings))
    single = OrderTables(shape, 1, stages["single_molecular"], (), ())
    q = sphere_quadrature(32, 48, hemisphere=True)
    out = []
    for mu_s in (1.0, 0.5):
        r = np.full(q.mu.shape, shape.top_radius - 1.0)
        mu = -q.mu
        nu = mu * mu_s + np.sqrt(1 - mu ** 2) * np.sqrt(1 - mu_s ** 2) * np.cos(q.phi)
        args = (r, mu, np.full_like(mu, mu_s), nu)
        up = (q.weight * q.mu) @ (order_radiance(single, *args) + order_radiance(multiple, *args))
        u, v = irradiance_uv(shape, shape.bottom_radius, mu_s)
        diffuse = sample_bilinear(stages["irradiance"], u, v)
        direct = direct_irradiance(atm, stages["optical_length"], np.array(shape.bottom_radius),
                                   np.array(mu_s))
        out.append((up + direct + diffuse) / (atm.solar * mu_s))
    return np.array(out)


def test_energy_is_conserved(conservative):
    balance = _energy_balance(*conservative)
    assert np.all(np.abs(balance - 1.0) < 0.01), balance


def test_geometric_tail_conserves_energy_with_three_orders():
    """Orders 4, 5, … as the geometric continuation of order 3: the same balance within 1 %
    (measured: 0.54 % at 440 nm, 10 orders 0.39 %), which order 3 alone misses (1.5 % at
    μ_s = 1, 3.0 % at 0.5, 440 nm)."""
    with_tail = _energy_balance(*_conservative_stages(orders=3, geometric_tail=True))
    without = _energy_balance(*_conservative_stages(orders=3, geometric_tail=False))
    assert np.all(np.abs(with_tail - 1.0) < 0.01), with_tail
    assert np.max(np.abs(without - 1.0)) > 0.01, without


def test_each_order_is_smaller_than_the_last(conservative):
    _, stages = conservative
    e = np.array(stages["order_energy"])
    assert len(e) == 9 and np.all(e > 0) and np.all(np.diff(e) < 0)


def test_stage_cache_reruns_only_what_changed(tmp_path):
    spec = load_preset("earth-rayleigh")
    settings = resolve_settings("preview", **TINY)
    first = compute_stages(spec, settings, tmp_path)
    assert not any(first["cached"].values())
    again = compute_stages(spec, settings, tmp_path)  # e.g. a new date: nothing re-runs
    assert all(again["cached"].values())
    brighter = dataclasses.replace(spec, planet=dataclasses.replace(spec.planet, ground_albedo=0.3))
    third = compute_stages(brighter, settings, tmp_path)
    assert third["cached"] == {"optics": True, "transmittance": True, "single_scattering": True,
                               "coarse_single_scattering": True, "multiple_scattering": False}
    # A truncated cache file is recomputed, not trusted.
    f = tmp_path / f"multiple_scattering-{first['hashes']['multiple_scattering']}.npz"
    f.write_bytes(f.read_bytes()[:100])
    fourth = compute_stages(spec, settings, tmp_path)
    assert fourth["cached"] == {"optics": True, "transmittance": True, "single_scattering": True,
                                "coarse_single_scattering": True, "multiple_scattering": False}
    assert f.stat().st_size > 100  # rewritten whole



def test_stage_files_saved_in_the_background_hold_the_results_and_report_failures(tmp_path,
                                                                                  monkeypatch):
    """The stage files are written on a background thread while the bake goes on
    (``StageCache.save_later``): each file holds exactly the arrays the bake used, and a
    write that fails (here: no space left) is the bake's error, not lost with its thread."""
    from mie_core.atmosphere import bake as bake_mod
    from mie_core.errors import MieSkyError

    spec = load_preset("earth-rayleigh")
    settings = resolve_settings("preview", **TINY)
    st = compute_stages(spec, settings, tmp_path)
    saved = np.load(tmp_path / f"single_scattering-{st['hashes']['single_scattering']}.npz")
    assert np.array_equal(saved["molecular"], st["single_molecular"])
    saved = np.load(tmp_path / f"transmittance-{st['hashes']['transmittance']}.npz")
    assert np.array_equal(saved["optical_length"], st["optical_length"])

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bake_mod.np, "savez", full_disk)
    with pytest.raises(MieSkyError, match="cannot write the stage cache file.*No space left"):
        compute_stages(spec, settings, tmp_path / "other")
    assert not list((tmp_path / "other").glob("*.npz"))       # nothing half-written
    # A bake waits for its last saves after the assembly: the error still ends it, and no
    # bundle is left behind.
    with pytest.raises(MieSkyError, match="cannot write the stage cache file.*No space left"):
        bake_mod.bake(spec, settings, tmp_path / "bundle", cache_dir=tmp_path / "third")
    assert not (tmp_path / "bundle").exists()
    assert not list((tmp_path / "third").glob("*.npz"))
    monkeypatch.undo()
    # Cancelled as the images are assembled: the stage files are written whole (waited
    # for), and the next bake loads every stage.
    BakeCancelled = bake_mod.BakeCancelled

    def cancel_at_write(stage, fraction):
        if stage == "write":
            raise BakeCancelled()

    with pytest.raises(BakeCancelled):
        bake_mod.bake(spec, settings, tmp_path / "bundle", progress=cancel_at_write,
                      cache_dir=tmp_path / "fourth")
    assert all(compute_stages(spec, settings, tmp_path / "fourth")["cached"].values())

def _finite_nonneg(a):
    return np.all(np.isfinite(a)) and np.all(a >= 0)


def test_hard_cases_stay_finite(tmp_path):
    # A Martian dust storm (τ ≈ 10), a zero-density constituent, sun 10° below the horizon,
    # observers at and far above the top, rays grazing the horizon.
    spec = load_preset("mars-dust")
    storm = dataclasses.replace(spec, constituents=(
        dataclasses.replace(spec.constituents[0], amount=0.0),
        dataclasses.replace(spec.constituents[1], amount=70.0)))
    settings = resolve_settings("preview", **TINY, orders=4)
    sky = SpectralSky(storm, settings, tmp_path)
    tau = sky.stages["optical_length"][0, 0, 1] * sky.atm.beta_ext[1]
    assert tau.max() > 9.0  # a vertical path from the ground
    shape = sky.shape
    R0, R1 = shape.bottom_radius, shape.top_radius
    mu_h = -np.sqrt(1 - (R0 / (R0 + 10.0)) ** 2)  # horizon seen from 10 m
    mu = np.array([1.0, 0.3, 1e-6, -1e-6, mu_h + 1e-6, mu_h - 1e-6, -0.5, -1.0])
    for r in (R0 + 10.0, R1, R1 + 1e5):
        for sun_zenith in (0.0, 60.0, 89.9, 90.0, 100.0):
            mu_s = np.cos(np.radians(sun_zenith))
            for nu_rel in (-1.0, 0.0, 1.0):
                s = np.sqrt((1 - mu ** 2) * (1 - mu_s ** 2))
                nu = mu * mu_s + nu_rel * s
                rad = sky.sky_radiance(r, mu, mu_s, nu)
                assert _finite_nonneg(rad), (r, sun_zenith, nu_rel, rad)
                assert _finite_nonneg(sky.transmittance(r, mu))
            assert _finite_nonneg(sky.sky_irradiance(r, mu_s))
            assert _finite_nonneg(sky.sun_irradiance(r, mu_s))
    night = sky.sky_radiance(R0 + 10.0, 1.0, np.cos(np.radians(100.0)), 0.0)
    day = sky.sky_radiance(R0 + 10.0, 1.0, 1.0, 1.0)
    assert np.all(night < 1e-2 * day)


def test_no_banding_around_a_sharp_forward_peak(tmp_path):
    # The Martian dust's aureole: radiance against the angle from the sun must fall
    # smoothly, without the rings a coarse ν axis would print (second differences small).
    spec = load_preset("mars-dust")
    sky = SpectralSky(spec, resolve_settings("preview", **{**TINY, "theta_samples": 1024}),
                      tmp_path)
    r = spec.planet.bottom_radius + 10.0
    mu_s = np.cos(np.radians(50.0))
    angles = np.radians(np.linspace(1.0, 40.0, 200))
    # Rays in the sun's vertical plane, above it.
    mu = np.cos(np.radians(50.0) - angles)
    nu = np.cos(angles)
    lum = sky.luminance(sky.sky_radiance(r, mu, mu_s, nu))
    assert np.all(np.diff(lum) < 0), "the aureole must fall monotonically away from the sun"
    curvature = np.abs(np.diff(np.log(lum), 2))
    assert curvature.max() < 0.05


def test_rain_phase_function_at_1024_samples_stays_stable(tmp_path):
    spec = load_preset("earth-rain")
    settings = resolve_settings("preview", **{**TINY, "theta_samples": 1024}, orders=2)
    sky = SpectralSky(spec, settings, tmp_path)
    phase = sky.atm.particles[0].phase
    assert phase.shape[1] == 1024 and _finite_nonneg(phase)
    mu = np.linspace(-1, 1, 101)
    rad = sky.sky_radiance(spec.planet.bottom_radius + 10.0, mu, 0.5, mu * 0.5)
    assert _finite_nonneg(rad)


def test_sky_command_contract(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "mie_core", "sky", "--preset", "earth-rayleigh", "--tier", "preview",
         "--altitude", "0", "--sun-zenith", "30,60", "--view-zenith", "0,100", "--azimuth", "45",
         "--wavelengths", "680,550,440", "--cache", str(tmp_path), "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    records = json.loads(out.stdout)
    assert len(records) == 4
    keys = {"altitude_m", "sun_zenith_deg", "view_zenith_deg", "azimuth_deg", "wavelengths_nm",
            "radiance", "transmittance", "sun_irradiance", "sky_irradiance", "rgb", "luminance"}
    assert all(keys <= set(r) for r in records)
    up = [r for r in records if r["view_zenith_deg"] == 0]
    down = [r for r in records if r["view_zenith_deg"] == 100]
    assert all(r["wavelengths_nm"] == [680.0, 550.0, 440.0] for r in records)
    assert all(r["radiance"][2] > r["radiance"][0] for r in up)  # blue sky
    assert all(r["transmittance"] == [0.0, 0.0, 0.0] for r in down)  # hits the ground
    bad = subprocess.run([sys.executable, "-m", "mie_core", "sky", "--altitude", "-5",
                          "--sun-zenith", "30", "--view-zenith", "0", "--azimuth", "0", "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--altitude -5 is out of range" in bad.stderr


@pytest.mark.parametrize("preset", ["earth-haze", "mars-dust"])
def test_sun_narrowed_bake_keeps_the_full_bakes_texels(tmp_path, preset):
    """A bake for suns above 35° crops the μ_s axis to the full axis's own texels (their μ_s
    are the full axis's, exactly) and bakes fewer of them; the sky it gives for any sun
    from 35° to the zenith is the full bake's, within 1e-4 (reference: the full bake of
    the same preset and tier: the cropped tables are a sub-block of its texels, and the
    margin keeps every sun the multiple scattering gathers from)."""
    import math

    from mie_core.atmosphere.bake import bake
    from mie_core.lut.bundle import load_bundle
    from mie_core.runtime.evaluate import bundle_shape, direction_from_angles, sky_rgb

    full_s = resolve_settings("preview")
    narrow_s = resolve_settings("preview", min_sun_elevation=math.radians(35.0))
    full = load_bundle(bake(load_preset(preset), full_s, tmp_path / "full"))
    narrow = load_bundle(bake(load_preset(preset), narrow_s, tmp_path / "narrow"))
    fs, ns = bundle_shape(full), bundle_shape(narrow)
    n_full, n = fs.scattering[2], ns.scattering[2]
    # Fewer texels (the μ_s axis gives half its length to the sun's zenith angle, so a
    # daytime crop keeps more of them than on Bruneton's twilight-heavy axis: 8–10 of 16).
    assert fs.mu_s_start == 0.0 and 0.0 < ns.mu_s_start < 1.0 and 2 <= n < n_full
    k = n_full - n
    full_mu_s = geo.mu_s_from_unit(fs, np.arange(n_full) / (n_full - 1))
    assert np.allclose(geo.mu_s_from_unit(ns, np.arange(n) / (n - 1)), full_mu_s[k:], atol=1e-12)
    lowest = math.radians(35.0) - precompute.sun_elevation_margin(fs.bottom_radius, fs.top_radius)
    assert full_mu_s[k] <= math.sin(lowest) < full_mu_s[k + 1]
    rng = np.random.default_rng(5)
    z = rng.uniform(-1, 1, 3000)
    a = rng.uniform(0, 2 * np.pi, 3000)
    dirs = np.stack([np.sqrt(1 - z * z) * np.sin(a), np.sqrt(1 - z * z) * np.cos(a), z], -1)
    for elevation in (35.0, 50.0, 89.0):
        sun = direction_from_angles(math.radians(90 - elevation), math.radians(30))
        ref = sky_rgb(full, dirs, sun, 200.0, ground="lit")
        got = sky_rgb(narrow, dirs, sun, 200.0, ground="lit")
        assert np.allclose(got, ref, rtol=1e-4, atol=1e-9 * ref.max()), elevation


@pytest.mark.parametrize("dtau", [0.0, 1e-5, 0.3, 0.49, 0.51, 2.0, 4.0, 10.0, 30.0])
def test_segment_weights(dtau):
    """∫₀¹ e^{−Δτ x} g(x) dx = w₀ g(0) + w_½ g(½) + w₁ g(1) for every quadratic g up to
    Δτ = 2 (the rule's switch is at 2.7), on both sides of the switch from the series to
    the closed forms (Δτ = 0.5), and for every linear g with all weights ≥ 0 beyond (where
    a quadratic's far weight is negative and a steeply growing g made a fog's sky
    negative): against a 40-node Gauss-Legendre quadrature (numpy; exact to round-off for
    this smooth integrand)."""
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    weights = precompute.segment_weights(np.array(dtau))
    assert min(float(v) for v in weights) >= 0.0
    shapes = [lambda t: np.ones_like(t), lambda t: t, lambda t: 3.0 - 2.0 * t]
    if dtau <= 2.0:
        shapes += [lambda t: t * t, lambda t: 3.0 - 2.0 * t + 5.0 * t * t]
    for g in shapes:
        exact = float(np.sum(w * np.exp(-dtau * x) * g(x)))
        ours = float(sum(wi * g(np.array(xi)) for wi, xi in zip(weights, (0.0, 0.5, 1.0))))
        assert ours == pytest.approx(exact, rel=1e-12, abs=1e-15), (dtau, ours, exact)


@pytest.mark.parametrize("preset", ["earth-bruneton", "mars-dust"])
def test_distinct_rays_stand_for_every_texel(preset):
    """The single scattering and the orders ≥ 2's view-ray integral march only each μ
    row's distinct (μ_s, ν) rays (``precompute.distinct_rays``) and copy each to the texels
    that repeat it: every texel of the production grid must get its own (μ_s, ν) back, and
    the rays must be distinct within each (μ, μ_s) row — that is, exactly numpy's
    ``np.unique`` of the clamped ν there (an independent count)."""
    shape = precompute.table_shape(load_preset(preset), resolve_settings("production"))
    _, _, mu_s4, nu4, _ = geo.scattering_coordinates(shape)
    n_r, n_mu, n_mu_s, n_nu = shape.scattering
    mu_s_axis = mu_s4[0, 0, :, 0]
    for k in (0, n_r - 1):
        nu = nu4[k]
        rays, mus_u, nu_u = precompute.distinct_rays(nu, mu_s_axis)
        rows = np.arange(n_mu)[:, None]
        assert np.array_equal(nu_u[rows, rays].reshape(nu.shape), nu)
        assert np.array_equal(mus_u[rows, rays].reshape(nu.shape),
                              np.broadcast_to(mu_s_axis[None, :, None], nu.shape))
        counts = [sum(np.unique(nu[j, i]).size for i in range(n_mu_s)) for j in range(n_mu)]
        assert np.array_equal(rays.max(axis=1) + 1, counts)
        # About half the texels lie outside the (μ, ν) band: the saving is real.
        assert sum(counts) < 0.6 * n_mu * n_mu_s * n_nu


def test_mu_s_levels_refine_only_where_the_sun_is_low():
    """The view-ray integral's J table has MU_S_REFINE levels per coarse μ_s interval
    below MU_S_REFINE_BELOW and the coarse texels themselves above (every coarse texel is a
    level, so the refined table agrees with the coarse one there)."""
    from mie_core.atmosphere import multiple_scattering as ms

    elevations = np.radians(np.array([-20.0, -9.0, -1.0, 2.0, 6.0, 9.9, 11.0, 30.0, 90.0]))
    levels = ms._mu_s_levels(np.sin(elevations))
    assert np.all(np.diff(levels) > 0)
    assert set(range(elevations.size)) <= set(levels.tolist())
    refined = np.count_nonzero(np.sin(elevations[1:]) < ms.MU_S_REFINE_BELOW)   # 5 here
    assert refined == 5
    assert levels.size == elevations.size + refined * (ms.MU_S_REFINE - 1)
    assert np.allclose(np.diff(levels)[:refined * ms.MU_S_REFINE], 1.0 / ms.MU_S_REFINE)
    assert np.allclose(np.diff(levels)[refined * ms.MU_S_REFINE:], 1.0)


@pytest.mark.parametrize("preset", ["earth-bruneton", "mars-dust"])
def test_band_edge_is_read_on_the_edge(preset):
    """``parametrisation.fit_nu_edge``: for a light linear in ν along each (r, μ, μ_s) row
    (an analytic case: the true light near the band's edge, ν − ν_edge ∝ ψ², is linear
    in ν), whose texels outside the band hold their edge's value as the tables' do, the
    table's own linear filter in u_ν must then read the exact light on both edges of
    every row whose edge lies at least NU_EDGE_MIN_SHARE of a texel interval beyond its
    last texel inside; the texels inside stay untouched. Before the fit, the filter on the
    edge blended the edge's value with the inside texel's."""
    shape = precompute.table_shape(load_preset(preset), resolve_settings("production"))
    r4, mu4, mu_s4, nu4, _ = geo.scattering_coordinates(shape)
    nominal = geo.nominal_scattering_coordinates(shape)[3]
    valid = np.abs(nu4 - nominal) < 1e-9

    def light(nu):                     # two channels, both linear in ν
        return np.stack([2.0 + nu, 5.0 - 3.0 * nu], axis=-1)

    table = light(nu4)                 # outside: the clamped ν, the edge's light
    before = table.copy()
    geo.fit_nu_edge(table, mu4, mu_s4, valid, ~valid)
    assert np.array_equal(table[valid], before[valid])
    n_nu = shape.scattering[3]
    th_v, th_s = np.arccos(mu4[..., 0]), np.arccos(mu_s4[..., 0])
    worst = {}
    for name, theta in (("far", np.minimum(th_v + th_s, 2 * np.pi - th_v - th_s)),
                        ("near", np.abs(th_v - th_s))):
        x = geo.nu_unit(np.cos(theta)) * (n_nu - 1)          # the edge in texel units
        k = np.clip(np.floor(x).astype(int), 0, n_nu - 2)
        f = x - k
        lo = np.take_along_axis(table, k[..., None, None], axis=3)[..., 0, :]
        hi = np.take_along_axis(table, k[..., None, None] + 1, axis=3)[..., 0, :]
        read = lo + (hi - lo) * f[..., None]
        # The rows whose edge lies between two texels, one inside and one outside, far
        # enough beyond the inside one.
        k_in = np.where(name == "far", k + 1, k)
        inside = np.take_along_axis(valid, k_in[..., None], axis=-1)[..., 0]
        share = np.where(name == "far", 1.0 - f, f)
        rows = inside & (share >= geo.NU_EDGE_MIN_SHARE) & valid.any(axis=-1)
        rows &= (f > 1e-6) & (f < 1 - 1e-6)
        assert rows.sum() > 100
        err = np.abs(read - light(np.cos(theta)))[rows]
        worst[name] = float(err.max())
        raw_lo = np.take_along_axis(before, k[..., None, None], axis=3)[..., 0, :]
        raw_hi = np.take_along_axis(before, k[..., None, None] + 1, axis=3)[..., 0, :]
        raw = raw_lo + (raw_hi - raw_lo) * f[..., None]
        worst[name + " before"] = float(np.abs(raw - light(np.cos(theta)))[rows].max())
    print(preset, worst)
    # (The edge's angle from arccos near the sun and the zenith: rounding ~1e-5 of the
    # light's scale of 1; the blend before the fit missed it by 0.15.)
    assert worst["far"] < 1e-4 and worst["near"] < 1e-4, worst
    assert worst["far before"] > 1e-2 and worst["near before"] > 1e-2, worst


def _layered_optics(scale_heights, tier="production"):
    """AtmosphereOptics of an 80 km Earth-sized shell with one manual constituent per
    density (``scale_heights``: metres for an exponential, None for a constant density)."""
    spec = parse_spec({
        "name": "layers", "body": "earth",
        "planet": {"bottom_radius": 6360000.0, "top_radius": 6440000.0, "ground_albedo": 0.1,
                   "solar_irradiance": 1.0},
        "constituents": [{"name": f"c{i}", "optics": {
            "model": "manual", "beta_sca": 1e-5, "beta_abs": 0.0, "phase": "rayleigh"},
            "density": ({"kind": "exponential", "scale_height": h} if h is not None else
                        {"kind": "tabulated", "altitudes": [0.0, 1e6], "values": [1.0, 1.0]})}
            for i, h in enumerate(scale_heights)],
    })
    settings = resolve_settings(tier)
    return precompute.build_optics(spec, settings, optics=()), settings


def test_thick_intervals_split_and_their_optical_depth():
    """``split_intervals``' optical-depth rule and ``interval_optical_depths``: a molecular
    atmosphere of one exponential layer (H = 8 km) has, per interval [h_a, h_b] of the r
    axis, τ = β H (e^(−h_a/H) − e^(−h_b/H)) (analytic), at its most opaque wavelength;
    none of Earth's thin intervals splits by optical depth, the dust storm's lowest three
    (τ ≈ 1.5, 1.8, 1.1 > 0.5) do, and only the storm and the fog count as thick."""
    from mie_core.atmosphere import multiple_scattering as ms
    from mie_core.atmosphere.spec import load_preset

    settings = resolve_settings("production", theta_samples=64)
    spec = load_preset("earth-rayleigh")
    atm = precompute.build_optics(spec, settings)
    n_r = settings.multiple_scattering_size[0]
    R0, R1 = atm.shape.bottom_radius, atm.shape.top_radius
    rho = np.sqrt(R1 ** 2 - R0 ** 2) * np.arange(n_r) / (n_r - 1)
    h = np.sqrt(rho ** 2 + R0 ** 2) - R0
    assert len(atm.optics) == 1
    H = 8000.0
    assert abs(float(np.ravel(atm.densities[0](np.array([H])))[0]) - np.exp(-1.0)) < 1e-9
    beta = float(atm.beta_ext.max())
    analytic = beta * H * (np.exp(-h[:-1] / H) - np.exp(-h[1:] / H))
    np.testing.assert_allclose(ms.interval_optical_depths(atm, n_r), analytic, rtol=1e-3)
    for preset, split, thick in (("earth-rayleigh", 0, False), ("mars-dust", 0, False),
                                 ("mars-storm", 3, True), ("earth-fog", 2, True)):
        atm = precompute.build_optics(load_preset(preset), settings)
        assert ms.split_intervals(atm, n_r) == split, preset
        assert ms.optically_thick(atm, settings) is thick, preset


def test_ground_interval_splits_only_under_a_layer_thinner_than_it():
    """``split_intervals``: some exactly where an exponential layer's scale height H is
    below the lowest r interval's height h₁ (its density then falls by more than e within
    it), h₁ from the ρ-uniform r axis: h₁ = √(ρ₁² + R²) − R, ρ₁ = √(R_top² − R²)/(n − 1);
    then the intervals whose bottom lies below 2H."""
    from mie_core.atmosphere import multiple_scattering as ms

    R0, R1, n_r = 6360000.0, 6440000.0, 8
    rho_1 = np.sqrt(R1 ** 2 - R0 ** 2) / (n_r - 1)
    h_1 = np.sqrt(rho_1 ** 2 + R0 ** 2) - R0                      # 1.64 km
    assert 1600.0 < h_1 < 1700.0
    h_2 = np.sqrt(4.0 * rho_1 ** 2 + R0 ** 2) - R0                # 6.6 km: interval 2's bottom
    for heights, split in [((8000.0,), 0), ((8000.0, 0.95 * h_1), 2), ((8000.0, 0.45 * h_1), 1),
                           ((8000.0, 1.05 * h_1), 0), ((None,), 0)]:
        atm, _ = _layered_optics(heights)
        assert ms.split_intervals(atm, n_r) == split, heights
    assert 2.0 * 0.95 * h_1 < h_2                                  # so interval 2 is not split
    # The doubled coarse grid, and the rows its orders are computed at.
    atm, settings = _layered_optics((8000.0, 1200.0))
    coarse = ms.coarse_optics(atm, settings)
    assert coarse.shape.scattering[0] == 2 * n_r - 1
    assert ms.density_rows(coarse, settings).tolist() == [0, 1, 2, 3, 4, 6, 8, 10, 12, 14]
    off = dataclasses.replace(settings, split_ground_interval=False)
    assert ms.coarse_optics(atm, off).shape.scattering[0] == n_r
    assert ms.density_rows(ms.coarse_optics(atm, off), off).tolist() == list(range(n_r))
    # The coarse stage's grid depends on the setting, so its cache key does (not the full
    # grid's single scattering).
    from mie_core.atmosphere.bake import _stage_keys

    spec = load_preset("earth-haze")
    on, no = (_stage_keys(spec, s)["stages"] for s in (settings, off))
    assert on["single_scattering"] == no["single_scattering"]
    assert on["coarse_single_scattering"] != no["coarse_single_scattering"]


def test_filled_rows_are_the_undoubled_grids_linear_blend():
    """``_fill_rows``: a table linear in the texel index along r is reproduced exactly from
    the computed rows, which are kept as they are."""
    from mie_core.atmosphere import multiple_scattering as ms

    rows = np.array([0, 1, 2, 3, 4, 6, 8, 10, 12, 14])
    full = (np.arange(15.0)[:, None] * np.array([2.0, -0.5]) + 3.0).astype(np.float32)
    filled = ms._fill_rows(full[rows], rows, 15)
    assert np.array_equal(filled[rows], full[rows])
    assert np.allclose(filled, full, rtol=0, atol=1e-6)


def test_sun_quadrature_cells_tile_the_sphere():
    """J's quadrature (``multiple_scattering.sun_quadrature``): the weights are the cells'
    solid angles, which tile the sphere (4π, analytic), the cells' 3 × 3 sub-directions
    lie inside their own cell, and t ↔ θ' round-trips with θ' one smooth, increasing map
    of [0, 1] onto [0, π] (its slope continuous where the two quadratics meet)."""
    from mie_core.atmosphere import multiple_scattering as ms

    n_t, n_psi = 24, 48
    q = ms.sun_quadrature(n_t, n_psi)
    assert q.weight.sum() == pytest.approx(4.0 * np.pi, rel=1e-12)
    _, edges = ms._sun_t_nodes(n_t)
    vec, wts = ms._sun_cell_subsamples(n_t, n_psi)
    theta_sub = np.arccos(np.clip(vec[..., 2], -1.0, 1.0)).reshape(n_t, n_psi, -1)
    lo, hi = ms.theta_of_t(edges[:-1]), ms.theta_of_t(edges[1:])
    assert np.all((theta_sub >= lo[:, None, None]) & (theta_sub <= hi[:, None, None]))
    assert np.allclose(wts.sum(axis=1), 1.0)
    t = np.linspace(0.0, 1.0, 1001)
    theta = ms.theta_of_t(t)
    assert theta[0] == 0.0 and theta[-1] == pytest.approx(np.pi)
    assert np.all(np.diff(theta) > 0)
    assert np.allclose(ms.t_of_theta(theta), t, atol=1e-12)
    a = ms.SUN_SIDE_SHARE
    assert ms._dtheta_dt(a - 1e-12) == pytest.approx(ms._dtheta_dt(a + 1e-12))
    assert np.allclose(np.gradient(theta, t)[1:-1], ms._dtheta_dt(t)[1:-1], rtol=1e-2)


def test_extra_orders_only_while_the_order_ratio_still_grows():
    """The thick-atmosphere rule of compute_multiple_scattering: one more order where the
    whole grid's order ratio is above THICK_RATIO *and* still growing (a dust storm: red
    0.73, 0.78, 0.81 over orders 4–6), not where it is falling (Earth's 360 nm: 0.506,
    0.503 over orders 4–5, which a geometric tail fits); with no earlier pair to compare,
    any ratio above it."""
    from mie_core.atmosphere import multiple_scattering as ms

    def orders(*ratios):
        """Per-order J means (1, 1, L) with these successive ratios (one row per λ)."""
        j = [np.ones((1, 1, len(ratios[0])))]
        for q in ratios:
            j.append(j[-1] * np.asarray(q))
        return j

    storm = orders([0.6, 0.2], [0.725, 0.2], [0.782, 0.2])
    earth = orders([0.48, 0.2], [0.506, 0.2], [0.503, 0.2])
    thin = orders([0.3, 0.2], [0.32, 0.2], [0.33, 0.2])
    assert ms._still_thickening(storm)
    assert not ms._still_thickening(earth)
    assert not ms._still_thickening(thin)
    assert ms._still_thickening(orders([0.55, 0.2]))
    assert not ms._still_thickening(orders([0.45, 0.2]))


@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
@pytest.mark.parametrize("tier", ["preview", "production"])
def test_j_lookups_mu_s_level_map_matches_the_composite_mapping(preset, tier):
    """The view-ray integral of orders ≥ 2 reads each sample's μ_s level of its J table
    from even nodes of the sun's zenith angle (``multiple_scattering._mu_s_level_map``), in
    place of the composite it tabulates: the axis mapping (``parametrisation.mu_s_unit``),
    the texel filter and the refined levels (``_mu_s_levels``). On the coarse grid (whose
    μ_s axis the orders ≥ 2 and their result share), at 400 000 suns from the zenith to
    the nadir and at the texels themselves: within 4e-4 of a level everywhere (the kinks
    of the composite fall between nodes 4.8e-5 rad apart; measured 3.4e-4) and within 2e-7
    for 99 % of them (measured 8e-8)."""
    from mie_core.atmosphere import multiple_scattering as ms
    from mie_core.lut.texture import axis_index

    settings = resolve_settings(tier)
    full = precompute.build_optics(load_preset(preset), settings, optics=()).shape
    coarse = dataclasses.replace(full, scattering=tuple(settings.multiple_scattering_size),
                                 rho_range=None, mu_s_start=0.0, mu_s_horizon_weight=0.0)
    n_nodes = ms.MU_S_LEVEL_MAP_NODES
    for shape in (coarse, ms.result_shape(coarse, settings)):
        n = shape.scattering[2]
        mu_s_axis = geo.scattering_coordinates(shape)[2][0, 0, :, 0]
        levels = ms._mu_s_levels(mu_s_axis)
        table = ms._mu_s_level_map(shape, levels)
        mu_s = np.concatenate([np.cos(np.linspace(0.0, np.pi, 400_001)), mu_s_axis])
        i_s, f_s = axis_index(geo.tex_coord(geo.mu_s_unit(shape, mu_s), n), n)
        exact = np.interp(i_s + f_s, levels, np.arange(levels.size, dtype=float))
        x = np.arccos(mu_s) * (n_nodes / np.pi)
        k = np.minimum(x.astype(np.intp), n_nodes - 1)
        ours = table[k] + (x - k) * (table[k + 1] - table[k])
        err = np.abs(ours - exact)
        print(preset, tier, shape.scattering, "max", err.max(), "99 %", np.quantile(err, 0.99))
        assert err.max() < 4e-4
        assert np.quantile(err, 0.99) < 2e-7
