"""Wall time of the main job, `elsync paper` with its defaults (48 runs, figures, report), from
an empty compile cache (compile included) and again with the cache warm, medians of 3 each.

    .venv/bin/python benchmarks/bench_paper.py

The target is ≤ 30 s on the 2-core project machine, compile included.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ELSYNC = str(Path(sys.executable).with_name("elsync"))


def timed(cache: str, out: str) -> float:
    env = {**os.environ, "ELSYNC_CACHE_DIR": cache}
    t0 = time.perf_counter()
    subprocess.run([ELSYNC, "paper", "--out", out], check=True, env=env, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cold = sorted(timed(f"{tmp}/cache{i}", f"{tmp}/a{i}") for i in range(3))  # a new cache each
        warm = sorted(timed(f"{tmp}/cache0", f"{tmp}/b{i}") for i in range(3))
    print("elsync paper (defaults: 6 scenarios x 2 schemes, baselines, wave filter, wild points; 10 seeds = 130 runs)")
    print(f"  empty compile cache : {cold[1]:6.1f} s  (median of 3; includes compiling its 22 closed loops)")
    print(f"  warm compile cache  : {warm[1]:6.1f} s  (median of 3)")


if __name__ == "__main__":
    main()
