"""Validation of the truth's direct single-scattering integral (tests/truth): convergence
with the number of quadrature nodes and agreement with closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from tests.truth import rays
from tests.truth.analytic import slab_single_scattering_up
from tests.truth.atmosphere import from_preset, homogeneous_layer, rayleigh_phase
from tests.truth.single_scattering import single_scattering, single_scattering_convergence

DIRECTIONS = [  # (altitude m, sun zenith, view zenith, azimuth) [degrees]
    (0.0, 60.0, 0.0, 0.0),      # zenith
    (0.0, 60.0, 59.0, 0.0),     # aureole 1°
    (0.0, 60.0, 90.0, 180.0),   # horizon, away from the sun
    (0.0, 94.0, 80.0, 0.0),     # twilight, through the planet's shadow
    (10000.0, 30.0, 91.0, 0.0),  # from 10 km, below the horizon (ray to the ground)
]


@pytest.fixture(scope="module")
def presets():
    return {name: from_preset(name) for name in ("earth-clear", "mars-dust")}


@pytest.mark.parametrize("name", ["earth-clear", "mars-dust"])
def test_converges_when_nodes_double(presets, name):
    for d in DIRECTIONS:
        a, b = single_scattering_convergence(presets[name], *d, n=8)
        assert np.all(b > 0), d
        assert np.max(np.abs(a / b - 1.0)) < 1e-4, (d, a, b)


def test_sun_ray_column_converges(presets):
    atm = presets["earth-clear"]
    rng = np.random.default_rng(3)
    h = atm.thickness * rng.random(500) ** 2
    mu = rng.uniform(-0.3, 1.0, 500)
    c8 = rays.column_to_top(atm, atm.bottom_radius + h, mu, 8)
    c32 = rays.column_to_top(atm, atm.bottom_radius + h, mu, 32)
    ok = np.isfinite(c32[0])
    assert ok.sum() > 300
    assert np.all(np.abs(c8[:, ok] - c32[:, ok]) <= 1e-4 * c32[:, ok] + 1e-9)


@pytest.mark.parametrize("d", [(0.0, 30.0, 0.0, 0.0), (0.0, 70.0, 80.0, 120.0),
                               (5000.0, 45.0, 120.0, 30.0), (5000.0, 45.0, 95.0, 0.0)])
def test_optically_thin_shell_limit(d):
    """L = E β_s P(θ) ℓ for an optically thin homogeneous shell (τ ~ 1e-8), ℓ the length of
    the view ray inside it (to the top or to the ground), on an Earth-sized planet."""
    beta = 1e-12
    atm = homogeneous_layer(10000.0, beta, 0.0, bottom_radius=6.371e6, solar=1.7,
                            phase=rayleigh_phase(np.linspace(0, np.pi, 2049), 0.03))
    h, sz, vz, az = d
    L = single_scattering(atm, h, sz, vz, az)[0]
    r0 = atm.bottom_radius + h
    mu = np.cos(np.radians(vz))
    length, _ = rays.ray_end(r0, mu, atm.bottom_radius, atm.top_radius)
    ts, tv, ph = np.radians([sz, vz, az])
    nu = np.cos(ts) * np.cos(tv) + np.sin(ts) * np.sin(tv) * np.cos(ph)
    expected = 1.7 * beta * atm.phase_at(nu)[0, 0] * float(length)
    assert L == pytest.approx(expected, rel=1e-6)


def test_thin_shell_planet_shadow():
    """Sun below the horizon, zenith view, thin shell: only the part of the vertical above
    r = R0 / sin θs is lit, so L = E β P(θ) (R1 − R0/sin θs)."""
    beta = 1e-12
    atm = homogeneous_layer(80000.0, beta, 0.0, bottom_radius=6.371e6)
    for sz in (95.0, 98.0):
        L = single_scattering(atm, 0.0, sz, 0.0, 0.0)[0]
        lit = atm.top_radius - atm.bottom_radius / np.sin(np.radians(sz))
        expected = beta * atm.phase_at(np.cos(np.radians(sz)))[0, 0] * lit
        assert L == pytest.approx(expected, rel=1e-6), sz


@pytest.mark.parametrize("mu,mu0", [(1.0, 0.5), (0.6, 0.9), (0.3, 0.3), (0.8, 0.2)])
def test_attenuated_plane_parallel_slab(mu, mu0):
    """Homogeneous absorbing slab (τ = 0.6) on a huge planet (plane-parallel limit): the
    closed form E β_s P e^{−τ0/μ0} ∫ exp(−β_e t (1 − μ/μ0)) dt from the ground."""
    H, bs, ba = 10000.0, 5e-5, 1e-5
    atm = homogeneous_layer(H, bs, ba, bottom_radius=1e11,
                            phase=rayleigh_phase(np.linspace(0, np.pi, 2049), 0.0))
    sz, vz = np.degrees(np.arccos(mu0)), np.degrees(np.arccos(mu))
    L = single_scattering(atm, 0.0, sz, vz, 40.0)[0]
    nu = mu * mu0 + np.sqrt(1 - mu * mu) * np.sqrt(1 - mu0 * mu0) * np.cos(np.radians(40.0))
    expected = slab_single_scattering_up(1.0, bs, bs + ba, atm.phase_at(nu)[0, 0], H, mu, mu0)
    assert L == pytest.approx(expected, rel=2e-5)
