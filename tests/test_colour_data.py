"""The colour data Mie Sky ships instead of importing colour-science at run time
(``mie_core.color.spectrum``: the CIE 1931 2° colour-matching functions and the XYZ → sRGB
matrix) are colour-science's own, value for value — the library is the reference."""
import numpy as np
import pytest

from mie_core.color import spectrum
from mie_core.color.colour_science import import_colour
from mie_core.errors import MieSkyError


def test_shipped_cmfs_are_colour_sciences():
    colour = import_colour()
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    lam, values = spectrum._cmfs()
    np.testing.assert_array_equal(lam, np.asarray(cmfs.wavelengths, float))
    np.testing.assert_array_equal(values, np.asarray(cmfs.values, float))


def test_shipped_srgb_matrix_is_colour_sciences():
    colour = import_colour()
    np.testing.assert_array_equal(spectrum.xyz_to_rgb_matrix(),
                                  np.asarray(colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB,
                                             float))


def test_the_white_point_comes_out_white():
    # Independent of both tables' provenance: D65's XYZ (CIE 015:2018, Y = 1) is RGB (1, 1, 1)
    # in linear sRGB to the matrix's 4 printed digits (IEC 61966-2-1).
    d65 = np.array([0.95047, 1.0, 1.08883])
    np.testing.assert_allclose(spectrum.xyz_to_rgb_matrix() @ d65, 1.0, atol=2e-3)


def test_a_run_does_not_import_colour_science():
    import subprocess
    import sys

    code = ("import sys\n"
            "from mie_core.color.spectrum import spectral_to_rgb_weights\n"
            "spectral_to_rgb_weights([680.0, 550.0, 440.0], 'solar_irradiance_astm_g173_etr_binned.csv')\n"
            "print('colour' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_a_damaged_table_is_named(tmp_path, monkeypatch):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / spectrum.CMFS_FILE).write_text("# header\nwavelength_nm,x,y,z\n360,1,2\n")
    monkeypatch.setattr(spectrum, "PRESETS_DIR", tmp_path)
    spectrum._cmfs.cache_clear()
    try:
        with pytest.raises(MieSkyError, match="cie1931_2deg_cmfs.csv"):
            spectrum._cmfs()
    finally:
        spectrum._cmfs.cache_clear()
