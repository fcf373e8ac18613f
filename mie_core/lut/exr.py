"""A small OpenEXR codec in numpy and zlib: the scanline files the bundles are made of.

Why not the ``OpenEXR`` wheel: Linux distributions' Blender builds (Debian's, for one) link
their own libOpenEXR, and importing the wheel's into such a Blender clashes with it — Blender
segfaults on the first table read. Blender's own image API is no way out for the bake, which
writes its bundle from a background thread where ``bpy.data`` must not be touched. So the
bundles are written and read here, the same files for the command line and the add-on, and
the wheel is only the tests' independent reference (``tests/test_exr.py``).

What it covers (OpenEXR's "Technical Introduction" and "OpenEXR File Layout"):

- writing: one part, scanlines, FLOAT channels, ZIP compression (16 lines per block);
- reading: one part, scanlines, HALF / FLOAT / UINT channels without subsampling, NO, RLE,
  ZIPS or ZIP compression — what this module and the wheel write, and Blender's renders
  with the "ZIP" codec (``blender_addon.render`` asks for it where it reads a render back).
  Anything else (tiles, deep data, several parts, PIZ, DWA, …) raises :class:`ExrError`.

Arrays are [row, column] with row 0 the file's *first* scanline (the top of the image);
:mod:`mie_core.lut.bundle` flips them to its bottom-first order.
"""
from __future__ import annotations

import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

MAGIC = 20000630
_TILED, _LONG_NAMES, _DEEP, _MULTIPART = 0x200, 0x400, 0x800, 0x1000
#: compression id → (name, scanlines per block)
_COMPRESSION = {0: ("NO", 1), 1: ("RLE", 1), 2: ("ZIPS", 1), 3: ("ZIP", 16), 4: ("PIZ", 32),
                5: ("PXR24", 16), 6: ("B44", 32), 7: ("B44A", 32), 8: ("DWAA", 32),
                9: ("DWAB", 256), 10: ("HTJ2K256", 256), 11: ("HTJ2K32", 32)}
_ZIP = 3
_PIXEL_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_FLOAT = 2
#: The zlib level. Measured on a production-size 4D table (19 MB): level 1 leaves the file
#: 10 % larger, 6 and 9 save 0.5 % for 6 % more time; 4 matches the wheel's size within 1 %.
ZIP_LEVEL = 4


class ExrError(ValueError):
    """A file that is not an EXR this codec reads, or channels it cannot write."""


# --- ZIP's byte shuffling (ImfZip.cpp): even bytes then odd bytes, then a delta predictor --

def _zip_pack(raw: bytes) -> bytes:
    b = np.frombuffer(raw, np.uint8)
    t = np.concatenate([b[0::2], b[1::2]])
    t[1:] = np.diff(t) + np.uint8(128)  # uint8 arithmetic wraps: the predictor's mod 256
    return zlib.compress(t.tobytes(), ZIP_LEVEL)


def _unshuffle(t: bytes, size: int, method: str) -> bytes:
    """Undo the predictor and the byte split of a decompressed ZIP or RLE block."""
    if len(t) != size:
        raise ExrError(f"a {method} block holds {len(t)} bytes, expected {size}")
    d = np.frombuffer(t, np.uint8).copy()
    d[1:] -= np.uint8(128)
    t = np.cumsum(d, dtype=np.uint8)  # wraps mod 256, as the predictor did
    out = np.empty(size, np.uint8)
    half = (size + 1) // 2
    out[0::2], out[1::2] = t[:half], t[half:]
    return out.tobytes()


def _zip_unpack(packed: bytes, size: int) -> bytes:
    # at most one byte past the expected size: a damaged block cannot inflate without bound
    return _unshuffle(zlib.decompressobj().decompress(packed, size + 1), size, "ZIP")


def _rle_unpack(packed: bytes, size: int) -> bytes:
    out, i = bytearray(), 0
    while i < len(packed):
        n = struct.unpack_from("b", packed, i)[0]
        if n < 0:  # -n literal bytes
            out += packed[i + 1:i + 1 - n]
            i += 1 - n
        else:  # one byte repeated n + 1 times
            out += packed[i + 1:i + 2] * (n + 1)
            i += 2
    return _unshuffle(bytes(out), size, "RLE")


# --- writing -------------------------------------------------------------------------------

def _attribute(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def encode_exr(channels: dict[str, np.ndarray], threads: int = 1) -> bytes:
    """The bytes of a ZIP-compressed FLOAT scanline EXR holding ``channels``.

    Parameters
    ----------
    channels : dict of str to ndarray
        Arrays [row, column] (row 0 the top scanline) by channel name, all the same shape;
        ``RGB`` / ``RGBA``, an array [row, column, 3 or 4], is written as the channels R, G, B
        (and A), as the OpenEXR wheel does.
    threads : int, optional
        Threads that compress the blocks side by side (zlib releases the interpreter lock;
        the bytes are the same whatever the count).

    Returns
    -------
    bytes
        The file.

    Raises
    ------
    ExrError
        No channels, arrays of different shapes, or a channel name EXR cannot hold.
    """
    planes: dict[str, np.ndarray] = {}
    for name, a in channels.items():
        a = np.asarray(a, np.float32)
        if name in ("RGB", "RGBA") and a.ndim == 3 and a.shape[2] == len(name):
            planes.update({c: a[..., i] for i, c in enumerate(name)})
        elif a.ndim == 2:
            planes[name] = a
        else:
            raise ExrError(f"channel {name!r} has shape {a.shape}: expected [row, column]")
    if not planes:
        raise ExrError("an EXR needs at least one channel")
    shapes = {a.shape for a in planes.values()}
    if len(shapes) != 1 or 0 in next(iter(shapes)):
        raise ExrError(f"the channels' shapes differ or are empty: {sorted(shapes)}")
    height, width = shapes.pop()
    names = sorted(planes, key=lambda n: n.encode())  # EXR lists channels sorted
    for n in names:
        if not n or not n.isascii() or "\0" in n or len(n) > 255:
            raise ExrError(f"channel name {n!r}: EXR takes 1 to 255 ASCII characters")
    long_names = any(len(n) > 31 for n in names)
    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", _FLOAT, 0, 1, 1)
                      for n in names) + b"\0"
    box = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    header = (struct.pack("<ii", MAGIC, 2 | (_LONG_NAMES if long_names else 0))
              + _attribute("channels", "chlist", chlist)
              + _attribute("compression", "compression", bytes([_ZIP]))
              + _attribute("dataWindow", "box2i", box)
              + _attribute("displayWindow", "box2i", box)
              + _attribute("lineOrder", "lineOrder", b"\0")
              + _attribute("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + _attribute("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0))
              + _attribute("screenWindowWidth", "float", struct.pack("<f", 1.0))
              + b"\0")
    # All scanlines at once: [row, channel, column] little-endian float32 is the raw layout.
    raw = np.stack([planes[n] for n in names], axis=1).astype("<f4")
    lines = _COMPRESSION[_ZIP][1]

    def pack_block(y):
        data = raw[y:y + lines].tobytes()
        packed = _zip_pack(data)
        if len(packed) >= len(data):  # the format's rule: never store a block bigger
            packed = data
        return struct.pack("<ii", y, len(packed)) + packed

    starts = range(0, height, lines)
    if threads > 1 and len(starts) > 1:
        with ThreadPoolExecutor(min(threads, len(starts))) as pool:
            blocks = list(pool.map(pack_block, starts))
    else:
        blocks = [pack_block(y) for y in starts]
    offset = len(header) + 8 * len(blocks)
    table = bytearray()
    for block in blocks:
        table += struct.pack("<Q", offset)
        offset += len(block)
    return header + bytes(table) + b"".join(blocks)


def write_exr_file(path: Path, channels: dict[str, np.ndarray], threads: int = 1) -> bytes:
    """Write :func:`encode_exr`'s file to ``path`` (one write; callers give a temporary
    name and rename it into place) and return its bytes. Raises :class:`ExrError` or
    OSError."""
    data = encode_exr(channels, threads)
    with open(path, "wb") as f:
        f.write(data)
    return data


# --- reading -------------------------------------------------------------------------------

def _cstring(data: bytes, pos: int, limit: int) -> tuple[str, int]:
    end = data.find(b"\0", pos, pos + limit + 1)
    if end < 0:
        raise ExrError("a name in the header is not terminated")
    return data[pos:end].decode("ascii", "replace"), end + 1


def decode_exr(data: bytes) -> dict[str, np.ndarray]:
    """The channels of an EXR file's bytes (see the module docstring for what it reads).

    Parameters
    ----------
    data : bytes
        The file.

    Returns
    -------
    dict of str to ndarray
        float32 arrays [row, column], row 0 the top scanline, by channel name; channels
        exactly R, G, B (and A) come as one ``RGB`` (``RGBA``) array [row, column, 3 (4)],
        as the OpenEXR wheel gives them.

    Raises
    ------
    ExrError
        Not an EXR, a kind this codec does not read, or a truncated or damaged file.
    """
    try:
        return _decode(data)
    except ExrError:
        raise
    except (struct.error, zlib.error, ValueError, IndexError, KeyError, OverflowError) as exc:
        raise ExrError(f"damaged or truncated ({type(exc).__name__}: {exc})") from None


def _decode(data: bytes) -> dict[str, np.ndarray]:
    magic, version = struct.unpack_from("<ii", data, 0)
    if magic != MAGIC:
        raise ExrError("not an OpenEXR file")
    if version & 0xFF != 2:
        raise ExrError(f"OpenEXR file version {version & 0xFF}, expected 2")
    for flag, what in ((_TILED, "tiled"), (_DEEP, "deep"), (_MULTIPART, "multi-part")):
        if version & flag:
            raise ExrError(f"a {what} EXR: only single-part scanline files are read")
    limit = 255 if version & _LONG_NAMES else 31
    pos, attrs = 8, {}
    while data[pos] != 0:
        name, pos = _cstring(data, pos, limit)
        kind, pos = _cstring(data, pos, limit)
        (size,) = struct.unpack_from("<i", data, pos)
        if size < 0 or pos + 4 + size > len(data):
            raise ExrError(f"attribute {name!r} runs past the end of the file")
        attrs[name] = (kind, data[pos + 4:pos + 4 + size])
        pos += 4 + size
    pos += 1
    for required in ("channels", "compression", "dataWindow"):
        if required not in attrs:
            raise ExrError(f"the header has no {required!r}")
    compression = attrs["compression"][1][0]
    method, lines = _COMPRESSION.get(compression, (f"#{compression}", 1))
    if method not in ("NO", "RLE", "ZIPS", "ZIP"):
        raise ExrError(f"{method} compression is not read here (only NO, RLE, ZIPS, ZIP): "
                       "save it with the ZIP codec")
    x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"][1])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width < 1 or height < 1:
        raise ExrError(f"empty data window {width} x {height}")
    chlist, channels, i = attrs["channels"][1], [], 0
    while chlist[i] != 0:
        name, i = _cstring(chlist, i, limit)
        ptype, _, xs, ys = struct.unpack_from("<iB3xii", chlist, i)
        i += 16
        if ptype not in _PIXEL_TYPES:
            raise ExrError(f"channel {name!r} has unknown pixel type {ptype}")
        if (xs, ys) != (1, 1):
            raise ExrError(f"channel {name!r} is subsampled: not read here")
        channels.append((name, _PIXEL_TYPES[ptype]))
    if not channels:
        raise ExrError("no channels")
    line_bytes = width * sum(dt.itemsize for _, dt in channels)
    n_blocks = -(-height // lines)
    offsets = struct.unpack_from(f"<{n_blocks}Q", data, pos)
    raw = bytearray(height * line_bytes)
    for offset in offsets:
        y, size = struct.unpack_from("<ii", data, offset)
        row = y - y0
        if not 0 <= row < height or size < 0 or offset + 8 + size > len(data):
            raise ExrError(f"a block at byte {offset} lies outside the file or the image")
        n = min(lines, height - row)
        expected = n * line_bytes
        packed = data[offset + 8:offset + 8 + size]
        if size < expected and method in ("ZIP", "ZIPS"):
            packed = _zip_unpack(packed, expected)
        elif size < expected and method == "RLE":
            packed = _rle_unpack(packed, expected)
        elif size != expected:
            raise ExrError(f"a block at byte {offset} holds {size} bytes, expected {expected}")
        raw[row * line_bytes:(row + n) * line_bytes] = packed
    rows = np.frombuffer(raw, np.uint8).reshape(height, line_bytes)
    out, start = {}, 0
    for name, dt in channels:
        stop = start + width * dt.itemsize
        out[name] = np.ascontiguousarray(rows[:, start:stop]).view(dt).astype(np.float32)
        start = stop
    for group in ("RGBA", "RGB"):
        if sorted(out) == sorted(group):
            return {group: np.stack([out[c] for c in group], axis=-1)}
    return out


def read_exr_file(path: Path) -> dict[str, np.ndarray]:
    """:func:`decode_exr` of the file at ``path``. Raises :class:`ExrError` or OSError."""
    return decode_exr(Path(path).read_bytes())
