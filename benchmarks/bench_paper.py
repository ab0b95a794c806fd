"""Wall time of the main job, `elsync paper` with its defaults (48 runs, figures, report), from
an empty compile cache (compile included) and again with the cache warm.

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
        cold = timed(f"{tmp}/cache", f"{tmp}/a")
        warm = [timed(f"{tmp}/cache", f"{tmp}/b{i}") for i in range(3)]
    warm.sort()
    print("elsync paper (defaults: 6 scenarios x 2 schemes, 10 seeds for force and noise = 48 runs)")
    print(f"  empty compile cache : {cold:6.1f} s  (includes compiling 12 closed loops)")
    print(f"  warm compile cache  : {warm[1]:6.1f} s  (median of 3)")


if __name__ == "__main__":
    main()
