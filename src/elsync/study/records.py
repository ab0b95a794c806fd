"""A study's run records: ``runs/<case>/<scheme>/seed-<k>/`` with ``result.nc`` and
``metrics.json``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from elsync.analysis.metrics import coordination_metrics, run_metrics
from elsync.sim.run import run, save


def run_dir(out: Path, scenario: str, scheme: str, seed: int) -> Path:
    return out / "runs" / scenario.split("/", 1)[1] / scheme / f"seed-{seed}"


def record_run(out: Path, sc, scheme: str, seed: int, pool, writes: list,
               extra: Callable | None = None) -> tuple:  # fmt: skip
    """One run and its files: ``result.nc`` (written by ``pool``, its future put in ``writes``)
    and ``metrics.json`` (with ``extra(ds)`` added). Returns the dataset and the metrics."""
    ds = run(sc, scheme=scheme, seed=seed)
    d = run_dir(out, sc.name, scheme, seed)
    d.mkdir(parents=True, exist_ok=True)
    writes.append(pool.submit(save, ds, d / "result.nc"))
    m = coordination_metrics(ds, sc, scheme, seed) | (extra(ds) if extra else {})
    (d / "metrics.json").write_text(json.dumps(m, indent=2))
    return ds, m


def record_metrics(out: Path, sc, scheme: str, seed: int) -> dict:
    """One run, metrics only (no signals kept): its ``metrics.json``. Returns the metrics."""
    m = run_metrics(sc, scheme=scheme, seed=seed)
    d = run_dir(out, sc.name, scheme, seed)
    d.mkdir(parents=True, exist_ok=True)
    (d / "metrics.json").write_text(json.dumps(m, indent=2))
    return m
