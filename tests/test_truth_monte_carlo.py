"""Validation of the truth's Monte Carlo (tests/truth): order 1 against the direct
integral, energy conservation, a published semi-infinite isotropic result, order 2 against
the deterministic order-2 quadrature. Fixed seeds; tolerances from the printed 1σ (4σ)."""
from __future__ import annotations

import numpy as np
import pytest

from tests.truth.analytic import (H1_CONSERVATIVE, chandrasekhar_h, chandrasekhar_h_iterative,
                                  h_moment0, semi_infinite_plane_albedo,
                                  semi_infinite_reflection)
from tests.truth.atmosphere import from_preset, homogeneous_layer, rayleigh_phase
from tests.truth.monte_carlo import monte_carlo, monte_carlo_flux
from tests.truth.order2_quadrature import SunTable, order2
from tests.truth.single_scattering import single_scattering

K = 4.0  # tolerance in standard errors


def _within(est, se, ref, extra=0.0, label=""):
    print(f"{label}: MC {est:.6g} ± {se:.2g}, reference {ref:.6g}, "
          f"{(est - ref) / se:+.2f} σ")
    assert abs(est - ref) <= K * se + extra * abs(ref), label


@pytest.fixture(scope="module")
def earth():
    return from_preset("earth-clear")


@pytest.fixture(scope="module")
def mars():
    return from_preset("mars-dust")


# (c) order 1 from next-event estimation = the direct single-scattering integral
@pytest.mark.parametrize("which,d", [("earth", (0.0, 60.0, 0.0, 0.0)),
                                     ("earth", (0.0, 85.0, 89.0, 180.0)),
                                     ("mars", (0.0, 60.0, 55.0, 0.0)),
                                     ("mars", (0.0, 94.0, 80.0, 0.0))])
def test_order1_nee_matches_direct_integral(which, d, request):
    atm = request.getfixturevalue(which)
    ref = single_scattering(atm, *d)
    r = monte_carlo(atm, *d, paths=2 ** 14, seed=1, max_order=1, remainder=False, order1="nee")
    for i in range(atm.wavelengths_nm.size):
        _within(r.orders[i, 0], r.orders_se[i, 0], ref[i], 1e-4, f"{which} {d} λ{i}")


# (d) energy: conservative (ω = 1) plane-parallel slab, Rayleigh phase, τ = 0.5
def _conservative_slab(albedo):
    return homogeneous_layer(10000.0, 5e-5, 0.0, bottom_radius=1e9, ground_albedo=albedo,
                             phase=rayleigh_phase(np.linspace(0, np.pi, 2049), 0.03))


def test_energy_white_ground_reflects_everything():
    """ω = 1 and a white ground: nothing is absorbed, so the upward flux at the top equals
    the incident μ0 E."""
    mu0 = 0.6
    atm = _conservative_slab(1.0)
    F, se = monte_carlo_flux(atm, atm.thickness, np.degrees(np.arccos(mu0)), True,
                             paths=2 ** 18, seed=2)
    _within(F, se, mu0, 0.0, "white ground: F_up(top)")


def test_energy_black_ground_reflected_plus_transmitted():
    """ω = 1, black ground: F_up(top) + F_down,diffuse(ground) + μ0 E e^{−τ/μ0} = μ0 E."""
    mu0 = 0.6
    sz = np.degrees(np.arccos(mu0))
    atm = _conservative_slab(0.0)
    fu, su = monte_carlo_flux(atm, atm.thickness, sz, True, paths=2 ** 18, seed=3)
    fd, sd = monte_carlo_flux(atm, 0.0, sz, False, paths=2 ** 18, seed=4)
    direct = mu0 * np.exp(-0.5 / mu0)
    _within(fu + fd + direct, np.hypot(su, sd), mu0, 0.0, "black ground: R + T")


# (e) semi-infinite isotropic medium, ϖ = 0.9 (Chandrasekhar's H-function)
def test_h_function_reference_values():
    # published conservative value and the exact zeroth moment
    assert chandrasekhar_h(1.0, 1.0) == pytest.approx(H1_CONSERVATIVE, abs=1e-4)
    assert h_moment0(0.9) == pytest.approx(2 / 0.9 * (1 - np.sqrt(0.1)), rel=1e-7)
    mu = np.array([0.0, 0.1, 0.5, 1.0])
    np.testing.assert_allclose(chandrasekhar_h(mu, 0.9), chandrasekhar_h_iterative(mu, 0.9),
                               rtol=1e-8)


def _semi_infinite():
    # τ = 30 above a black ground: the reflection differs from a semi-infinite medium's by
    # ~e^{−2kτ}, k ≈ 0.53 for ϖ = 0.9 (diffusion exponent): < 1e-13.
    return homogeneous_layer(3000.0, 9e-3, 1e-3, bottom_radius=1e9)


@pytest.mark.parametrize("mu", [1.0, 0.5])
def test_semi_infinite_isotropic_reflection(mu):
    atm = _semi_infinite()
    vz = 180.0 - np.degrees(np.arccos(mu))
    r = monte_carlo(atm, atm.thickness, 60.0, vz, 30.0, paths=2 ** 15, seed=5, order1="nee",
                    max_order=3)
    ref = semi_infinite_reflection(mu, 0.5, 0.9)
    _within(r.total[0], r.total_se[0], ref, 0.0, f"semi-infinite I(μ={mu}; μ0=0.5)")


def test_semi_infinite_isotropic_plane_albedo():
    atm = _semi_infinite()
    F, se = monte_carlo_flux(atm, atm.thickness, 60.0, True, paths=2 ** 16, seed=6)
    _within(F / 0.5, se / 0.5, semi_infinite_plane_albedo(0.5, 0.9), 0.0, "plane albedo A(0.5)")


# (f) order 2: Monte Carlo against the deterministic quadrature (Mars dust, 550 nm)
@pytest.mark.parametrize("albedo", [None, 0.0])
def test_order2_matches_quadrature(mars, albedo):
    atm = mars.at_wavelength(1)
    if albedo is not None:
        atm = atm.replace(ground_albedo=albedo)
    d = (0.0, 60.0, 0.0, 0.0)
    table = SunTable(atm, n_h=129, n_mu=513, n=8)
    q = order2(atm, *d, sun_table=table)[0]
    r = monte_carlo(atm, *d, paths=2 ** 18, seed=7, max_order=2, remainder=False)
    _within(r.orders[0, 1], r.orders_se[0, 1], q, 2e-3, f"order 2 (albedo {atm.ground_albedo})")
