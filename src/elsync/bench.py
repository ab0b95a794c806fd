"""``elsync bench``: the compiled loop against what a user would otherwise run, side by side in
one process, medians of repeated runs. Baselines: a hand-written numpy RK4 loop
(:mod:`elsync.baselines.numpy_loop`), the same blocks through python-control's ``nlsys`` and
``input_output_response`` (the ``bench`` extra), and CasADi's virtual machine without JIT.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from elsync._caches import set_aside
from elsync.baselines.numpy_loop import loop_blocks, rot, simulate_coordination
from elsync.scenario import load_scenario
from elsync.sim.assemble import coordination_spec
from elsync.sim.loop import CompiledLoop, clear_lead_runs, horizon_steps
from elsync.sim.run import prepare, run


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def fresh_compile(sc, scheme: str, enabled: bool = True, split: bool = True) -> tuple[CompiledLoop, float]:
    """Build and compile the loop from nothing (empty disk cache, no in-process cache);
    ``split=False``: as one joint RK4 step, without the leader's own pass (the baseline of
    :class:`~elsync.sim.loop._Split`)."""
    old = {k: os.environ.get(k) for k in ("ELSYNC_CACHE_DIR", "ELSYNC_JIT")}
    with tempfile.TemporaryDirectory() as tmp, set_aside():
        os.environ["ELSYNC_CACHE_DIR"], os.environ["ELSYNC_JIT"] = tmp, "1" if enabled else "0"
        try:
            t0 = time.perf_counter()
            spec = coordination_spec(sc, scheme)
            loop = CompiledLoop(spec if split else replace(spec, lead=()), sc.dt, horizon_steps(sc.t_end, sc.dt))
            return loop, time.perf_counter() - t0
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def control_response(sc, scheme: str) -> Callable[[], object]:
    """The same closed loop as python-control ``nlsys`` blocks, simulated by
    ``input_output_response`` (scipy's adaptive RK45 underneath)."""
    import control as ct

    leader, controller, follower, X0 = loop_blocks(sc, scheme)
    pos = [f"xm[{i}]" for i in range(3)]
    lead = ct.nlsys(lambda t, x, u, params: leader(t, x), lambda t, x, u, params: x[:3],
                    inputs=0, outputs=pos, states=6, name="leader")  # fmt: skip
    ins = pos + [f"x[{i}]" for i in range(3)] + [f"xdot[{i}]" for i in range(3)]
    ctrl = ct.nlsys(lambda t, x, u, params: controller(t, u[:3], u[3:6], u[6:], x)[1],
                    lambda t, x, u, params: controller(t, u[:3], u[3:6], u[6:], x)[0],
                    inputs=ins, outputs=[f"tau[{i}]" for i in range(3)], states=6, name="observer")  # fmt: skip
    plant = ct.nlsys(lambda t, x, u, params: follower(x[:3], x[3:], u),
                     lambda t, x, u, params: np.concatenate([x[:3], rot(x[2]) @ x[3:]]),
                     inputs=[f"tau[{i}]" for i in range(3)], outputs=ins[3:], states=6, name="follower")  # fmt: skip
    loop = ct.interconnect([lead, ctrl, plant], inplist=[], outlist=ins[3:6])
    T = np.arange(horizon_steps(sc.t_end, sc.dt) + 1) * sc.dt
    x0 = np.concatenate([X0[:6], X0[12:], X0[6:12]])
    return lambda: ct.input_output_response(loop, T, X0=x0)


def bench(scenario: str = "paper/nominal", repeats: int = 7, baseline_repeats: int = 3,
          with_control: bool = True) -> dict:  # fmt: skip
    """Per scheme: seconds per 100 s run of each implementation, ratios to elsync, compile time."""
    sc = load_scenario(scenario)
    out: dict = {"scenario": scenario, "steps": horizon_steps(sc.t_end, sc.dt), "repeats": repeats}
    for scheme in ("kinematic", "dynamic"):
        _, compile_s = fresh_compile(sc, scheme)
        vm, _ = fresh_compile(sc, scheme, enabled=False)
        joint, _ = fresh_compile(sc, scheme, split=False)
        loop, X0, p, w = prepare(sc, scheme, 0)
        r: dict = {"compile_s": compile_s, "compiled": bool(loop.compiled)}
        # a whole run, the leader's pass included; then a run of a Monte Carlo, whose leader
        # pass an earlier run computed (loop._Split; the last whole run left it)
        r["elsync_s"] = median_time(lambda: (clear_lead_runs(), loop.simulate(X0, p, w)), repeats)  # noqa: B023
        r["elsync_shared_leader_s"] = median_time(lambda: loop.simulate(X0, p, w), repeats)  # noqa: B023
        r["elsync_joint_s"] = median_time(lambda: joint.simulate(X0, p, w), repeats)  # noqa: B023
        r["elsync_api_s"] = median_time(lambda: (clear_lead_runs(), run(sc, scheme=scheme)), repeats)  # noqa: B023
        r["casadi_vm_s"] = median_time(lambda: vm.simulate(X0, p, w), baseline_repeats)  # noqa: B023
        r["numpy_loop_s"] = median_time(lambda: simulate_coordination(sc, scheme), baseline_repeats)  # noqa: B023
        if with_control:
            try:
                r["python_control_s"] = median_time(control_response(sc, scheme), 1)
            except ImportError:
                r["python_control_s"] = None
        for key in ("numpy_loop_s", "casadi_vm_s", "python_control_s", "elsync_api_s", "elsync_shared_leader_s",
                    "elsync_joint_s"):
            if r.get(key) is not None:
                r[f"ratio_{key[:-2]}"] = r[key] / r["elsync_s"]
        out[scheme] = r
    return out


def format_bench(result: dict) -> str:
    lines = [f"{result['scenario']}: one 100 s run = {result['steps']} RK4 steps; medians "
             f"({result['repeats']} repeats for elsync, fewer for the slow baselines)"]  # fmt: skip
    for scheme in ("kinematic", "dynamic"):
        r = result[scheme]
        lines.append(f"  {scheme} scheme (compile {r['compile_s']:.2f} s, native={r['compiled']})")
        lines.append(f"    elsync compiled run       {r['elsync_s'] * 1e3:10.2f} ms")
        lines.append(f"    same, leader pass shared  {r['elsync_shared_leader_s'] * 1e3:10.2f} ms   "
                     f"{r['ratio_elsync_shared_leader']:8.2f}x   (another seed or follower gain)")  # fmt: skip
        lines.append(f"    one joint step, no pass   {r['elsync_joint_s'] * 1e3:10.2f} ms   "
                     f"{r['ratio_elsync_joint']:8.2f}x   (leader and follower in one RK4 step)")  # fmt: skip
        lines.append(f"    elsync.run() incl. setup  {r['elsync_api_s'] * 1e3:10.2f} ms   "
                     f"{r['ratio_elsync_api']:8.1f}x")  # fmt: skip
        for key, label in (("casadi_vm", "CasADi VM (no JIT)"), ("numpy_loop", "numpy RK4 loop"),
                           ("python_control", "python-control nlsys")):  # fmt: skip
            if r.get(f"{key}_s") is not None:
                lines.append(f"    {label:<25} {r[f'{key}_s'] * 1e3:10.2f} ms   {r[f'ratio_{key}']:8.1f}x")
    return "\n".join(lines)
