"""Anchor sequences (issue 17): the sky view's anchor images for each keyed frame's sun,
written once as numbered image sequences (mie_core.runtime.anchor_sequence). The render
on a worker without the add-on is tested in test_addon_anchor_frames.py."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mie_core.errors import MieSkyError
from mie_core.lut.bundle import read_exr
from mie_core.runtime import anchor_sequence as aseq
from mie_core.runtime import sky_view as sv
from mie_core.runtime.evaluate import direction_from_angles

SMALL = (32, 16)  # anchor images: small, the tests are about files


def _sun(elevation_deg, azimuth_deg=170.0):
    return direction_from_angles(math.radians(90.0 - elevation_deg), math.radians(azimuth_deg))


def _layout(bundle, sun=None):
    return sv.plan_layout(bundle, 2.0, "lit", _sun(20.0) if sun is None else sun,
                          anchor_size=SMALL)


@pytest.fixture()
def counting(monkeypatch):
    calls = []
    real = aseq.compute_sky_view

    def count(bundle, layout, part="all"):
        calls.append(layout.anchor_sun)
        return real(bundle, layout, part)

    monkeypatch.setattr(aseq, "compute_sky_view", count)
    return calls


def test_anchored_layout_is_plan_layout_at_that_sun(bundles):
    bundle = bundles["mars-dust"]
    for sun in (_sun(10.0, 30.0), _sun(-3.0, 250.0)):  # north (flip +1) and south (−1)
        assert sv.anchored_layout(_layout(bundle), sun) == _layout(bundle, sun)
    with pytest.raises(MieSkyError, match="unit"):
        sv.anchored_layout(_layout(bundle), (0.0, 0.0, 2.0))


def test_sequence_holds_each_frames_anchor_images(bundles, tmp_path, counting):
    bundle = bundles["mars-dust"]  # a particle constituent: base, single and lighting images
    layout = _layout(bundle)
    suns = [_sun(e, a) for e, a in ((20.0, 170.0), (12.0, 200.0), (4.0, 300.0))]  # y changes sign
    seq = aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 3, 5], tmp_path)
    assert seq.folder == tmp_path / f"seq-{seq.key}"
    assert seq.names == tuple(aseq.anchor_names(layout)) and len(seq.names) == 3
    assert seq.indices == [1, 3, 5] and len(counting) == 3
    assert sorted(p.name for p in seq.folder.iterdir()) == sorted(
        [p.name for p in seq.files()] + [aseq.MANIFEST])
    assert seq.first_files()["anchor_skyview_base"].name == "anchor_skyview_base_0001.exr"
    for f, sun in zip(seq.frames, suns):
        want = sv.compute_sky_view(bundle, sv.anchored_layout(layout, sun), "anchor")
        np.testing.assert_allclose(f["sun"], sun)
        assert f["flip_y"] == (1.0 if sun[1] >= 0 else -1.0)
        for n in seq.names:
            np.testing.assert_array_equal(read_exr(seq.file(n, f["index"]))["RGB"], want[n])
    assert aseq.check_anchor_sequence(seq, full=True)
    assert seq.bytes() == sum(p.stat().st_size for p in seq.files())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_sequences_are_reused_whole_and_frame_by_frame(bundles, tmp_path, counting):
    bundle = bundles["earth-clear"]
    layout = _layout(bundle)
    suns = [_sun(e) for e in (15.0, 14.0, 13.0)]
    first = aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 2, 3], tmp_path)
    stamps = {p: p.stat().st_mtime_ns for p in first.files()}
    assert len(counting) == 3
    again = aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 2, 3], tmp_path)
    assert again == first and len(counting) == 3  # the same folder, nothing written
    assert {p: p.stat().st_mtime_ns for p in first.files()} == stamps
    # Two frames more, two of the old suns kept (on other frame numbers): only new suns
    # are computed.
    more = aseq.ensure_anchor_sequence(bundle, layout, suns[1:] + [_sun(12.0), _sun(11.0)],
                                       [1, 2, 3, 4], tmp_path, reuse=[first])
    assert more.key != first.key and len(counting) == 5
    for n in more.names:
        np.testing.assert_array_equal(read_exr(more.file(n, 1))["RGB"],
                                      read_exr(first.file(n, 2))["RGB"])
    # The sky view's own anchor images (ensure_sky_view's, in the bundle folder) count too.
    sv.ensure_sky_view(bundle, sv.anchored_layout(layout, _sun(9.0)))
    aseq.ensure_anchor_sequence(bundle, layout, [_sun(9.0)], [1], tmp_path)
    assert len(counting) == 5


def test_damaged_sequence_is_rebuilt_and_foreign_files_are_left_alone(bundles, tmp_path,
                                                                     counting):
    bundle = bundles["earth-clear"]
    layout = _layout(bundle)
    suns = [_sun(e) for e in (15.0, 14.0)]
    seq = aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 2], tmp_path)
    broken = seq.file(seq.names[0], 2)
    broken.write_bytes(broken.read_bytes()[:100])  # truncated
    assert not aseq.check_anchor_sequence(seq)
    foreign = seq.folder / "notes.txt"
    foreign.write_text("mine")
    # A file that is not ours in the folder: refused, nothing touched ...
    before = {p.name: p.read_bytes() for p in seq.folder.iterdir()}
    with pytest.raises(MieSkyError, match="not touching it"):
        aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 2], tmp_path)
    assert {p.name: p.read_bytes() for p in seq.folder.iterdir()} == before
    foreign.unlink()
    # ... without it, the damaged sequence is replaced: its intact frame linked, the other
    # recomputed ...
    n = len(counting)
    fixed = aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 2], tmp_path)
    assert fixed.folder == seq.folder
    assert aseq.check_anchor_sequence(fixed, full=True) and len(counting) == n + 1
    # ... removing one deletes what its manifest lists, nothing else.
    foreign.write_text("mine")
    assert aseq.remove_anchor_sequence(fixed.folder)
    assert [p.name for p in fixed.folder.iterdir()] == ["notes.txt"]
    foreign.unlink()
    fixed.folder.rmdir()
    # A folder of that name that is not a sequence of ours is refused, untouched.
    other = tmp_path / f"seq-{aseq.sequence_key(bundle, layout, suns, [1, 2])}"
    other.mkdir()
    (other / "x.exr").write_bytes(b"not ours")
    with pytest.raises(MieSkyError, match="not touching it"):
        aseq.ensure_anchor_sequence(bundle, layout, suns, [1, 2], tmp_path)
    assert not aseq.remove_anchor_sequence(other) and (other / "x.exr").read_bytes() == b"not ours"


def test_bad_frames_are_named(bundles, tmp_path):
    bundle = bundles["earth-clear"]
    layout = _layout(bundle)
    with pytest.raises(MieSkyError, match="one frame number per sun"):
        aseq.ensure_anchor_sequence(bundle, layout, [], [], tmp_path)
    with pytest.raises(MieSkyError, match="increasing"):
        aseq.ensure_anchor_sequence(bundle, layout, [_sun(5.0)] * 2, [2, 2], tmp_path)
    with pytest.raises(MieSkyError, match="increasing"):
        aseq.ensure_anchor_sequence(bundle, layout, [_sun(5.0)], [0], tmp_path)
    (tmp_path / "seq-x").mkdir()
    (tmp_path / "seq-x" / aseq.MANIFEST).write_text(json.dumps({"key": "x"}))
    assert aseq.read_anchor_sequence(tmp_path / "seq-x") is None  # not our format
