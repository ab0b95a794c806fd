"""This checkout against another one (by default the commit before the composable loop), side by
side in one run: the same measurements in alternating subprocesses, medians of the rounds.

    git worktree add /tmp/base 7432d86
    .venv/bin/python benchmarks/bench_versions.py --base /tmp/base [--rounds 5]

Per version: ``import elsync``; a 100 s ship run (paper/nominal) compiled, with its leader's pass and with the pass
shared (another seed), ``elsync.run()`` with its setup, the build and compile of the loop from an
empty cache; a 10 s Puma run (robot/puma-nominal, 10⁴ RK4 steps at 1 kHz). Both versions run in
the same interpreter and virtual environment, each from its own ``src`` first on the path.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, os, statistics, sys, tempfile, time
t_import = time.perf_counter()
import elsync
t_import = time.perf_counter() - t_import
from elsync.sim.loop import clear_lead_runs
from elsync.sim.run import prepare

def median(fn, n):
    out = []
    for _ in range(n):
        t0 = time.perf_counter(); fn(); out.append(time.perf_counter() - t0)
    return statistics.median(out)

res = {"version_src": elsync.__file__, "import_s": t_import}
for scheme in ("kinematic", "dynamic"):
    t0 = time.perf_counter()
    sc = elsync.load_scenario("paper/nominal")
    loop, X0, p, w = prepare(sc, scheme, 0)  # builds and compiles (the cache is empty)
    res[f"ship_{scheme}_first_s"] = time.perf_counter() - t0
    res[f"ship_{scheme}_run_s"] = median(lambda: (clear_lead_runs(), loop.simulate(X0, p, w)), 9)
    res[f"ship_{scheme}_shared_s"] = median(lambda: loop.simulate(X0, p, w), 9)
    res[f"ship_{scheme}_api_s"] = median(lambda: (clear_lead_runs(), elsync.run(sc, scheme=scheme)), 5)
if os.environ.get("BENCH_PUMA") == "1":
    for scheme in ("kinematic", "dynamic"):
        sc = elsync.load_scenario("robot/puma-nominal", {"t_end": 10.0, "steady_window": [5.0, 10.0]})
        loop, X0, p, w = prepare(sc, scheme, 0)
        res[f"puma_{scheme}_run_s"] = median(lambda: (clear_lead_runs(), loop.simulate(X0, p, w)), 5)
print(json.dumps(res))
"""


def probe(src: Path, cache: str, puma: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "ELSYNC_CACHE_DIR": cache, "BENCH_PUMA": "1" if puma else "0"}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", type=Path, default=Path("/tmp/base"))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    versions = {"base": args.base / "src", "this": HERE / "src"}
    rounds: dict[str, list[dict]] = {k: [] for k in versions}
    with tempfile.TemporaryDirectory() as tmp:
        warm = {k: f"{tmp}/{k}-warm" for k in versions}  # the Puma's loops compile once per version
        for i in range(args.rounds):
            for name, src in (versions.items() if i % 2 == 0 else reversed(versions.items())):
                r = probe(src, f"{tmp}/{name}-{i}", puma=False)  # an empty cache: the first run's cost
                r |= {k: v for k, v in probe(src, warm[name], puma=True).items() if k.startswith("puma")}
                rounds[name].append(r)
                print(f"round {i + 1}/{args.rounds} {name}: " + ", ".join(
                    f"{k} {v * 1e3:.1f} ms" for k, v in r.items() if k.endswith("_s")), file=sys.stderr)
    keys = [k for k in rounds["this"][0] if k.endswith("_s")]
    med = {name: {k: statistics.median(r[k] for r in rs) for k in keys} for name, rs in rounds.items()}
    print(f"medians of {args.rounds} rounds, this checkout ({HERE}) against {args.base}:")
    for k in keys:
        print(f"  {k:26s} base {med['base'][k] * 1e3:9.2f} ms   this {med['this'][k] * 1e3:9.2f} ms   "
              f"this/base {med['this'][k] / med['base'][k]:.3f}")
    if args.json:
        args.json.write_text(json.dumps({"rounds": rounds, "medians": med}, indent=1))


if __name__ == "__main__":
    main()
