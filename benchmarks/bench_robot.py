"""The 6-DOF closed loop: two Puma 560s (robot/puma-nominal), 10 s at 1 kHz (10⁴ RK4 steps),
both schemes, side by side in one process, medians of repeated runs.

    .venv/bin/python benchmarks/bench_robot.py [--repeats N] [--inlined] [--figure PATH]

- elsync compiled: build + compile from an empty cache, then the run (the leader's pass
  included; "leader shared": a further run with the same leader, whose pass is reused);
- the same loop in CasADi's virtual machine (no JIT);
- a floor for any Python loop: the two arms alone (no observer, no controller, τ = 0), RK4 in a
  Python loop over Pinocchio's C++ forward dynamics (``aba``), four calls per arm per step;
- ``--inlined``: the loop built the ship's way, the four RK4 stages inlined into one function
  (what the called stages replaced for large right-hand sides; compiles for about a minute).

Writes a bar chart (``docs/bench_robot.png`` by default).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from elsync.bench import fresh_compile, median_time
from elsync.plants.arm import model_file
from elsync.scenario import load_scenario
from elsync.sim import loop as loop_module
from elsync.sim.loop import clear_lead_runs
from elsync.sim.run import prepare


def pinocchio_floor(sc, steps: int) -> float:
    """The two arms under τ = 0 integrated by RK4 in Python with Pinocchio's ABA."""
    import pinocchio as pin

    from elsync.plants.arm import PUMA560_ARMATURE

    model = pin.buildModelFromUrdf(str(model_file("puma560.urdf")))
    model.armature = np.asarray(PUMA560_ARMATURE)
    data = model.createData()
    tau = np.zeros(6)

    def f(x):
        return np.concatenate([x[6:], pin.aba(model, data, x[:6], x[6:], tau)])

    h = sc.dt
    X = [np.concatenate([np.asarray(sc.follower.x0), np.zeros(6)]) for _ in range(2)]
    t0 = time.perf_counter()
    for _ in range(steps):
        for i, x in enumerate(X):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            X[i] = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--inlined", action="store_true")
    ap.add_argument("--figure", default=str(Path(__file__).resolve().parents[1] / "docs" / "bench_robot.png"))
    args = ap.parse_args()
    sc = load_scenario("robot/puma-nominal", {"t_end": 10.0, "steady_window": [6.0, 10.0]})
    rows = {}
    for scheme in ("kinematic", "dynamic"):
        loop, compile_s = fresh_compile(sc, scheme)
        _, X0, p, w = prepare(sc, scheme, 0)
        vm, _ = fresh_compile(sc, scheme, enabled=False)
        run_t, vm_t = [], []
        for i in range(args.repeats):  # interleaved, so both see the same machine load
            clear_lead_runs()  # a whole run, the leader's pass included
            t0 = time.perf_counter()
            y = loop.simulate(X0, p, w)
            run_t.append(time.perf_counter() - t0)
            if i < 3:
                t0 = time.perf_counter()
                y_vm = vm.simulate(X0, p, w)
                vm_t.append(time.perf_counter() - t0)
        r = {"compile_s": compile_s, "elsync_s": statistics.median(run_t), "casadi_vm_s": statistics.median(vm_t),
             "vm_agreement": float(np.abs(y - y_vm).max()),
             "shared_s": median_time(lambda: loop.simulate(X0, p, w), args.repeats)}  # noqa: B023  # fmt: skip
        if args.inlined:
            old = loop_module.INLINE_LIMIT
            loop_module.INLINE_LIMIT = 10**9
            try:
                inl, r["inlined_compile_s"] = fresh_compile(sc, scheme)
            finally:
                loop_module.INLINE_LIMIT = old
            r["inlined_s"] = median_time(lambda: (clear_lead_runs(), inl.simulate(X0, p, w)), args.repeats)  # noqa: B023
        rows[scheme] = r
    floor = statistics.median(pinocchio_floor(sc, loop.steps) for _ in range(3))
    print(f"robot/puma-nominal: 10 s at 1 kHz ({loop.steps} RK4 steps), both arms 6-DOF, medians "
          f"of {args.repeats} runs (VM: 3)")  # fmt: skip
    for scheme, r in rows.items():
        print(f"  {scheme:9s} elsync compiled : {r['elsync_s'] * 1e3:8.1f} ms"
              f"   (build + compile {r['compile_s']:.1f} s)")  # fmt: skip
        print(f"  {'':9s} leader shared   : {r['shared_s'] * 1e3:8.1f} ms   ×{r['shared_s'] / r['elsync_s']:.2f}"
              "   (another seed or follower gain: the leader's pass reused)")
        print(f"  {'':9s} CasADi VM       : {r['casadi_vm_s'] * 1e3:8.1f} ms   ×{r['casadi_vm_s'] / r['elsync_s']:.0f}"
              f"   (max |Δ| {r['vm_agreement']:.1e})")  # fmt: skip
        if "inlined_s" in r:
            print(f"  {'':9s} inlined stages  : {r['inlined_s'] * 1e3:8.1f} ms   ×{r['inlined_s'] / r['elsync_s']:.2f}"
                  f"   (build + compile {r['inlined_compile_s']:.1f} s)")  # fmt: skip
    print(f"  arms alone, Python RK4 over Pinocchio aba: {floor * 1e3:8.1f} ms   "
          f"×{floor / rows['dynamic']['elsync_s']:.1f} the whole compiled dynamic loop")  # fmt: skip
    figure(rows, floor, Path(args.figure))
    print(f"  figure: {args.figure}")


def figure(rows: dict, floor: float, path: Path) -> None:
    from elsync.report.figures import plt, save_figure

    labels, values, colors = [], [], []
    for scheme, r in rows.items():
        labels += [f"{scheme}\nelsync compiled", f"{scheme}\nleader shared", f"{scheme}\nCasADi VM"]
        values += [r["elsync_s"], r["shared_s"], r["casadi_vm_s"]]
        colors += ["tab:blue", "tab:green", "tab:gray"]
        if "inlined_s" in r:
            labels.append(f"{scheme}\ninlined RK4")
            values.append(r["inlined_s"])
            colors.append("tab:cyan")
    labels.append("arms alone (τ = 0)\nPython + Pinocchio")
    values.append(floor)
    colors.append("tab:orange")
    fig, ax = plt.subplots(figsize=(11, 3.8), constrained_layout=True)
    bars = ax.bar(range(len(values)), values, color=colors)
    for b, v in zip(bars, values, strict=True):
        ax.text(b.get_x() + b.get_width() / 2, v * 1.1, f"{v:.2f} s", ha="center", fontsize=8)
    ax.set_xticks(range(len(values)), labels, fontsize=8)
    ax.set(yscale="log", ylabel="wall time for 10 s simulated [s]",
           title="Two Puma 560s in closed loop, 10 s at 1 kHz (benchmarks/bench_robot.py)")  # fmt: skip
    ax.set_ylim(min(values) / 2, max(values) * 3)
    save_figure(fig, path)


if __name__ == "__main__":
    main()
