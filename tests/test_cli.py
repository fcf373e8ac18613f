"""The command-line interface: subcommands listed, bake works, bad input is one clear line."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(*args):
    return subprocess.run([sys.executable, "-m", "mie_core", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_help_lists_subcommands():
    out = run("--help")
    assert out.returncode == 0
    assert "bake" in out.stdout


def test_bake_writes_bundle(tmp_path):
    out = run("bake", "--tier", "preview", "--output", str(tmp_path / "b"), "--json", "-q")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert set(summary["stage_hashes"]) >= {"optics", "transmittance", "single_scattering"}
    meta = json.loads((tmp_path / "b" / "metadata.json").read_text())
    assert meta["wavelengths_nm"] == [680.0, 550.0, 440.0]
    for name in ("transmittance", "scattering"):
        assert (tmp_path / "b" / f"{name}.exr").is_file()


def test_bad_input_is_one_line_without_traceback(tmp_path):
    out = run("bake", "--preset", "nope", "--output", str(tmp_path / "x"))
    assert out.returncode == 2
    assert "unknown preset 'nope'" in out.stderr and "Traceback" not in out.stderr
    out = run("bake", "--tier", "preview", "--wavelengths", "680,abc", "-o", str(tmp_path / "y"))
    assert out.returncode == 2 and "--wavelengths '680,abc'" in out.stderr
    assert not (tmp_path / "y").exists()


def test_no_geometric_tail_flag_reaches_the_settings():
    """`--no-geometric-tail` (bake and sky) turns the tail off; without it the tier's."""
    import argparse

    from mie_core.commands import bake, sky
    from mie_core.commands._atmosphere import spec_and_settings

    for command, extra in ((bake, []), (sky, ["--altitude", "0", "--sun-zenith", "30",
                                              "--view-zenith", "0", "--azimuth", "0"])):
        parser = argparse.ArgumentParser()
        command.add_arguments(parser)
        args = ["--preset", "earth-rayleigh", "--tier", "preview"] + extra
        assert spec_and_settings(parser.parse_args(args))[1].geometric_tail is True
        off = parser.parse_args(args + ["--no-geometric-tail"])
        assert spec_and_settings(off)[1].geometric_tail is False
