"""SIMD lanes against one run at a time: runs per second on one core, side by side in one process.

    .venv/bin/python benchmarks/bench_lanes.py [--runs 32] [--repeats 7] [--lanes 2 4 8]

For each loop (the kinematic and dynamic ship loops of ``paper/nominal``, ``paper/noise``'s,
the planar arm), ``--runs`` runs of different seeds (their leader's pass shared, as in a sweep)
are timed with lanes and with ``lanes=1``, the variants interleaved in every repeat (the machine
is shared: medians), with glibc's allocator set as on a sweep's worker:

- ``simulation``: :meth:`CompiledLoop.simulate_many` alone (the runs' inputs prepared before);
- ``metrics path``: :func:`elsync.analysis.metrics.run_metrics_many`, what a sweep's worker does
  for each run (parameters and noise drawn, the simulation, the metrics).

Then the largest relative difference of any metric, and the number of recorded values whose
bits differ, between the lanes and one run at a time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from elsync.analysis.metrics import ERRORS, NEEDED, run_metrics_many
from elsync.scenario import load_scenario
from elsync.sim.lanes import isa
from elsync.sim.run import prepare
from elsync.sweeps import tune_malloc

CASES = [("paper/nominal", "kinematic"), ("paper/nominal", "dynamic"), ("paper/noise", "kinematic"),
         ("robot/planar-nominal", "kinematic")]  # fmt: skip


def largest_difference(a: list[dict], b: list[dict]) -> float:
    """Largest |a − b| / |b| over every number of every metric record (0 where both are 0)."""
    worst = 0.0

    def walk(x, y) -> None:
        nonlocal worst
        if isinstance(x, dict):
            for k in x:
                walk(x[k], y[k])
        elif isinstance(x, list):
            for u, v in zip(x, y, strict=True):
                walk(u, v)
        elif isinstance(x, float) and np.isfinite(x) and x != y:
            worst = max(worst, abs(x - y) / max(abs(y), 1e-300))

    for x, y in zip(a, b, strict=True):
        walk(x, y)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--lanes", type=int, nargs="+", default=[isa()[0]])
    args = ap.parse_args()
    tune_malloc()  # as on a sweep's worker: a run's buffers reused, not mapped afresh (page faults)
    widths = [1, *args.lanes]
    print(f"lane width of this CPU: {isa()[0]} doubles (flags {' '.join(isa()[1]) or 'none'}); "
          f"{args.runs} runs a loop, medians of {args.repeats}, one process, one core")  # fmt: skip
    for name, scheme in CASES:
        sc = load_scenario(name)
        prepared = [prepare(sc, scheme, seed, NEEDED + ERRORS) for seed in range(args.runs)]
        loop = prepared[0][0]
        runs = [(x0, p, w) for _, x0, p, w in prepared]
        items = [(sc, scheme, seed) for seed in range(args.runs)]
        reference = loop.simulate_many(runs, lanes=1)
        bits = {}
        for width in args.lanes:  # (compiles the lanes once, outside the timing)
            laned = loop.simulate_many(runs, lanes=width)
            bits[width] = sum(int((~((y.view(np.int64) == r.view(np.int64)) | (np.isnan(y) & np.isnan(r)))).sum())
                              for y, r in zip(laned, reference, strict=True))  # fmt: skip
        records = {w: run_metrics_many(items, lanes=w) for w in widths}
        sim = {w: [] for w in widths}
        path = {w: [] for w in widths}
        for _ in range(args.repeats):
            for w in widths:
                t0 = time.perf_counter()
                loop.simulate_many(runs, lanes=w)
                t1 = time.perf_counter()
                run_metrics_many(items, lanes=w)
                t2 = time.perf_counter()
                sim[w].append(t1 - t0)
                path[w].append(t2 - t1)
        print(f"  {name} {scheme} ({loop.steps} RK4 steps a run)")
        for label, times in (("simulation", sim), ("metrics path", path)):
            base = statistics.median(times[1])
            row = [f"lanes=1 {args.runs / base:7.0f} runs/s"]
            row += [f"lanes={w} {args.runs / statistics.median(times[w]):7.0f} runs/s "
                    f"(x{base / statistics.median(times[w]):.2f})" for w in args.lanes]  # fmt: skip
            print(f"    {label:<13}" + "   ".join(row))
        for w in args.lanes:
            same = json.dumps(records[w]) == json.dumps(records[1])
            print(f"    lanes={w}: {bits[w]} of {sum(r.size for r in reference)} recorded values differ in any bit; "
                  f"largest relative difference of a metric {largest_difference(records[w], records[1]):.1e}"
                  f"{' (the records are identical)' if same else ''}")  # fmt: skip


if __name__ == "__main__":
    main()
