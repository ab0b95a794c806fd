"""How fast could a ship run be? The RK4 step of `paper/nominal` timed with its transcendental
calls and without them, against the compiled run and the numpy loop, side by side in one process.

    .venv/bin/python benchmarks/bench_floor.py [--repeats N]

Each variant is the step's generated C, compiled with elsync's flags, with a C loop appended that
calls the step 10⁴ times, each call's input depending on the previous call's output (``x + 0·x⁺``,
which the compiler may not fold), from the run's initial state:

- ``step``: the step as elsync compiles it;
- ``arithmetic only``: every ``sin`` and ``cos`` replaced by ``fabs`` and ``atan2(a, b)`` by
  ``a + b`` (one instruction each): what the step's ~2 000 additions and multiplications cost alone;
- ``run``: elsync's compiled run (the horizon loop, the signals written out);
- ``numpy loop``: :mod:`elsync.baselines.numpy_loop`, the ``elsync bench`` baseline.

``numpy loop / arithmetic only`` is a ceiling on the ratio ``elsync bench`` can report for this
loop without removing operations from it.
"""

from __future__ import annotations

import argparse
import ctypes
import re
import statistics
import subprocess
import tempfile
import time
from functools import partial
from pathlib import Path

import casadi as ca
import numpy as np

from elsync.baselines.numpy_loop import simulate_coordination
from elsync.scenario import load_scenario
from elsync.sim.assemble import coordination_spec
from elsync.sim.compile import FLAGS, compiler
from elsync.sim.loop import step_function
from elsync.sim.run import prepare

STEPS = 10_000


def repeat_source(step: ca.Function) -> str:
    name, n_x = step.name(), step.nnz_in(0)
    return f"""
CASADI_SYMBOL_EXPORT void {name}_repeat(const casadi_real* x0, const casadi_real* t, const casadi_real* W,
    const casadi_real* p, long long n, casadi_real* y, casadi_int* iw, casadi_real* w) {{
  const casadi_real* arg[{step.sz_arg()}];
  casadi_real* res[{step.sz_res()}];
  casadi_real x[{n_x}], xn[{n_x}];
  long long k, i;
  for (i = 0; i < {n_x}; ++i) x[i] = x0[i];
  for (k = 0; k < n; ++k) {{
    arg[0] = x; arg[1] = t; arg[2] = W; arg[3] = p; res[0] = xn; res[1] = y;
    {name}(arg, res, iw, w, 0);
    for (i = 0; i < {n_x}; ++i) x[i] = x0[i] + 0.0 * xn[i];
  }}
}}
"""


def arithmetic_only(source: str) -> tuple[str, int]:
    """The source with its transcendental calls replaced, and how many were."""
    source, n_trig = re.subn(r"=(sin|cos)\(", "=fabs(", source)
    source, n_atan = re.subn(r"=atan2\((\w+),(\w+)\)", r"=(\1+\2)", source)
    if re.search(r"\b(sin|cos|tan|atan2|exp|log|sqrt|pow)\(", source):
        raise RuntimeError("a transcendental call is left in the step: extend arithmetic_only")
    return source, n_trig + n_atan


def build(source: str, path: Path) -> ctypes.CDLL:
    path.with_suffix(".c").write_text(source)
    subprocess.run([*(compiler() or ["cc"]), *FLAGS, str(path.with_suffix(".c")), "-o", str(path), "-lm"], check=True)
    return ctypes.CDLL(str(path))


def time_scheme(sc, scheme: str, repeats: int, numpy_repeats: int, tmp: Path) -> dict[str, float]:
    """Median seconds of each variant for one scheme."""
    loop, x0, p, w = prepare(sc, scheme, 0)
    step = step_function(coordination_spec(sc, scheme), sc.dt)
    cg = ca.CodeGenerator("step.c", {"with_header": False})
    cg.add(step)
    source = cg.dump() + repeat_source(step)
    arith, replaced = arithmetic_only(source)
    libs = {"step": build(source, tmp / f"{scheme}.so"), "arithmetic only": build(arith, tmp / f"{scheme}_arith.so")}
    y = np.empty(step.nnz_out(1))
    iw, work = np.zeros(step.sz_iw() + 1, dtype=np.int64), np.zeros(step.sz_w() + 1)
    t, wk = np.zeros(1), np.zeros(max(1, step.nnz_in(2)))
    args = [a.ctypes.data for a in (x0, t, wk, p)] + [STEPS] + [a.ctypes.data for a in (y, iw, work)]
    calls = {}
    for label, lib in libs.items():
        fun = getattr(lib, f"{step.name()}_repeat")
        fun.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_longlong] + [ctypes.c_void_p] * 3
        calls[label] = partial(fun, *args)
    calls["run"] = partial(loop.simulate, x0, p, w)
    times: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(repeats):  # interleaved: every variant sees the same machine load
        for label, call in calls.items():
            times[label].append(_timed(call))
    med = {k: statistics.median(v) for k, v in times.items()}
    med["numpy loop"] = statistics.median(_timed(partial(simulate_coordination, sc, scheme))
                                          for _ in range(numpy_repeats))  # fmt: skip
    med["replaced"] = replaced
    return med


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--numpy-repeats", type=int, default=3)
    args = ap.parse_args()
    sc = load_scenario("paper/nominal")
    print(f"paper/nominal, {STEPS} RK4 steps; medians of {args.repeats} (numpy loop: {args.numpy_repeats})")
    with tempfile.TemporaryDirectory() as tmp:
        for scheme in ("kinematic", "dynamic"):
            med = time_scheme(sc, scheme, args.repeats, args.numpy_repeats, Path(tmp))
            print(f"  {scheme} scheme ({med['replaced']} transcendental calls a step)")
            for label in ("step", "arithmetic only", "run"):
                print(f"    {label:<16} {med[label] * 1e3:9.2f} ms")
            n = med["numpy loop"]
            print(f"    {'numpy loop':<16} {n * 1e3:9.2f} ms   ratio to the run {n / med['run']:.0f}x, "
                  f"ceiling (to arithmetic only) {n / med['arithmetic only']:.0f}x")  # fmt: skip


if __name__ == "__main__":
    main()
