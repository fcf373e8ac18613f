"""Agreement with miepython (an independent implementation) and a NaN/Inf sweep."""
import numpy as np
import pytest

from mie_core.optics.mie import mie_sphere

miepython = pytest.importorskip("miepython")

# hard cases: tiny/huge x, m near 1, strong absorption, weak absorption, large |mx|.
# miepython uses truncated small-sphere formulas for small x (its Q_back differs from an
# exact series by ~1e-6 at x = 0.1), so it is compared where it is converged (x >= 0.5);
# below, test_mie_sphere uses Wiscombe's published cases and analytic limits.
HARD = [(m, x) for m in (1.0001, 1.0001 + 1e-10j, 0.75, 1.33 + 1e-8j, 1.5 + 0.015j,
                         1.55 + 0.0015j, 2 + 1j, 3 + 1e-4j, 10 + 10j, 10 + 1e-6j, 1.0001 + 10j)
        for x in (0.5, 3.0, 25.0, 310.0, 1100.0)]


def test_efficiencies_match_miepython():
    m = np.array([c[0] for c in HARD])
    x = np.array([c[1] for c in HARD])
    r = mie_sphere(m, x)
    worst = 0.0
    for i, (mi, xi) in enumerate(HARD):
        # miepython uses m = n - ik; its qext, qsca, qback, g are B&H definitions
        qe, qs, qb, g = miepython.efficiencies_mx(np.conj(mi), xi)
        # miepython stops at Wiscombe's term count, where Q_back of large weakly absorbing
        # spheres is converged only to ~2e-6 (mie_core uses ~20 more terms, see mie.py);
        # Q_back is compared at 1e-6 where that count converges it (x <= 310).
        qb_tol = 1e-6 if xi <= 310 else 5e-6
        for ours, ref, tol in ((r.qext[i], qe, 1e-6), (r.qsca[i], qs, 1e-6),
                               (r.qback[i], qb, qb_tol), (r.g[i], g, 1e-6)):
            rel = abs(ours - ref) / abs(ref)
            worst = max(worst, rel if tol == 1e-6 else 0.0)
            assert rel < tol, (mi, xi, ours, ref)
    assert worst < 1e-6


def test_amplitudes_match_miepython():
    mu = np.cos(np.radians([0, 1, 10, 45, 90, 137.9, 170, 180]))
    for m, x in [(1.33 + 1e-8j, 30.0), (1.5 + 0.015j, 3.0), (10 + 10j, 50.0), (1.0001, 10.0),
                 (1.33 + 1e-8j, 1100.0)]:
        r = mie_sphere(m, x, np.arccos(mu))
        s1, s2 = miepython.S1_S2(np.conj(m), x, mu, norm="wiscombe")
        # miepython's exp(+iωt) convention: its S are the complex conjugates of B&H's.
        scale = np.max(np.abs(s1))
        np.testing.assert_allclose(r.s1, np.conj(s1), rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(r.s2, np.conj(s2), rtol=0, atol=1e-6 * scale)


def test_no_nan_or_inf_over_the_whole_range():
    # x from 1e-6 to 2e4, m from 1.0001 to 10+10i, tiny and large imaginary parts.
    xs = np.logspace(-6, np.log10(2e4), 13)
    ms = np.array([1.0001, 1.0001 + 1e-12j, 1.33 + 1e-8j, 2 + 1j, 10 + 10j, 10 + 1e-9j,
                   1.0001 + 10j, 10.0])
    M, X = np.meshgrid(ms, xs)
    r = mie_sphere(M, X, np.linspace(0, np.pi, 5))
    for v in (r.qext, r.qsca, r.qabs, r.qback, r.g, r.s1, r.s2):
        assert np.all(np.isfinite(v))
    assert np.all(r.qsca > 0) and np.all(r.qabs >= 0)
    assert np.all(r.qext >= r.qsca * (1 - 1e-12))
    assert np.all(np.abs(r.g) <= 1)
