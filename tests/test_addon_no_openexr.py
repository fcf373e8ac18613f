"""The add-on's whole path — bake (writing the bundle), loading it, building the world, the
sky-view images, rendering, reading a render back — without the OpenEXR module (issue 16):
a Linux distribution's Blender links its own libOpenEXR, and importing the wheel's into it
segfaults. Run as ``python -m blender_addon render`` in a subprocess where importing
OpenEXR fails and says so, and compared with the same render where it is importable."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.render
ROOT = Path(__file__).resolve().parent.parent
OpenEXR = pytest.importorskip("OpenEXR")  # the independent reader of the results

#: Runs ``python -m blender_addon`` with a finder first on sys.meta_path that refuses
#: OpenEXR and reports every attempt (a caller that caught the ImportError and fell back
#: would pass unnoticed otherwise).
_WITHOUT_OPENEXR = textwrap.dedent("""
    import runpy, sys

    class NoOpenEXR:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "OpenEXR":
                sys.stderr.write("OPENEXR-IMPORT-ATTEMPTED\\n")
                raise ImportError("OpenEXR is unimportable here (as in a distribution's Blender)")
            return None

    sys.modules.pop("OpenEXR", None)
    sys.meta_path.insert(0, NoOpenEXR())
    sys.argv = ["blender_addon", *sys.argv[1:]]
    runpy.run_module("blender_addon", run_name="__main__", alter_sys=True)
""")

RENDER = ["render", "--preset", "earth-clear", "--tier", "preview", "--resolution", "64x32",
          "--samples", "4", "--sun-elevation", "15"]


def _run(tmp_path, cache: str, args: list[str], block: bool):
    script = tmp_path / "without_openexr.py"
    script.write_text(_WITHOUT_OPENEXR)
    cmd = [sys.executable, str(script)] if block else [sys.executable, "-m", "blender_addon"]
    env = dict(os.environ, MIE_SKY_CACHE=str(tmp_path / cache),
               BLENDER_USER_RESOURCES=str(tmp_path / "user"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run(cmd + args, cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OPENEXR-IMPORT-ATTEMPTED" not in out.stderr
    return out


def _read(path):
    with OpenEXR.File(str(path)) as f:
        channels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    return channels.get("RGBA", channels.get("RGB"))[..., :3]


def _bundle(cache: Path) -> Path:
    (bundle,) = [p for p in cache.iterdir() if p.is_dir() and not p.name.startswith(".")]
    return bundle


def test_bake_load_and_render_without_the_openexr_module(tmp_path):
    # bakes, writes the bundle and the sky view, renders to EXR
    _run(tmp_path, "blocked", RENDER + ["-o", str(tmp_path / "blocked.exr")], block=True)
    # loads the cached bundle, renders to EXR and reads it back (the paper's tone mapping)
    again = _run(tmp_path, "blocked", RENDER + ["--tonemap", "paper", "--exposure", "0",
                                                "-o", str(tmp_path / "paper.png")], block=True)
    assert "baking" not in again.stderr + again.stdout  # the bundle was loaded, not re-baked
    assert (tmp_path / "paper.png").stat().st_size > 0
    _run(tmp_path, "normal", RENDER + ["-o", str(tmp_path / "normal.exr")], block=False)

    blocked, normal = _read(tmp_path / "blocked.exr"), _read(tmp_path / "normal.exr")
    assert blocked.shape == (32, 64, 3) and np.all(np.isfinite(blocked))
    sky = blocked[: 32 * 80 // 100]  # the panorama's top 80 %: above the horizon
    assert sky.mean() > 0.05 and sky.min() > 0.0  # not black, no hole
    assert np.all(sky[..., 2] >= sky[..., 0])  # a clear day's sky: bluer than red
    np.testing.assert_allclose(blocked, normal, rtol=1e-4, atol=1e-6)

    # The bundle the add-on wrote is the one the command line would have: same files, same
    # values, read by the OpenEXR wheel.
    ours, theirs = _bundle(tmp_path / "blocked"), _bundle(tmp_path / "normal")
    assert ours.name == theirs.name
    files = sorted(p.name for p in theirs.glob("*.exr") if not p.name.startswith("skyview-"))
    assert "optical_length.exr" in files and "scattering.exr" in files
    for name in files:
        with OpenEXR.File(str(ours / name)) as a, OpenEXR.File(str(theirs / name)) as b:
            ca, cb = a.channels(), b.channels()
            assert sorted(ca) == sorted(cb)
            for c in ca:
                np.testing.assert_array_equal(ca[c].pixels, cb[c].pixels)
