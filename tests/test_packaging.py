"""Packaging: tools/build_extension.py builds a valid extension zip that Blender's own
extension installer installs (and the legacy add-on installer too), whose panel appears and
whose vendored core bakes a sky.

No network here: the tests bundle a tiny stand-in wheel (a pure-Python package) to check
that the manifest lists the wheels and Blender installs them; the real wheels (scipy,
colour-science) are downloaded by the build command itself (see its --help).
Each install runs in a fresh Python process with its own BLENDER_USER_RESOURCES.
"""
from __future__ import annotations

import importlib.util
import os
import platform as _platform
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def builder():
    spec = importlib.util.spec_from_file_location("build_extension",
                                                  ROOT / "tools" / "build_extension.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["build_extension"] = mod
    spec.loader.exec_module(mod)
    return mod


def _current_platform():
    machine = _platform.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform)
    return f"{system}-{arch}"


def _fake_wheel(tmp_path: Path) -> Path:
    """A minimal valid pure-Python wheel: package ``mie_sky_testdep``."""
    name = "mie_sky_testdep-1.0-py3-none-any.whl"
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("mie_sky_testdep/__init__.py", "VALUE = 42\n")
        di = "mie_sky_testdep-1.0.dist-info"
        z.writestr(f"{di}/METADATA", "Metadata-Version: 2.1\nName: mie-sky-testdep\nVersion: 1.0\n")
        z.writestr(f"{di}/WHEEL", "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\n"
                                  "Tag: py3-none-any\n")
        z.writestr(f"{di}/RECORD", "")
    return path


@pytest.fixture(scope="module")
def built_zip(builder, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dist")
    wheel = _fake_wheel(tmp)
    return builder.build(_current_platform(), tmp / "out", [wheel])


def _blender_ext_cli():
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return None
    hits = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    return hits[-1] if hits else None


def test_zip_layout_and_manifest(builder, built_zip):
    with zipfile.ZipFile(built_zip) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("mie_sky/blender_manifest.toml").decode())
    assert built_zip.name == f"mie_sky-{builder.version()}-{_current_platform()}.zip"
    for must in ("mie_sky/__init__.py", "mie_sky/api.py", "mie_sky/ui.py",
                 "mie_sky/vendor/mie_core/__init__.py",
                 "mie_sky/vendor/mie_core/atmosphere/bake.py",
                 "mie_sky/vendor/shader_nodes/world.py", "mie_sky/vendor/presets/sites.toml",
                 "mie_sky/vendor/presets/earth-rayleigh.toml",
                 "mie_sky/wheels/mie_sky_testdep-1.0-py3-none-any.whl"):
        assert must in names, must
    data = [n for n in names if n.startswith("mie_sky/vendor/presets/data/")]
    assert len(data) == len(list((ROOT / "presets" / "data").glob("*"))) > 0
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    assert not [n for n in names if "/tests/" in n or n.startswith("mie_sky/vendor/tests")]
    assert manifest["id"] == "mie_sky" and manifest["version"] == builder.version()
    assert manifest["platforms"] == [_current_platform()]
    assert manifest["wheels"] == ["./wheels/mie_sky_testdep-1.0-py3-none-any.whl"]


def test_no_wheels_zip_is_platform_independent(builder, tmp_path):
    path = builder.build(None, tmp_path, [])
    assert path.name.endswith("-any.zip")
    with zipfile.ZipFile(path) as z:
        manifest = tomllib.loads(z.read("mie_sky/blender_manifest.toml").decode())
        assert not [n for n in z.namelist() if "/wheels/" in n]
    assert "wheels" not in manifest and "platforms" not in manifest
    assert path.stat().st_size < 2_000_000  # code and presets only


def test_offline_build_takes_exactly_the_platforms_wheels(builder, tmp_path):
    cache = tmp_path / "cache"
    for plat, tag in (("linux-x64", "manylinux_2_17_x86_64"), ("windows-x64", "win_amd64")):
        (cache / plat).mkdir(parents=True)
        for req in builder.REQUIREMENTS:
            name, ver = req.split("==")
            stem = name.replace("-", "_").lower()
            binary = name.lower() == "scipy"
            (cache / plat / f"{stem}-{ver}-{'cp311-cp311-' + tag if binary else 'py3-none-any'}"
             ".whl").write_bytes(b"PK\x05\x06" + b"\0" * 18)
    assert builder.main(["--platform", "windows-x64", "--offline", "--wheel-cache", str(cache),
                         "-o", str(tmp_path / "out")]) == 0
    z = zipfile.ZipFile(tmp_path / "out" / f"mie_sky-{builder.version()}-windows-x64.zip")
    manifest = tomllib.loads(z.read("mie_sky/blender_manifest.toml").decode())
    assert manifest["platforms"] == ["windows-x64"]
    assert len(manifest["wheels"]) == len(builder.REQUIREMENTS)
    assert all("manylinux" not in w for w in manifest["wheels"])
    assert any("win_amd64" in w and "scipy" in w for w in manifest["wheels"])
    with pytest.raises(SystemExit, match="macos-arm64"):
        builder.main(["--platform", "macos-arm64", "--offline", "--wheel-cache", str(cache),
                      "-o", str(tmp_path / "out")])


def test_blenders_validator_accepts_the_zip(built_zip):
    cli = _blender_ext_cli()
    if cli is None:
        pytest.skip("Blender's extension command-line tool (bl_pkg) was not found")
    r = subprocess.run([sys.executable, str(cli), "validate", str(built_zip)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FATAL" not in r.stdout + r.stderr


_INSTALL = textwrap.dedent("""
    import importlib, sys
    import bpy
    mode, zip_path = sys.argv[1], sys.argv[2]
    if mode == "extension":
        r = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                     enable_on_install=True)
        package = "bl_ext.user_default.mie_sky"
    else:
        r = bpy.ops.preferences.addon_install(filepath=zip_path)
        import addon_utils
        addon_utils.enable("mie_sky", default_set=True)
        package = "mie_sky"
    assert r == {"FINISHED"}, r
    assert package in bpy.context.preferences.addons, list(bpy.context.preferences.addons.keys())
    assert hasattr(bpy.types, "WORLD_PT_mie_sky")
    assert "mie_sky_bake" in dir(bpy.ops.world)
    import mie_core, mie_sky_testdep
    assert "/vendor/mie_core/" in mie_core.__file__.replace("\\\\", "/"), mie_core.__file__
    assert mie_sky_testdep.VALUE == 42
    api = importlib.import_module(package + ".api")
    bpy.ops.wm.read_homefile(use_empty=True)
    world = api.setup_sky(bpy.context.scene, "earth-rayleigh", "preview", site="Jezero",
                          sol=100, ltst_hours=17.0)
    assert not world.mie_sky.stale and "LTST 17:00" in world.mie_sky.sun_status
    print("OK", mie_core.__file__, flush=True)
    import os
    os._exit(0)  # bpy 4.2.0 as a module segfaults at interpreter exit once any class with a
                 # Python property callback was registered (even after unregister)
""")


@pytest.mark.render
@pytest.mark.parametrize("mode", ["extension", "legacy"])
def test_blender_installs_the_zip_and_the_panel_appears(built_zip, tmp_path, mode):
    pytest.importorskip("bpy")  # in a fresh process below; only check it exists here
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"),
               MIE_SKY_CACHE=str(tmp_path / "cache"))
    env.pop("PYTHONPATH", None)
    script = tmp_path / "install.py"
    script.write_text(_INSTALL)
    r = subprocess.run([sys.executable, str(script), mode, str(built_zip)], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "OK" in r.stdout
    assert str(tmp_path / "blender_user") in r.stdout  # the vendored core, not the repo's
