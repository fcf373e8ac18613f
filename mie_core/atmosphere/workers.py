"""The bake's worker threads: chunks of a table computed side by side.

numpy releases the interpreter lock inside its array loops (ufuncs, ``take``, ``einsum``,
BLAS), so the chunks of a table — disjoint slices of one output array — can be computed
on every core by plain threads, without copying the inputs into processes. The number of
threads is :func:`thread_count`; each holds one chunk's temporaries (tens of MB), so it is
capped. :func:`bake_heap` keeps those temporaries' memory mapped between chunks, and
:func:`blas_single_threaded` keeps BLAS from starting threads of its own under them.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

from mie_core.errors import MieSkyError

#: Upper bound on the default thread count: each thread holds one chunk's temporaries.
MAX_DEFAULT_THREADS = 4


def thread_count() -> int:
    """Threads a bake uses: ``$MIE_SKY_THREADS`` if set, else the cores, at most 4.

    Returns
    -------
    int
        At least 1.

    Raises
    ------
    MieSkyError
        ``MIE_SKY_THREADS`` is not a whole number from 1 to 256.
    """
    value = os.environ.get("MIE_SKY_THREADS", "").strip()
    if value:
        if not value.isdigit() or not 1 <= int(value) <= 256:
            raise MieSkyError(f"MIE_SKY_THREADS = {value!r}: a whole number from 1 to 256")
        return int(value)
    return max(1, min(os.cpu_count() or 1, MAX_DEFAULT_THREADS))


def run_chunks(work, chunks, progress=None) -> None:
    """Call ``work(chunk)`` for every chunk, on :func:`thread_count` threads.

    ``work`` writes its results into its own slice of an output array and returns nothing.
    ``progress(fraction)`` is called from the calling thread after each chunk; if it raises
    (a cancelled bake), the chunks not started are dropped, the running ones finish, and
    the exception propagates; so does the first exception of a chunk.

    Parameters
    ----------
    work : callable(chunk)
        Computes one chunk.
    chunks : sequence
        The chunks, in any order.
    progress : callable(fraction), optional
        Progress callback, fraction in (0, 1].
    """
    chunks = list(chunks)
    n = thread_count()
    if n <= 1 or len(chunks) <= 1:
        for i, chunk in enumerate(chunks):
            work(chunk)
            if progress is not None:
                progress((i + 1) / len(chunks))
        return
    with blas_single_threaded(), ThreadPoolExecutor(n, thread_name_prefix="mie-sky-bake") as pool:
        pending = {pool.submit(work, chunk) for chunk in chunks}
        done_count = 0
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    future.result()
                    done_count += 1
                if progress is not None:
                    progress(done_count / len(chunks))
        finally:
            for future in pending:
                future.cancel()


# --- BLAS under the worker threads -------------------------------------------------------

_blas_lock = threading.Lock()
_blas_users = 0
_blas_saved: list = []
#: The thread-count setters and getters OpenBLAS exports, by the symbol suffix of its
#: build: numpy's wheels ship a 64-bit-integer OpenBLAS whose symbols end in ``64_``.
_OPENBLAS_SYMBOLS = (("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
                     ("openblas_set_num_threads", "openblas_get_num_threads"),
                     ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"))


@functools.lru_cache(maxsize=1)
def _openblas_controls() -> tuple:
    """(set, get) of each OpenBLAS the process has loaded (Linux: found in
    ``/proc/self/maps``; elsewhere none). Looked up once: numpy, and with it its OpenBLAS,
    is loaded before any bake, and every ``run_chunks`` asks."""
    if not sys.platform.startswith("linux"):
        return ()
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            fields = [line.split(None, 5) for line in maps if "openblas" in line.lower()]
    except OSError:
        return ()
    paths = sorted({f[5].strip() for f in fields if len(f) == 6})
    controls = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)     # already loaded: the same library, no second copy
        except OSError:
            continue
        for set_name, get_name in _OPENBLAS_SYMBOLS:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes, setter.restype = [ctypes.c_int], None
                getter.argtypes, getter.restype = [], ctypes.c_int
                controls.append((setter, getter))
                break
    return tuple(controls)


@contextlib.contextmanager
def blas_single_threaded():
    """One BLAS thread per calling thread while the bake's worker threads run (OpenBLAS on
    Linux; elsewhere nothing).

    The chunks call BLAS (the J products, the single scattering's sums along the rays)
    from every worker thread at once, and OpenBLAS would start its own threads for each
    call — one per core again — which then wait for work by spinning: on this project's
    2-core machine 8.3 s of a 21 s production bake (`earth-haze`) was system time, 2.0 s
    with one BLAS thread, and the bake took 2 s less. The count is set back when the last
    of nested or concurrent uses leaves, so the single-threaded parts of a bake (and the
    host, Blender) keep BLAS's own threads.
    """
    global _blas_users, _blas_saved
    with _blas_lock:
        _blas_users += 1
        if _blas_users == 1:
            _blas_saved = [(setter, getter()) for setter, getter in _openblas_controls()]
            for setter, _ in _blas_saved:
                setter(1)
    try:
        yield
    finally:
        with _blas_lock:
            _blas_users -= 1
            if _blas_users == 0:
                for setter, count in _blas_saved:
                    setter(max(1, int(count)))
                _blas_saved = []


# --- the heap of the chunks' temporaries ---------------------------------------------------

# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: After a bake: the mmap threshold glibc's own dynamic adjustment rises to at most
#: (DEFAULT_MMAP_THRESHOLD_MAX on 64-bit) and the trim threshold it pairs with it (twice
#: that) [bytes]. Setting either turns that adjustment off, so these stand in for it.
AFTER_MMAP_THRESHOLD = 32 << 20
AFTER_TRIM_THRESHOLD = 64 << 20
#: During a bake: arrays below this come from the heap, not from mmap [bytes].
BAKE_MMAP_THRESHOLD = 1 << 30
#: During a bake: free memory at the heap's top above this goes back to the system [bytes]
#: (mallopt takes a C int: at most 2 GiB − 1).
BAKE_TRIM_THRESHOLD = (1 << 31) - 1
_heap_lock = threading.Lock()
_heap_users = 0


def _glibc():
    """The process's C library if it is glibc (has mallopt and malloc_trim), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None
    except OSError:
        return None


@contextlib.contextmanager
def bake_heap():
    """Keep the memory of freed temporaries in the process while a bake runs (glibc only).

    Every chunk of a 4D stage allocates and frees tens of arrays of 1–30 MB. glibc serves
    such arrays by mmap and gives them back at free, or trims its heap when the top is
    free, so the next chunk's arrays start on fresh pages, each zero-filled by the kernel
    at its first touch: measured on this project's 2-core machine, page faults took half
    the single scattering's time (earth-haze, 2.2 s → 1.1 s per 2 r texels). Raising the
    mmap and trim thresholds (``mallopt``, Linux's malloc(3)) lets the chunks reuse the
    same pages. On leaving the last of nested uses the thresholds drop to what glibc's own
    dynamic adjustment reaches (:data:`AFTER_MMAP_THRESHOLD`, :data:`AFTER_TRIM_THRESHOLD`:
    setting them turned it off) and ``malloc_trim(0)`` returns the free memory, so the
    host — Blender — does not keep the bake's peak. Elsewhere (macOS, Windows, musl) it
    does nothing.
    """
    global _heap_users
    libc = _glibc()
    if libc is None:
        yield
        return
    with _heap_lock:
        _heap_users += 1
        if _heap_users == 1:
            libc.mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(BAKE_MMAP_THRESHOLD))
            libc.mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(BAKE_TRIM_THRESHOLD))
    try:
        yield
    finally:
        with _heap_lock:
            _heap_users -= 1
            if _heap_users == 0:
                libc.mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(AFTER_MMAP_THRESHOLD))
                libc.mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(AFTER_TRIM_THRESHOLD))
                libc.malloc_trim(ctypes.c_size_t(0))
