"""Single-sphere Mie theory (mie_core.optics.mie) against published tables, miepython and limits."""
import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.mie import mie_coefficients, mie_sphere, term_count

# Wiscombe (1979), "Mie scattering calculations: advances in technique and fast,
# vector-speed computer codes", NCAR/TN-140+STR, MIEV0 test cases (Table of test
# results; as transcribed in the MIEV0 test driver and e.g. Mätzler's mieQvalsTest).
# m is given with k >= 0 (Wiscombe writes m = n - ik). Columns: x, m, Qext, Qsca, g*Qsca.
WISCOMBE = [
    (0.099, 0.75, 7.417859e-06, 7.417859e-06, 1.074279e-08),
    (0.101, 0.75, 8.033542e-06, 8.033542e-06, 1.211000e-08),
    (10.0, 0.75, 2.232265, 2.232265, 2.001164),
    (1000.0, 0.75, 1.997908, 1.997908, 1.688121),
    (1.0, 1.33 + 1e-5j, 9.395198e-02, 9.392330e-02, 1.733048e-02),
    (100.0, 1.33 + 1e-5j, 2.101321, 2.096594, 1.821854),
    (10000.0, 1.33 + 1e-5j, 2.004089, 1.723857, 1.564987),
    (0.055, 1.5 + 1j, 1.014910e-01, 1.131687e-05, 5.558541e-09),
    (0.056, 1.5 + 1j, 1.033467e-01, 1.216311e-05, 6.193255e-09),
    (1.0, 1.5 + 1j, 2.336321, 6.634538e-01, 1.274736e-01),
    (100.0, 1.5 + 1j, 2.097502, 1.283697, 1.091466),
    (10000.0, 1.5 + 1j, 2.004368, 1.236574, 1.046525),
    (1.0, 10 + 10j, 2.532993, 2.049405, -2.267961e-01),
    (100.0, 10 + 10j, 2.071124, 1.836785, 1.021648),
    (10000.0, 10 + 10j, 2.005914, 1.795393, 9.842238e-01),
]


@pytest.mark.parametrize("x,m,qext,qsca,gqsca", WISCOMBE)
def test_wiscombe_miev0_cases(x, m, qext, qsca, gqsca):
    r = mie_sphere(m, x)
    # published to 7 significant digits: allow the rounding of the last digit. For
    # x < 0.1 MIEV0 uses its small-particle expansion, whose g·Qsca at x = 0.099 is itself
    # 1.5e-6 off the exact series (a 40-digit evaluation with exact Bessel functions
    # gives 1.0742773437e-08, as mie_core does), hence 2e-6 there.
    g_tol = 2e-6 if x < 0.1 else 1e-6
    assert r.qext == pytest.approx(qext, rel=1e-6, abs=0)
    assert r.qsca == pytest.approx(qsca, rel=1e-6, abs=0)
    assert r.g * r.qsca == pytest.approx(gqsca, rel=g_tol, abs=0)


def test_bohren_huffman_appendix_example():
    # Bohren & Huffman (1983), Appendix A, BHMIE example output: sphere of radius 0.525 µm,
    # m = 1.55, λ = 0.6328 µm: QSCA = QEXT = 3.10543, QBACK = 2.92534 (single precision),
    # S11(θ)/S11(0) at 0, 30, 60, 90, 180° from the same run (their 9°-step table is
    # interpolated nowhere: we check the printed efficiencies).
    x = 2 * np.pi * 0.525 / 0.6328
    r = mie_sphere(1.55, x)
    assert r.qext == pytest.approx(3.10543, abs=6e-6)
    assert r.qsca == pytest.approx(3.10543, abs=6e-6)
    assert r.qback == pytest.approx(2.92534, abs=6e-6)
    assert r.qabs == 0.0


def test_optical_theorem_and_backscatter_definition():
    # BH eq. 4.76: Q_ext = 4/x² Re S(0); BH eq. 4.82: Q_back = 4|S1(π)|²/x².
    for m, x in [(1.33 + 1e-8j, 1000.0), (1.5 + 0.1j, 3.7), (10 + 10j, 50.0)]:
        r = mie_sphere(m, x, np.array([0.0, np.pi]))
        assert 4 / x**2 * r.s1[0].real == pytest.approx(r.qext, rel=1e-10, abs=0)
        assert r.s1[0] == pytest.approx(r.s2[0], rel=1e-12, abs=0)
        assert 4 * abs(r.s1[1]) ** 2 / x**2 == pytest.approx(r.qback, rel=1e-9, abs=0)


def test_rayleigh_limit_tiny_sphere():
    # Analytic small-particle limit (BH eqs. 5.8, 5.11): Q_sca = 8/3 x⁴ |K|², Q_abs = 4x Im K,
    # K = (m²-1)/(m²+2); g ≈ x² (3/(2K)) (β₁ + γ₂) for real m from a_1, b_1, a_2
    # (Wiscombe 1980 small-particle expansions), relative corrections O(x²).
    x = 1e-6
    for m in (1.33 + 1e-8j, 1.5 + 0.5j, 10 + 10j, 1.0001):
        K = (m * m - 1) / (m * m + 2)
        r = mie_sphere(m, x)
        assert r.qsca == pytest.approx(8 / 3 * x**4 * abs(K) ** 2, rel=1e-9, abs=0)
        assert r.qabs == pytest.approx(4 * x * K.imag, rel=1e-9, abs=1e-300)
    m = 1.33
    K = (m * m - 1) / (m * m + 2)
    g = 1.5 / K * ((m * m - 1) / 45 + (m * m - 1) / (15 * (2 * m * m + 3))) * x**2
    assert mie_sphere(m, x).g == pytest.approx(g, rel=1e-8, abs=0)


def test_extinction_paradox_large_sphere():
    # Q_ext -> 2 for x -> infinity (van de Hulst 1957, §8.22); deviation O(x^-2/3).
    for m in (1.33 + 1e-8j, 1.5 + 0.015j, 10 + 10j):
        assert mie_sphere(m, 2e4).qext == pytest.approx(2.0, abs=0.01)


def test_term_count_at_least_wiscombe():
    # never fewer terms than Wiscombe (1980): x + 4.05 x^(1/3) + 2
    x = np.logspace(-6, 4.3, 50)
    assert np.all(term_count(x) >= np.floor(x + 4.05 * np.cbrt(x) + 2))


def test_vectorised_matches_scalar_and_shapes():
    x = np.array([[0.5, 50.0], [1e-3, 1100.0]])
    m = np.array([1.33 + 1e-8j, 1.5 + 0.015j])
    th = np.radians([0, 45, 137.5, 180])
    r = mie_sphere(m, x, th)
    assert r.qext.shape == (2, 2) and r.s1.shape == (2, 2, 4)
    for i in range(2):
        for j in range(2):
            s = mie_sphere(m[j], x[i, j], th)
            assert r.qsca[i, j] == s.qsca
            np.testing.assert_allclose(r.s1[i, j], s.s1, rtol=1e-13)


def test_coefficients_first_terms_small_sphere():
    # a_1 ≈ -i 2/3 K x³ (BH eq. 5.4 leading term, time convention exp(-iωt))
    x, m = 1e-4, 1.5 + 0.0j
    a, b = mie_coefficients(m, x)
    K = (m * m - 1) / (m * m + 2)
    assert a[0] == pytest.approx(-2j / 3 * K * x**3, rel=1e-7, abs=0)


@pytest.mark.parametrize("m,x", [(0.0, 1.0), (np.nan, 1.0), (1.5 - 0.1j, 1.0), (1.5, -1.0),
                                 (1.5, 0.0), (1.5, np.inf), (1.5, 1e9)])
def test_bad_input_raises(m, x):
    with pytest.raises(MieSkyError) as e:
        mie_sphere(m, x)
    assert "must" in str(e.value)


def test_bad_angles_raise():
    with pytest.raises(MieSkyError):
        mie_sphere(1.5, 1.0, [0.0, 4.0])


def test_recomputed_angular_blocks_match_kept_ones(monkeypatch):
    # the angular functions beyond the kept budget are recomputed per group from the state
    # saved at their block's start: with a budget of one block, every sphere's amplitudes
    # (x up to 3000: three blocks of 1024 terms) must equal those of the all-kept table
    import mie_core.optics.mie as mie

    x = np.array([30.0, 900.0, 1500.0, 3000.0])
    m = np.full(x.shape, 1.33 + 1e-3j)
    th = np.radians(np.linspace(0, 180, 37))
    kept = mie.mie_batch(m, x, th, amplitudes=True)
    monkeypatch.setattr(mie, "_TABLE_BYTES", 1)
    monkeypatch.setattr(mie, "_GROUP_CELLS", 3000)   # one sphere per group
    again = mie.mie_batch(m, x, th, amplitudes=True)
    for key in ("s1", "s2"):
        np.testing.assert_allclose(again[key], kept[key], rtol=1e-12, atol=0)


def test_angular_functions_shared_between_calls():
    # a size distribution's refinement levels share one AngularFunctions: made for small
    # spheres first (one block) and reused for larger ones (three blocks), the amplitudes
    # equal those of a fresh table; a table for other angles is refused by name
    import mie_core.optics.mie as mie

    th = np.radians(np.linspace(0, 180, 37))
    shared = mie.AngularFunctions(th)
    m = np.full(2, 1.33 + 1e-3j)
    for x in (np.array([5.0, 40.0]), np.array([900.0, 2500.0])):
        fresh = mie.mie_batch(m, x, th, amplitudes=True)
        reused = mie.mie_batch(m, x, th, amplitudes=True, angular=shared)
        for key in ("s1", "s2"):
            np.testing.assert_array_equal(reused[key], fresh[key])
    with pytest.raises(MieSkyError, match="angular was made for other angles"):
        mie.mie_batch(m, x, th[:-1], amplitudes=True, angular=shared)


def test_single_precision_intensity_sums_match_miepython():
    # size-distribution tables sum the angular functions in float32 (mie_batch with a
    # single=True AngularFunctions): the weighted intensities of rain drops (x up to 3000,
    # 3000+ terms, the rainbow's dark band included) stay within 1e-5 of
    # miepython's float64 amplitudes (independent library; m = n − ik convention), far below
    # the radius quadrature's 2e-3 tolerance; single spheres' amplitudes refuse such a table
    import mie_core.optics.mie as mie

    miepython = pytest.importorskip("miepython")
    th = np.radians(np.linspace(0, 180, 181))
    x = np.array([700.0, 1500.0, 3000.0])
    m = np.full(x.size, 1.333 + 1e-8j)
    w = np.array([[0.5, 0.3, 0.2], [0.0, 1.0, 0.0]])
    table = mie.AngularFunctions(th, single=True)
    got = mie.mie_batch(m, x, th, weights=w, angular=table)["intensity_sums"]
    inten = []
    for xi in x:
        s1, s2 = miepython.S1_S2(1.333 - 1e-8j, xi, np.cos(th), norm="wiscombe")
        inten.append(0.5 * (np.abs(s1) ** 2 + np.abs(s2) ** 2))
    want = w @ np.array(inten)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=0)
    with pytest.raises(MieSkyError, match="amplitudes need float64"):
        mie.mie_batch(m, x, th, amplitudes=True, angular=table)
