"""The bake's worker threads: chunks of a table computed side by side.

numpy releases the interpreter lock inside its array loops (ufuncs, ``take``, ``einsum``,
BLAS), so the chunks of a table — disjoint slices of one output array — can be computed
on every core by plain threads, without copying the inputs into processes. The number of
threads is :func:`thread_count`; each holds one chunk's temporaries (tens of MB), so it is
capped.
"""
from __future__ import annotations

import os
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
    with ThreadPoolExecutor(n, thread_name_prefix="mie-sky-bake") as pool:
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
