"""Anchor frames: a sky-view world's anchor images for every keyed frame of its sun path,
so that a render-farm worker without the add-on renders each frame with the one-lookup sky
(issue 17).

:func:`write_anchor_frames` (run by the sun-path bake, :func:`.sun.bake_sun_path`) writes
the anchor images of each keyed frame's sun as numbered image sequences
(:mod:`mie_core.runtime.anchor_sequence`), points the group's anchor Image Texture nodes at
them (:func:`shader_nodes.sky_view.use_anchor_sequence`) and keyframes the anchor sun (and
the anchor mapping's sign of y) on the same frames with constant interpolation. On each
keyed frame the sun equals the anchor, the world's Mix folds to its anchor branch, and Cycles
reads one image per kind, that frame's file. Any other time (a frame between keys with a
frame step, a subframe) the sun is off the anchor and the world blends the tiles, which stay
correct.

Where the files go, by the world's LUT storage (``world.mie_sky.lut_storage``):

- ``CACHE``: ``<bundle>/anchor-sequences/seq-<key>/`` in this machine's cache;
- ``BLEND_DIR``: ``//mie_sky_luts/<bundle>/anchor-sequences/seq-<key>/`` beside the .blend
  (referenced ``//``-relative, so the folder travels with it);
- ``PACKED``: none. Blender does not pack image sequences (4.2 to 5.0: "packing movies or
  image sequences not supported"), and an unpacked sequence would break the promise that a
  packed .blend renders alone. A packed world keeps the tiles on moving suns (about 1.5×
  the built-in sky's time on a worker without the add-on); "Next to .blend" ships the
  anchor frames.

Atlas worlds (EEVEE before Blender 4.5) read every image from one atlas and get no anchor
frames either. :func:`clear_anchor_frames` puts the world's own anchor images back and
deletes what the bake wrote (only files its manifest lists); a rebuild of the world (a new
bake, a re-anchor) drops the frames too (:func:`forget_anchor_frames`).
"""
from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import bpy
import numpy as np

from mie_core.errors import MieSkyError
from mie_core.runtime.anchor_sequence import (SEQUENCES, check_anchor_sequence,
                                              ensure_anchor_sequence, read_anchor_sequence,
                                              remove_anchor_sequence)
from mie_core.runtime.sky_view import (ANCHOR, AT_ANCHOR, ensure_sky_view, plan_layout,
                                       sky_view_hashes)
from shader_nodes.sky_view import (ANCHOR_SUN_NODE, ANCHOR_VECTOR_NODE, anchor_node_name,
                                   use_anchor_sequence)
from shader_nodes.world import SUN_NODE, load_table_image

from .cache import world_bundle
from .world_state import fcurves, sky_group, world_images

#: The world's record of its anchor frames (folder as stored, key, frames).
ANCHOR_FRAMES_PROPERTY = "mie_sky_anchor_frames"
#: Folder next to the .blend for tables that travel with it ("Next to .blend").
BLEND_DIR_NAME = "mie_sky_luts"


def _group(world):
    return sky_group(world, "mie_sky_anchor")


def recorded(world) -> dict | None:
    """The world's record of its anchor frames, or None."""
    info = world.get(ANCHOR_FRAMES_PROPERTY)
    return info.to_dict() if info is not None else None


def sequence_root(world, storage: str) -> Path:
    """The folder that receives the world's anchor sequences for LUT storage ``storage``
    (``CACHE`` or ``BLEND_DIR``; see the module docstring)."""
    bundle = Path(world.get("mie_sky_bundle", "") or "")
    if storage == "BLEND_DIR":
        if not bpy.data.filepath:
            raise MieSkyError("save the .blend first: 'Next to .blend' stores the anchor "
                              f"frames in a {BLEND_DIR_NAME} folder beside it")
        return Path(bpy.path.abspath(f"//{BLEND_DIR_NAME}")) / bundle.name / SEQUENCES
    return bundle / SEQUENCES


def why_no_anchor_frames(world, storage: str) -> str:
    """Why the world gets no anchor frames ("" where it does)."""
    group = _group(world)
    if group is None:
        return "the world is not a sky view (only the sky view has anchor images)"
    if group.get("mie_sky_atlas", False):
        return "the world reads one atlas image (EEVEE): no anchor frames"
    if ANCHOR_SUN_NODE not in group.nodes:
        return "the world was built by an older Mie Sky: bake the sky again"
    if storage == "PACKED":
        return ("Blender cannot pack image sequences: a packed world renders moving suns "
                "with the tiles; choose 'Next to .blend' to ship per-frame anchor images")
    return ""


def sun_keys(world, frames) -> np.ndarray:
    """The world's sun (unit vectors) at ``frames`` from the keyframes of its sun node: what
    a worker without the add-on renders. Raises :class:`MieSkyError` when the sun node is
    not keyframed."""
    curves = {fc.data_path: fc for fc in fcurves(world.node_tree)}
    node = world.node_tree.nodes.get(SUN_NODE)
    paths = [f'nodes["{SUN_NODE}"].inputs[{i}].default_value' for i in range(3)]
    if node is None or not any(p in curves for p in paths):
        raise MieSkyError(f"world {world.name!r}: the sun is not keyframed: bake the sun "
                          "path first")
    out = []
    for f in frames:
        d = np.array([curves[p].evaluate(f) if p in curves else node.inputs[i].default_value
                      for i, p in enumerate(paths)], float)
        out.append(d / np.linalg.norm(d))
    return np.array(out)


def _layout(world, bundle):
    group = _group(world)
    return plan_layout(bundle, group["mie_sky_altitude"], group["mie_sky_ground"],
                       tuple(group["mie_sky_anchor"]))


def _stored(path: Path, storage: str) -> str:
    return bpy.path.relpath(str(path)) if storage == "BLEND_DIR" else str(path)


def _key_anchor(group, frames, suns, flips) -> None:
    """Keyframe the anchor sun and the anchor mapping's sign of y, constant per frame."""
    group.animation_data_clear()  # the group's only animation is its anchor frames'
    sun_input = group.nodes[ANCHOR_SUN_NODE].inputs[1]
    vector = group.nodes[ANCHOR_VECTOR_NODE].inputs[1]
    for f, d, flip in zip(frames, suns, flips):
        sun_input.default_value = tuple(float(c) for c in d)
        sun_input.keyframe_insert("default_value", frame=f)
        vector.default_value[1] = 0.5 * flip
        vector.keyframe_insert("default_value", index=1, frame=f)
    for fc in fcurves(group):
        for k in fc.keyframe_points:
            k.interpolation = "CONSTANT"


def write_anchor_frames(scene, world, frames, storage: str | None = None, progress=None):
    """Write the anchor frames of the world's keyed sun at ``frames`` (increasing scene
    frames, the sun path's keys) and switch the world to them (module docstring). Returns
    the :class:`~mie_core.runtime.anchor_sequence.AnchorSequence`, or None (changing
    nothing, and printing why) for a world that gets none: not a sky view, an atlas, or
    ``storage`` (default: the panel's LUT storage) ``PACKED``. An earlier sequence of the
    world is replaced, its unchanged frames reused. ``progress(done, total)`` after each
    frame. Raises :class:`MieSkyError` when the world's tables are not on this machine or
    its sun is not keyframed."""
    s = getattr(world, "mie_sky", None)
    storage = storage or (s.lut_storage if s is not None else "CACHE")
    why = why_no_anchor_frames(world, storage)
    if why:
        print(f"Mie Sky: no anchor frames for world {world.name!r}: {why}")
        return None
    frames = sorted({int(f) for f in frames})
    if not frames:
        raise MieSkyError("anchor frames need at least one frame")
    bundle = world_bundle(world)
    if bundle is None:
        raise MieSkyError(f"the tables of world {world.name!r} are not on this machine")
    root = sequence_root(world, storage)
    if storage == "BLEND_DIR" and not (root.parent / "metadata.json").is_file():
        raise MieSkyError(f"the tables of world {world.name!r} are not beside the .blend yet "
                          f"({root.parent}): make them portable ('Next to .blend') first")
    suns = sun_keys(world, frames)
    layout = _layout(world, bundle)
    start = frames[0]
    old = recorded(world)
    previous = read_anchor_sequence(Path(bpy.path.abspath(old["folder"]))) if old else None
    seq = ensure_anchor_sequence(bundle, layout, suns, [f - start + 1 for f in frames],
                                 root, reuse=[previous] if previous is not None else [],
                                 progress=progress)
    group = _group(world)
    before = set(world_images(world))
    use_anchor_sequence(group, {n: _stored(p, storage) for n, p in seq.first_files().items()},
                        start, frames[-1] - start + 1)
    _key_anchor(group, frames, [f["sun"] for f in seq.frames],
                [f["flip_y"] for f in seq.frames])
    world[ANCHOR_FRAMES_PROPERTY] = {"folder": _stored(seq.folder, storage), "key": seq.key,
                                     "frames": frames, "bytes": seq.bytes()}
    if previous is not None and previous.folder.resolve() != seq.folder.resolve():
        remove_anchor_sequence(previous.folder)  # ours: its frames were reused where unchanged
    _drop_unused(before - set(world_images(world)))
    return seq


def _drop_unused(images) -> None:
    """Remove the images the world no longer reads (not kept in memory, nor saved)."""
    for img in images:
        if img.users == 0:
            bpy.data.images.remove(img)


def anchor_frames_state(world) -> str:
    """"none" (no anchor frames), "current", "stale" (the sun keys moved since, or the world
    was rebuilt: those frames render with the tiles) or "missing" (files gone or damaged:
    those frames would render the missing-texture colour; a render with the add-on writes
    them again)."""
    info = recorded(world)
    if info is None:
        return "none"
    group = _group(world)
    seq = read_anchor_sequence(Path(bpy.path.abspath(info["folder"])))
    if seq is None or not check_anchor_sequence(seq):
        return "missing"
    if group is None or ANCHOR_SUN_NODE not in group.nodes:
        return "stale"
    node = group.nodes.get(anchor_node_name(seq.names[0]))
    if node is None or node.image is None or node.image.source != "SEQUENCE":
        return "stale"
    frames = [int(f) for f in info["frames"]]
    try:
        suns = sun_keys(world, frames)
    except MieSkyError:
        return "stale"
    keyed = {fc.array_index: fc for fc in fcurves(group)
             if fc.data_path == f'nodes["{ANCHOR_SUN_NODE}"].inputs[1].default_value'}
    if len(keyed) != 3:
        return "stale"
    for f, d in zip(frames, suns):
        anchor = np.array([keyed[i].evaluate(f) for i in range(3)])
        if float(np.linalg.norm(d - anchor)) >= AT_ANCHOR:
            return "stale"
    return "current"


def clear_anchor_frames(world) -> bool:
    """Put the world's own anchor images back (the ones it was built with), remove the
    anchor keys and delete the files the anchor frames' bake wrote (only those). Returns
    whether there were anchor frames. Raises :class:`MieSkyError` when the world's tables
    are not on this machine (changing nothing)."""
    info = recorded(world)
    group = _group(world)
    sequenced = group is not None and any(
        n.type == "TEX_IMAGE" and n.image is not None and n.image.source == "SEQUENCE"
        and n.name.startswith(anchor_node_name(ANCHOR)) for n in group.nodes)
    if info is None and not sequenced:
        return False
    if sequenced:
        bundle = world_bundle(world)
        if bundle is None:
            raise MieSkyError(f"the tables of world {world.name!r} are not on this machine: "
                              "its anchor frames stay")
        layout = _layout(world, bundle)
        paths = ensure_sky_view(bundle, layout)  # the world's own anchor images
        sha = sky_view_hashes(paths)
        before = set(world_images(world))
        for name, path in paths.items():
            node = group.nodes.get(anchor_node_name(name))
            if node is not None:
                node.image = load_table_image(path, f"MieSky {path.stem}", sha[name])
        group.animation_data_clear()
        group.nodes[ANCHOR_SUN_NODE].inputs[1].default_value = layout.anchor_sun
        group.nodes[ANCHOR_VECTOR_NODE].inputs[1].default_value = layout.anchor_vector()[0]
        _drop_unused(before - set(world_images(world)))
    forget_anchor_frames(world)
    return True


def forget_anchor_frames(world) -> None:
    """Delete the files of the world's recorded anchor frames (only those its manifest
    lists) and the record; for a world rebuilt since (its nodes no longer read them)."""
    info = recorded(world)
    if info is None:
        return
    remove_anchor_sequence(Path(bpy.path.abspath(info["folder"])))
    del world[ANCHOR_FRAMES_PROPERTY]


def relocate_anchor_frames(world, storage: str) -> bool:
    """Move the world's anchor frames to where LUT storage ``storage`` keeps them
    (``CACHE`` or ``BLEND_DIR``): the folder is copied (under a temporary name, checked,
    renamed into place), the images pointed at it, the old copy deleted. Returns whether
    there were anchor frames to move."""
    info = recorded(world)
    if info is None:
        return False
    src = Path(bpy.path.abspath(info["folder"]))
    seq = read_anchor_sequence(src)
    if seq is None or not check_anchor_sequence(seq):
        raise MieSkyError(f"the anchor frames of world {world.name!r} are missing or "
                          f"damaged ({src}): bake the sun animation again")
    dest = sequence_root(world, storage) / src.name
    if dest.resolve() != src.resolve():
        there = read_anchor_sequence(dest)
        if there is None or not check_anchor_sequence(there, full=True):
            if dest.exists():
                raise MieSkyError(f"{dest} is there and is not these anchor frames: not "
                                  "touching it")
            dest.parent.mkdir(parents=True, exist_ok=True)
            tmp = dest.parent / f".{dest.name}.tmp-{uuid.uuid4().hex[:8]}"
            try:
                tmp.mkdir()
                for path in [*seq.files(), src / "sequence.json"]:
                    shutil.copy2(path, tmp / path.name)
                copied = read_anchor_sequence(tmp)
                if copied is None or not check_anchor_sequence(copied, full=True):
                    raise MieSkyError(f"copying the anchor frames to {dest} failed")
                os.replace(tmp, dest)
            finally:
                if tmp.exists():
                    shutil.rmtree(tmp)
    moved = read_anchor_sequence(dest)
    for img in world_images(world):
        if img.source == "SEQUENCE" and \
                Path(bpy.path.abspath(img.filepath)).parent.resolve() == src.resolve():
            img.filepath = _stored(dest / Path(img.filepath).name, storage)
            img.reload()
    info["folder"] = _stored(moved.folder, storage)
    world[ANCHOR_FRAMES_PROPERTY] = info
    if dest.resolve() != src.resolve():
        remove_anchor_sequence(src)
    return True
