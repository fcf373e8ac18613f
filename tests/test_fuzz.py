"""Issue 15: a seeded fuzz over every option of the command line and every key of a preset.

Each case must end in exit 0 with finite output, or exit 2 with exactly one line on stderr:
never a traceback, a hang or a NaN. Most cases run in-process (``mie_core.cli.main`` with
captured stdout/stderr, each under a time limit); a handful run as subprocesses. No new
dependency: the generator is ``random.Random`` with a fixed seed, so a failure names a case
that reproduces. ``CASES`` says how many cases run (see the assertion at the end).
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from mie_core import cli

ROOT = Path(__file__).resolve().parent.parent
SEED = 15

# Values of every kind a careless or hostile user types.
NUMBERS = ["0", "-0", "1", "-1", "0.5", "90", "-90", "180", "360", "1000", "1e-300", "1e300",
           "1e10", "-1e9", "nan", "NaN", "inf", "-inf", "abc", "", " ", "1,2", "0x10", "1e",
           "--", "1.5+j", "9" * 400, "-" + "9" * 40]
LISTS = ["0", "0,45", "0,45,90", "30,80", "-1", "181", "nan", "0,nan", "1,,2", ",", "abc",
         "1e300", "0," * 50 + "0", "45"]
WAVELENGTHS = ["550", "680,550,440", "550,550", "300", "900", "nan", "abc", "", "550,", "inf",
               ",".join(str(400 + i) for i in range(100))]
INTS = ["0", "1", "2", "-1", "3", "100000", "1e3", "abc", "", "nan", "99999999999999999999"]
TIMES = ["2024-06-21T12:00", "2003-10-17T19:30:30", "2023-02-30T12:00", "0001-01-01T00:00",
         "9999-12-31T23:59", "garbage", "", "2024-13-01T00:00", "2024-06-21T25:00",
         "2024-06-21T12:00+05:00", "-2000-01-01T00:00"]
ZONES = ["UTC", "+05:30", "-7", "Europe/Berlin", "Mars/Olympus", "+99:00", "", "nan", "../x"]
SITES = ["Curiosity", "Brocken", "Atlantis", "", "Perseverance", "Golden (NREL SRRL)", "x" * 300]
LTST = ["12:00", "17:30", "24:00", "25:00", "-1:00", "abc", "", "12:61", "12"]


class Timeout(Exception):
    pass


@contextlib.contextmanager
def time_limit(seconds: float):
    if not hasattr(signal, "setitimer"):  # Windows: no alarm; the subprocess cases still time out
        yield
        return

    def handler(signum, frame):
        raise Timeout(f"case ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


_NAN = re.compile(r"(?<![A-Za-z])(nan|inf|infinity)(?![A-Za-z])", re.IGNORECASE)


def _reject_constant(name):
    raise ValueError(f"non-finite JSON constant {name}")


def check_case(argv, limit=60.0):
    """Run one in-process case and check the contract; returns the exit status."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            with time_limit(limit):
                status = cli.main(argv)
        except Timeout:
            raise AssertionError(f"hang: {argv}")
        except SystemExit as exc:  # pragma: no cover - main() returns, never exits
            raise AssertionError(f"SystemExit {exc.code} escaped main(): {argv}")
        except BaseException as exc:
            raise AssertionError(f"{type(exc).__name__} escaped main() for {argv}: {exc}")
    stdout, stderr = out.getvalue(), err.getvalue()
    # the bake's progress lines and notes end in \r or are notes: the error is the last line
    lines = [ln for ln in stderr.replace("\r", "\n").splitlines()
             if ln.strip() and not ln.startswith("note: ")
             and not re.match(r"^\S+\s+\d+\.\d %$", ln.strip())]
    assert "Traceback" not in stderr, (argv, stderr)
    if status == 0:
        assert lines == [], (argv, stderr)
        if "--json" in argv:
            json.loads(stdout, parse_constant=_reject_constant)
        assert not _NAN.search(stdout.replace("Infinity", "inf")), (argv, stdout[:500])
    else:
        assert status == 2, (argv, status, stderr)
        assert len(lines) == 1 and lines[0].startswith("error: "), (argv, stderr)
    return status


def _pick(rng, pool, p_omit=0.3):
    return None if rng.random() < p_omit else rng.choice(pool)


def _args(pairs):
    argv = []
    for opt, value in pairs:
        if value is None:
            continue
        if value is True:
            argv.append(opt)
        else:
            argv.append(f"{opt}={value}")  # "=": values that start with '-' stay values
    return argv


# --- the preset-key fuzz ---------------------------------------------------------------------

def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(data: dict) -> str:
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and k != "constituents"]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    for c in data.get("constituents", []) if isinstance(data.get("constituents"), list) else []:
        lines.append("\n[[constituents]]")
        if isinstance(c, dict):
            lines += [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in c.items()]
    if "constituents" in data and not isinstance(data["constituents"], list):
        lines.insert(0, f"constituents = {_toml_value(data['constituents'])}")
    return "\n".join(lines) + "\n"


PRESET_VALUES = [0, -1, 1, 0.5, 1e-300, 1e300, -1e300, float("nan"), float("inf"), 42,
                 10 ** 30, True, "string", "", "../../../victim", [1, 2], [], {"a": 1}, {},
                 [1.0, "x"], "8000"]


def _paths(node, prefix=()):
    """Every key path of a parsed preset (tables, arrays of tables, leaves)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _set(data, path, value):
    node = data
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()


def preset_cases(rng, tmp_path, n):
    tmp_path.mkdir(parents=True, exist_ok=True)
    bases = {name: tomllib.loads((ROOT / "presets" / f"{name}.toml").read_text())
             for name in ("earth-rayleigh", "earth-clear", "mars-dust", "earth-fog")}
    for i in range(n):
        name = rng.choice(list(bases))
        data = copy.deepcopy(bases[name])
        paths = list(_paths(data))
        for _ in range(rng.choice((1, 1, 2))):
            path = rng.choice(paths)
            value = _DELETE if rng.random() < 0.1 else copy.deepcopy(rng.choice(PRESET_VALUES))
            try:
                _set(data, path, value)
            except (KeyError, IndexError, TypeError):
                pass
            paths = list(_paths(data))
        file = tmp_path / f"fuzz-{i}.toml"
        try:
            file.write_text(to_toml(data))
        except TypeError:
            continue
        yield file


def test_fuzz_cli_and_presets(tmp_path, monkeypatch):
    rng = random.Random(SEED)
    monkeypatch.setenv("MIE_SKY_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    user = tmp_path / "mine"
    user.mkdir()
    (user / "keep.txt").write_text("keep")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    folder_preset = tmp_path / "folder.toml"
    folder_preset.mkdir()
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    haze = tmp_path / "haze.json"
    haze.write_text(json.dumps({"sizeModes": [{"type": "logNormal", "mean": -16.316,
                                               "sigma": 0.6, "relativeNumberDensity": 1}],
                                "ior": [[0, [1.4, 0.015]]]}))
    density = tmp_path / "den.json"
    density.write_text(json.dumps({"densityModes": [
        {"type": "exponential", "scaleHeight": 1200, "relativeNumberDensity": 1}]}))
    arr = tmp_path / "arr.json"
    arr.write_text("[1, 2]")
    bad_json = tmp_path / "bad.json"
    bad_json.write_bytes(b"\xff\xfe\x00garbage")
    presets = ["earth-rayleigh", "nope", str(binary), str(folder_preset), str(a_file), "",
               "../../etc/passwd", str(tmp_path / "missing.toml")]
    outputs = [lambda i: str(tmp_path / "out" / f"b{i}"), lambda i: str(user),
               lambda i: str(a_file), lambda i: str(a_file / "sub"), lambda i: ".",
               lambda i: "/proc/mie-sky-test", lambda i: ""]
    counts = {}
    t_start = time.perf_counter()

    ok = {}

    def run(kind, argv, limit=60.0):
        counts[kind] = counts.get(kind, 0) + 1
        status = check_case(argv, limit)
        ok[kind] = ok.get(kind, 0) + (status == 0)
        return status

    # Each case starts from a valid command and replaces 0 to 3 of its options (any option
    # of the command, also ones the base leaves out) by a random or boundary value, or
    # drops them: so both the exit-0 path (finite output) and every error path are hit.
    def case(kind, base: dict, pools: dict, flags=(), limit=60.0, extra=()):
        opts = dict(base)
        for opt in rng.sample(sorted(pools), k=min(len(pools), rng.choice((0, 1, 1, 2, 2, 3)))):
            opts[opt] = None if rng.random() < 0.15 else rng.choice(pools[opt])
        argv = [kind] + _args(list(opts.items()))
        argv += [f for f in flags if rng.random() < 0.5] + list(extra)
        return run(kind, argv, limit)

    # --- mie
    m_pool = ["1.33", "1.5+0.1j", "1.5+j", "2+1e-8j", "1e10+1e10j", "0", "-1", "nan",
              "inf+0j", "1.5-0.1j", "abc", "", "1.33+1e-8i", "+1.5", "1e3+1e3j", "1.5+nanj"]
    x_pool = ["1", "1e-300", "1e-30", "100", "1e5", "1e6", "0", "-1", "nan", "inf", "abc",
              "3000"]
    angle_pool = ["0,90,180", "0", "180", "-1", "181", "nan", "", ",", "abc", "0,1e-300",
                  ",".join(["1"] * 20000), "90"]
    for _ in range(300):
        case("mie", {"--m": "1.33+1e-8j", "--x": "10", "--angles": "0,90,180"},
             {"--m": m_pool, "--x": x_pool, "--angles": angle_pool}, ["--json"])

    # --- sun (Earth and Mars bases)
    sun_pools = {"--body": ["earth", "mars", "venus", ""], "--utc": TIMES, "--time": TIMES,
                 "--tz": ZONES, "--lat": NUMBERS, "--lon": NUMBERS, "--elevation": NUMBERS,
                 "--site": SITES, "--sol": INTS, "--ltst": LTST, "--mission": SITES,
                 "--pressure": NUMBERS, "--temperature": NUMBERS, "--delta-t": NUMBERS}
    for i in range(400):
        base = ({"--body": "earth", "--utc": "2024-06-21T12:00", "--lat": "40", "--lon": "-105"}
                if i % 2 else {"--site": "Curiosity", "--sol": "100", "--ltst": "12:00"})
        case("sun", base, sun_pools, ["--json"])

    # --- bake (valid bakes are cheap: preview, one or three wavelengths, stages cached)
    for i in range(80):
        case("bake", {"--preset": "earth-rayleigh", "--tier": "preview", "--wavelengths": "550",
                      "--orders": "1", "--output": str(tmp_path / "out" / f"b{i}")},
             {"--preset": presets, "--tier": ["preview", "bogus", ""],
              "--wavelengths": WAVELENGTHS, "--multiple-scattering": ["bruneton", "hillaire", "x"],
              "--orders": ["0", "1", "2", "-1", "abc", "100000", "1e3"],
              "--output": [f(i) for f in outputs]}, ["--json"], 120.0, ["-q"])

    # --- sky (one cached preview bake at one wavelength serves the valid ones)
    for _ in range(100):
        case("sky", {"--preset": "earth-rayleigh", "--tier": "preview", "--orders": "1",
                     "--wavelengths": "550", "--cache": str(tmp_path / "sky-cache"),
                     "--altitude": "0", "--sun-zenith": "30", "--view-zenith": "10",
                     "--azimuth": "0"},
             {"--altitude": LISTS + ["1e9", "1e10", "-1"], "--sun-zenith": LISTS,
              "--view-zenith": LISTS, "--azimuth": LISTS + ["-360", "720"],
              "--preset": presets, "--cache": [str(a_file), str(a_file / "x")],
              "--wavelengths": ["550", "abc", "550,550"], "--orders": ["1", "0", "x"]},
             ["--json"], 120.0)

    # --- cosmoscout-tables (small radius counts and one wavelength)
    (tmp_path / "cs").mkdir()
    settings_pool = [str(haze), str(arr), str(bad_json), str(tmp_path), str(tmp_path / "no.json")]
    for i in range(80):
        case("cosmoscout-tables",
             {"--mie-settings": str(haze), "--radius-samples": "8", "--lambdas": "550e-9",
              "--theta-samples": "19", "--output": str(tmp_path / "cs" / f"t{i}")},
             {"--mie-settings": settings_pool, "--density-settings": [str(density)] + settings_pool,
              "--number-density": NUMBERS, "--theta-samples": ["2", "91", "0", "-1", "1000000", "abc"],
              "--radius-samples": ["8", "16", "0", "-5", "abc", "1000000"],
              "--tolerance": NUMBERS, "--phase-tolerance": NUMBERS,
              "--lambdas": ["550e-9", "440e-9,550e-9", "0", "nan", "abc", "1"],
              "--phase-flattening": NUMBERS, "--altitude-samples": INTS + ["16"],
              "--min-altitude": NUMBERS, "--max-altitude": NUMBERS,
              "--output": [str(tmp_path / f"t{i}"), str(a_file / "t"), str(tmp_path),
                           "/proc/x/t", ""]}, (), 120.0)

    # --- argparse: unknown options, missing values, no subcommand
    for argv in (["--bogus"], ["mie"], ["mie", "--m"], ["bake", "--tier"], ["nope"],
                 ["sky", "--altitude=0"], ["sun", "--lat"], ["bake", "--orders=x"],
                 ["cosmoscout-tables", "--number-density=abc"]):
        run("argparse", argv)

    # --- preset keys: every key of four presets set to random and boundary values
    real_bakes = 0
    for file in preset_cases(rng, tmp_path / "presets", 400):
        from mie_core.atmosphere.spec import load_preset
        from mie_core.errors import MieSkyError

        try:
            load_preset(file)
            loads = True
        except MieSkyError:
            loads = False
        except Exception as exc:  # the loader must only ever raise MieSkyError
            raise AssertionError(f"{type(exc).__name__} from load_preset({file}): {exc}\n"
                                 f"{file.read_text()}")
        if loads and real_bakes >= 10:
            counts["preset (loads, not baked)"] = counts.get("preset (loads, not baked)", 0) + 1
            continue
        real_bakes += loads
        run("preset", ["bake", f"--preset={file}", "--tier=preview", "--wavelengths=550",
                       "--orders=1", "-q", "--json", f"--output={tmp_path / 'pb' / file.stem}"], 120.0)

    # nothing of the user's was touched
    assert (user / "keep.txt").read_text() == "keep" and sorted(os.listdir(user)) == ["keep.txt"]
    assert a_file.read_text() == "x"
    total = sum(counts.values())
    elapsed = time.perf_counter() - t_start
    print(f"fuzz: {total} cases in {elapsed:.1f} s: {counts}; exit 0: {ok}")
    assert total >= CASES


#: Cases the in-process fuzz runs (at least; the preset generator may skip a few).
CASES = 1350


@pytest.mark.parametrize("argv, limit", [
    (["-m", "mie_core", "mie", "--m", "1e10+1e10j", "--x", "1000"], 60),
    (["-m", "mie_core", "mie", "--m", "1.5", "--x", "1e-300", "--json"], 60),
    (["-m", "mie_core", "bake", "--bogus"], 60),
    (["-m", "mie_core", "sky", "--altitude", "0"], 60),
    (["-m", "mie_core", "bake", "--tier", "preview", "-o", "."], 60),
    (["-m", "blender_addon", "render", "--exposure", "nan"], 60),
    (["-m", "blender_addon", "render", "--below-horizon", "1000"], 60),
])
def test_fuzz_subprocess_cases(tmp_path, argv, limit):
    (tmp_path / "keep.txt").write_text("keep")
    out = subprocess.run([sys.executable, *argv], cwd=tmp_path, capture_output=True, text=True,
                         timeout=limit, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), out.stderr
    assert (tmp_path / "keep.txt").read_text() == "keep"
