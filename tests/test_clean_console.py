"""The console stays clean (issue 16 item 4): colour-science's three-line
'"Matplotlib" related API features are not available' notice, issued at ``import colour``
when Matplotlib is missing, is dropped (mie_core.color.colour_science); real warnings are
not.

Matplotlib is hidden from the subprocesses by a stand-in package on PYTHONPATH whose import
fails, as on a machine (or in Blender) without it."""
from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTICE = "Matplotlib"


@pytest.fixture(scope="module")
def no_matplotlib_env(tmp_path_factory):
    fake = tmp_path_factory.mktemp("no_matplotlib") / "matplotlib"
    fake.mkdir()
    (fake / "__init__.py").write_text(
        'raise ImportError("No module named \'matplotlib\' (hidden by test_clean_console)")\n')
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(fake.parent), str(ROOT)])
    env["PYTHONWARNINGS"] = "default"
    return env


def _python(env, *args):
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)


def test_plain_import_shows_the_notice(no_matplotlib_env):
    # the control: without the helper, this environment does produce the notice (so the
    # tests below would see it if the helper let it through)
    out = _python(no_matplotlib_env, "-c", "import colour")
    assert out.returncode == 0, out.stderr
    assert NOTICE in out.stderr


def test_bake_cli_has_no_matplotlib_notice(no_matplotlib_env, tmp_path):
    out = _python(no_matplotlib_env, "-m", "mie_core", "bake", "--tier", "preview", "-q",
                  "--output", str(tmp_path / "b"))
    assert out.returncode == 0, out.stderr
    # The bake no longer imports colour-science (its CMFs ship in presets/data); should it
    # ever again, the notice must stay quiet.
    assert (tmp_path / "b" / "metadata.json").is_file()
    assert NOTICE not in out.stderr, out.stderr


def test_real_colour_warning_passes_through(no_matplotlib_env):
    code = ("from mie_core.color.colour_science import import_colour\n"
            "colour = import_colour()\n"
            "colour.utilities.usage_warning('a real usage warning')\n")
    out = _python(no_matplotlib_env, "-c", code)
    assert out.returncode == 0, out.stderr
    assert "a real usage warning" in out.stderr
    assert NOTICE not in out.stderr, out.stderr


def test_filter_is_exactly_the_notice_and_only_inside():
    from mie_core.color.colour_science import quiet_matplotlib_notice

    notice = ('"Matplotlib" related API features are not available: "No module named '
              "'matplotlib'\".")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with quiet_matplotlib_notice():
            warnings.warn(notice, UserWarning)
            warnings.warn('"Pandas" related API features are not available', UserWarning)
        warnings.warn(notice, UserWarning)
    messages = [str(w.message) for w in seen]
    assert messages == ['"Pandas" related API features are not available', notice]
