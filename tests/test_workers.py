"""The bake's worker threads (mie_core.atmosphere.workers): every chunk computed once, the
same tables on 1 or 2 threads, a cancel that stops the work, a clear error for a bad
MIE_SKY_THREADS."""
import threading
import time

import numpy as np
import pytest

from mie_core.atmosphere import precompute
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import load_preset
from mie_core.atmosphere.workers import run_chunks, thread_count
from mie_core.errors import MieSkyError


@pytest.mark.parametrize("threads", ["1", "2", "3"])
def test_every_chunk_once_and_progress_to_one(monkeypatch, threads):
    monkeypatch.setenv("MIE_SKY_THREADS", threads)
    seen, fractions, lock = [], [], threading.Lock()

    def work(c):
        with lock:
            seen.append(c)

    run_chunks(work, range(17), fractions.append)
    assert sorted(seen) == list(range(17))
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


@pytest.mark.parametrize("threads", ["1", "2"])
def test_cancel_from_progress_stops_the_remaining_chunks(monkeypatch, threads):
    monkeypatch.setenv("MIE_SKY_THREADS", threads)
    started = []

    class Cancelled(Exception):
        pass

    def progress(fraction):
        raise Cancelled

    def work(c):
        started.append(c)
        time.sleep(0.01)

    with pytest.raises(Cancelled):
        run_chunks(work, range(200), progress)
    assert len(started) < 200


def test_a_chunks_error_propagates(monkeypatch):
    monkeypatch.setenv("MIE_SKY_THREADS", "2")

    def work(c):
        if c == 5:
            raise ValueError("chunk 5")

    with pytest.raises(ValueError, match="chunk 5"):
        run_chunks(work, range(10))


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5", "999"])
def test_bad_thread_count_is_named(monkeypatch, value):
    monkeypatch.setenv("MIE_SKY_THREADS", value)
    with pytest.raises(MieSkyError, match="MIE_SKY_THREADS"):
        thread_count()


def test_default_thread_count_is_bounded(monkeypatch):
    monkeypatch.delenv("MIE_SKY_THREADS", raising=False)
    assert 1 <= thread_count() <= 4


def test_single_scattering_is_the_same_on_one_and_two_threads(monkeypatch):
    settings = resolve_settings("preview")
    atm = precompute.build_optics(load_preset("mars-dust"), settings)
    ol = precompute.compute_optical_length_table(atm, settings.transmittance_steps)
    results = []
    for threads in ("1", "2"):
        monkeypatch.setenv("MIE_SKY_THREADS", threads)
        mol, parts = precompute.compute_single_scattering(atm, ol, settings.single_scattering_steps)
        results.append([mol] + parts)
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)
