"""Rayleigh gas optics and Penndorf's air refractive index."""
import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.gas import (king_factor, penndorf_refractivity, penndorf_table,
                          rayleigh_gas_optics)
from mie_core.optics.particles import phase_integral


def test_penndorf_formula_matches_his_table():
    # Penndorf (1957) Table I: (n-1)·1e8 of standard air (15 °C), printed to 1 unit.
    lam, nm1, _ = penndorf_table()
    np.testing.assert_allclose(penndorf_refractivity(lam) * 1e8, nm1 * 1e8, atol=2.0)


def test_rayleigh_reproduces_penndorf_scattering_table():
    # Penndorf (1957) Table III: β_sca of standard air at 0 °C, 760 mmHg with his
    # depolarisation δ = 0.035 and N = 2.687e25 m^-3 (n-1 from eq. 2 scaled to 0 °C).
    # The table's last three rows (810-830 nm) fall off faster than λ^-4 allows (they look
    # like rows of other wavelengths); they are left out.
    lam, nm1_15, beta0 = penndorf_table()
    lam, nm1_15, beta0 = lam[:-3], nm1_15[:-3], beta0[:-3]
    nm1_0 = nm1_15 * 288.15 / 273.15
    beta, _, _ = rayleigh_gas_optics(lam, [0.0], 2.6868e25, nm1_0, depolarization=0.035)
    np.testing.assert_allclose(beta, beta0, rtol=1e-3)


def test_king_factor():
    # (6+3δ)/(6-7δ) (Bucholtz 1995 eq. 3)
    assert king_factor(0.0) == 1.0
    assert king_factor(0.0279) == pytest.approx((6 + 3 * 0.0279) / (6 - 7 * 0.0279))


def test_phase_normalised_and_lambda4():
    lam = np.array([400e-9, 800e-9])
    th = np.linspace(0, np.pi, 181)
    for phase in ("rayleigh", "penndorf"):
        b, a, p = rayleigh_gas_optics(lam, th, 2.05e23, 3.37e-6, 0.09, phase=phase)
        assert b[0] / b[1] == pytest.approx(16.0, rel=1e-12, abs=0)
        np.testing.assert_allclose(phase_integral(th, p), 1.0, atol=2e-4)
        assert np.all(a == 0)


@pytest.mark.parametrize("kw", [dict(number_density=-1.0), dict(depolarization=0.9),
                                dict(refractivity=-1e-4), dict(phase="hg")])
def test_bad_gas_input(kw):
    args = dict(number_density=2.5e25, refractivity=None, depolarization=0.03)
    args.update(kw)
    with pytest.raises(MieSkyError):
        rayleigh_gas_optics([550e-9], [0.0], **args)
