"""Parametric phase functions: normalisation, asymmetry and published values."""
import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.phase_functions import (cornette_shanks, double_henyey_greenstein,
                                      henyey_greenstein, penndorf_phase)

MU, W = np.polynomial.legendre.leggauss(400)


def integral(p):
    return 2 * np.pi * np.sum(W * p)


@pytest.mark.parametrize("g", [-0.5, 0.0, 0.3, 0.76, 0.9])
def test_hg_normalised_and_mean_cosine_is_g(g):
    # Henyey & Greenstein (1941): ∫P dΩ = 1 and <cos θ> = g.
    p = henyey_greenstein(MU, g)
    assert integral(p) == pytest.approx(1.0, rel=1e-10, abs=0)
    assert integral(p * MU) == pytest.approx(g, abs=1e-9)


@pytest.mark.parametrize("g", [0.0, 0.5, 0.76])
def test_cornette_shanks(g):
    # Cornette & Shanks (1992) eq. 8 is normalised; g = 0 gives Rayleigh 3/(16π)(1+μ²);
    # its mean cosine is 3g(4+g²)/(5(2+g²)) (their eq. 9).
    p = cornette_shanks(MU, g)
    assert integral(p) == pytest.approx(1.0, rel=1e-9, abs=0)
    assert integral(p * MU) == pytest.approx(3 * g * (4 + g * g) / (5 * (2 + g * g)), abs=1e-8)
    if g == 0:
        np.testing.assert_allclose(p, 3 / (16 * np.pi) * (1 + MU**2))


def test_cornette_shanks_forward_value_cosmoscout():
    # CosmoScout VR's mars_collienne_aerosols_phase.csv (g = 0.76) starts 2.8299975009227807.
    assert cornette_shanks(1.0, 0.76) == pytest.approx(2.8299975009227807, rel=1e-12, abs=0)


def test_double_hg_costa():
    # paper eq. 5 with α = 0.743, g₁ = 0.67, g₂ = 0.094 (Table 1): normalised, mean cosine
    # α g₁ - (1-α) g₂.
    p = double_henyey_greenstein(MU, 0.67, 0.094, 0.743)
    assert integral(p) == pytest.approx(1.0, rel=1e-10, abs=0)
    assert integral(p * MU) == pytest.approx(0.743 * 0.67 - 0.257 * 0.094, abs=1e-9)


def test_penndorf_phase_normalised():
    # ∫ = 0.7629 (1 + 0.932/3) = 0.99991 (the rounded constants of paper Table 1)
    assert integral(penndorf_phase(MU)) == pytest.approx(0.7629 * (1 + 0.932 / 3), rel=1e-12, abs=0)
    assert integral(penndorf_phase(MU)) == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("call", [lambda: henyey_greenstein(0.5, 1.0),
                                  lambda: cornette_shanks(0.5, np.nan),
                                  lambda: double_henyey_greenstein(0.5, 0.5, 0.1, 1.5)])
def test_bad_parameters(call):
    with pytest.raises(MieSkyError):
        call()
