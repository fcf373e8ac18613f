"""Several tables in one image (an atlas), for renderers that sample few images.

EEVEE before Blender 4.5 samples at most 4 images in a world shader (more and the shader
fails to compile: the sky renders black); our worlds read 5–13. An atlas holds all of a
world's tables in one RGB image, and :class:`AtlasOps` wraps any ops back end
(:mod:`mie_core.ops`) so that ``texture(name, u, v)`` reads table ``name``'s place in the
atlas instead: the same formulas, one image.

Filtering: the atlas is filtered by hand, each lookup four unfiltered texel fetches
(Closest) blended bilinearly, which is what Cycles' Linear does. EEVEE's Linear also
mipmaps (and filters anisotropically) by the lookup's screen-space derivatives: the Martian
sky view rendered up to 550 times too bright at some pixels where they are large (its mean
5–7 times; measured on 4.2.0 with a Linear atlas and on 5.0.1 with the normal world);
with Closest, no such pixels. Each table is surrounded by one texel that repeats its edge
texels (corners included), so a lookup anywhere in the table's [0, 1]² fetches only the
table and its own border, and gives what Extend gives on the table alone. The formulas read
every table inside [0, 1]² (texel centres, or a full [0, 1] range with Extend at the edge,
as the anchor images' seam).

Tables taller than wide are stored transposed (the phase images are 2 texels wide and
thousands tall) so that shelves of similar heights pack them densely.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mie_core.errors import MieSkyError
from mie_core.lut.bundle import read_exr, sha256_file, write_exr

#: The name :class:`AtlasOps` looks the atlas up by in the wrapped back end.
ATLAS = "atlas"
#: Largest side GPUs load (OpenGL's and Vulkan's common limit, and Cycles GPU's).
MAX_SIDE = 16384
#: Texels of edge copy around every table.
PAD = 1
#: Changing how atlases are laid out changes this, so old files are never reused.
FORMAT = 1
#: Atlas files kept per folder (older ones are deleted first).
KEEP = 8


@dataclass(frozen=True)
class AtlasLayout:
    """Where each table lies in the atlas.

    Attributes
    ----------
    size : (int, int)
        (width, height) of the atlas in texels.
    places : dict
        name → (x, y, width, height, transposed): the table's first texel (column x, row y,
        row 0 at v = 0), its own width and height, and whether it is stored transposed
        (then it spans ``height`` columns and ``width`` rows).
    """

    size: tuple
    places: dict

    def to_json(self) -> dict:
        return {"size": list(self.size), "places": {n: list(p) for n, p in self.places.items()}}

    @classmethod
    def from_json(cls, d: dict) -> "AtlasLayout":
        places = {n: (int(x), int(y), int(w), int(h), bool(t))
                  for n, (x, y, w, h, t) in d["places"].items()}
        return cls(tuple(int(s) for s in d["size"]), places)

    def coords(self, name: str):
        """(a_u, b_u, a_v, b_v, transposed): atlas u = a_u + b_u · (u or v), atlas v likewise,
        for table ``name``'s (u, v)."""
        x, y, w, h, transposed = self.places[name]
        width, height = self.size
        sw, sh = (h, w) if transposed else (w, h)  # the stored extent
        return x / width, sw / width, y / height, sh / height, transposed


def plan_atlas(shapes: dict) -> AtlasLayout:
    """Pack tables of the given (height, width) into one atlas: shelves of the tables by
    falling height (each transposed if taller than wide), about as wide as tall.

    Parameters
    ----------
    shapes : dict of str to (int, int)
        name → (height, width) of each table.

    Returns
    -------
    AtlasLayout

    Raises
    ------
    MieSkyError
        An atlas wider or taller than :data:`MAX_SIDE`.
    """
    stored = {n: ((w, h) if h > w else (h, w)) for n, (h, w) in shapes.items()}  # (rows, cols)
    order = sorted(stored, key=lambda n: (-stored[n][0], n))
    area = sum((r + 2 * PAD) * (c + 2 * PAD) for r, c in stored.values())
    width = max(max(c + 2 * PAD for _, c in stored.values()), math.ceil(math.sqrt(area)))
    places, x, y, shelf = {}, 0, 0, 0
    for n in order:
        rows, cols = stored[n]
        if x + cols + 2 * PAD > width:  # next shelf
            x, y, shelf = 0, y + shelf, 0
        h, w = shapes[n]
        places[n] = (x + PAD, y + PAD, w, h, h > w)
        x += cols + 2 * PAD
        shelf = max(shelf, rows + 2 * PAD)
    height = y + shelf
    if max(width, height) > MAX_SIDE:
        raise MieSkyError(f"the tables need a {width} × {height} atlas; GPUs load at most "
                          f"{MAX_SIDE} texels a side (use a lower quality tier)")
    return AtlasLayout((width, height), places)


def pack_atlas(layout: AtlasLayout, images: dict) -> np.ndarray:
    """The atlas of ``images`` (name → (height, width, 3), row 0 at v = 0) as
    :func:`plan_atlas` laid it out, each table with its edge copied into its border.

    Returns
    -------
    ndarray, shape (height, width, 3), float32
    """
    width, height = layout.size
    atlas = np.zeros((height, width, 3), np.float32)
    for name, (x, y, w, h, transposed) in layout.places.items():
        image = np.asarray(images[name], np.float32)[..., :3]
        if image.shape[:2] != (h, w):
            raise MieSkyError(f"table {name!r} is {image.shape[1]} × {image.shape[0]}, "
                              f"the atlas was planned for {w} × {h}")
        if transposed:
            image = image.transpose(1, 0, 2)
        rows, cols = image.shape[:2]
        atlas[y - PAD:y + rows + PAD, x - PAD:x + cols + PAD] = np.pad(
            image, ((PAD, PAD), (PAD, PAD), (0, 0)), mode="edge")
    return atlas


class AtlasOps:
    """An ops back end whose ``texture(name, u, v)`` reads table ``name`` in the atlas,
    bilinearly from four unfiltered texels (module docstring).

    Everything else is the wrapped back end's; its texture :data:`ATLAS` must be the atlas,
    read by its ``texel``. Per lookup: four texel fetches, three blends and ten scalar
    operations (folded for numbers).

    Parameters
    ----------
    ops : ops back end
        NumpyOps, NodeOps or OslOps, with the atlas as texture :data:`ATLAS`.
    layout : AtlasLayout
        The atlas's layout.
    """

    def __init__(self, ops, layout: AtlasLayout):
        self.inner = ops
        self.layout = layout

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def texture(self, name: str, u, v):
        au, bu, av, bv, transposed = self.layout.coords(name)
        if transposed:
            u, v = v, u
        width, height = self.layout.size
        ops = self.inner
        corners = []
        for t, a, b, n in ((u, au, bu, width), (v, av, bv, height)):
            x = t * (b * n) + (a * n - 0.5)  # texel units, texel centres on integers
            x0 = ops.floor(x)
            c0 = x0 * (1.0 / n) + 0.5 / n  # the centres of the two texels around it
            corners.append((c0, c0 + 1.0 / n, x - x0))
        (u0, u1, fu), (v0, v1, fv) = corners
        lo = ops.cblend(ops.texel(ATLAS, u0, v0), ops.texel(ATLAS, u1, v0), fu)
        hi = ops.cblend(ops.texel(ATLAS, u0, v1), ops.texel(ATLAS, u1, v1), fu)
        return ops.cblend(lo, hi, fv)


def ensure_atlas(folder: Path, images: dict, sha256: dict) -> tuple[Path, AtlasLayout, str]:
    """The atlas of ``images`` as ``atlas-<key>.exr`` (+ ``atlas-<key>.json``: its layout and
    SHA-256) in ``folder``, written (atomically) unless already there.

    Parameters
    ----------
    folder : Path
        Where the atlas goes (the bundle's folder).
    images : dict of str to Path or callable
        name → the table's EXR file (RGB), or a function returning the array, read only
        when the atlas must be made.
    sha256 : dict of str to str
        name → the table's SHA-256: the atlas's key.

    Returns
    -------
    (Path, AtlasLayout, str)
        The atlas file, its layout and its SHA-256.
    """
    folder = Path(folder)
    key = hashlib.sha256(json.dumps({"format": FORMAT, "pad": PAD, "sha256": sha256},
                                    sort_keys=True).encode()).hexdigest()[:16]
    path, meta_path = folder / f"atlas-{key}.exr", folder / f"atlas-{key}.json"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        if verify_atlas_file(path):
            os.utime(meta_path)  # recently used: kept by the clean-up
            return path, AtlasLayout.from_json(meta["layout"]), meta["sha256"]
    except (OSError, ValueError, KeyError):
        pass
    arrays = {}
    for name, source in images.items():
        arrays[name] = source() if callable(source) else read_exr(Path(source))["RGB"]
    layout = plan_atlas({n: a.shape[:2] for n, a in arrays.items()})
    atlas = pack_atlas(layout, arrays)
    tag = uuid.uuid4().hex[:8]
    tmp = folder / f".{path.name}.tmp-{tag}"
    try:
        write_exr(tmp, {"RGB": atlas})
        sha = sha256_file(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    tmp = folder / f".{meta_path.name}.tmp-{tag}"
    tmp.write_text(json.dumps({"layout": layout.to_json(), "sha256": sha, "tables": sha256},
                              indent=1), encoding="utf-8")
    os.replace(tmp, meta_path)
    _clean(folder, KEEP)
    return path, layout, sha


def verify_atlas_file(path: Path) -> bool:
    """Whether an ``atlas-<key>.exr`` matches the SHA-256 its ``atlas-<key>.json`` records
    (False for a missing, truncated, corrupt or orphaned file)."""
    path = Path(path)
    try:
        meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
        return sha256_file(path) == meta["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _clean(folder: Path, keep: int) -> None:
    """Delete all but the ``keep`` most recently used atlases of a folder."""
    metas = sorted(folder.glob("atlas-*.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for meta in metas[keep:]:
        (folder / f"{meta.stem}.exr").unlink(missing_ok=True)
        meta.unlink(missing_ok=True)
