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
