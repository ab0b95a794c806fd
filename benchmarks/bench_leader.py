"""Leader-ship run (100 s, dt = 0.01 s, 10⁴ RK4 steps): elsync's compiled loop against the
straightforward numpy RK4 loop of the same closed loop, side by side in one process.

    .venv/bin/python benchmarks/bench_leader.py [--repeats N]

Prints the median of repeated runs for each and their ratio, and elsync's compile time.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from elsync.baselines.numpy_loop import simulate_leader as numpy_simulate
from elsync.scenario import load_scenario
from elsync.sim.assemble import initial_leader, leader_spec, leader_values
from elsync.sim.loop import CompiledLoop, horizon_steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    sc = load_scenario("paper/nominal")
    steps = horizon_steps(sc.t_end, sc.dt)
    t0 = time.perf_counter()
    loop = CompiledLoop(leader_spec(sc), sc.dt, steps)
    compile_s = time.perf_counter() - t0
    p = loop.spec.params.pack(leader_values(sc))
    x0 = loop.spec.pack_state(dict(zip(("xm", "vm"), initial_leader(loop.spec, sc, p), strict=True)))
    w = np.zeros((0, steps + 1))

    elsync_t, numpy_t = [], []
    for _ in range(args.repeats):  # interleaved, so both see the same machine load
        t0 = time.perf_counter()
        y = loop.simulate(x0, p, w)
        elsync_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        xs, _ = numpy_simulate(sc.t_end, sc.dt)
        numpy_t.append(time.perf_counter() - t0)
    diff = np.abs(y[3:6].T - xs).max()
    e, n = statistics.median(elsync_t), statistics.median(numpy_t)
    print(f"leader ship, {steps} RK4 steps, median of {args.repeats} runs (compiled={loop.compiled})")
    print(f"  elsync compiled : {e * 1e3:9.2f} ms   (build + compile or cache load {compile_s:.2f} s)")
    print(f"  numpy RK4 loop  : {n * 1e3:9.2f} ms")
    print(f"  ratio numpy/elsync: {n / e:.0f}x   max |Δ position| = {diff:.1e}")


if __name__ == "__main__":
    main()
