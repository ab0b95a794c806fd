"""Wall time of the main job, `elsync paper` with its defaults (the ships' six cases, baselines,
wave filter, wild points, sampled controller, and the robot section; figures, report), from an
empty compile cache (compile included) and again with the cache warm, medians of 3 each.

    .venv/bin/python benchmarks/bench_paper.py

The ships' study alone had a target of ≤ 30 s on the 2-core project machine, compile included.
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
    done = subprocess.run([ELSYNC, "paper", "--out", out], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"elsync paper failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cold = sorted(timed(f"{tmp}/cache{i}", f"{tmp}/a{i}") for i in range(3))  # a new cache each
        warm = sorted(timed(f"{tmp}/cache0", f"{tmp}/b{i}") for i in range(3))
    from elsync import job
    from elsync.study import paper as study

    loops = len(study.study_loops())  # (one a structure: whole, metrics-only)
    print(f"elsync paper (defaults: ships' 6 cases x 2 schemes, baselines, wave filter, wild points, sampled; robot "
          f"section; 10 seeds = {job.total_runs(10)} runs)")  # fmt: skip
    print(f"  empty compile cache : {cold[1]:6.1f} s  (median of 3; includes compiling its {loops} closed loops)")
    print(f"  warm compile cache  : {warm[1]:6.1f} s  (median of 3)")


if __name__ == "__main__":
    main()
