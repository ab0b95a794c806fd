"""Time to a first result: ``import elsync`` and a first ``elsync run paper/nominal``, each a
fresh process, side by side with ``python -c "import numpy"`` (the floor of any Python tool
that computes), medians.

    .venv/bin/python benchmarks/bench_first_result.py [--repeats 5]

- ``import elsync``: the package itself (heavy modules load where they are used);
- ``elsync run paper/nominal``, end to end (its result.nc, metrics.json and three figures, PNG
  and SVG), with an empty compile cache (a new ``ELSYNC_CACHE_DIR`` each time: the closed loop
  built and compiled) and with the cache warm.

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


def timed(cmd: list[str], env: dict | None = None) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env={**os.environ, **(env or {})}, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rows: dict[str, list[float]] = {k: [] for k in ("numpy", "elsync", "cold", "warm")}
    with tempfile.TemporaryDirectory() as tmp:
        warm_cache = f"{tmp}/warm"
        timed([ELSYNC, "run", "paper/nominal", "--out", f"{tmp}/w0"], {"ELSYNC_CACHE_DIR": warm_cache})
        for i in range(args.repeats):
            rows["numpy"].append(timed([sys.executable, "-c", "import numpy"]))
            rows["elsync"].append(timed([sys.executable, "-c", "import elsync"]))
            rows["cold"].append(timed([ELSYNC, "run", "paper/nominal", "--out", f"{tmp}/c{i}"],
                                      {"ELSYNC_CACHE_DIR": f"{tmp}/cold{i}"}))  # fmt: skip
            rows["warm"].append(timed([ELSYNC, "run", "paper/nominal", "--out", f"{tmp}/w{i + 1}"],
                                      {"ELSYNC_CACHE_DIR": warm_cache}))  # fmt: skip
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"time to a first result, fresh processes, medians of {args.repeats}")
    print(f"  python -c 'import numpy'              {med['numpy']:6.3f} s")
    print(f"  python -c 'import elsync'             {med['elsync']:6.3f} s   "
          f"({med['elsync'] / med['numpy']:.2f} x numpy)")  # fmt: skip
    for key, label in (("cold", "cold cache"), ("warm", "warm cache")):
        print(f"  elsync run paper/nominal, {label}  {med[key]:6.3f} s   "
              f"(range {min(rows[key]):.2f}-{max(rows[key]):.2f})")  # fmt: skip

if __name__ == "__main__":
    main()
