"""Size distributions and the radius quadrature against analytic moments."""
import math

import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.size_distribution import (LogNormal, ModifiedGamma, Multimodal,
                                        modified_lognormal, radius_quadrature)


def test_lognormal_moments_analytic():
    # <r^k> = exp(kμ + k²σ²/2) for ln r ~ N(μ, σ²) (Hansen & Travis 1974 eq. 2.53).
    d = LogNormal(-16.316, 0.6)
    r, w = radius_quadrature(d, 128)
    for k in (0, 1, 2, 3, 4):
        exact = math.exp(k * -16.316 + 0.5 * (k * 0.6) ** 2)
        assert (w * r**k).sum() == pytest.approx(exact, rel=1e-6, abs=0)


def test_modified_lognormal_effective_radius_and_variance():
    # Hansen & Travis (1974) eq. 2.57: r_eff = exp(μ + 2.5σ²), v_eff = exp(σ²) - 1.
    d = modified_lognormal(1.4e-6, 0.35)
    assert d.effective_radius == pytest.approx(1.4e-6, rel=1e-12, abs=0)
    assert d.effective_variance == pytest.approx(0.35, rel=1e-12, abs=0)
    r, w = radius_quadrature(d, 256)
    reff = (w * r**3).sum() / (w * r**2).sum()
    assert reff == pytest.approx(1.4e-6, rel=1e-6, abs=0)


def test_modified_gamma_effective_radius_and_variance():
    # Hansen & Travis (1974) eqs. 2.53-2.56: n(r) ∝ r^((1-3b)/b) exp(-r/(ab)) has
    # r_eff = a and v_eff = b.
    d = ModifiedGamma(1e-4, 0.1)
    r, w = radius_quadrature(d, 256)
    m2, m3, m4 = ((w * r**k).sum() for k in (2, 3, 4))
    assert m3 / m2 == pytest.approx(1e-4, rel=1e-6, abs=0)
    assert m4 * m2 / m3**2 - 1 == pytest.approx(0.1, rel=1e-5, abs=0)
    assert w.sum() == pytest.approx(1.0, abs=1e-6)


def test_pdf_normalised():
    for d in (LogNormal(-13.6, 0.6), ModifiedGamma(1.6e-6, 0.2)):
        s = np.linspace(*d.support_ln_r(), 20001)
        r = np.exp(s)
        f = d.pdf(r) * r
        assert np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(s)) == pytest.approx(1.0, abs=1e-6)


def test_multimodal_weights_by_relative_number_density():
    a, b = LogNormal(-16.316, 0.6), LogNormal(-13.616, 0.6)
    d = Multimodal((a, b), (10000, 1))
    r, w = radius_quadrature(d, 64)
    assert w.sum() == pytest.approx(1.0, abs=1e-6)
    assert (w * r**2).sum() == pytest.approx((10000 * a.moment(2) + b.moment(2)) / 10001,
                                             rel=1e-6, abs=0)


@pytest.mark.parametrize("make", [
    lambda: LogNormal(-16, -0.1), lambda: LogNormal(float("nan"), 0.5),
    lambda: ModifiedGamma(-1e-6, 0.1), lambda: ModifiedGamma(1e-6, 0.6),
    lambda: modified_lognormal(0.0, 0.1), lambda: Multimodal((), ()),
    lambda: Multimodal((LogNormal(-16, 0.5),), (0,)),
    lambda: radius_quadrature(LogNormal(-16, 0.5), 2),
])
def test_bad_distributions_raise(make):
    with pytest.raises(MieSkyError):
        make()
