"""CosmoScout VR interoperability: settings JSON in, CSV tables out and back in; CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from mie_core.interop import cosmoscout as cs
from mie_core.errors import MieSkyError
from mie_core.optics.base import theta_grid
from mie_core.optics.registry import compute_optics
from mie_core.optics.particles import phase_integral

# CosmoScout VR mie-settings/earth_haze.json and density-settings/mars_cosmoscout_aerosols_
# realistic.json (values as listed in presets/data/preset_*_modes.csv).
HAZE = {"sizeModes": [
    {"type": "logNormal", "mean": -16.316, "sigma": 0.6, "relativeNumberDensity": 10000},
    {"type": "logNormal", "mean": -13.616, "sigma": 0.6, "relativeNumberDensity": 1}],
    "ior": [[0, [1.4, 0.015]]]}
MARS_DENSITY = {"densityModes": [
    {"type": "doubleExponential", "scaleHeight": 4000, "relativeNumberDensity": 3},
    {"type": "doubleExponential", "scaleHeight": 20000, "relativeNumberDensity": 1}]}
COSTA_DENSITY = {"densityModes": [
    {"type": "exponential", "scaleHeight": 11100, "relativeNumberDensity": 1}]}


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mie_core", *args], capture_output=True,
                          text=True, timeout=120)


def test_density_matches_cosmoscout_output(tmp_path):
    # CosmoScout VR output/mars_costa_aerosols_density.csv begins 1.0, 0.9929795906850043,
    # 0.9860084675169588 (exp(-h/11100) at 0, 80000/1023, 2·80000/1023 m).
    p = tmp_path / "d.json"
    p.write_text(json.dumps(COSTA_DENSITY))
    h = np.linspace(0, 80000, 1024)
    d = cs.sample_density(cs.read_density_settings(p), h)
    np.testing.assert_allclose(d[:3], [1.0, 0.9929795906850043, 0.9860084675169588], rtol=1e-14)


def test_double_exponential_profile():
    # docs/ARCHITECTURE.md: ρ ∝ exp(1 - exp(h/H)), weighted 3 : 1, normalised so ρ(0) = 1.
    h = np.array([0.0, 4000.0])
    d = cs.sample_density(MARS_DENSITY["densityModes"], h)
    ref = (3 * np.exp(1 - np.exp(h / 4000)) + np.exp(1 - np.exp(h / 20000))) / 4
    np.testing.assert_allclose(d, ref, rtol=1e-14)


def test_cli_writes_cosmoscout_layout(tmp_path):
    mie = tmp_path / "haze.json"
    mie.write_text(json.dumps(HAZE))
    den = tmp_path / "den.json"
    den.write_text(json.dumps(MARS_DENSITY))
    out = tmp_path / "haze"
    r = run_cli("cosmoscout-tables", "--mie-settings", str(mie), "--number-density", "5e8",
                "--theta-samples", "91", "--radius-samples", "65",
                "--lambdas", "440e-9,550e-9,680e-9", "--density-settings", str(den),
                "--altitude-samples", "16", "--output", str(out))
    assert r.returncode == 0, r.stderr
    lines = (tmp_path / "haze_phase.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert head[0] == "lambda" and head[1] == "0.0" and head[-1] == "180.0"
    assert len(head) == 1 + 181 and head[2] == "1.0"    # 2·91 - 1 angles, 1° apart
    assert lines[1].startswith("4.4e-07,")
    assert (tmp_path / "haze_scattering.csv").read_text().startswith("lambda,beta_sca\n4.4e-07,")
    assert (tmp_path / "haze_absorption.csv").read_text().startswith("lambda,beta_abs\n")
    dens = (tmp_path / "haze_density.csv").read_text().splitlines()
    assert dens[0] == "density" and float(dens[1]) == 1.0 and len(dens) == 17
    # read back as a constituent
    lam, th, ph, bs, ba = cs.read_tables(out)
    np.testing.assert_allclose(np.degrees(th), np.arange(0, 181, 1.0))
    np.testing.assert_allclose(phase_integral(th, ph), 1.0, atol=1e-3)
    assert np.all(bs > 0) and np.all(ba > 0)
    o = compute_optics("haze", "cosmoscout_tables", {"prefix": str(out)},
                       np.array([500e-9]), theta_grid(37))
    np.testing.assert_allclose(phase_integral(o.theta, o.phase), 1.0, rtol=1e-12)
    w = (500e-9 - 440e-9) / (550e-9 - 440e-9)      # linear in λ between the rows
    assert o.beta_sca[0] == pytest.approx((1 - w) * bs[0] + w * bs[1], rel=1e-12, abs=0)


def test_cli_phase_flattening(tmp_path):
    mie = tmp_path / "haze.json"
    mie.write_text(json.dumps(HAZE))
    r = run_cli("cosmoscout-tables", "--mie-settings", str(mie), "--number-density", "1",
                "--theta-samples", "4", "--radius-samples", "33", "--lambdas", "5.5e-7",
                "--phase-flattening", "1", "--output", str(tmp_path / "f"))
    assert r.returncode == 0, r.stderr
    vals = [float(v) for v in (tmp_path / "f_phase.csv").read_text().splitlines()[1].split(",")[1:]]
    np.testing.assert_allclose(vals, 1 / (4 * np.pi), rtol=1e-15)


@pytest.mark.parametrize("args,msg", [
    (["--output", "x"], "mie-settings"),
    (["--mie-settings", "/nonexistent.json", "--output", "x"], "not found"),
    (["--mie-settings", "{tmp}/bad.json", "--output", "x"], "sizeModes"),
])
def test_cli_errors_are_one_line(tmp_path, args, msg):
    (tmp_path / "bad.json").write_text(json.dumps({"sizeModes": [], "ior": [[0, [1.5, 0]]]}))
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = run_cli("cosmoscout-tables", *args)
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr


def test_mie_cli_json():
    # Same sphere as Wiscombe's MIEV0 case (x = 100, m = 1.33 - 1e-5 i): Qext 2.101321,
    # Qsca 2.096594 (Wiscombe 1979).
    r = run_cli("mie", "--m", "1.33+1e-5j", "--x", "100", "--angles", "0,90,180", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(d) >= {"qext", "qsca", "qabs", "qback", "g", "angles_deg", "s1", "s2"}
    assert d["qext"] == pytest.approx(2.101321, rel=1e-6, abs=0)
    assert d["qsca"] == pytest.approx(2.096594, rel=1e-6, abs=0)
    assert d["angles_deg"] == [0.0, 90.0, 180.0]
    assert len(d["s1"]) == 3 and len(d["s1"][0]) == 2
    # optical theorem (BH eq. 4.76): Re S1(0) = x² Qext / 4
    assert d["s1"][0][0] == pytest.approx(100**2 * d["qext"] / 4, rel=1e-12, abs=0)


def test_mie_cli_bad_index():
    r = run_cli("mie", "--m", "0", "--x", "1", "--json")
    assert r.returncode == 2 and "refractive index" in r.stderr and "Traceback" not in r.stderr


def test_settings_json_errors(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(MieSkyError, match="JSON"):
        cs.read_mie_settings(p)
    p.write_text(json.dumps({"densityModes": [{"type": "tent", "peakAltitude": 25000}]}))
    with pytest.raises(MieSkyError, match="width"):
        cs.read_density_settings(p)


def test_gamma_mode_is_the_modified_gamma(tmp_path):
    # A gamma density of shape α and scale b has r_eff = b(α + 2), v_eff = 1/(α + 2)
    # (Hansen & Travis 1974 eqs. 2.53-2.56): shape 8, scale 1e-5 m = r_eff 1e-4, v 0.1.
    p = tmp_path / "g.json"
    p.write_text(json.dumps({"sizeModes": [{"type": "gamma", "shape": 8.0, "scale": 1e-5,
                                            "relativeNumberDensity": 1}],
                             "ior": [[0, [1.33, 0.0]]]}))
    dist, index = cs.read_mie_settings(p)
    mode = dist.modes[0]
    assert mode.moment(3) / mode.moment(2) == pytest.approx(1e-4, rel=1e-12, abs=0)
    assert mode.shape == pytest.approx(8.0, rel=1e-12)
    assert mode.scale == pytest.approx(1e-5, rel=1e-12, abs=0)
    assert index([5e-7])[0] == 1.33 + 0j


# Nearly one radius (σ of ln r 1e-3 around 0.5 µm): the table's P(0°) is then that sphere's
# i(0)/(k² C_sca) to ~1e-5 (the spread's effect is second order in σ).
NARROW = {"sizeModes": [{"type": "logNormal", "mean": float(np.log(0.5e-6)), "sigma": 1e-3,
                         "relativeNumberDensity": 1}],
          "ior": [[0, [1.4, 0.015]]]}


def _phase_rows(path):
    return np.array([[float(v) for v in line.split(",")[1:]]
                     for line in path.read_text().splitlines()[1:]])


def test_cli_forward_peak_default_is_energy(tmp_path):
    from mie_core.optics.particles import mie_bulk_optics

    mie = tmp_path / "haze.json"
    mie.write_text(json.dumps(HAZE))
    common = ("cosmoscout-tables", "--mie-settings", str(mie), "--theta-samples", "31",
              "--radius-samples", "33", "--lambdas", "4.4e-7,6.8e-7")
    assert run_cli(*common, "--output", str(tmp_path / "d")).returncode == 0
    r = run_cli(*common, "--forward-peak", "energy", "--output", str(tmp_path / "e"))
    assert r.returncode == 0, r.stderr
    default = (tmp_path / "d_phase.csv").read_text()
    assert default == (tmp_path / "e_phase.csv").read_text()
    # ... and is what the library writes with forward_peak="energy" (today's tables)
    dist, index = cs.read_mie_settings(mie)
    theta = cs.cosmoscout_theta(31)
    lam = np.array([4.4e-7, 6.8e-7])
    out = mie_bulk_optics(dist, index, 1000.0, lam, theta, radius_samples=33,
                          forward_peak="energy")
    cs.write_phase_csv(tmp_path / "lib_phase.csv", lam, theta, out.phase)
    assert default == (tmp_path / "lib_phase.csv").read_text()


def test_cli_forward_peak_sample_is_the_point_value(tmp_path):
    miepython = pytest.importorskip("miepython")
    mie = tmp_path / "narrow.json"
    mie.write_text(json.dumps(NARROW))
    common = ("cosmoscout-tables", "--mie-settings", str(mie), "--theta-samples", "91",
              "--radius-samples", "33", "--lambdas", "5.5e-7")
    for peak in ("energy", "sample"):
        r = run_cli(*common, "--forward-peak", peak, "--output", str(tmp_path / peak))
        assert r.returncode == 0, r.stderr
    energy = _phase_rows(tmp_path / "energy_phase.csv")[0]
    sample = _phase_rows(tmp_path / "sample_phase.csv")[0]
    # independent value: miepython (m = n - ik convention, Wiscombe's normalisation of
    # S1, S2 = Bohren & Huffman's), P(0) = (|S1|² + |S2|²)/2 / (π x² Q_sca)
    x = 2 * np.pi * 0.5e-6 / 5.5e-7
    m = 1.4 - 0.015j
    s1, s2 = miepython.S1_S2(m, x, np.array([1.0]), norm="wiscombe")
    qsca = miepython.efficiencies_mx(m, x)[1]
    p0 = 0.5 * (abs(s1[0]) ** 2 + abs(s2[0]) ** 2) / (np.pi * x * x * qsca)
    assert sample[0] == pytest.approx(p0, rel=1e-4)
    # the energy table differs only at 0° (there it holds the lobe's energy, not its height;
    # elsewhere the extra lobe angles change only the round-off of the angular sums, which
    # size-distribution tables form in float32: ~1e-7)
    assert abs(energy[0] / p0 - 1) > 1e-3
    np.testing.assert_allclose(energy[1:], sample[1:], rtol=1e-6, atol=0)


def test_cli_forward_peak_rejects_other_values(tmp_path):
    mie = tmp_path / "haze.json"
    mie.write_text(json.dumps(HAZE))
    r = run_cli("cosmoscout-tables", "--mie-settings", str(mie), "--forward-peak", "point",
                "--output", str(tmp_path / "x"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--forward-peak" in r.stderr and "'point'" in r.stderr
    assert "energy" in r.stderr and "sample" in r.stderr
    assert not (tmp_path / "x_phase.csv").exists()
