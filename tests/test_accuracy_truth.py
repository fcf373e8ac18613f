"""The tables against an independent truth (issue 13), where the eye looks.

References, none of them the project's precompute (``tests/truth``):

- single scattering: the direct quadrature along the view ray with the sun's transmittance
  integrated along its own ray (``truth.single_scattering``; converged to < 1e-4, see
  test_truth_single_scattering.py);
- all orders: that integral plus the Monte Carlo path tracer's orders ≥ 2
  (``truth.monte_carlo``; validated against analytic limits, Chandrasekhar's semi-infinite
  isotropic layer and a deterministic order-2 quadrature in test_truth_monte_carlo.py);
- order 2: that deterministic quadrature (``truth.order2_quadrature``), its values kept in
  ``benchmarks/truth-cache`` with the Monte Carlo's (keyed by the truth's atmosphere and
  version: :func:`~tests.truth.order2_quadrature.order2_cached`).

Ours: :class:`mie_core.runtime.spectral_sky.SpectralSky`, the spectral sky the ``sky``
command prints, from the production tier's tables at 680, 550 and 440 nm.

Before issue 13's fix the Martian sky's orders ≥ 2 were wrong by factors: 20° from a sun
4° high +77/+131/+230 % (R/G/B), the zenith with the sun 60° high +27/+41/+65 %.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from tests.truth.atmosphere import from_preset
from tests.truth.monte_carlo import monte_carlo
from tests.truth.single_scattering import single_scattering

WAVELENGTHS = (680.0, 550.0, 440.0)


@pytest.fixture(scope="module")
def stage_cache(tmp_path_factory):
    """One stage cache for the module: the all-orders bake reuses the single-scattering
    bake's optics, transmittance and single-scattering stages."""
    return tmp_path_factory.mktemp("truth-stages")


def _sky(preset, cache, orders, **overrides):
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset
    from mie_core.runtime.spectral_sky import SpectralSky

    spec = load_preset(preset)
    settings = resolve_settings("production", wavelengths_nm=WAVELENGTHS, orders=orders,
                                **overrides)
    sky = SpectralSky(spec, settings, cache)
    R0 = spec.planet.bottom_radius

    def radiance(altitude, sun_zenith, view_zenith, azimuth):
        """Spectral radiance (L,) for angles in degrees, altitude in metres."""
        sz, vz, az = (math.radians(a) for a in (sun_zenith, view_zenith, azimuth))
        mu, mu_s = math.cos(vz), math.cos(sz)
        nu = mu * mu_s + math.sin(vz) * math.sin(sz) * math.cos(az)
        return sky.sky_radiance(np.array([R0 + altitude]), np.array([mu]), np.array([mu_s]),
                                np.array([nu]))[0]
    return radiance


@pytest.fixture(scope="module")
def single_mars(stage_cache):
    return _sky("mars-dust", stage_cache, 1)


@pytest.fixture(scope="module")
def single_earth(stage_cache):
    return _sky("earth-clear", stage_cache, 1)


@pytest.fixture(scope="module")
def all_orders_mars(stage_cache):
    return _sky("mars-dust", stage_cache, None)


# Daytime directions seen from the ground (sun 30° and 60° high): the zenith, towards and
# away from the sun, 90° across, the horizon + 1°, and the aureole.
DAYTIME = ([(0.0, sz, vz, az) for sz in (30.0, 60.0) for vz in (0.0, 45.0, 80.0, 89.0)
            for az in (0.0, 90.0, 180.0)]
           + [(0.0, 60.0, 60.0, a) for a in (1.0, 2.0, 5.0, 10.0)])


@pytest.mark.parametrize("preset", ["mars-dust", "earth-clear"])
def test_tables_single_scattering_matches_the_direct_integral(preset, request):
    """Single scattering of the production tables, daytime sky from the ground (incl. the
    aureole 1–10° from the sun and the horizon + 1°): within 1 % of the direct integral
    (measured: Mars 0.12 % max; Earth with haze 0.7 % max, near the horizon)."""
    _check_single_scattering(preset, request, DAYTIME, 0.01)


def _check_single_scattering(preset, request, directions, tolerance):
    """The production tables' single scattering against the direct integral at
    ``directions`` (altitude, sun zenith, view zenith, azimuth), each within ``tolerance``."""
    ours = request.getfixturevalue({"mars-dust": "single_mars", "earth-clear": "single_earth",
                                    "mars-storm": "single_storm"}[preset])
    truth = from_preset(preset, WAVELENGTHS)
    worst = 0.0
    for d in directions:
        ref = single_scattering(truth, *d, n=16, n_sun=16)
        err = np.abs(ours(*d) / ref - 1.0)
        worst = max(worst, float(err.max()))
        assert np.all(err < tolerance), (preset, d, err)
    print(f"{preset}: worst single-scattering error {100 * worst:.2f} %")


# Twilight suns between the production tier's μ_s texels (Earth's lie at −4.86, −4.14,
# −3.46, −2.81, −2.20, −1.63, −1.11, −0.65°, Mars's at −4.83, −3.90, −3.02, −2.20, −1.45,
# −0.81°), the zenith and 60° towards and away from the sun.
TWILIGHT = [(0.0, 90.0 - e, vz, az) for e in (-1.5, -2.4, -4.3)
            for vz, az in ((0.0, 0.0), (60.0, 0.0), (60.0, 180.0))]


@pytest.mark.parametrize("preset", ["mars-dust", "earth-clear"])
def test_twilight_single_scattering_between_the_sun_texels(preset, request):
    """Single scattering of the twilight sky between the tables' μ_s texels, where it falls
    by up to ~4× per texel as the sun sinks: within 3.5 % of the direct integral with the
    run time's cubic of the log over μ_s (the linear blend was +12 % at the Martian zenith
    4.7° after sunset, +29 % 60° away from the sun). Measured since the view ray's
    segments take the sun's transmittance at their middle too (issue 13): worst −3.1 %
    (Mars, 4.7° after sunset, 60° away from the sun; −2.7 % with 200 steps instead of 50,
    so the rest is the μ_s texels' blend); before, the segments' chord overestimated the
    exponential sunlight by +2.6 % there and hid a part of it (−0.8 %)."""
    _check_single_scattering(preset, request, TWILIGHT, 0.035)


# A sun on the horizon and a quarter degree above and below it: the zenith, 60° and 1° above
# the horizon towards and away from it.
SUNSET = [(0.0, 90.0 - e, vz, az) for e in (-0.25, 0.0, 0.25)
          for vz, az in ((0.0, 0.0), (60.0, 0.0), (60.0, 180.0), (89.0, 0.0), (89.0, 180.0))]


@pytest.mark.parametrize("preset,worst,mean", [("mars-dust", 0.04, 0.006),
                                               ("earth-clear", 0.06, 0.01)])
def test_sunset_single_scattering(preset, worst, mean, request):
    """The setting sun's single scattering, where it changes fastest with the sun's height:
    within ``worst`` of the direct integral everywhere and ``mean`` in the mean over these
    15 directions × 3 λ. Measured with production's μ_s axis gathered at the horizon (68
    texels, 0.2–0.26° apart there): Mars 2.3 % worst (1° above the horizon away from a sun
    0.25° high), 0.34 % mean; Earth 4.2 % (the same direction, the sun 0.25° below the
    horizon, 440 nm), 0.52 %. With 64 texels 0.55° apart there: Mars −8.9 % (away from a
    sun on the horizon), mean 1.36 %; Earth −21.4 % there, mean 1.87 %, and −2.4 % towards
    the sun. With the older axes (μ 128 × μ_s 48, the sun's texels 1° apart) Mars's −35.8 %."""
    ours = request.getfixturevalue({"mars-dust": "single_mars",
                                    "earth-clear": "single_earth"}[preset])
    truth = from_preset(preset, WAVELENGTHS)
    errors = []
    for d in SUNSET:
        ref = single_scattering(truth, *d, n=16, n_sun=16)
        errors.append(np.abs(ours(*d) / ref - 1.0))
        assert np.all(errors[-1] < worst), (d, errors[-1])
    average = float(np.mean(errors))
    print(f"{preset} sunset single scattering: mean error {100 * average:.2f} %, worst "
          f"{100 * float(np.max(errors)):.2f} %")
    assert average < mean, average


# Observers above the ground, where the tables' r axis (uniform in ρ = √(r² − R²)) has
# its texels ever wider apart upwards: the production tier's lie at 0, 0.36, 1.43, 3.2,
# 5.7, 8.9, 12.9, 17.5, 22.9 … 80 km (Earth) and 0, 0.38, 1.52, 3.4, 6.1, 9.5, 13.7, 18.6,
# 24.3 … 84.5 km (Mars). Measured at these four directions, the r slices blended linearly
# (the image filter): Earth 1 / 10 / 20 / 40 km −1.76 / +1.44 / +4.47 / +10.3 %, Mars
# −2.33 / +0.44 / +5.23 / +68.4 %; by the run time's cubic of the log (issue 13) 1.01 /
# 0.36 / 0.29 / 0.28 % and 1.53 / 0.10 / 0.35 / 2.82 % (the largest: 5° below the
# horizon, and Mars 40 km up, where the dust's sky is faint).
ABOVE_GROUND = [("earth-clear", 1000.0, 0.015), ("earth-clear", 10000.0, 0.006),
                ("earth-clear", 20000.0, 0.006), ("earth-clear", 40000.0, 0.006),
                ("mars-dust", 1000.0, 0.02), ("mars-dust", 10000.0, 0.006),
                ("mars-dust", 20000.0, 0.006), ("mars-dust", 40000.0, 0.04)]


@pytest.mark.parametrize("preset,altitude,tolerance", ABOVE_GROUND)
def test_single_scattering_from_above_the_ground(preset, altitude, tolerance, request):
    """Observers 1 to 40 km up looking at the zenith, 45° towards and away from a sun 30°
    high and 5° below the horizon: within ``tolerance`` of the direct integral (fails with
    the r slices blended linearly from 10 km up)."""
    directions = [(altitude, 60.0, vz, az)
                  for vz, az in ((0.0, 0.0), (45.0, 0.0), (45.0, 180.0), (95.0, 90.0))]
    _check_single_scattering(preset, request, directions, tolerance)


# Where the old tables failed by factors, and the aureole of a setting sun.
MARS_MS = [(0.0, 30.0, 0.0, 0.0),     # the zenith, sun 60° high
           (0.0, 60.0, 0.0, 0.0),     # the zenith, sun 30° high
           (0.0, 86.0, 86.0, 5.0),    # 5°, 20° and 45° from a sun 4° high
           (0.0, 86.0, 86.0, 20.0),
           (0.0, 86.0, 86.0, 45.0)]


@pytest.mark.parametrize("direction", MARS_MS)
def test_mars_all_orders_match_the_monte_carlo(all_orders_mars, direction):
    """All orders of the Martian sky (the paper's dust) within 5 % (+ 4σ of the Monte
    Carlo) at the zenith under a high and a low sun and around a setting sun (measured:
    within 1 % at the zenith, −1.6…+3.9 % around the setting sun)."""
    _check_all_orders("mars-dust", all_orders_mars, direction, 2 ** 15, 0.05, 4.0)


def _check_all_orders(preset, sky, direction, paths, tolerance, n_sigma):
    """``sky`` (all orders) at ``direction`` within ``tolerance`` (relative) + ``n_sigma`` σ
    of a Monte Carlo of ``paths`` paths per wavelength (seed 7)."""
    mc = monte_carlo(from_preset(preset, WAVELENGTHS), *direction, paths=paths, seed=7)
    ours = sky(*direction)
    print(preset, direction, "all orders: ours/truth − 1 =",
          np.round(ours / mc.total - 1.0, 4), "σ", np.round(mc.total_se / mc.total, 4))
    assert np.all(np.abs(ours - mc.total) <= tolerance * mc.total + n_sigma * mc.total_se), \
        (direction, ours, mc.total, mc.total_se)


@pytest.fixture(scope="module")
def second_order_mars(stage_cache, single_mars):
    """Order 2 alone of the production tables: sky(orders 2) − sky(orders 1)."""
    orders_2 = _sky("mars-dust", stage_cache, 2)
    return lambda *d: orders_2(*d) - single_mars(*d)


# The forward peak's second scattering just above and below a sun 30° high, 17° beside it,
# and the antisolar side (the (μ, ν) band's edge, where the old lookup of J failed).
MARS_O2 = [(0.0, 60.0, 55.0, 0.0),    # 5° above the sun
           (0.0, 60.0, 65.0, 0.0),    # 5° below
           (0.0, 60.0, 60.0, 180.0)]  # 120° from the sun, across the zenith


@pytest.mark.parametrize("direction", MARS_O2)
def test_mars_second_order_matches_the_quadrature(second_order_mars, direction):
    """The Martian dust's second order on the edge of the tables' (μ, ν) band within 6 % of
    the deterministic order-2 quadrature (``truth.order2_quadrature``; itself checked
    against the Monte Carlo's order 2 in test_truth_monte_carlo.py). Before J stayed in
    the sun's frame (issue 13): 5° above the sun −15/−21/−27 % (R/G/B), 5° below
    −15/−21/−27 %, antisolar +11/+12/+10 %; then +0.8/+1.4/+4.0 %, −0.8/−0.4/+1.9 %,
    +4.0/+4.3/+3.4 %; since the view-ray integral's segment weights are exact for the
    dust's exponential profile (its trapezoid had hidden a few per cent of deficit here)
    −3.5/−3.0/−0.5 %, −4.9/−4.5/−2.3 %, +1.1/+1.4/+0.6 %; since the J lookup resamples
    ln(J/σ) in r by a monotone cubic and the segments take J at their middle too (what 32
    coarse r texels and 96 steps give) −4.3/−3.9/−1.6 %, −5.5/−5.2/−3.1 %, +0.9/+1.1/+0.2 %
    (the −3…−5 % near this sun does not change with any table size or quadrature: J at its
    own nodes is −2 % next to the sun with 24 θ' nodes, −0.5 % with 48); with the
    production tier's ν 24 (2026-12-24) −2.7/−2.6/−1.7 %, −3.7/−3.6/−2.8 %,
    −2.5/−3.1/−4.0 %; with the coarse grid's μ_s 32 and J's 48 azimuths (stop 29)
    −4.9/−4.7/−3.9 %, −3.8/−3.7/−2.9 %, −1.5/−2.0/−2.7 %."""
    from tests.truth.order2_quadrature import order2_cached as order2

    truth = from_preset("mars-dust", WAVELENGTHS)
    ref = order2(truth, *direction)
    err = second_order_mars(*direction) / ref - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.06), (direction, err)


# Views in the sun's vertical plane lie on the (μ, ν) band's edge: 1° above the horizon
# away from a sun 4° high (175° from it, where the ν texels lie 15° apart) and towards a
# sun 15° high.
MARS_O2_EDGE = [(0.0, 86.0, 89.0, 180.0), (0.0, 75.0, 89.0, 0.0)]


@pytest.mark.parametrize("direction", MARS_O2_EDGE)
def test_mars_second_order_on_the_band_edge(second_order_mars, direction):
    """The Martian second order in the sun's vertical plane near the horizon within 4.5 % of
    the order-2 quadrature: the tables' filter must read the edge's light on the edge
    (``parametrisation.fit_nu_edge``). Before, the filter blended it with the texel inside
    the band (R/G/B): away from the 4° sun −4.3/−4.6/−3.0 %, towards the 15° sun
    −6.2/−6.8/−7.1 % (the Monte Carlo's order 2: −5.9/−6.8/−7.1 %, 1σ 0.5–0.7 %); with
    the fit +2.6/+2.9/+3.7 % and −3.4/−3.3/−3.3 %."""
    from tests.truth.order2_quadrature import order2_cached as order2

    truth = from_preset("mars-dust", WAVELENGTHS)
    err = second_order_mars(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.045), (direction, err)


def test_mars_second_order_at_the_zenith(second_order_mars):
    """The Martian second order at the zenith under a sun 60° high within 2 % of the
    order-2 quadrature: the view-ray integral of J weights each segment by its exact
    ∫σ_s e^{−τ} ds (log-mean density). With the trapezoid of σ_s at the segment ends it
    was +4.6/+4.8/+4.8 % (R/G/B: the dust's exponential profile on 3–4 km segments);
    then +0.2/+0.4/+0.7 %; −0.8/−0.6/−0.3 % with ν 16, +0.5/+0.7/+1.1 % with ν 24,
    −0.8/−0.6/−0.2 % with the coarse μ_s 32 and 48 azimuths."""
    from tests.truth.order2_quadrature import order2_cached as order2

    direction = (0.0, 30.0, 0.0, 0.0)
    truth = from_preset("mars-dust", WAVELENGTHS)
    err = second_order_mars(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.02), (direction, err)


@pytest.mark.parametrize("direction", [(10000.0, 60.0, 0.0, 0.0),     # 10 km, the zenith
                                       (10000.0, 60.0, 60.0, 180.0)])  # and 60° antisolar
def test_mars_second_order_above_the_ground(second_order_mars, direction):
    """The Martian second order seen from 10 km (sun 30° high) within 3 % of the order-2
    quadrature. The orders ≥ 2 are integrated on the full grid's r texels (16 at
    production; ``multiple_scattering.result_shape``), from J on the coarse grid's r
    texels refined in r by the integral: on the coarse grid's 8, at 7.0 and 15.7 km here,
    the radiance blended linearly between them was +9.4/+9.8/+10.1 % (R/G/B) at the
    zenith and +2.3/+3.0/+4.7 % at 60° (Earth haze: +7.3/+7.6/+6.6 %), the sky's light
    falling about exponentially with the observer's altitude; measured after:
    −2.0/−1.9/−1.3 % and +0.2/+0.2/+0.2 % (Earth haze −0.2/−0.2/−0.3 %)."""
    from tests.truth.order2_quadrature import order2_cached as order2

    truth = from_preset("mars-dust", WAVELENGTHS)
    err = second_order_mars(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.03), (direction, err)


@pytest.fixture(scope="module")
def second_order_earth(stage_cache, single_earth):
    """Order 2 alone of the production tables of ``earth-clear``."""
    orders_2 = _sky("earth-clear", stage_cache, 2)
    return lambda *d: orders_2(*d) - single_earth(*d)


def test_earth_second_order_at_the_horizon(second_order_earth):
    """Earth's second order 1° above the horizon towards a sun 30° high within 2 % of the
    order-2 quadrature (``earth-clear``). The haze (scale height 1.2 km) lives within the
    coarse grid's lowest r interval (0–1.6 km), where J changes its shape with the altitude
    beyond any interpolation between the interval's ends: interpolated, order 2 was
    −3.0/−2.9/−1.9 % (R/G/B; earth-haze −7.0/−7.2/−6.2 %); with J and each order's
    radiance also at the midpoint of the intervals the haze lives in
    (``multiple_scattering.split_intervals``: 0–1.6 and 1.6–6.6 km) −1.2/−1.2/−1.0 %
    (earth-haze −3.2/−3.0/−2.6 %; the lowest interval alone −1.0/−1.1/−1.0 %)."""
    from tests.truth.order2_quadrature import order2_cached as order2

    direction = (0.0, 60.0, 89.0, 0.0)
    truth = from_preset("earth-clear", WAVELENGTHS)
    err = second_order_earth(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.02), (direction, err)


def test_earth_second_order_away_from_a_setting_sun(second_order_earth):
    """Earth's second order 1° above the horizon straight away from a sun 1.2° high within
    1.25 % of the order-2 quadrature (``earth-clear``). That ray lies on the ν band's edge
    (the sun's vertical plane), at a θ' from the sun between two of the J lookup's θ'
    samples 3.8° apart; taken at the nearest one, J was read ~2° of elevation off the
    horizon, where it changes by 3.5 % a degree: +0.1/+0.7/+1.8 % (R/G/B; earth-haze
    +1.0/+2.5/+4.0 %); interpolated between the two, −0.9/−0.5/+0.6 % (−1.0/−0.1/+1.1 %)."""
    from tests.truth.order2_quadrature import order2_cached as order2

    direction = (0.0, 88.8, 89.0, 180.0)
    truth = from_preset("earth-clear", WAVELENGTHS)
    err = second_order_earth(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.0125), (direction, err)


def test_mars_second_order_takes_the_full_grids_nu_axis(second_order_mars):
    """A full grid finer in ν than the coarse one gets orders ≥ 2 that fine (production:
    the full grid's ν 24, the coarse grid's 16): 10° above the horizon away from a Martian
    sun 4° high (166° from it, the dust's backscatter), order 2 within 5 % of the order-2
    quadrature. When the full grid resampled the coarse one it was −18/−19/−15 % (R/G/B)
    whatever its own ν count; then, with a full grid of ν 32 (μ 128 × μ_s 48),
    −5.8/−5.4/−3.7 % and −3.2/−2.6/−1.0 %; production at ν 24 measured −3.5/−3.1/−1.8 %,
    with the coarse μ_s 32 and 48 azimuths −2.8/−2.5/−1.2 %."""
    from tests.truth.order2_quadrature import order2_cached as order2

    direction = (0.0, 86.0, 80.0, 180.0)
    truth = from_preset("mars-dust", WAVELENGTHS)
    err = second_order_mars(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2 (production): ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.05), (direction, err)


def test_mars_second_order_at_the_horizon_away_from_the_sun(second_order_mars):
    """The Martian second order 1° above the horizon straight away from a sun 15° high
    within 3 % of the order-2 quadrature. The light there is the dust's forward scattering
    of the light near the horizon, whose step (bright sky, dark ground) J's quadrature cells
    (13.6° in θ') carried only as their sub-directions' mean at the node: −3.7 / −4.2 /
    −3.0 % (R/G/B); with those sub-directions entering J one by one for the dust
    (``multiple_scattering.phase_kernel_spectra``'s ``sub_spectra``) −2.0 / −2.3 / −1.2 %."""
    from tests.truth.order2_quadrature import order2_cached as order2

    direction = (0.0, 75.0, 89.0, 180.0)
    truth = from_preset("mars-dust", WAVELENGTHS)
    err = second_order_mars(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.03), (direction, err)


def test_mars_twilight_second_order_towards_the_sun(second_order_mars):
    """The Martian twilight's second order 1° above the horizon towards a sun 1° below it
    within 7 % of the order-2 quadrature: it falls ever faster as the sun sinks, and the
    coarse grid's μ_s texels lie 2° apart there. With μ_s 24 and the J lookup geometric
    between its texels it was −9.9/−12.4/−14.8 % (R/G/B; the Monte Carlo's order 2 said
    −9.3/−12.1/−14.3 %, 1σ 0.9 %); with μ_s 32 and the lookup refined 2× in μ_s below a
    sun 10° high (a monotone cubic of ln(J/σ_s), ``multiple_scattering._mu_s_levels``)
    −3.5/−4.9/−6.1 %."""
    from tests.truth.order2_quadrature import order2_cached as order2

    direction = (0.0, 91.0, 89.0, 0.0)
    truth = from_preset("mars-dust", WAVELENGTHS)
    err = second_order_mars(*direction) / order2(truth, *direction) - 1.0
    print(direction, "order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.07), (direction, err)


# --- a thick atmosphere: the Martian dust storm (τ ≈ 5) ----------------------------------------

@pytest.fixture(scope="module")
def single_storm(stage_cache):
    return _sky("mars-storm", stage_cache, 1)


def test_storm_single_scattering_matches_the_direct_integral(request):
    """A hard case: single scattering in a global dust storm (τ ≈ 5 at 880 nm), where a
    production ray's segments are up to an optical depth thick, within 1 % of the direct
    integral in the daytime directions (measured 0.48 % max, the aureole 1–10° from a sun
    30° high). When the segments took the sun's transmittance as a chord between their
    ends it was +2.3 % at the zenith and +4…+11 % near the sun (issue 13)."""
    _check_single_scattering("mars-storm", request, DAYTIME, 0.01)


@pytest.mark.parametrize("direction", [(0.0, 30.0, 0.0, 0.0), (0.0, 60.0, 0.0, 0.0)])
def test_storm_second_order_at_the_zenith(stage_cache, single_storm, direction):
    """The storm's second order at the zenith (sun 60° and 30° high) within 5 % of the
    order-2 quadrature (measured +2.4/+2.6/+2.8 % and −1.4/−1.7/−1.8 % with ν 16,
    +3.5/+3.7/+4.2 % and +0.9/+0.7/+0.5 % with the production tier's ν 24). It was
    +19…+21 %: J/σ_s interpolated linearly between coarse r texels where the sunlight
    reaching into the storm falls 100-fold between them, and the view-ray segments taking
    it as a chord between their ends (issue 13)."""
    from tests.truth.order2_quadrature import order2_cached as order2

    orders_2 = _sky("mars-storm", stage_cache, 2)
    truth = from_preset("mars-storm", WAVELENGTHS)
    err = (orders_2(*direction) - single_storm(*direction)) / order2(truth, *direction) - 1.0
    print(direction, "storm order 2: ours/truth − 1 =", np.round(err, 4))
    assert np.all(np.abs(err) < 0.05), (direction, err)


@pytest.mark.parametrize("direction", [(0.0, 30.0, 0.0, 0.0), (0.0, 60.0, 0.0, 0.0)])
def test_storm_all_orders_at_the_zenith_match_the_monte_carlo(stage_cache, direction):
    """All orders of the dust storm's sky at the zenith (sun 60° and 30° high) within 5 %
    (+ 3σ of the Monte Carlo, 2¹⁶ paths: σ 0.9–2.7 %). Measured (benchmarks/bench_truth.py --quick,
    2¹⁹ paths): −3.1 / +2.4 / +3.0 % and −5.9 / +0.4 / +2.8 % at 680 / 550 / 440 nm. It
    was −12.1 / −4.7 / −3.1 % and −19.4 / −11.2 / −7.4 %: each order the iteration passed
    on lost a few per cent, compounding over the storm's orders, until its thick lowest
    r intervals were split, its view rays took twice the steps and the tail took the
    whole grid's rising ratio (``multiple_scattering.optically_thick``, issue 13)."""
    _check_all_orders("mars-storm", _sky("mars-storm", stage_cache, None), direction,
                      2 ** 16, 0.05, 3.0)


def test_fog_tables_are_never_negative(stage_cache):
    """A hard case for the view-ray segment weights: a 700 m fog layer, where one segment
    can be many optical depths thick and the sunlight grows steeply along it as the ray
    leaves the fog. The quadratic rule's far weight is negative beyond Δτ ≈ 2.7 and made
    the fog's orders ≥ 2 as low as −0.27 W·m⁻²·sr⁻¹·nm⁻¹ (and its single scattering
    slightly negative) before the non-negative rule took over there."""
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset
    from mie_core.runtime.spectral_sky import SpectralSky

    settings = resolve_settings("production", wavelengths_nm=WAVELENGTHS)
    sky = SpectralSky(load_preset("earth-fog"), settings, stage_cache)
    tables = ([sky.stages["single_molecular"], sky.stages["multiple"]]
              + list(sky.stages["single_particles"]))
    for table in tables:
        assert np.isfinite(table).all() and float(np.min(table)) >= 0.0


def test_j_nodes_interpolate_the_truths_j_across_the_horizon():
    """J's lookup between its θ' nodes (``multiple_scattering._log_interpolate_t``, a
    monotone cubic of ln J in t) resolves the horizon: the truth's own scattering density
    (``truth.order2_quadrature.scattering_density``, Martian dust, the ground, the sun 30°
    high, views in the sun's vertical plane below the sun from 15° above the horizon to
    15° below it), taken at the production tier's 24 t nodes (``sun_quadrature``) and
    interpolated to the directions between them, within 2 % of its value there. The light
    steps at the horizon (sky above, ground below) and the dust's forward peak turns that
    step into a kink of J a few degrees wide. With θ' = π t² at Gauss-Legendre nodes (9–10°
    apart there) it was off by −2.9 % 5° above the horizon and +3.9/+4.3 % 2.5° below it
    (550/440 nm); with even t nodes and θ' mirrored near the antisolar point
    (``multiple_scattering.theta_of_t``) 1.1 % at most."""
    from mie_core.atmosphere.multiple_scattering import (_log_interpolate_t, _sun_t_nodes,
                                                         t_of_theta, theta_of_t)
    from mie_core.atmosphere.settings import resolve_settings
    from tests.truth.order2_quadrature import SunTable, scattering_density

    truth = from_preset("mars-dust", WAVELENGTHS)
    table = SunTable(truth)
    x = np.array([0.0, 0.0, truth.bottom_radius])
    th_s = math.radians(60.0)
    s = np.array([math.sin(th_s), 0.0, math.cos(th_s)])
    e1 = np.array([math.cos(th_s), 0.0, -math.sin(th_s)])     # ψ = 0: below the sun

    def J(theta):
        v = math.cos(theta) * s + math.sin(theta) * e1
        return scattering_density(truth, x, v, s, table, symmetric=True)[0]

    t_nodes, _ = _sun_t_nodes(resolve_settings("production").directions[0])
    theta = np.radians(np.linspace(15.0, 45.0, 13))            # the horizon at θ' = 30°
    t = t_of_theta(theta)
    near = np.flatnonzero((t_nodes > t[0] - 0.1) & (t_nodes < t[-1] + 0.1))
    nodes = np.array([J(a) for a in theta_of_t(t_nodes[near])])  # (n, L)
    est = np.exp(_log_interpolate_t(nodes[:, None, :], t_nodes[near], t))[:, 0, :]
    err = est / np.array([J(a) for a in theta]) - 1.0
    print("J interpolated/truth − 1 (%):", np.round(100 * err, 2))
    assert np.all(np.abs(err) < 0.02), err
