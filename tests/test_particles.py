"""Bulk Mie optics of particle populations (mie_core.optics.particles)."""
import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.optics.base import theta_grid
from mie_core.optics.registry import compute_optics
from mie_core.optics.particles import linear_phase_weights, mie_bulk_optics, phase_integral
from mie_core.optics.refractive_index import ConstantIndex, MaxwellGarnettIndex, read_index_table
from mie_core.optics.size_distribution import LogNormal, ModifiedGamma, Multimodal, \
    modified_lognormal

LAM3 = np.array([440e-9, 550e-9, 680e-9])


def test_linear_weights_integrate_linear_interpolant_exactly():
    # ∫ dΩ of P = a + bθ over the sphere: 2π ∫ (a + bθ) sin θ dθ = 2π (2a + πb).
    th = np.linspace(0, np.pi, 7)
    a, b = 0.3, -0.05
    assert phase_integral(th, a + b * th) == pytest.approx(2 * np.pi * (2 * a + np.pi * b),
                                                           rel=1e-13, abs=0)
    assert linear_phase_weights(th).sum() == pytest.approx(4 * np.pi, rel=1e-13, abs=0)


def test_narrow_distribution_equals_single_sphere_miepython():
    # A nearly monodisperse population (σ of ln r = 1e-4) must give β = N π r² Q and
    # P = i(θ)/(π x² Q_sca) of one sphere; reference: miepython (independent code).
    miepython = pytest.importorskip("miepython")
    r0, N, m = 0.5e-6, 1e6, 1.5 + 0.01j
    th = np.linspace(0, np.pi, 181)
    o = mie_bulk_optics(LogNormal(np.log(r0), 1e-4), ConstantIndex(m), N, LAM3, th,
                        radius_samples=33, forward_peak="sample")
    for i, lam in enumerate(LAM3):
        x = 2 * np.pi * r0 / lam
        qe, qs, qb, g = miepython.efficiencies_mx(np.conj(m), x)
        # the residual width σ = 1e-4 shifts the averages by ~1e-6
        assert o.beta_sca[i] == pytest.approx(N * np.pi * r0**2 * qs, rel=1e-5, abs=0)
        assert o.beta_sca[i] + o.beta_abs[i] == pytest.approx(N * np.pi * r0**2 * qe, rel=1e-5, abs=0)
        s1, s2 = miepython.S1_S2(np.conj(m), x, np.cos(th), norm="wiscombe")
        p = 0.5 * (abs(s1) ** 2 + abs(s2) ** 2) / (np.pi * x * x * qs)
        np.testing.assert_allclose(o.phase[i], p, rtol=1e-4, atol=1e-5 * p.max())
        assert o.g[i] == pytest.approx(g, rel=1e-5, abs=0)


def test_rayleigh_limit_of_population():
    # Tiny spheres (r ~ 1 nm): β_sca = N (8π/3) k⁴ |K|² <r⁶> (BH eq. 5.8 with <r⁶> of the
    # log-normal, exp(6μ + 18σ²)) and P = 3/(16π)(1 + cos²θ), both up to O(x²) ≈ 2e-4.
    mu, s = np.log(1e-9), 0.3
    m = 1.45 + 0.0j
    K = (m * m - 1) / (m * m + 2)
    th = np.linspace(0, np.pi, 91)
    o = mie_bulk_optics(LogNormal(mu, s), ConstantIndex(m), 1e12, LAM3, th, radius_samples=65)
    k = 2 * np.pi / LAM3
    ref = 1e12 * 8 * np.pi / 3 * k**4 * abs(K) ** 2 * np.exp(6 * mu + 18 * s * s)
    np.testing.assert_allclose(o.beta_sca, ref, rtol=1e-3)
    np.testing.assert_allclose(o.phase, np.broadcast_to(3 / (16 * np.pi) * (1 + np.cos(th) ** 2),
                                                        o.phase.shape), rtol=1e-3)


def test_extinction_paradox_for_rain():
    # Drops with x ~ 1000: β_ext -> 2 N π <r²> (van de Hulst §8.22); the edge correction
    # is positive and of order x^(-2/3) ≈ 1 % here.
    d = ModifiedGamma(1e-4, 0.1)
    o = mie_bulk_optics(d, read_index_table("water_refractive_index.csv"), 1000.0, LAM3,
                        np.linspace(0, np.pi, 5), radius_samples=65)
    ratio = (o.beta_sca + o.beta_abs) / (2 * 1000 * np.pi * d.moment(2))
    assert np.all(ratio > 1) and np.all(ratio < 1.02)


MARS_DUST = Multimodal((modified_lognormal(0.04e-6, 0.1), modified_lognormal(1.4e-6, 0.35)),
                       (1000, 1))
EARTH_HAZE = Multimodal((LogNormal(-16.316, 0.6), LogNormal(-13.616, 0.6)), (10000, 1))


def _mars_index(host=1.5, f=0.03):
    return MaxwellGarnettIndex(ConstantIndex(host), read_index_table(
        "hematite_refractive_index.csv"), f, host_real_only=True)


@pytest.mark.parametrize("name,dist,index,lam,T,K", [
    ("earth haze, 181 angles", EARTH_HAZE, ConstantIndex(1.4 + 0.015j),
     np.array([360e-9, 550e-9, 830e-9]), 181, 129),
    ("mars dust realistic, 181 angles", MARS_DUST, _mars_index(),
     np.array([360e-9, 550e-9, 830e-9]), 181, 129),
    ("mars dust cinematic, 181 angles",
     Multimodal((modified_lognormal(0.04e-6, 0.1), modified_lognormal(1.4e-6, 0.35)), (1000, 1)),
     _mars_index(1.3, 0.05), np.array([440e-9, 680e-9]), 181, 129),
    ("mars ehlers, 1024 angles", ModifiedGamma(1.6e-6, 0.2), _mars_index(),
     np.array([440e-9, 680e-9]), 1024, 129),
    ("rain, 1024 angles", ModifiedGamma(1e-4, 0.1), read_index_table("water_refractive_index.csv"),
     np.array([360e-9, 550e-9, 830e-9]), 1024, 1025),
])
def test_tabulated_phase_integrates_to_one(name, dist, index, lam, T, K):
    # The table, interpolated linearly in θ as the shader does, holds all the scattered
    # energy within 0.1 % (the forward lobe is integrated separately, see particles.py).
    th = np.linspace(0, np.pi, T)
    o = mie_bulk_optics(dist, index, 1.0, lam, th, radius_samples=K)
    np.testing.assert_allclose(phase_integral(th, o.phase), 1.0, atol=1e-3, err_msg=name)
    assert np.all(o.phase >= 0)


def test_sampled_forward_peak_misses_rain_energy():
    # Without the separate forward lobe a 1024 grid loses much of a 0.1 mm drop's
    # diffraction peak (issue 3: a 1° grid catches about half of it).
    th = np.linspace(0, np.pi, 1024)
    o = mie_bulk_optics(ModifiedGamma(1e-4, 0.1), read_index_table("water_refractive_index.csv"),
                        1.0, np.array([550e-9]), th, radius_samples=65, forward_peak="sample")
    assert abs(phase_integral(th, o.phase)[0] - 1) > 0.05


def test_mars_dust_blue_forward_peak_and_red_absorption():
    # Paper Sec. 3.2 / Fig. 9: hematite makes the forward peak bluer and absorbs blue.
    th = np.linspace(0, np.pi, 181)
    o = mie_bulk_optics(MARS_DUST, _mars_index(), 5e9, LAM3, th, radius_samples=129)
    assert o.beta_abs[0] > o.beta_abs[1] > o.beta_abs[2]
    assert o.phase[0, 2] > o.phase[2, 2]          # 2°: blue above red


def test_mie_model_through_optics_interface():
    params = {"size_modes": [
        {"type": "lognormal", "mean_ln_r": -16.316, "sigma_ln_r": 0.6,
         "relative_number_density": 10000},
        {"type": "lognormal", "mean_ln_r": -13.616, "sigma_ln_r": 0.6,
         "relative_number_density": 1}],
        "refractive_index": [1.4, 0.015], "number_density": 5e8,
        "radius_samples": 65, "phase_flattening": 0.5}
    th = theta_grid(91)
    o = compute_optics("haze", "mie", params, LAM3, th)
    assert not o.molecular
    np.testing.assert_allclose(phase_integral(th, o.phase), 1.0, atol=1e-3)
    assert o.phase.min() >= 0.5 / (4 * np.pi)      # flattened by half


@pytest.mark.parametrize("params,match", [
    ({"size_modes": [], "refractive_index": [1.5, 0], "number_density": 1}, "non-empty"),
    ({"size_modes": [{"type": "lognormal", "mean_ln_r": -14, "sigma_ln_r": 0.5}],
      "refractive_index": [0.0, 0.0], "number_density": 1}, "not allowed"),
    ({"size_modes": [{"type": "gaussian"}], "refractive_index": [1.5, 0],
      "number_density": 1}, "not known"),
    ({"size_modes": [{"type": "modified_gamma", "effective_radius": -1e-6,
                      "effective_variance": 0.1}], "refractive_index": [1.5, 0],
      "number_density": 1}, "effective_radius"),
    ({"size_modes": [{"type": "modified_gamma", "effective_radius": 1e-6,
                      "effective_variance": 0.1}], "refractive_index": "hematite_refractive_index.csv",
      "number_density": 1}, "outside"),
])
def test_bad_mie_params(params, match):
    with pytest.raises(MieSkyError, match=match):
        compute_optics("bad", "mie", params, np.array([550e-9, 1.5e-6]), theta_grid(5))


def _preset_optics():
    import tomllib
    from pathlib import Path

    from mie_core.optics.models import MODELS as MINE
    out = []
    for p in sorted((Path(__file__).resolve().parent.parent / "presets").glob("*.toml")):
        data = tomllib.loads(p.read_text())
        for c in data.get("constituents", []):
            opt = dict(c.get("optics", {}))
            model = opt.pop("model", None)
            if model in MINE:
                out.append(pytest.param(model, opt, id=f"{p.stem}:{c['name']}"))
    return out


@pytest.mark.parametrize("model,params", _preset_optics())
def test_every_preset_phase_table_integrates_to_one(model, params):
    # Issue 3: the tabulated phase, interpolated linearly in θ as the shader does, holds
    # the scattered energy within 0.1 % for every preset (1024 angles, as the paper).
    # Mie presets run with 1025 radii per mode here (the quadrature setting, not physics).
    if model == "mie":
        params = {**params, "radius_samples": 1025}
    lam = np.array([360e-9, 550e-9, 830e-9])
    th = theta_grid(1024)
    o = compute_optics("c", model, params, lam, th)
    np.testing.assert_allclose(phase_integral(th, o.phase), 1.0, atol=1e-3)
