"""Making a Mie Sky world's tables travel with the .blend: packed into it, copied next to it,
or back to this machine's cache (:func:`make_portable`); the anchor frames of a baked sun
path (:mod:`.anchor_frames`) move with them, except into a packed .blend, which cannot hold
image sequences."""
from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import bpy

from mie_core.errors import BundleError, MieSkyError
from mie_core.lut.bundle import verify_bundle

from mie_core.runtime.anchor_sequence import SEQUENCES

from .anchor_frames import (BLEND_DIR_NAME, clear_anchor_frames, recorded,
                            relocate_anchor_frames)
from .world_state import expect_id, world_images

LUT_STORAGE = ("CACHE", "BLEND_DIR", "PACKED")
__all__ = ["BLEND_DIR_NAME", "LUT_STORAGE", "make_portable"]


def _copy_bundle(src: Path, dest: Path) -> None:
    """Copy a bundle folder atomically (temporary name, verify, rename)."""
    try:
        verify_bundle(dest)
        return  # already there
    except BundleError:
        pass
    tmp = dest.parent / f".{dest.name}.tmp-{uuid.uuid4().hex[:8]}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        # Anchor sequences travel on their own (relocate_anchor_frames): a bundle folder in
        # the cache may hold other .blends' too.
        shutil.copytree(src, tmp, ignore=shutil.ignore_patterns(SEQUENCES))
        verify_bundle(tmp)
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def make_portable(world, mode: str = "PACKED") -> list:
    """Make a Mie Sky world's tables travel with the .blend. ``mode``:

    - ``"PACKED"``: pack the EXR tables into the .blend (always portable). Blender cannot
      pack image sequences: anchor frames (:mod:`.anchor_frames`) are removed and the
      world's own anchor images put back, so moving suns render with the tiles there;
    - ``"BLEND_DIR"``: copy the bundle into ``mie_sky_luts/`` next to the saved .blend and
      reference it with ``//``-relative paths (the .blend must be saved); anchor frames
      move there too;
    - ``"CACHE"``: back to the cache files on this machine (unpacks; anchor frames move
      back into the cache).

    Returns the images touched. Raises :class:`MieSkyError` naming what is missing.
    """
    expect_id(world, "World", "make_portable")
    if mode not in LUT_STORAGE:
        raise MieSkyError(f"mode {mode!r}; allowed: {', '.join(LUT_STORAGE)}")
    images = world_images(world)
    if not images:
        raise MieSkyError(f"world {world.name!r} has no Mie Sky tables: bake it first")
    bundle = Path(world.get("mie_sky_bundle", "") or "")
    s = getattr(world, "mie_sky", None)
    if mode == "PACKED":
        if recorded(world) is not None and clear_anchor_frames(world):
            print(f"Mie Sky: world {world.name!r}: Blender cannot pack image sequences, so "
                  "its anchor frames were removed: moving suns render with the tiles on "
                  "machines without the add-on ('Next to .blend' keeps them)")
            images = world_images(world)
        for img in images:
            if not img.packed_file and img.source != "SEQUENCE":
                img.pack()
    else:
        if mode == "BLEND_DIR":
            if not bpy.data.filepath:
                raise MieSkyError("save the .blend first: 'Next to .blend' stores the tables "
                                  f"in a {BLEND_DIR_NAME} folder beside it")
            target = Path(bpy.path.abspath(f"//{BLEND_DIR_NAME}")) / bundle.name
        else:
            target = bundle
        if not bundle.name:
            raise MieSkyError(f"world {world.name!r} records no bundle: bake it first")
        if mode == "BLEND_DIR":
            if not (bundle / "metadata.json").is_file():
                raise MieSkyError(f"the bundle {bundle} is not in the cache: bake first")
            _copy_bundle(bundle, target)
        elif not (target / "metadata.json").is_file():
            raise MieSkyError(f"the bundle {target} is not in the cache: bake first")
        for img in images:
            if img.source == "SEQUENCE":
                continue  # anchor frames: relocate_anchor_frames below
            source = Path(bpy.path.abspath(img.filepath))
            file = target / source.name
            if mode == "BLEND_DIR" and not file.is_file() and source.is_file() \
                    and source.parent.resolve() == bundle.resolve():
                # made after the bundle was copied (a sky view of a new altitude or sun)
                tmp = file.parent / f".{file.name}.tmp-{uuid.uuid4().hex[:8]}"
                shutil.copy2(source, tmp)
                os.replace(tmp, file)
            if not file.is_file():
                continue  # not one of ours
            if img.packed_file:
                img.unpack(method="REMOVE")
            img.filepath = bpy.path.relpath(str(file)) if mode == "BLEND_DIR" else str(file)
            img.reload()
        relocate_anchor_frames(world, mode)
    if s is not None:
        s.suppress_updates = True
        try:
            s.lut_storage = mode
        finally:
            s.suppress_updates = False
    return images
