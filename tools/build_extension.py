"""Build the Mie Sky Blender extension: ``dist/mie_sky-<version>-<platform>.zip``.

    python tools/build_extension.py                       # every platform, wheels from PyPI
    python tools/build_extension.py --platform linux-x64  # one platform
    python tools/build_extension.py --no-wheels           # no wheels (a Blender that has them)

Each zip holds one top-level folder ``mie_sky/`` with the add-on (``blender_addon/``'s
files and its ``blender_manifest.toml``), the core packages and presets vendored under
``mie_sky/vendor/`` (``mie_core``, ``shader_nodes``, ``presets``; the add-on puts that
folder on ``sys.path``), and under ``mie_sky/wheels/`` the Python wheels the bake imports
that Blender does not ship — colour-science (pure Python, which needs scipy at import),
scipy and typing-extensions — for that platform only, listed in the manifest's
``wheels`` (Blender installs them). Installing from disk as an extension (Blender 4.2+)
or as a legacy add-on works with the same zip (a legacy install unpacks the wheels into
``vendor/`` on first start).

Wheels come from ``pip download --only-binary=:all: --platform ... --python-version 3.11``
into a cache (``--wheel-cache``, default ``build/wheels``); ``--offline`` uses only what is
cached there. Blender 4.2–5.0 ship Python 3.11 and numpy 1.26 (scipy is pinned to a release
that supports it). Nothing here imports bpy.
"""
from __future__ import annotations

import argparse
import fnmatch
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ADDON = ROOT / "blender_addon"
VENDORED = ("mie_core", "shader_nodes", "presets")
TOP = "mie_sky"

#: What the bake imports that Blender lacks (pinned; numpy comes with Blender).
#: No OpenEXR wheel: mie_core.lut.exr writes and reads the tables, and the wheel's libOpenEXR
#: crashes a Blender that links its own (Linux distributions' builds).
REQUIREMENTS = ("colour-science==0.4.6", "scipy==1.15.3", "typing-extensions==4.12.2")
#: Blender platform name → pip platform tags (the first is the newest accepted).
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_12_0_arm64", "macosx_11_0_arm64"),
    "macos-x64": ("macosx_12_0_x86_64", "macosx_10_13_x86_64", "macosx_10_9_x86_64"),
}
_EXCLUDE = ("__pycache__", "*.pyc", "*.pyo", ".*", "*.egg-info")


def _excluded(path: Path) -> bool:
    return any(fnmatch.fnmatch(part, pat) for part in path.parts for pat in _EXCLUDE)


def _files(base: Path, pattern: str = "**/*"):
    for p in sorted(base.glob(pattern)):
        if p.is_file() and not _excluded(p.relative_to(base)):
            yield p


def manifest_text(platform: str | None, wheels: list[str]) -> str:
    """The add-on's blender_manifest.toml with ``platforms`` and ``wheels`` for one
    platform (both left out for a platform-independent zip without wheels)."""
    text = (ADDON / "blender_manifest.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^(platforms|wheels)\s*=.*\n", "", text)
    extra = []
    if platform:
        extra.append(f'platforms = ["{platform}"]')
    if wheels:
        extra.append("wheels = [\n" + "".join(f'  "./wheels/{w}",\n' for w in wheels) + "]")
    if not extra:
        return text
    head, sep, tail = text.partition("\n[")  # top-level keys go before the first table
    return head.rstrip("\n") + "\n" + "\n".join(extra) + "\n" + (sep + tail if sep else "")


def version() -> str:
    return tomllib.loads((ADDON / "blender_manifest.toml").read_text(encoding="utf-8"))["version"]


def download_wheels(platform: str, cache: Path, offline: bool = False) -> list[Path]:
    """The wheels of :data:`REQUIREMENTS` for ``platform`` (downloaded into ``cache`` unless
    ``offline``); exactly one wheel per requirement, or :class:`SystemExit` saying which
    is missing."""
    target = cache / platform
    target.mkdir(parents=True, exist_ok=True)
    if not offline:
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
               "--only-binary=:all:", "--python-version", "3.11", "--implementation", "cp",
               "--dest", str(target)]
        for tag in PLATFORMS[platform]:
            cmd += ["--platform", tag]
        subprocess.run(cmd + list(REQUIREMENTS), check=True)
    wheels = []
    for req in REQUIREMENTS:
        name, ver = req.split("==")
        stem = re.sub(r"[-_.]+", "_", name).lower()
        found = [w for w in sorted(target.glob("*.whl"))
                 if re.sub(r"[-_.]+", "_", w.name.split("-")[0]).lower() == stem
                 and w.name.split("-")[1] == ver]
        if not found:
            raise SystemExit(f"no wheel of {req} for {platform} in {target}"
                             + (" (run without --offline to download it)" if offline else ""))
        wheels.append(found[-1])
    return wheels


def build(platform: str | None, out_dir: Path, wheels: list[Path]) -> Path:
    """Write one extension zip; returns its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = platform or "any"
    path = out_dir / f"{TOP}-{version()}-{suffix}.zip"
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        for f in _files(ADDON, "*"):
            if f.name == "blender_manifest.toml":
                continue
            z.write(f, f"{TOP}/{f.name}")
        z.writestr(f"{TOP}/blender_manifest.toml", manifest_text(platform, [w.name for w in wheels]))
        for pkg in VENDORED:
            for f in _files(ROOT / pkg):
                z.write(f, f"{TOP}/vendor/{pkg}/{f.relative_to(ROOT / pkg).as_posix()}")
        for w in wheels:
            z.write(w, f"{TOP}/wheels/{w.name}", compress_type=zipfile.ZIP_STORED)
        lic = ROOT / "LICENSE"
        if lic.is_file():
            z.write(lic, f"{TOP}/LICENSE")
    tmp.replace(path)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python tools/build_extension.py",
                                description="Build the Mie Sky Blender extension zip(s).")
    p.add_argument("--platform", action="append", choices=[*PLATFORMS, "all"],
                   help="Blender platform (repeatable; default: all)")
    p.add_argument("--no-wheels", action="store_true",
                   help="bundle no wheels: one platform-independent zip for a Blender whose "
                        "Python already has colour-science and scipy")
    p.add_argument("--wheel-cache", type=Path, default=ROOT / "build" / "wheels",
                   help="where downloaded wheels are kept (default build/wheels)")
    p.add_argument("--offline", action="store_true", help="use only the cached wheels")
    p.add_argument("--output-dir", "-o", type=Path, default=ROOT / "dist",
                   help="where the zips go (default dist/)")
    args = p.parse_args(argv)
    if args.no_wheels:
        path = build(None, args.output_dir, [])
        print(f"{path}  {path.stat().st_size / 1e6:.2f} MB")
        return 0
    plats = args.platform or ["all"]
    plats = list(PLATFORMS) if "all" in plats else plats
    for plat in plats:
        wheels = download_wheels(plat, args.wheel_cache, args.offline)
        path = build(plat, args.output_dir, wheels)
        print(f"{path}  {path.stat().st_size / 1e6:.2f} MB  "
              f"({', '.join(w.name for w in wheels)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
