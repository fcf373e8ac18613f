"""LUT bundles: the tables as float32 OpenEXR files (written and read by
:mod:`mie_core.lut.exr`, not the OpenEXR wheel) plus one metadata file.

A bundle is a folder::

    metadata.json          format version, every input, wavelengths, sizes, hashes, timings
    transmittance.exr      RGB transmittance to the top of the atmosphere (sun-weighted)
    optical_length.exr     one channel per constituent: ∫ρ ds [m] (spectral transmittance)
    scattering.exr         4D scattering packed in 2D (see mie_core.lut.texture.pack_4d), RGB

Images are stored with their first scanline at the *top* (OpenEXR's order), so Blender,
whose texture coordinate v = 0 is the bottom row, sees row 0 of our arrays at v = 0.

Writing is atomic: everything goes to a temporary folder beside the target, which is then
renamed into place, so an interrupted bake never leaves a half bundle. A bundle is only ever
written into a folder that is new, empty or already a bundle (:func:`check_bundle_target`):
a folder of the user's is never replaced. An existing bundle is first renamed aside
(``.NAME.old-*``), the new one renamed into place, then the old one deleted; a kill between
the two renames leaves the aside copy, which :func:`recover_bundle` renames back. Loading
verifies the SHA-256 of every file listed in the metadata and raises :class:`BundleError`
for a missing, truncated, corrupt or stale bundle.

:func:`bundle_lock` is the one lock on a bundle (a lock file beside it), taken by the CLI's
bake and the add-on's cache alike; it is re-entrant within a process.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mie_core.errors import BundleError, MieSkyError
from mie_core.lut.exr import ExrError, read_exr_file, write_exr_file

FORMAT_VERSION = 3  # 3: μ with a zenith-angle term in its sky half (2: ν crowded towards the sun)
METADATA = "metadata.json"


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes.

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    str
        The hex digest.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_exr(path: Path, channels: dict[str, np.ndarray], threads: int = 1) -> str:
    """Write float32 channels to an EXR (:mod:`mie_core.lut.exr`), flipping rows so that
    row 0 is the bottom scanline.

    Parameters
    ----------
    path : Path
        The EXR file.
    channels : dict of str to ndarray
        Arrays [row, column] or an ``RGB`` [row, column, 3], by channel name.
    threads : int, optional
        Threads that compress its blocks (:func:`~mie_core.lut.exr.encode_exr`).

    Returns
    -------
    str
        The SHA-256 hex digest of the file's bytes.

    Raises
    ------
    MieSkyError
        Channels an EXR cannot hold (OSError, e.g. a full disk, passes through).
    """
    try:
        data = write_exr_file(path, {name: np.asarray(a, np.float32)[::-1]
                                     for name, a in channels.items()}, threads)
        return hashlib.sha256(data).hexdigest()
    except ExrError as exc:
        raise MieSkyError(f"cannot write the table {str(path)!r}: {exc}") from None


def read_exr(path: Path) -> dict[str, np.ndarray]:
    """Read the channels of an EXR written by :func:`write_exr` (row 0 = bottom).

    Parameters
    ----------
    path : Path
        The EXR file.

    Returns
    -------
    dict of str to ndarray
        The channels, by name (``RGB`` as one [row, column, 3] array).

    Raises
    ------
    BundleError
        A missing, unreadable or damaged file, or an EXR of a kind :mod:`mie_core.lut.exr`
        does not read.
    """
    try:
        return {name: a[::-1].copy() for name, a in read_exr_file(path).items()}
    except (ExrError, OSError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise BundleError(f"cannot read table {path}: {why}") from None


@dataclass
class Bundle:
    """A loaded, verified bundle: its folder, metadata and images (float32 arrays).

    Attributes
    ----------
    path : Path
        The bundle's folder.
    metadata : dict
        The contents of ``metadata.json``.
    images : dict of str to dict of str to ndarray
        The channels of each image (float32 arrays), by image name and channel name.
    """

    path: Path
    metadata: dict
    images: dict[str, dict[str, np.ndarray]]

    def image(self, name: str) -> np.ndarray:
        """An image as one (H, W, C) array.

        Parameters
        ----------
        name : str
            The image name (file stem).

        Returns
        -------
        ndarray, shape (H, W, C)
            ``RGB`` as stored, other channels stacked in the order the metadata lists them.
        """
        channels = self.images[name]
        if "RGB" in channels:
            return channels["RGB"]
        order = self.metadata["images"][name]["channels"]
        return np.stack([channels[c] for c in order], axis=-1)


#: The files a bundle folder holds (the bake's images and metadata, the sky views and the
#: EEVEE atlases written later, and their temporary names while being written).
_BUNDLE_FILE = re.compile(
    r"\.?(metadata\.json|transmittance\.exr|optical_length\.exr|scattering\.exr|"
    r"irradiance\.exr|(single|phase)_\d+\.exr|(skyview|atlas)-[A-Za-z0-9_.-]+\.(exr|json))"
    r"(\.tmp-[A-Za-z0-9-]+)?")


def is_bundle_folder(path: Path) -> bool:
    """Whether ``path`` is a folder holding a bundle of ours (of any format version, also a
    damaged one).

    It has a ``metadata.json`` and nothing but the plain files a bundle has (a file of anyone
    else's in it, or a subfolder, and it is not ours alone).

    Parameters
    ----------
    path : Path
        The folder.

    Returns
    -------
    bool
        Whether it holds a bundle of ours.
    """
    path = Path(path)
    try:
        if path.is_symlink() or not (path / METADATA).is_file():
            return False
        entries = list(path.iterdir())
    except OSError:
        return False
    return all(_BUNDLE_FILE.fullmatch(e.name) and e.is_file() and not e.is_symlink()
               for e in entries)


def check_bundle_target(target: Path) -> None:
    """Raise :class:`MieSkyError` naming ``target`` unless a bundle may be written there.

    Allowed: a path that does not exist yet (its parent, if it exists, a folder), an empty
    folder, or a folder holding a bundle of ours (:func:`is_bundle_folder`). Never a file,
    and never a folder with anything else in it: those are the user's.

    Parameters
    ----------
    target : Path
        Where the bundle would be written.

    Raises
    ------
    MieSkyError
        A bundle may not be written there (the message names ``target``).
    """
    target = Path(target)
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise MieSkyError(f"output {str(target)!r} exists and is not a folder: choose a new "
                          "folder (a bundle is a folder)")
    if target.is_dir():
        try:
            empty = not any(target.iterdir())
        except OSError as exc:
            raise MieSkyError(f"output {str(target)!r} cannot be read: {exc.strerror or exc}") from None
        if not empty and not is_bundle_folder(target):
            raise MieSkyError(f"output {str(target)!r} is a folder that is neither empty nor "
                              "a Mie Sky bundle: refusing to replace it; choose a new folder")
        return
    for parent in target.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise MieSkyError(f"output {str(target)!r}: {str(parent)!r} is not a folder")
            break


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


#: Temporary files and folders older than this are stale whoever made them.
STALE_AFTER_S = 6 * 3600.0


def is_stale_temp(path: Path, now: float | None = None) -> bool:
    """Whether a temporary ``path`` was left by a process that is gone.

    Parameters
    ----------
    path : Path
        A temporary path, named ``...tmp-PID-HEX`` or ``...old-PID-HEX`` by this module and
        the stage cache.
    now : float, optional
        The current time [s since the epoch]; default the clock's.

    Returns
    -------
    bool
        True if its process is gone (and it is older than a minute), or it is older than
        :data:`STALE_AFTER_S`.
    """
    try:
        age = (now or time.time()) - path.lstat().st_mtime
    except OSError:
        return False
    if age > STALE_AFTER_S:
        return True
    tail = path.name.rsplit("-", 2)
    if len(tail) == 3 and tail[1].isdigit():
        return age > 60.0 and not _pid_alive(int(tail[1]))
    return age > 600.0  # an older name without the pid


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def recover_bundle(target: Path) -> bool:
    """Rename the aside copy of a bundle back, after a kill between the two renames of
    :func:`write_bundle` (no bundle at ``target``, its old copy set aside as ``.NAME.old-*``).

    Also removes stale temporary folders of ``target``.

    Parameters
    ----------
    target : Path
        The bundle's folder.

    Returns
    -------
    bool
        Whether it recovered.
    """
    target = Path(target)
    parent = target.parent
    if not parent.is_dir():
        return False
    recovered = False
    try:
        asides = sorted(parent.glob(f".{target.name}.old-*"),
                        key=lambda p: p.lstat().st_mtime, reverse=True)
        temps = list(parent.glob(f".{target.name}.tmp-*"))
    except OSError:
        return False
    for aside in asides:
        if not target.exists() and is_bundle_folder(aside):
            try:
                os.replace(aside, target)
                recovered = True
                print(f"note: recovered the bundle {target} from {aside.name}",
                      file=sys.stderr, flush=True)
                continue
            except OSError:
                pass
        if is_stale_temp(aside):
            _remove(aside)
    for tmp in temps:
        if is_stale_temp(tmp):
            _remove(tmp)
    # temporary folders of other bundles here that a killed process left (ours by name)
    with contextlib.suppress(OSError):
        for tmp in parent.glob(".*.tmp-*"):
            if _OUR_TEMP.fullmatch(tmp.name) and tmp.is_dir() and is_stale_temp(tmp):
                _remove(tmp)
    return recovered


_OUR_TEMP = re.compile(r"\..+\.tmp-\d+-[0-9a-f]{8}")


def _tag() -> str:
    return f"{os.getpid()}-{uuid.uuid4().hex[:8]}"


# --- the lock on a bundle ------------------------------------------------------------------

_LOCKS_GUARD = threading.Lock()
_LOCKS: dict[str, list] = {}  # lock file → [RLock, depth, open file]


def _lock_file(path: Path) -> Path:
    return Path(path).parent / f".{Path(path).name}.lock"


@contextlib.contextmanager
def bundle_lock(path: Path):
    """An exclusive lock on the bundle at ``path`` across processes (a context manager).

    The lock file is ``.NAME.lock`` beside the bundle. It is re-entrant within a process: a
    thread that holds it may take it again (e.g. a bake's progress callback that asks for
    the same bundle); other threads of the process wait, as other processes do. A lock path
    that is an empty folder is replaced; anything else there is an error naming it.

    Parameters
    ----------
    path : Path
        The bundle's folder.

    Raises
    ------
    MieSkyError
        The folder cannot be created, or the lock path holds something else.
    """
    path = Path(path)
    lock_path = _lock_file(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MieSkyError(f"cannot create the folder {str(path.parent)!r}: "
                          f"{exc.strerror or exc}") from None
    key = os.path.abspath(lock_path)
    with _LOCKS_GUARD:
        entry = _LOCKS.setdefault(key, [threading.RLock(), 0, None])
    entry[0].acquire()
    try:
        if entry[1] == 0:
            entry[2] = _open_and_lock(lock_path)
        entry[1] += 1
        try:
            yield
        finally:
            entry[1] -= 1
            if entry[1] == 0:
                _unlock_and_close(entry[2])
                entry[2] = None
    finally:
        entry[0].release()


def _open_and_lock(lock_path: Path):
    if lock_path.is_dir() and not lock_path.is_symlink():
        with contextlib.suppress(OSError):
            lock_path.rmdir()  # an empty folder where the lock file goes: heal
    try:
        lock = open(lock_path, "a+b")
    except OSError as exc:
        raise MieSkyError(f"cannot open the lock file {str(lock_path)!r}: "
                          f"{exc.strerror or exc}") from None
    try:
        if os.name == "nt":
            import msvcrt

            lock.seek(0)
            while True:
                try:
                    msvcrt.locking(lock.fileno(), msvcrt.LK_LOCK, 1)
                    break
                except OSError:  # LK_LOCK gives up after 10 s: keep waiting
                    continue
        else:
            import fcntl

            fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
    except BaseException:
        lock.close()
        raise
    return lock


def _unlock_and_close(lock) -> None:
    if lock is None:
        return
    if os.name == "nt":
        import msvcrt

        with contextlib.suppress(OSError):
            lock.seek(0)
            msvcrt.locking(lock.fileno(), msvcrt.LK_UNLCK, 1)
    lock.close()  # closing releases a flock


def write_bundle(target: Path, metadata: dict, images: dict[str, dict[str, np.ndarray]],
                 threads: int = 1) -> Path:
    """Atomically write a bundle folder at ``target`` (replacing an existing bundle; see
    :func:`check_bundle_target` for what it refuses to replace).

    Parameters
    ----------
    target : Path
        The bundle's folder.
    metadata : dict
        The metadata; it gets the format version and, per image, its file name, channel
        names and SHA-256.
    images : dict of str to dict of str to ndarray
        Maps an image name (file stem) to its channels, each checked finite.
    threads : int, optional
        Threads that compress each image's blocks side by side.

    Returns
    -------
    Path
        ``target``.

    Raises
    ------
    MieSkyError
        ``target`` may not be written, or a channel holds non-finite values.
    """
    target = Path(target)
    check_bundle_target(target)
    for name, channels in images.items():
        for channel, a in channels.items():
            if not np.all(np.isfinite(a)):
                raise MieSkyError(f"the bake produced non-finite values in {name}.exr "
                                  f"({channel}): the preset's numbers are outside what the "
                                  "model can compute")
    target.parent.mkdir(parents=True, exist_ok=True)
    recover_bundle(target)
    tmp = target.parent / f".{target.name}.tmp-{_tag()}"
    tmp.mkdir()
    try:
        meta = dict(metadata, format_version=FORMAT_VERSION, images={})
        for name, channels in images.items():
            path = tmp / f"{name}.exr"
            meta["images"][name] = {"file": path.name, "channels": list(channels),
                                    "sha256": write_exr(path, channels, threads)}
        (tmp / METADATA).write_text(json.dumps(meta, indent=1, sort_keys=True), encoding="utf-8")
        old = None
        if target.exists():
            check_bundle_target(target)  # still ours (not changed while we baked)
            old = target.parent / f".{target.name}.old-{_tag()}"
            os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            if old is not None and not target.exists():
                os.replace(old, target)  # put the old bundle back
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def read_metadata(path: Path) -> dict:
    """The metadata of the bundle at ``path``.

    Parameters
    ----------
    path : Path
        The bundle's folder.

    Returns
    -------
    dict
        The metadata.

    Raises
    ------
    BundleError
        The metadata is missing or invalid (or of another format version).
    """
    meta_path = Path(path) / METADATA
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BundleError(f"no LUT bundle at {path} (missing {METADATA})") from None
    except (OSError, ValueError) as exc:
        raise BundleError(f"corrupt bundle metadata {meta_path}: {exc}") from None
    if not isinstance(meta, dict):
        raise BundleError(f"corrupt bundle metadata {meta_path}: not a JSON object")
    if meta.get("format_version") != FORMAT_VERSION:
        raise BundleError(f"bundle {path} has format version {meta.get('format_version')!r}; "
                          f"this version reads {FORMAT_VERSION}: re-bake it")
    images = meta.get("images")
    ok = isinstance(images, dict) and all(
        isinstance(info, dict) and isinstance(info.get("file"), str)
        and isinstance(info.get("sha256"), str) and isinstance(info.get("channels"), list)
        and info["file"] == os.path.basename(info["file"]) and info["file"] not in ("", ".", "..")
        for info in images.values())
    if not ok:
        raise BundleError(f"corrupt bundle metadata {meta_path}: its 'images' table is not "
                          "what this version writes: re-bake it")
    return meta


def verify_bundle(path: Path) -> dict:
    """Check every image file's SHA-256 against the metadata.

    Parameters
    ----------
    path : Path
        The bundle's folder.

    Returns
    -------
    dict
        The metadata.

    Raises
    ------
    BundleError
        Invalid metadata, or a file missing or not matching its hash.
    """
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
    """Load and verify a bundle.

    Parameters
    ----------
    path : Path
        The bundle's folder.

    Returns
    -------
    Bundle
        The bundle, its images read.

    Raises
    ------
    BundleError
        A missing, truncated, corrupt or stale bundle, or one with non-finite values.
    """
    path = Path(path)
    meta = verify_bundle(path)
    try:
        images = {name: read_exr(path / info["file"]) for name, info in meta["images"].items()}
        bundle = Bundle(path, meta, images)
        for name in meta["images"]:
            if not np.all(np.isfinite(bundle.image(name))):
                raise BundleError(f"bundle {path}: {name} holds non-finite values: re-bake it")
    except BundleError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:  # any other damage
        raise BundleError(f"bundle {path} does not load ({type(exc).__name__}: {exc}): "
                          "re-bake it") from None
    return bundle
