"""LUT bundles: the tables as float32 OpenEXR files plus one metadata file.

A bundle is a folder::

    metadata.json          format version, every input, wavelengths, sizes, hashes, timings
    transmittance.exr      RGB transmittance to the top of the atmosphere (sun-weighted)
    optical_length.exr     one channel per constituent: ∫ρ ds [m] (spectral transmittance)
    scattering.exr         4D scattering packed in 2D (see mie_core.lut.texture.pack_4d), RGB

Images are stored with their first scanline at the *top* (OpenEXR's order), so Blender,
whose texture coordinate v = 0 is the bottom row, sees row 0 of our arrays at v = 0.

Writing is atomic: everything goes to a temporary folder beside the target, which is then
renamed into place, so an interrupted bake never leaves a half bundle. Loading verifies the
SHA-256 of every file listed in the metadata and raises :class:`BundleError` for a missing,
truncated, corrupt or stale bundle.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mie_core.errors import BundleError

FORMAT_VERSION = 2  # 2: the 4D tables' ν axis crowded towards the sun (geometry.nu_unit)
METADATA = "metadata.json"


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_exr(path: Path, channels: dict[str, np.ndarray]) -> None:
    """Write float32 channels (arrays [row, column] or an ``RGB`` [row, column, 3]) to an EXR,
    flipping rows so that row 0 is the bottom scanline."""
    import OpenEXR

    data = {name: np.ascontiguousarray(np.asarray(a, np.float32)[::-1]) for name, a in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, data).write(str(path))


def read_exr(path: Path) -> dict[str, np.ndarray]:
    """Read the channels of an EXR written by :func:`write_exr` (row 0 = bottom)."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            return {name: np.asarray(ch.pixels, np.float32)[::-1].copy()
                    for name, ch in f.channels().items()}
    except Exception as exc:  # OpenEXR raises several types for damaged files
        raise BundleError(f"cannot read table {path}: {exc}") from None


@dataclass
class Bundle:
    """A loaded, verified bundle: its folder, metadata and images (float32 arrays)."""

    path: Path
    metadata: dict
    images: dict[str, dict[str, np.ndarray]]

    def image(self, name: str) -> np.ndarray:
        """An image as one (H, W, C) array: ``RGB`` as stored, other channels stacked in the
        order the metadata lists them."""
        channels = self.images[name]
        if "RGB" in channels:
            return channels["RGB"]
        order = self.metadata["images"][name]["channels"]
        return np.stack([channels[c] for c in order], axis=-1)


def write_bundle(target: Path, metadata: dict, images: dict[str, dict[str, np.ndarray]]) -> Path:
    """Atomically write a bundle folder at ``target`` (replacing an existing one).

    ``images`` maps an image name (file stem) to its channels. The metadata gets the format
    version and, per image, its file name, channel names and SHA-256.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.parent / f".{target.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        meta = dict(metadata, format_version=FORMAT_VERSION, images={})
        for name, channels in images.items():
            path = tmp / f"{name}.exr"
            write_exr(path, channels)
            meta["images"][name] = {"file": path.name, "channels": list(channels),
                                    "sha256": sha256_file(path)}
        (tmp / METADATA).write_text(json.dumps(meta, indent=1, sort_keys=True), encoding="utf-8")
        old = None
        if target.exists():
            old = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def read_metadata(path: Path) -> dict:
    """The metadata of the bundle at ``path``; :class:`BundleError` if missing or invalid."""
    meta_path = Path(path) / METADATA
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BundleError(f"no LUT bundle at {path} (missing {METADATA})") from None
    except (OSError, ValueError) as exc:
        raise BundleError(f"corrupt bundle metadata {meta_path}: {exc}") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise BundleError(f"bundle {path} has format version {meta.get('format_version')!r}; "
                          f"this version reads {FORMAT_VERSION}: re-bake it")
    return meta


def verify_bundle(path: Path) -> dict:
    """Check every image file's SHA-256 against the metadata; returns the metadata."""
    meta = read_metadata(path)
    for name, info in meta["images"].items():
        file = Path(path) / info["file"]
        if not file.is_file():
            raise BundleError(f"bundle {path} is missing {info['file']}")
        if sha256_file(file) != info["sha256"]:
            raise BundleError(f"bundle {path}: {info['file']} does not match its hash "
                              f"(corrupt or truncated): re-bake it")
    return meta


def load_bundle(path: Path) -> Bundle:
    """Load and verify a bundle."""
    path = Path(path)
    meta = verify_bundle(path)
    images = {name: read_exr(path / info["file"]) for name, info in meta["images"].items()}
    return Bundle(path, meta, images)
