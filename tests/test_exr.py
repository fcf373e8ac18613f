"""mie_core.lut.exr, the bundles' EXR codec, against two independent implementations of the
format: the OpenEXR wheel (the reference library) and Blender's own image API (what the world
shader samples the tables through)."""
from __future__ import annotations

import numpy as np
import pytest

from mie_core.errors import BundleError
from mie_core.lut import exr
from mie_core.lut.bundle import read_exr, write_exr

OpenEXR = pytest.importorskip("OpenEXR")

# 1 × 1, a width that is odd, heights that are not a multiple of ZIP's 16-line blocks
SHAPES = [(1, 1), (17, 5), (33, 70), (64, 128)]


def _table(shape, seed=0, channels=3):
    """Values of every magnitude and sign (as the tables hold, and worse), exact in float32."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal(shape + (channels,)) * 10.0 ** rng.integers(-30, 30, shape + (channels,))
            ).astype(np.float32)


def _smooth(shape, seed=0):
    """Smooth like the real tables, so ZIP compresses the blocks (random data is stored raw,
    and would leave the compressed path untested)."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    phase = np.random.default_rng(seed).random(3).astype(np.float32)
    rgb = np.stack([np.exp(-x / (w + 1) - c) * np.cos(y / (h + 1) + c) for c in phase], axis=-1)
    return np.round(rgb * 1024.0) / 1024.0  # few mantissa bits: compressible


def _wheel_read(path):
    with OpenEXR.File(str(path)) as f:
        return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def _wheel_write(path, channels, compression):
    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("kind", [_table, _smooth])
def test_the_wheel_reads_our_files_exactly(tmp_path, shape, kind):
    rgb = kind(shape)
    exr.write_exr_file(tmp_path / "rgb.exr", {"RGB": rgb})
    got = _wheel_read(tmp_path / "rgb.exr")
    assert list(got) == ["RGB"] and got["RGB"].dtype == np.float32
    np.testing.assert_array_equal(got["RGB"], rgb)
    if kind is _smooth and rgb.size > 1000:  # the blocks went through zlib
        assert (tmp_path / "rgb.exr").stat().st_size < 0.8 * rgb.nbytes
    # named channels (optical_length.exr: one per constituent), also past 31 characters
    named = {"molecules": rgb[..., 0], "haze": rgb[..., 1], "x" * 40: rgb[..., 2]}
    exr.write_exr_file(tmp_path / "named.exr", named)
    got = _wheel_read(tmp_path / "named.exr")
    assert sorted(got) == sorted(named)
    for name, a in named.items():
        np.testing.assert_array_equal(got[name], a)


@pytest.mark.parametrize("compression", ["NO_COMPRESSION", "RLE_COMPRESSION",
                                         "ZIPS_COMPRESSION", "ZIP_COMPRESSION"])
@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_we_read_the_wheels_files_exactly(tmp_path, compression, dtype):
    """Also the bundles the wheel wrote before this codec (ZIP, float32) and half floats."""
    for i, shape in enumerate(SHAPES):
        with np.errstate(over="ignore"):
            rgb = _table(shape, i).astype(dtype)
        if dtype == np.float16:
            rgb = np.nan_to_num(rgb, posinf=0.0, neginf=0.0)  # past half's range
        path = tmp_path / f"{i}.exr"
        _wheel_write(path, {"RGB": rgb, "Z": rgb[..., 0]}, getattr(OpenEXR, compression))
        got = exr.read_exr_file(path)
        assert sorted(got) == ["B", "G", "R", "Z"]  # not only R, G, B: kept apart
        for c, name in enumerate("RGB"):
            assert got[name].dtype == np.float32
            np.testing.assert_array_equal(got[name], rgb[..., c].astype(np.float32))
        _wheel_write(path, {"RGBA": np.dstack([rgb, rgb[..., :1]])}, getattr(OpenEXR, compression))
        np.testing.assert_array_equal(exr.read_exr_file(path)["RGBA"][..., :3], rgb.astype(np.float32))


def test_bundle_rows_are_bottom_first_as_before(tmp_path):
    """bundle.write_exr's row 0 is the file's last scanline (Blender's v = 0), as with the
    wheel, so bundles baked before the codec still sample the same."""
    rgb = _table((9, 4))
    write_exr(tmp_path / "t.exr", {"RGB": rgb})
    np.testing.assert_array_equal(_wheel_read(tmp_path / "t.exr")["RGB"], rgb[::-1])
    np.testing.assert_array_equal(read_exr(tmp_path / "t.exr")["RGB"], rgb)


def test_damaged_and_unsupported_files_give_one_line_errors(tmp_path):
    rgb = np.broadcast_to(np.linspace(0.0, 1.0, 30, dtype=np.float32)[None, :, None], (40, 30, 3))
    path = tmp_path / "t.exr"
    exr.write_exr_file(path, {"RGB": rgb})  # smooth: every block ZIP-compressed
    data = path.read_bytes()
    header = data.index(b"screenWindowWidth") + len(b"screenWindowWidth\0float\0") + 9
    cases = {
        "truncated": data[: len(data) // 2],
        "header only": data[:40],
        "not an exr": b"P6\n1 1\n255\n\0\0\0",
        "garbled block": data[:-40] + bytes(40),
        "offsets past the end": data[:header] + b"\xff" * 24 + data[header + 24:],
        "empty": b"",
    }
    for what, damaged in cases.items():
        path.write_bytes(damaged)
        with pytest.raises(BundleError, match="cannot read table") as info:
            read_exr(path)
        assert "\n" not in str(info.value), what
    _wheel_write(path, {"RGB": rgb}, OpenEXR.PIZ_COMPRESSION)
    with pytest.raises(BundleError, match="PIZ compression is not read here"):
        read_exr(path)
    with pytest.raises(BundleError, match="No such file"):
        read_exr(tmp_path / "missing.exr")


def test_channels_an_exr_cannot_hold_are_refused(tmp_path):
    from mie_core.errors import MieSkyError

    for channels in ({}, {"a": np.zeros((2, 2)), "b": np.zeros((3, 2))}, {"é": np.zeros((2, 2))},
                     {"a": np.zeros((0, 2))}, {"a": np.zeros((2, 2, 2))}):
        with pytest.raises(MieSkyError, match="cannot write the table"):
            write_exr(tmp_path / "t.exr", channels)
    assert not (tmp_path / "t.exr").exists()  # refused before anything was written


def _blender_pixels(bpy, path):
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        img.colorspace_settings.name = "Non-Color"  # as shader_nodes.world loads the tables
        px = np.empty(img.size[0] * img.size[1] * img.channels, np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(img.size[1], img.size[0], img.channels)  # bottom row first
    finally:
        bpy.data.images.remove(img)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("kind", [_table, _smooth])
def test_blender_reads_our_files_exactly(bpy_module, tmp_path, shape, kind):
    """What the world shader samples: Blender's own EXR reader gives the float32 values
    bundle.write_exr was given, row 0 at the bottom (v = 0)."""
    rgb = kind(shape, 3)
    write_exr(tmp_path / "t.exr", {"RGB": rgb})
    px = _blender_pixels(bpy_module, tmp_path / "t.exr")
    np.testing.assert_array_equal(px[..., :3], rgb)


def test_we_read_blenders_exr_files(bpy_module, tmp_path):
    """Blender's image API writing a float image as OPEN_EXR (the writer renders use): our
    reader and the wheel's agree on every value, and both match what Blender reads back."""
    bpy = bpy_module
    h, w = 21, 34
    rgb = _smooth((h, w), 5) * 100.0
    rgba = np.dstack([rgb, np.ones((h, w, 1), np.float32)])
    img = bpy.data.images.new("exr-test", w, h, alpha=True, float_buffer=True)
    try:
        img.colorspace_settings.name = "Non-Color"
        img.pixels.foreach_set(rgba.ravel())
        img.filepath_raw = str(tmp_path / "blender.exr")
        img.file_format = "OPEN_EXR"
        img.save()
    finally:
        bpy.data.images.remove(img)
    ours = read_exr(tmp_path / "blender.exr")
    wheel = _wheel_read(tmp_path / "blender.exr")
    key = "RGBA" if "RGBA" in wheel else "RGB"
    assert list(ours) == [key]
    np.testing.assert_array_equal(ours[key], wheel[key][::-1])
    np.testing.assert_array_equal(ours[key], _blender_pixels(bpy, tmp_path / "blender.exr")[..., :len(key)])
    # and what the file holds is what was set, to the file's precision (half or float)
    np.testing.assert_allclose(ours[key][..., :3], rgba[..., :3], rtol=1e-3, atol=0.0)


def test_blocks_compressed_on_threads_give_the_same_file(tmp_path):
    """The bake compresses an image's blocks on its worker threads: the bytes (and so the
    SHA-256 the bundle records) are those of one thread, and read back exactly."""
    import hashlib

    rng = np.random.default_rng(7)
    channels = {"R": rng.random((97, 41), np.float32), "G": np.zeros((97, 41), np.float32)}
    one = exr.encode_exr(channels)
    assert exr.encode_exr(channels, threads=4) == one
    digest = write_exr(tmp_path / "t.exr", channels, threads=3)
    assert digest == hashlib.sha256((tmp_path / "t.exr").read_bytes()).hexdigest()
    back = read_exr(tmp_path / "t.exr")
    assert all(np.array_equal(back[k], channels[k]) for k in channels)
