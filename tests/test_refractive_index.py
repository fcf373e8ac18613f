"""Refractive index tables and Maxwell-Garnett mixing."""
import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.refractive_index import (ConstantIndex, MaxwellGarnettIndex, maxwell_garnett,
                                       read_index_table)


def test_tables_shipped_and_interpolated_linearly():
    # hematite table rows (presets/data, copied from CosmoScout VR): 440 nm 2.766+0.936i,
    # 450 nm 2.809+0.873i; the midpoint is their mean.
    t = read_index_table("hematite_refractive_index.csv")
    assert t([440e-9])[0] == pytest.approx(2.766 + 0.936j)
    assert t([445e-9])[0] == pytest.approx((2.766 + 2.809) / 2 + 1j * (0.936 + 0.873) / 2)
    w = read_index_table("water_refractive_index.csv")
    m = w(np.linspace(360e-9, 830e-9, 15))
    assert np.all((m.real > 1.32) & (m.real < 1.36)) and np.all(m.imag < 1e-6)


def test_outside_table_raises():
    t = read_index_table("hematite_refractive_index.csv")   # 0.22 .. 1.00 µm
    with pytest.raises(MieSkyError, match="outside"):
        t([1.2e-6])


def test_maxwell_garnett_limits():
    # f = 0 gives the host, f = 1 the inclusion (Bohren & Huffman 1983 eq. 8.50).
    assert maxwell_garnett(1.5, 2.8 + 0.5j, 0.0) == pytest.approx(1.5)
    assert maxwell_garnett(1.5, 2.8 + 0.5j, 1.0) == pytest.approx(2.8 + 0.5j)


def test_maxwell_garnett_dilute_limit():
    # Dilute limit (BH eq. 8.50 to first order in f): ε_eff ≈ ε_h (1 + 3f (ε_i-ε_h)/(ε_i+2ε_h)).
    eh, ei, f = 1.5**2, (2.9 + 0.46j) ** 2, 1e-6
    approx = np.sqrt(eh * (1 + 3 * f * (ei - eh) / (ei + 2 * eh)))
    assert maxwell_garnett(1.5, 2.9 + 0.46j, f) == pytest.approx(approx, rel=1e-11, abs=0)


def test_martian_dust_mix_absorbs_blue_more():
    # 3 % hematite in n = 1.5 feldspar (paper Fig. 4): k falls from blue to red.
    mg = MaxwellGarnettIndex(ConstantIndex(1.5), read_index_table(
        "hematite_refractive_index.csv"), 0.03)
    m = mg(np.array([440e-9, 550e-9, 680e-9]))
    assert np.all(np.diff(m.imag) < 0) and np.all(m.imag > 0)
    assert np.all(np.abs(m.real - 1.53) < 0.01)


@pytest.mark.parametrize("bad", [0.0, float("nan"), [1.5, -0.1], "x"])
def test_bad_constant_index_raises(bad):
    with pytest.raises(MieSkyError):
        ConstantIndex(bad)


def test_missing_file_raises():
    with pytest.raises(MieSkyError, match="not found"):
        read_index_table("no_such_table.csv")


def test_maxwell_garnett_zero_fraction_is_the_host_over_the_hematite_table():
    # Issue 12: at f = 0 rounding left Im ε_eff ≈ −1e-17, and flipping the root gave
    # m = −1.5 + 2e-17i ("not allowed"). The host's index must come back at every λ.
    hematite = read_index_table("hematite_refractive_index.csv")
    lam = np.linspace(360e-9, 830e-9, 48)
    host = np.full(lam.shape, 1.5 + 0j)
    m0 = maxwell_garnett(host, hematite(lam), 0.0)
    np.testing.assert_allclose(m0, host, rtol=0, atol=0)
    # Just above 0 the branch is still the physical one: n > 0, k ≥ 0, continuous from f = 0.
    for f in (1e-15, 1e-9, 1e-6):
        m = maxwell_garnett(host, hematite(lam), f)
        assert np.all(m.real > 0) and np.all(m.imag >= 0)
        np.testing.assert_allclose(m, host, rtol=10 * f + 1e-14)
    mix = MaxwellGarnettIndex(ConstantIndex(1.5), hematite, 0.0, host_real_only=True)
    np.testing.assert_allclose(mix(lam), host, rtol=0, atol=0)


def test_maxwell_garnett_fraction_one_limit_is_the_inclusion():
    hematite = read_index_table("hematite_refractive_index.csv")
    lam = np.linspace(360e-9, 830e-9, 48)
    host = np.full(lam.shape, 1.5 + 0j)
    np.testing.assert_allclose(maxwell_garnett(host, hematite(lam), 1.0), hematite(lam),
                               rtol=1e-15)
    for f in (1 - 1e-6, 1 - 1e-9):     # the formula's own limit, not only the f = 1 case
        np.testing.assert_allclose(maxwell_garnett(host, hematite(lam), f), hematite(lam),
                                   rtol=1e-5 * (1 - f) / 1e-6)


def test_hematite_free_mars_dust_computes_optics():
    # The paper's Fig. 12 sweep starts at 0 % hematite ("the Martian sky would be grey").
    from mie_core.atmosphere.spec import apply_overrides, load_preset
    from mie_core.optics.base import theta_grid
    from mie_core.optics.registry import compute_optics

    spec = apply_overrides(load_preset("mars-dust"), {"inclusion_fraction": 0.0})
    dust = next(c for c in spec.constituents if c.name == "dust")
    lam = np.array([440e-9, 550e-9, 680e-9])
    opt = compute_optics("dust", dust.model, dust.params, lam, theta_grid(64))
    assert np.all(np.isfinite(opt.beta_sca)) and np.all(opt.beta_sca > 0)
    np.testing.assert_allclose(opt.beta_abs, 0.0, atol=1e-30)   # n = 1.5 + 0i absorbs nothing
