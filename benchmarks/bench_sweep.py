"""A 10⁴-run Monte Carlo sweep of paper/noise (metrics only) on a local Dask cluster of two
worker processes: wall time (cluster start and the summary included), runs per second, and the
peak resident memory of the client and of the busiest worker.

    .venv/bin/python benchmarks/bench_sweep.py [--runs 10000] [--scheme kinematic] [--lanes N]
    .venv/bin/python benchmarks/bench_sweep.py --runs 100000   # memory flat in the runs: compare
    .venv/bin/python benchmarks/bench_sweep.py --lanes 1       # one run at a time, for comparison

Target: ≤ 60 s for 10⁴ runs on the 2-core project machine. Run each size in a process of its
own (the client's peak RSS is the process's).
"""

from __future__ import annotations

import argparse
import tempfile
import time

from elsync.sweeps import sweep


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--scheme", default="kinematic")
    ap.add_argument("--lanes", type=int, default=None, help="SIMD lanes a worker (default: the CPU's width)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sweep("paper/noise", args.scheme, tmp, seeds=20)  # warm the compile cache first
        t0 = time.perf_counter()
        r = sweep("paper/noise", args.scheme, f"{tmp}/main", seeds=args.runs, workers=2, lanes=args.lanes)
        wall = time.perf_counter() - t0
    from elsync.sim.lanes import default_lanes

    lanes = default_lanes() if args.lanes is None else args.lanes
    print(f"sweep paper/noise {args.scheme}, lanes={lanes}: {r['ran']} runs on 2 workers in {wall:.1f} s "
          f"({r['ran'] / wall:.0f} runs/s, {2 * wall / r['ran'] * 1e3:.1f} ms per run per core)")  # fmt: skip
    print(f"  running {r['run_s']:.1f} s (cluster start included), summary and figure {r['summary_s']:.1f} s")
    print(f"  peak RSS: client {r['client_peak_rss_mb']:.0f} MB, busiest worker {r['worker_peak_rss_mb']:.0f} MB")


if __name__ == "__main__":
    main()
