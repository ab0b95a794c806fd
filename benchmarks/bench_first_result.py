"""Time to a first result: ``import elsync`` and a first ``elsync run paper/nominal``, each a
fresh process, side by side with ``python -c "import numpy"`` (the floor of any Python tool
that computes), medians.

    .venv/bin/python benchmarks/bench_first_result.py [--repeats 5]

- ``import elsync``: the package itself (heavy modules load where they are used);
- ``elsync run paper/nominal``, end to end (its result.nc, metrics.json and three figures, PNG
  and SVG), with an empty compile cache (a new ``ELSYNC_CACHE_DIR`` each time: the closed loop
  built and compiled) and with the cache warm; and when its result was on the screen (the
  metrics table, result.nc and metrics.json written, the figures still being drawn).

The variants are interleaved in each repeat (the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ELSYNC = str(Path(sys.executable).with_name("elsync"))


def timed(cmd: list[str], env: dict | None = None, shown: list[float] | None = None) -> float:
    """The wall time of ``cmd`` to its exit; with ``shown``, the time its result was on the
    screen appended there (``elsync run``'s table and data files, before its figures are done:
    the line that says so)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as err:  # (a file: a full stderr pipe would stall the command)
        proc = subprocess.Popen(cmd, env={**os.environ, **(env or {}), "COLUMNS": "200"}, stdout=subprocess.PIPE,
                                stderr=err, text=True)  # fmt: skip
        out, told = [], None
        for line in proc.stdout:
            if told is None and "; drawing " in line:
                told = time.perf_counter() - t0
            out.append(line)
        if proc.wait() != 0 or (shown is not None and told is None):
            err.seek(0)
            sys.exit(f"{' '.join(cmd)} failed (or never said it was drawing):\n{''.join(out)[-2000:]}"
                     f"{err.read()[-2000:]}")  # fmt: skip
    if shown is not None:
        shown.append(told)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rows: dict[str, list[float]] = {k: [] for k in ("numpy", "elsync", "cold", "warm", "cold shown", "warm shown")}
    with tempfile.TemporaryDirectory() as tmp:
        warm_cache = f"{tmp}/warm"
        timed([ELSYNC, "run", "paper/nominal", "--out", f"{tmp}/w0"], {"ELSYNC_CACHE_DIR": warm_cache})
        for i in range(args.repeats):
            rows["numpy"].append(timed([sys.executable, "-c", "import numpy"]))
            rows["elsync"].append(timed([sys.executable, "-c", "import elsync"]))
            rows["cold"].append(timed([ELSYNC, "run", "paper/nominal", "--out", f"{tmp}/c{i}"],
                                      {"ELSYNC_CACHE_DIR": f"{tmp}/cold{i}"}, rows["cold shown"]))  # fmt: skip
            rows["warm"].append(timed([ELSYNC, "run", "paper/nominal", "--out", f"{tmp}/w{i + 1}"],
                                      {"ELSYNC_CACHE_DIR": warm_cache}, rows["warm shown"]))  # fmt: skip
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"time to a first result, fresh processes, medians of {args.repeats}")
    print(f"  python -c 'import numpy'              {med['numpy']:6.3f} s")
    print(f"  python -c 'import elsync'             {med['elsync']:6.3f} s   "
          f"({med['elsync'] / med['numpy']:.2f} x numpy)")  # fmt: skip
    for key, label in (("cold", "cold cache"), ("warm", "warm cache")):
        print(f"  elsync run paper/nominal, {label}  {med[key]:6.3f} s   "
              f"(range {min(rows[key]):.2f}-{max(rows[key]):.2f}; the result shown at {med[key + ' shown']:.3f} s, "
              f"its figures drawn after)")  # fmt: skip

if __name__ == "__main__":
    main()
