"""Per-frame anchor images of a moving sun, as numbered image sequences ("anchor sequence").

The sky view (:mod:`mie_core.runtime.sky_view`) renders fastest at its anchor sun: one
lookup per image. A sun that moves (an animation) blends two tiles per image instead, about
1.5× the built-in Sky Texture's render time, unless something rebuilds the anchor images for
every frame — which the add-on's frame handler does, but a render-farm worker without the
add-on cannot. This module writes, once, the anchor images of every keyed frame's sun: one
numbered EXR sequence per anchor image (``anchor_skyview_base_0001.exr``, …), which the
world reads through Image Texture nodes whose source is the sequence, with the anchor sun
keyframed (constant) on the same frames, so that on each keyed frame the renderer folds the
world to its one-lookup anchor branch (:mod:`shader_nodes.sky_view`).

Files: a folder ``seq-<key>`` (under a folder the caller names; the add-on puts it inside the
bundle folder, or beside the .blend, in ``anchor-sequences/``) holding the images and
``sequence.json`` (the frames' suns, their anchor keys and every file's SHA-256 and size).
The key is the hash of the frames' anchor keys (:func:`mie_core.runtime.sky_view.anchor_key`),
so a folder's name fixes its content: the folder is built under a temporary name and renamed
into place when complete, and a sequence asked for again is reused as it is. Frames whose
anchor images already exist (in an earlier sequence passed as ``reuse``, or as the sky view's
own anchor images in the bundle folder) are linked or copied instead of recomputed.
Nothing is overwritten or deleted that a ``sequence.json`` of ours does not list.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

from mie_core.errors import MieSkyError
from mie_core.lut.bundle import Bundle, sha256_file, write_exr
from mie_core.runtime.sky_view import (ANCHOR, SkyViewLayout, anchor_key, anchored_layout,
                                       compute_sky_view, verify_sky_view_file)

#: Folder (in a bundle folder, or beside the .blend's copy of it) of the anchor sequences.
SEQUENCES = "anchor-sequences"
#: The manifest of a sequence folder.
MANIFEST = "sequence.json"
#: Changing the folder's layout or the manifest's fields changes this.
SEQUENCE_FORMAT = 1
_MARK = "mie_sky_anchor_sequence"


@dataclass(frozen=True)
class AnchorSequence:
    """A written anchor sequence (as :func:`read_anchor_sequence` reads it back).

    Attributes
    ----------
    folder : Path
        Its folder, ``seq-<key>``.
    key : str
        The hash of its frames' anchor keys.
    names : tuple of str
        The anchor images (``anchor_…``), one sequence each.
    digits : int
        Digits of the frame numbers in the file names.
    frames : tuple of dict
        Per frame: ``index`` (the number in the file names, from 1), ``sun`` (the anchor
        sun, a unit vector), ``flip_y`` (its anchor mapping's sign of y), ``anchor_key``,
        ``sha256`` and ``size`` (per image name).
    """

    folder: Path
    key: str
    names: tuple
    digits: int
    frames: tuple

    def file(self, name: str, index: int) -> Path:
        """The file of image ``name`` at frame number ``index``."""
        return self.folder / f"{name}_{int(index):0{self.digits}d}.exr"

    @property
    def indices(self) -> list[int]:
        return [int(f["index"]) for f in self.frames]

    def first_files(self) -> dict[str, Path]:
        """Image name → its first file (what an image sequence's file path names)."""
        return {n: self.file(n, self.indices[0]) for n in self.names}

    def files(self) -> list[Path]:
        """Every image file of the sequence."""
        return [self.file(n, f["index"]) for f in self.frames for n in self.names]

    def bytes(self) -> int:
        """Size of the image files [bytes]."""
        return sum(int(s) for f in self.frames for s in f["size"].values())


def anchor_names(layout: SkyViewLayout) -> list[str]:
    """The anchor images of a layout (one sequence each)."""
    return [n for n in layout.image_names() if n.startswith(ANCHOR)]


def sequence_key(bundle: Bundle, layout: SkyViewLayout, suns, indices) -> str:
    """The key (folder ``seq-<key>``) of the anchor sequence for ``suns`` at frame numbers
    ``indices`` (see :func:`ensure_anchor_sequence`)."""
    frames = [[int(i), anchor_key(bundle, anchored_layout(layout, s))]
              for i, s in zip(indices, suns)]
    text = json.dumps({"format": SEQUENCE_FORMAT, "frames": frames}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_anchor_sequence(folder: Path) -> AnchorSequence | None:
    """The anchor sequence in ``folder`` from its manifest; None where there is no manifest
    of ours (missing, malformed, another format)."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        if meta.get(_MARK) != SEQUENCE_FORMAT:
            return None
        frames = tuple(dict(index=int(f["index"]), sun=[float(c) for c in f["sun"]],
                            flip_y=float(f["flip_y"]), anchor_key=str(f["anchor_key"]),
                            sha256=dict(f["sha256"]), size={k: int(v) for k, v in f["size"].items()})
                       for f in meta["frames"])
        return AnchorSequence(folder, str(meta["key"]), tuple(meta["names"]),
                              int(meta["digits"]), frames)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def check_anchor_sequence(seq: AnchorSequence, full: bool = False) -> bool:
    """Whether every file of ``seq`` is there with its recorded size (``full``: and its
    recorded SHA-256, which reads every file)."""
    try:
        for f in seq.frames:
            for n in seq.names:
                path = seq.file(n, f["index"])
                if path.stat().st_size != f["size"][n]:
                    return False
                if full and sha256_file(path) != f["sha256"][n]:
                    return False
    except (OSError, KeyError):
        return False
    return True


def remove_anchor_sequence(folder: Path) -> bool:
    """Delete the anchor sequence in ``folder``: the files its manifest lists, then the
    manifest, then the folder if nothing else is left in it. A folder without a manifest of
    ours is left alone. Returns whether it was a sequence of ours."""
    seq = read_anchor_sequence(folder)
    if seq is None:
        return False
    for path in seq.files():
        path.unlink(missing_ok=True)
    (Path(folder) / MANIFEST).unlink(missing_ok=True)
    try:
        Path(folder).rmdir()
    except OSError:  # something not ours is left in it
        pass
    return True


def _link_or_copy(src: Path, dest: Path) -> None:
    try:
        os.link(src, dest)
    except OSError:
        shutil.copy2(src, dest)


def _available(bundle: Bundle, names, sequences) -> dict:
    """anchor key → (name → path) of anchor images already written and intact."""
    out = {}
    for seq in sequences:
        if seq is None or set(seq.names) != set(names):
            continue
        for f in seq.frames:
            if f["anchor_key"] in out:
                continue
            paths = {n: seq.file(n, f["index"]) for n in names}
            try:
                if all(sha256_file(paths[n]) == f["sha256"][n] for n in names):
                    out[f["anchor_key"]] = paths
            except (OSError, KeyError):
                pass
    return out


def ensure_anchor_sequence(bundle: Bundle, layout: SkyViewLayout, suns, indices, root: Path,
                           reuse=(), progress=None) -> AnchorSequence:
    """Write (or reuse) the anchor images of each sun of ``suns`` as numbered image
    sequences in ``root/seq-<key>``.

    Parameters
    ----------
    bundle : Bundle
        The LUT bundle of the sky view.
    layout : SkyViewLayout
        The sky view (its tiles; the anchor fields are each frame's, :func:`anchored_layout`).
    suns : sequence of (3,) array_like
        Unit sun vectors (x east, y north, z up), one per frame.
    indices : sequence of int
        The frames' numbers in the file names: ≥ 1, increasing (gaps allowed: a frame step).
    root : Path
        The folder that receives ``seq-<key>`` (created if missing).
    reuse : sequence of AnchorSequence
        Earlier sequences whose intact frames are linked (or copied) rather than recomputed
        where their anchor key is the same.
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Returns
    -------
    AnchorSequence

    Raises
    ------
    MieSkyError
        No frames, bad frame numbers, a sun that is not a unit vector, or a folder
        ``seq-<key>`` that is there but not a sequence of ours (left untouched).
    """
    suns = [tuple(float(c) for c in s) for s in suns]
    indices = [int(i) for i in indices]
    if not suns or len(suns) != len(indices):
        raise MieSkyError(f"an anchor sequence needs one frame number per sun "
                          f"({len(indices)} numbers, {len(suns)} suns)")
    if indices[0] < 1 or any(b <= a for a, b in zip(indices, indices[1:])):
        raise MieSkyError(f"anchor sequence frame numbers {indices[:4]}…: allowed increasing "
                          "numbers from 1")
    layouts = [anchored_layout(layout, s) for s in suns]
    keys = [anchor_key(bundle, lay) for lay in layouts]
    names = anchor_names(layout)
    key = sequence_key(bundle, layout, suns, indices)
    root = Path(root)
    folder = root / f"seq-{key}"
    existing = read_anchor_sequence(folder)
    if existing is not None and check_anchor_sequence(existing, full=True):
        os.utime(folder / MANIFEST)
        return existing
    if folder.exists():
        ours = set(existing.files()) | {folder / MANIFEST} if existing is not None else set()
        foreign = sorted(p.name for p in folder.iterdir() if p not in ours)
        if foreign:
            raise MieSkyError(f"{folder} holds files that are not Mie Sky's anchor sequence "
                              f"({', '.join(foreign[:3])}): not touching it (remove or "
                              "rename them)")
    available = _available(bundle, names, [existing, *reuse])
    digits = max(4, len(str(indices[-1])))
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".seq-{key}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    frames = []
    try:
        for done, (index, lay, k) in enumerate(zip(indices, layouts, keys), 1):
            targets = {n: tmp / f"{n}_{index:0{digits}d}.exr" for n in names}
            own = {n: Path(bundle.path) / f"skyview-{k}-{n}.exr" for n in names}
            if k not in available and all(verify_sky_view_file(p) for p in own.values()):
                available[k] = own  # the sky view's own anchor images for this sun
            if k in available:
                for n in names:
                    _link_or_copy(available[k][n], targets[n])
            else:
                images = compute_sky_view(bundle, lay, "anchor")
                for n in names:
                    write_exr(targets[n], {"RGB": images[n]})
                available[k] = targets
            frames.append({"index": index, "sun": list(lay.anchor_sun), "flip_y": lay.flip_y,
                           "anchor_key": k,
                           "sha256": {n: sha256_file(p) for n, p in targets.items()},
                           "size": {n: p.stat().st_size for n, p in targets.items()}})
            if progress is not None:
                progress(done, len(indices))
        (tmp / MANIFEST).write_text(json.dumps(
            {_MARK: SEQUENCE_FORMAT, "key": key, "names": names, "digits": digits,
             "layout": layout.tiles_json(), "frames": frames}, indent=1), encoding="utf-8")
        if existing is not None:  # ours, but damaged: replaced (its good frames were linked)
            remove_anchor_sequence(folder)
        elif folder.is_dir():
            folder.rmdir()  # empty (checked above)
        try:
            os.replace(tmp, folder)
        except OSError:
            # Another process finished the same sequence first: same name, same content.
            done_there = read_anchor_sequence(folder)
            if done_there is None or not check_anchor_sequence(done_there):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)  # our own temporary folder
    return read_anchor_sequence(folder)
