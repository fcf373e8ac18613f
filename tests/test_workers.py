"""The bake's worker threads (mie_core.atmosphere.workers): every chunk computed once, the
same tables on 1 or 2 threads, a cancel that stops the work, a clear error for a bad
MIE_SKY_THREADS, the bake's allocator thresholds set and restored."""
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


class _FakeLibc:
    """Records the allocator calls bake_heap makes (glibc's mallopt and malloc_trim)."""

    def __init__(self):
        self.calls = []

    def mallopt(self, param, value):
        self.calls.append(("mallopt", param, value.value))
        return 1

    def malloc_trim(self, pad):
        self.calls.append(("malloc_trim", pad.value))
        return 1


def test_bake_heap_raises_the_thresholds_once_and_restores_them_after_an_error(monkeypatch):
    """Nested bakes raise glibc's thresholds once; leaving the outer one — even by an
    exception, a cancelled bake — sets them back and trims the heap, so the host process
    (Blender) neither keeps the bake's memory nor the bake's allocator settings."""
    from mie_core.atmosphere import workers
    libc = _FakeLibc()
    monkeypatch.setattr(workers, "_glibc", lambda: libc)
    with pytest.raises(RuntimeError):
        with workers.bake_heap():
            with workers.bake_heap():
                pass
            assert libc.calls == [("mallopt", -3, workers.BAKE_MMAP_THRESHOLD),
                                  ("mallopt", -1, workers.BAKE_TRIM_THRESHOLD)]
            raise RuntimeError("cancelled")
    assert libc.calls[2:] == [("mallopt", -3, workers.AFTER_MMAP_THRESHOLD),
                              ("mallopt", -1, workers.AFTER_TRIM_THRESHOLD),
                              ("malloc_trim", 0)]
    assert workers._heap_users == 0


def test_bake_heap_is_a_no_op_without_glibc(monkeypatch):
    from mie_core.atmosphere import workers
    monkeypatch.setattr(workers, "_glibc", lambda: None)
    with workers.bake_heap():
        assert workers._heap_users == 0


def test_blas_runs_one_thread_under_the_workers_and_gets_its_count_back(monkeypatch):
    # The OpenBLAS numpy's wheel loads (Linux): one thread per caller while the bake's
    # workers run (their BLAS threads spun: 8 s of system time in a 21 s bake), its own
    # count again after, also after a chunk's error.
    from mie_core.atmosphere import workers
    controls = workers._openblas_controls()
    if not controls:
        pytest.skip("no OpenBLAS found in this process (not Linux, or another BLAS)")
    before = [get() for _, get in controls]
    for setter, _ in controls:
        setter(2)
    monkeypatch.setenv("MIE_SKY_THREADS", "2")
    seen, lock = [], threading.Lock()

    def work(c):
        with lock:
            seen.append([get() for _, get in controls])
        if c == 3:
            raise ValueError("chunk 3")

    try:
        with pytest.raises(ValueError, match="chunk 3"):
            run_chunks(work, range(6))
        assert seen and all(counts == [1] * len(controls) for counts in seen)
        assert [get() for _, get in controls] == [2] * len(controls)
        with workers.blas_single_threaded():                 # nested: restored by the outer
            with workers.blas_single_threaded():
                pass
            assert [get() for _, get in controls] == [1] * len(controls)
        assert [get() for _, get in controls] == [2] * len(controls)
    finally:
        for (setter, _), count in zip(controls, before):
            setter(count)
