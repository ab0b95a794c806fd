"""`elsync findings` on a local Dask cluster of two workers: wall time of the whole answer
(drawing, matching, runs, judging), and its runs per second against a plain sweep of the same
number of paper/nominal runs on the same cluster size, side by side in this process.

    .venv/bin/python benchmarks/bench_findings.py [--samples 200] [--seeds 5]

Target (issue 19): minutes, not hours, for 200 pairs and 5 seeds on the 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from elsync.findings import findings
from elsync.sweeps import sweep


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        findings(2, 1, f"{tmp}/warm")  # the compile cache warm for both
        t0 = time.perf_counter()
        a = findings(args.samples, args.seeds, f"{tmp}/main", workers=2)
        wall = time.perf_counter() - t0
        runs = a["runs"] + a["match_runs"]
        t1 = time.perf_counter()
        sweep("paper/nominal", "dynamic", f"{tmp}/sweep", seeds=runs, workers=2)
        base = time.perf_counter() - t1
    print(f"findings --samples {args.samples} --seeds {args.seeds}: {wall:.1f} s in all ({a['matched']} pairs "
          f"matched; {a['match_runs']} runs to match, {a['runs']} to judge: {runs / wall:.0f} runs/s overall; "
          f"running {a['run_s']:.1f} s, judging {a['judge_s']:.1f} s)")  # fmt: skip
    print(f"  baseline, a sweep of {runs} paper/nominal runs: {base:.1f} s ({runs / base:.0f} runs/s); "
          f"findings / sweep = {wall / base:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
