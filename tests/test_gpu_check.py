"""tools/gpu_check.sh on a machine without a Cycles GPU backend: one clear line and exit
status 3, before any bake or render (on a machine with a GPU the check itself takes
minutes: run it by hand, see the README)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_gpu_check_says_there_is_no_gpu(bpy_module, tmp_path):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import gpu_check
    finally:
        sys.path.remove(str(ROOT / "tools"))
    prefs = bpy_module.context.preferences.addons["cycles"].preferences
    before = prefs.compute_device_type
    try:
        found = gpu_check.gpu_backends(bpy_module)
    finally:
        prefs.compute_device_type = before
    if found:
        pytest.skip(f"this machine has {found}: run tools/gpu_check.sh by hand")
    env = dict(os.environ, MIE_SKY_PYTHON=sys.executable, MIE_SKY_CACHE=str(tmp_path / "cache"),
               BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    r = subprocess.run([str(ROOT / "tools" / "gpu_check.sh")], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == gpu_check.NO_GPU, r.stderr[-2000:]
    assert "gpu_check: no Cycles GPU backend on this machine (tried OPTIX, CUDA, HIP, METAL, " \
           "ONEAPI" in r.stderr
    assert "Traceback" not in r.stderr and "| scene |" not in r.stdout  # no table
    assert not (tmp_path / "cache").exists()  # nothing baked
