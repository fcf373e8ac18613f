"""The truth's values kept on disk: one JSON file per computation, named by a hash of what
determines it (``benchmarks/truth-cache``, committed, so that a fresh checkout re-measures
without recomputing the truth). Used by ``benchmarks/bench_truth.py`` (the Monte Carlo) and
:func:`tests.truth.order2_quadrature.order2_cached`.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

#: The committed cache of the repository.
CACHE_DIR = Path(__file__).resolve().parents[2] / "benchmarks" / "truth-cache"


def cache_path(cache_dir: Path, payload: dict, prefix: str = "") -> Path:
    """The file of the computation that ``payload`` (JSON-able) determines: 24 hex digits of
    the SHA-256 of its sorted JSON, after ``prefix``."""
    key = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]
    return Path(cache_dir) / f"{prefix}{key}.json"


def write_record(path: Path, record: dict) -> None:
    """``record`` as JSON at ``path``, atomically (a temporary file renamed into place), so a
    killed run never leaves a half-written entry."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(record))
    os.replace(tmp, path)
