"""Issue 15: nothing lost, nothing silently wrong (mie_core and the CLI; the add-on's cases
are in test_addon_reliability.py). Data-loss cases use real files that must survive."""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from mie_core import cli
from mie_core.atmosphere import bake as bake_mod
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import load_preset, safe_name
from mie_core.errors import MieSkyError, PresetError
from mie_core.lut import bundle as bundle_mod

ROOT = Path(__file__).resolve().parent.parent


def main(*argv):
    """Run the CLI in-process: (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main([str(a) for a in argv])
        except SystemExit as exc:  # argparse's --help
            status = exc.code
    return status, out.getvalue(), err.getvalue()


def one_line_error(status, err):
    assert status == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _user_folder(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("years of work")
    (folder / "sub").mkdir()
    (folder / "sub" / "data.csv").write_text("1,2,3")
    return folder


def _survived(folder):
    assert (folder / "thesis.tex").read_text() == "years of work"
    assert (folder / "sub" / "data.csv").read_text() == "1,2,3"


# --- 1. data loss ---------------------------------------------------------------------------

def test_bake_never_replaces_a_users_folder(tmp_path):
    folder = _user_folder(tmp_path)
    status, _, err = main("bake", "--tier", "preview", "-q", "-o", folder)
    line = one_line_error(status, err)
    assert str(folder) in line and "refusing" in line
    _survived(folder)


def test_bake_never_replaces_a_file(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("keep me")
    status, _, err = main("bake", "--tier", "preview", "-q", "-o", f)
    assert str(f) in one_line_error(status, err)
    assert f.read_text() == "keep me"


def test_bake_refuses_the_current_folder(tmp_path, monkeypatch):
    folder = _user_folder(tmp_path)
    monkeypatch.chdir(folder)
    status, _, err = main("bake", "--tier", "preview", "-q", "-o", ".")
    one_line_error(status, err)
    _survived(folder)


def test_bake_writes_into_new_empty_or_own_bundle_folders(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    status, out, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q",
                            "-o", empty)
    assert status == 0, err
    assert bundle_mod.is_bundle_folder(empty)
    status, out, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q",
                            "-o", empty)  # a bundle of ours: replaced
    assert status == 0, err
    bundle_mod.verify_bundle(empty)
    # a bundle folder with a file of the user's in it is no longer ours alone
    (empty / "notes.txt").write_text("mine")
    status, _, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q",
                          "-o", empty)
    one_line_error(status, err)
    assert (empty / "notes.txt").read_text() == "mine"


def test_a_bundle_with_its_sky_view_and_atlas_files_is_still_ours(tmp_path):
    """The files written into a bundle later (sky views; atlases for EEVEE) keep it ours: a
    re-bake replaces it (an EEVEE scene's re-bake was refused as "not a Mie Sky bundle")."""
    out = tmp_path / "b"
    assert main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q", "-o", out)[0] == 0
    for name in ("atlas-0123abcd.exr", "atlas-0123abcd.json", "skyview-0123abcd.json"):
        (out / name).write_bytes(b"derived")  # names as lut.atlas and runtime.sky_view write
    assert bundle_mod.is_bundle_folder(out)
    status, _, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q", "-o", out)
    assert status == 0, err
    bundle_mod.verify_bundle(out)


def _preset(tmp_path, name: str, extra: str = "") -> Path:
    text = (ROOT / "presets" / "earth-rayleigh.toml").read_text()
    text = text.replace('name = "earth-rayleigh"', f"name = {json.dumps(name)}", 1)
    path = tmp_path / "p.toml"
    path.write_text(text + extra)
    return path


def test_preset_name_must_be_an_identifier(tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("keep")
    path = _preset(tmp_path, "../../../victim")
    with pytest.raises(PresetError, match="allowed: letters, digits"):
        load_preset(path)
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    status, _, err = main("bake", "--preset", path, "--tier", "preview", "-q")
    assert "../../../victim" in one_line_error(status, err)
    assert (victim / "keep.txt").read_text() == "keep"
    for bad in ("", "a b", "x/y", "..", "-x", "é", 42):
        with pytest.raises(PresetError):
            load_preset(_preset(tmp_path, bad) if isinstance(bad, str) else
                        _write_raw(tmp_path, f"name = {bad}"))
    assert safe_name("../../../victim") == "victim"
    assert safe_name("a b/c") == "a_b_c" and safe_name("") == "preset"


def _write_raw(tmp_path, first_line):
    text = (ROOT / "presets" / "earth-rayleigh.toml").read_text()
    text = text.replace('name = "earth-rayleigh"', first_line, 1)
    path = tmp_path / "raw.toml"
    path.write_text(text)
    return path


# --- 2. hangs and silent wrong results --------------------------------------------------------

def test_bundle_lock_is_reentrant_and_excludes_other_threads(tmp_path):
    target = tmp_path / "b"
    order = []
    with bundle_mod.bundle_lock(target):
        with bundle_mod.bundle_lock(target):  # the same thread again: no deadlock
            order.append("inner")

        def other():
            with bundle_mod.bundle_lock(target):
                order.append("other")

        t = threading.Thread(target=other)
        t.start()
        t.join(0.3)
        assert t.is_alive()  # waits for us
        order.append("outer")
    t.join(10)
    assert not t.is_alive() and order == ["inner", "outer", "other"]


def test_bake_from_a_bakes_progress_callback_does_not_deadlock(tmp_path):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")
    target = tmp_path / "b"
    calls = []

    def progress(stage, fraction):
        if stage == "single_scattering" and not calls:
            calls.append(stage)
            bake_mod.bake_locked(spec, settings, target)  # the same bundle, re-entered

    result = {}
    t = threading.Thread(target=lambda: result.update(
        baked=bake_mod.bake_locked(spec, settings, target, progress)), daemon=True)
    t.start()
    t.join(240)
    assert not t.is_alive(), "deadlocked"
    assert result["baked"] and calls
    bundle_mod.verify_bundle(target)


def test_mie_bounds(tmp_path):
    status, _, err = main("mie", "--m", "1e10+1e10j", "--x", "1000")
    assert "|m|·x" in one_line_error(status, err)
    status, _, err = main("mie", "--m", "1.5", "--x", "1e-300")
    assert "size parameter x" in one_line_error(status, err)
    status, _, err = main("mie", "--m=1.5+j", "--x", "1")
    assert "1.5+j" in one_line_error(status, err)
    status, out, err = main("mie", "--m", "1.5+0.01j", "--x", "1e-20", "--json")
    assert status == 0 and "NaN" not in out
    json.loads(out)


@pytest.mark.parametrize("old, new, words", [
    ("bottom_radius = 6360000.0", "bottom_radius = 1e-300", "bottom_radius"),
    ("top_radius = 6420000.0", "top_radius = 1e300", "top_radius"),
    ("scale_height = 8000.0", "scale_height = 1e-300", "scale_height"),
    ("scale_height = 8000.0", 'scale_height = "8000"', "scale_height"),
])
def test_preset_ranges(tmp_path, old, new, words):
    text = (ROOT / "presets" / "earth-rayleigh.toml").read_text()
    assert old in text
    path = tmp_path / "p.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(PresetError, match=words):
        load_preset(path)


def test_sun_distance_range(tmp_path):
    text = (ROOT / "presets" / "earth-rayleigh.toml").read_text()
    path = tmp_path / "p.toml"
    import re
    text = re.sub(r"(?m)^sun_distance_au *=.*$", "", text)
    path.write_text(text.replace("[planet]", "[planet]\nsun_distance_au = 1e-300", 1))
    with pytest.raises(PresetError, match="sun_distance_au"):
        load_preset(path)


def test_non_finite_tables_are_never_written(tmp_path):
    with pytest.raises(MieSkyError, match="non-finite"):
        bundle_mod.write_bundle(tmp_path / "b", {}, {"t": {"RGB": np.full((2, 2, 3), np.nan)}})
    assert not (tmp_path / "b").exists()


# --- 3. bounded work --------------------------------------------------------------------------

def test_bounded_work(tmp_path):
    many = ",".join(str(360 + i * 0.5) for i in range(200))
    status, _, err = main("bake", "--tier", "preview", "--wavelengths", many, "-o", tmp_path / "b")
    assert "at most" in one_line_error(status, err)
    status, _, err = main("sky", "--tier", "preview", "--altitude", ",".join(["0"] * 100),
                          "--sun-zenith", ",".join(["30"] * 100), "--view-zenith",
                          ",".join(["10"] * 100), "--azimuth", "0", "--cache", tmp_path / "c")
    assert "combinations" in one_line_error(status, err)
    status, _, err = main("mie", "--m", "1.5", "--x", "1", "--angles", ",".join(["1"] * 20000))
    assert "at most" in one_line_error(status, err)
    status, _, err = main("bake", "--tier", "preview", "--orders", "100000", "-o", tmp_path / "b")
    assert "orders" in one_line_error(status, err)
    assert not (tmp_path / "b").exists() and not (tmp_path / ".stages").exists()


def test_a_failed_bake_leaves_nothing_in_the_cache(tmp_path, monkeypatch):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")

    def broken(*a, **k):
        raise MieSkyError("simulated failure after the stages")

    monkeypatch.setattr(bake_mod, "assemble_images", broken)
    with pytest.raises(MieSkyError, match="simulated"):
        bake_mod.bake(spec, settings, tmp_path / "b", cache_dir=tmp_path / "stages")
    assert not (tmp_path / "b").exists()
    assert [p.name for p in (tmp_path / "stages").iterdir()] == []
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


# --- 4. caches that heal ----------------------------------------------------------------------

def _stage_files(folder):
    return {p.name.split("-")[0]: p for p in folder.glob("*.npz")}


@pytest.mark.parametrize("damage", ["shape", "keys", "dtype", "garbage", "nan", "folder"])
def test_a_damaged_stage_is_discarded_and_recomputed(tmp_path, capfd, damage):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")
    stages = tmp_path / "stages"
    good = bake_mod.compute_stages(spec, settings, stages)
    path = _stage_files(stages)["transmittance"]
    if damage == "shape":
        np.savez(path, optical_length=np.zeros((3, 3, 1)))
    elif damage == "keys":
        np.savez(path, something_else=np.zeros(3))
    elif damage == "dtype":
        np.savez(path, optical_length=np.array(["a", "b"]))
    elif damage == "garbage":
        path.write_bytes(b"\x00garbage" * 100)
    elif damage == "nan":
        np.savez(path, optical_length=np.full(good["optical_length"].shape, np.nan))
    else:
        path.unlink()
        path.mkdir()
    capfd.readouterr()
    again = bake_mod.compute_stages(spec, settings, stages)
    err = capfd.readouterr().err
    assert "discarding the cached transmittance stage" in err and len(err.splitlines()) == 1
    assert not again["cached"]["transmittance"]
    np.testing.assert_array_equal(again["optical_length"], good["optical_length"])
    third = bake_mod.compute_stages(spec, settings, stages)
    assert third["cached"]["transmittance"]


def test_stale_temporaries_are_swept_and_live_ones_kept(tmp_path):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")
    out = tmp_path / "b"
    stages = tmp_path / "stages"
    stages.mkdir()
    dead = stages / ".optics-0123.tmp-999999999-abcd1234.npz"   # no such process
    live = stages / f".optics-0123.tmp-{os.getpid()}-abcd1234.npz"
    old_style = tmp_path / f".b.tmp-999999999-deadbeef"
    for p in (dead, live):
        p.write_bytes(b"partial")
    old_style.mkdir()
    (old_style / "scattering.exr").write_bytes(b"partial")
    other = tmp_path / ".other-bundle.tmp-999999999-0badf00d"  # another bundle's, killed
    other.mkdir()
    os.utime(other, (120.0, 120.0))
    users = tmp_path / ".notes.tmp-keep"  # not a name of ours: never touched
    users.mkdir()
    os.utime(users, (120.0, 120.0))
    past = 1_000_000_000
    for p in (dead, old_style):
        os.utime(p, (past, past))  # long ago
    bake_mod.bake(spec, settings, out, cache_dir=stages)
    assert not dead.exists() and not old_style.exists() and live.exists()
    assert not other.exists() and users.exists()


def test_an_orphaned_aside_bundle_is_recovered(tmp_path):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")
    out = tmp_path / "b"
    bake_mod.bake(spec, settings, out)
    aside = tmp_path / ".b.old-999999999-0000abcd"  # a kill between the two renames
    os.replace(out, aside)
    assert not bake_mod.bake_locked(spec, settings, out)  # recovered, not re-baked
    bundle_mod.verify_bundle(out)
    assert not aside.exists()


def test_wrong_metadata_structure_is_a_bundle_error_and_rebaked(tmp_path):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")
    out = tmp_path / "b"
    bake_mod.bake(spec, settings, out)
    v = bundle_mod.FORMAT_VERSION  # the current version: only the structure is wrong
    for bad in ("[1, 2]", f'{{"format_version": {v}, "images": [1]}}',
                f'{{"format_version": {v}, "images": {{"x": {{"file": "../../etc/passwd", '
                '"sha256": "0", "channels": []}}}'):
        (out / "metadata.json").write_text(bad)
        with pytest.raises(MieSkyError):
            bundle_mod.load_bundle(out)
        assert bake_mod.bake_locked(spec, settings, out)  # replaced: it is ours
        bundle_mod.verify_bundle(out)


def test_lock_path_that_is_a_folder_heals(tmp_path):
    spec, settings = load_preset("earth-rayleigh"), resolve_settings("preview")
    out = tmp_path / "b"
    (tmp_path / ".b.lock").mkdir()
    bake_mod.bake(spec, settings, out)
    bundle_mod.verify_bundle(out)


def test_cli_bake_takes_the_bundle_lock(tmp_path):
    """While another holder has the lock, the CLI bake waits for it."""
    out = tmp_path / "b"
    script = ("import sys, time; from mie_core.lut.bundle import bundle_lock\n"
              f"with bundle_lock({str(out)!r}):\n"
              "    print('LOCKED', flush=True); time.sleep(3)\n")
    holder = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                              text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert holder.stdout.readline().strip() == "LOCKED"
    import time
    t0 = time.time()
    status, _, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q", "-o", out)
    assert status == 0, err
    assert time.time() - t0 > 1.5  # waited for the holder
    holder.wait(30)


# --- 5. one line and exit 2 for file-system errors --------------------------------------------

def test_disk_full_is_one_line_naming_the_path(tmp_path, monkeypatch):
    import errno

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(bake_mod.np, "savez", full)  # the stage cache's save
    status, _, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q",
                          "--wavelengths", "550", "-o", tmp_path / "b")
    line = one_line_error(status, err)
    assert "No space left on device" in line and str(tmp_path) in line
    monkeypatch.undo()
    monkeypatch.setattr(bundle_mod, "write_exr", full)  # the bundle's tables
    status, _, err = main("bake", "--preset", "earth-rayleigh", "--tier", "preview", "-q",
                          "--wavelengths", "550", "-o", tmp_path / "c")
    line = one_line_error(status, err)
    assert "No space left on device" in line and ".exr" in line
    assert not (tmp_path / "c").exists()
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


@pytest.mark.parametrize("argv", [
    ["bake", "--tier", "preview", "-q", "-o", "/proc/mie-sky-test/b"],
    ["bake", "--tier", "preview", "-q", "-o", "{file}/sub"],
    ["sky", "--altitude", "0", "--sun-zenith", "30", "--view-zenith", "0", "--azimuth", "0",
     "--tier", "preview", "--cache", "{file}"],
    ["cosmoscout-tables", "--density-settings", "{folder}", "--output", "{tmp}/x"],
    ["cosmoscout-tables", "--density-settings", "{binary}", "--output", "{tmp}/x"],
    ["cosmoscout-tables", "--density-settings", "{den}", "--output", "{file}/x"],
    ["bake", "--preset", "{binary}", "-o", "{tmp}/b"],
    ["bake", "--preset", "{folder}", "-o", "{tmp}/b"],
    ["bake", "--bogus"],
    ["mie", "--m", "1.5"],
])
def test_file_system_and_usage_errors_are_one_line(tmp_path, argv):
    f = tmp_path / "a_file"
    f.write_text("x")
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)))
    den = tmp_path / "den.json"
    den.write_text('{"densityModes": [{"type": "exponential", "scaleHeight": 1200, '
                   '"relativeNumberDensity": 1}]}')
    argv = [a.format(file=f, folder=folder, binary=binary, tmp=tmp_path, den=den) for a in argv]
    status, _, err = main(*argv)
    one_line_error(status, err)
    assert f.read_text() == "x"
