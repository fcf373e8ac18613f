"""Ångström turbidity and Costa et al.'s anomalous-diffraction model (paper Table 1)."""
import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.mie import mie_sphere
from mie_core.optics.parametric import (angstrom_extinction, anomalous_diffraction_qext,
                                 costa_optics, per_wavelength)

LAM = np.array([440e-9, 550e-9, 680e-9])


def test_costa_table1_numbers():
    # Paper Table 1 (Costa column, notes [7] and [8]): turbidity T = 1.01, κ = [0.07, 0.16,
    # 0.31], Junge exponent 4; ADA with r = 1.6 µm, n = 1.52 + [0.013, 0.006, 0.001]i,
    # N = 2e6 m^-3. β_sca = [12.65, 18.51, 23.46]e-6, β_abs = [24.36, 12.90, 7.852]e-6 1/m.
    sca, ab = costa_optics(LAM, 1.01, [0.07, 0.16, 0.31], 1.6e-6, 1.52,
                           [0.013, 0.006, 0.001], 2e6)
    np.testing.assert_allclose(sca, [12.65e-6, 18.51e-6, 23.46e-6], rtol=5e-4)
    np.testing.assert_allclose(ab, [24.36e-6, 12.90e-6, 7.852e-6], rtol=5e-4)


def test_ada_non_absorbing_van_de_hulst():
    # van de Hulst (1957) eq. 11.22 for k = 0: Q = 2 - (4/ρ) sin ρ + (4/ρ²)(1 - cos ρ).
    x = np.array([5.0, 20.0, 100.0])
    rho = 2 * x * 0.33
    q = 2 - 4 / rho * np.sin(rho) + 4 / rho**2 * (1 - np.cos(rho))
    np.testing.assert_allclose(anomalous_diffraction_qext(x, 1.33, 0.0), q, rtol=1e-12)


def test_ada_close_to_mie_for_soft_large_spheres():
    # ADA is the limit m -> 1, x -> ∞ (van de Hulst §11.2); it lacks the edge term
    # (~ x^(-2/3)), so it stays within ~3 % of Mie for m = 1.02, x = 200..1000, and its
    # error shrinks with x.
    x = np.array([200.0, 400.0, 1000.0])
    q = anomalous_diffraction_qext(x, 1.02, 0.001)
    mie = mie_sphere(1.02 + 0.001j, x).qext
    np.testing.assert_allclose(q, mie, rtol=3e-2)
    assert abs(q[-1] / mie[-1] - 1) < abs(q[0] / mie[0] - 1)


def test_angstrom_bruneton_demo():
    # Bruneton (2017) demo: Ångström α = 0, β = 5.328e-3, H = 1200 m, ω = 0.9:
    # β_ext = 5.328e-3 / 1200 = 4.44e-6 1/m at every wavelength.
    sca, ab = angstrom_extinction(LAM, 0.0, 5.328e-3, 1200.0, 0.9)
    np.testing.assert_allclose(sca + ab, 4.44e-6, rtol=1e-12)
    np.testing.assert_allclose(sca, 0.9 * 4.44e-6, rtol=1e-12)


def test_angstrom_power_law():
    sca, ab = angstrom_extinction([0.5e-6, 1e-6], 1.3, 0.1, 1000.0, 1.0)
    assert sca[0] / sca[1] == pytest.approx(2**1.3, rel=1e-12, abs=0)


def test_per_wavelength_forms_and_errors():
    assert per_wavelength("g", 0.5, LAM).tolist() == [0.5, 0.5, 0.5]
    tab = {"wavelengths": [400e-9, 700e-9], "values": [1.0, 4.0]}
    np.testing.assert_allclose(per_wavelength("g", tab, [550e-9]), [2.5])
    with pytest.raises(MieSkyError, match="3 wavelengths"):
        per_wavelength("g", [0.1, 0.2], LAM)
    with pytest.raises(MieSkyError, match="outside"):
        per_wavelength("g", tab, [800e-9])


@pytest.mark.parametrize("call", [
    lambda: anomalous_diffraction_qext(10.0, 0.9, 0.0),
    lambda: angstrom_extinction(LAM, 0.0, 1e-3, -5.0, 0.9),
    lambda: angstrom_extinction(LAM, 0.0, 1e-3, 1200.0, 1.5),
    lambda: costa_optics(LAM, 0.5, 0.1, 1.6e-6, 1.52, 0.0, 2e6),
])
def test_bad_parametric_input(call):
    with pytest.raises(MieSkyError):
        call()
