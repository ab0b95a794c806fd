"""A study's run records: ``runs/<case>/<scheme>/seed-<k>/`` with ``result.nc`` and
``metrics.json``. A study resumes: a run whose record on disk was made from the same scenario,
scheme, seed and elsync is read back instead of run again (``REUSED`` counts them). A run that
fails (it diverges, or is refused) is recorded as ``failed.json`` with its reason (``FAILED``);
the study goes on without it, and a rerun does not retry it unless asked."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import xarray as xr

from elsync._files import read_record, write_json
from elsync._version import __version__
from elsync.analysis.metrics import run_metrics_many, run_with_metrics
from elsync.errors import ElsyncError
from elsync.sim.compile import package_digest
from elsync.sim.resolve import resolve
from elsync.sim.run import save

REUSED: list[Path] = []  # the run folders the study read back, this process
FAILED: list[tuple[Path, str]] = []  # the run folders that failed, with the reason
RETRY_FAILED = {"on": False}


def _failure(d: Path, key: str) -> str | None:
    """The reason of a failure recorded from ``key`` (None: none, or retrying failures)."""
    f = read_record(d / "failed.json")
    return f.get("reason") if f is not None and f.get("run_key") == key and not RETRY_FAILED["on"] else None


def _fail(d: Path, key: str, exc: Exception) -> None:
    reason = f"{type(exc).__name__}: {exc}"
    write_json(d / "failed.json", {"run_key": key, "reason": reason})
    FAILED.append((d, reason))


def run_dir(out: Path, scenario: str, scheme: str, seed: int) -> Path:
    return out / "runs" / scenario.split("/", 1)[1] / scheme / f"seed-{seed}"


def run_key(sc, scheme: str, seed: int) -> str:
    """What a record was made from: the resolved scenario, the scheme, the seed, and the code: the
    loop's structure (with the fingerprints of schemes and plants of the user's own) and elsync's
    source."""
    structure = resolve(sc, scheme).key
    text = f"{sc.to_toml()}|{scheme}|{seed}|{__version__}|{package_digest()}|{structure}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _done(d: Path, key: str, signals: bool) -> dict | None:
    """The metrics of a finished record made from ``key`` (and its ``result.nc``, with ``signals``)."""
    m = read_record(d / "metrics.json")
    if m is None or m.get("run_key") != key or (signals and not (d / "result.nc").is_file()):
        return None
    return m


def record_run(out: Path, sc, scheme: str, seed: int, pool, writes: list,
               extra: Callable | None = None) -> tuple:  # fmt: skip
    """One run and its files: ``result.nc`` (written by ``pool``, its future put in ``writes``)
    and ``metrics.json`` (with ``extra(ds)`` added, written after the signals so that a record
    means a complete run). Returns the dataset and the metrics."""
    d, key = run_dir(out, sc.name, scheme, seed), run_key(sc, scheme, seed)
    m = _done(d, key, signals=True)
    if m is not None:
        try:
            ds = xr.load_dataset(d / "result.nc", engine="netcdf4")
            REUSED.append(d)
            return ds, m
        except (OSError, ValueError):
            pass  # a damaged file: run again
    if (reason := _failure(d, key)) is not None:
        FAILED.append((d, reason))
        return None, None
    d.mkdir(parents=True, exist_ok=True)
    try:
        ds, m = run_with_metrics(sc, scheme, seed)
    except ElsyncError as exc:
        _fail(d, key, exc)
        return None, None
    (d / "failed.json").unlink(missing_ok=True)
    m |= (extra(ds) if extra else {}) | {"run_key": key}
    writes.append(pool.submit(_save_then_record, ds, d, m))
    return ds, m


def _save_then_record(ds, d: Path, m: dict) -> None:
    save(ds, d / "result.nc")
    write_json(d / "metrics.json", m)


def record_metrics(out: Path, sc, scheme: str, seed: int, whole: bool = False) -> dict:
    """One run, metrics only (no signals kept): its ``metrics.json``. Returns the metrics.
    ``whole``: run in the whole run's loop (:func:`~elsync.analysis.metrics.run_metrics_many`)."""
    d, key = run_dir(out, sc.name, scheme, seed), run_key(sc, scheme, seed)
    m = _done(d, key, signals=False)
    if m is not None:
        REUSED.append(d)
        return m
    if (reason := _failure(d, key)) is not None:
        FAILED.append((d, reason))
        return None
    d.mkdir(parents=True, exist_ok=True)
    try:
        (m,) = run_metrics_many([(sc, scheme, seed)], lanes=1, whole=whole)
        if isinstance(m, Exception):
            raise m
        m |= {"run_key": key}
    except ElsyncError as exc:
        _fail(d, key, exc)
        return None
    (d / "failed.json").unlink(missing_ok=True)
    write_json(d / "metrics.json", m)
    return m
