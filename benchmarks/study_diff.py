"""Two ``elsync paper`` folders compared file by file: what "every number the same to the last bit"
is checked with when the code under a study changes.

    git worktree add /tmp/base <commit>
    ELSYNC_CACHE_DIR=/tmp/c1 PYTHONPATH=/tmp/base/src .venv/bin/elsync paper --out /tmp/a
    ELSYNC_CACHE_DIR=/tmp/c2 .venv/bin/elsync paper --out /tmp/b
    .venv/bin/python benchmarks/study_diff.py /tmp/a /tmp/b

- every JSON record (run metrics, failures, matches, findings) as parsed JSON, less what names
  the code, the process or the clock rather than the result (run and content keys, the package
  digest, the worker's pid, timings);
- every ``result.nc``: its variables and coordinates by their bytes, and ``identical()`` less the
  global attributes (they hold the elsync version and the resolved scenario's text);
- ``summary.csv``, every PNG, and every SVG (the same bytes from 549b0c6 on: earlier ones carry
  a date and random ids, so they differ between any two runs) byte for byte.

Exits 1 where anything differs or is missing, naming the first ten of each kind.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

VOLATILE = {"content", "run_key", "worker_pid", "seconds", "package", "elapsed", "time_s", "judge_s", "started",
            "finished"}  # fmt: skip


def _clean(value):
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items() if k not in VOLATILE and not k.endswith("_s")}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _same_netcdf(a: Path, b: Path) -> bool:
    with xr.open_dataset(a) as x, xr.open_dataset(b) as y:
        x.attrs, y.attrs = {}, {}
        names = [*x.data_vars, *x.coords]
        return x.identical(y) and all(np.ascontiguousarray(x[k].values).tobytes()
                                      == np.ascontiguousarray(y[k].values).tobytes() for k in names)  # fmt: skip


def compare(a: Path, b: Path) -> tuple[dict[str, int], dict[str, list[str]]]:
    """Files compared and files that differ, by kind."""
    counts: dict[str, int] = {}
    differ: dict[str, list[str]] = {}
    for p in sorted(a.rglob("*")):
        kind = {".json": "json", ".nc": "netcdf", ".png": "png", ".svg": "svg"}.get(p.suffix)
        if kind is None and p.name == "summary.csv":
            kind = "csv"
        if p.is_dir() or kind is None:
            continue
        q = b / p.relative_to(a)
        counts[kind] = counts.get(kind, 0) + 1
        if not q.is_file():
            differ.setdefault("missing", []).append(str(q))
        elif kind == "json":
            if _clean(json.loads(p.read_text())) != _clean(json.loads(q.read_text())):
                differ.setdefault(kind, []).append(str(p.relative_to(a)))
        elif kind == "netcdf":
            if not _same_netcdf(p, q):
                differ.setdefault(kind, []).append(str(p.relative_to(a)))
        elif p.read_bytes() != q.read_bytes():
            differ.setdefault(kind, []).append(str(p.relative_to(a)))
    return counts, differ


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    args = ap.parse_args()
    counts, differ = compare(args.a, args.b)
    print("compared:", ", ".join(f"{n} {kind}" for kind, n in counts.items()))
    for kind, paths in differ.items():
        print(f"{kind}: {len(paths)} differ, first {', '.join(paths[:10])}")
    if not differ:
        print("every file the same")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
