"""SIMD lanes (:mod:`elsync.sim.lanes`): each run in a lane is its scalar run, bit for bit.

The oracle is CasADi's own generated C of the same step, compiled as every scalar run is; the
lanes' C is written from the step's instruction list by elsync. They agree on every bit of every
signal at every step, but for one thing C leaves to the compiler: which zero ``fmin``/``fmax``
return given +0 and −0 (GCC may swap their operands, equal numbers either way).
"""

import json

import casadi as ca
import numpy as np
import pytest

from elsync.analysis.metrics import run_metrics, run_metrics_many
from elsync.batch import run_batch
from elsync.errors import InputError, SimulationDiverged
from elsync.scenario import load_scenario
from elsync.sim import lanes
from elsync.sim.compile import compile_functions
from elsync.sim.run import prepare
from elsync.sweeps import Task, execute


def same_bits(a: np.ndarray, b: np.ndarray, zeros: bool = False) -> np.ndarray:
    """Where ``a`` and ``b`` hold the same double (any NaN matches any NaN; ``zeros``: +0 and −0
    match)."""
    same = (a.view(np.int64) == b.view(np.int64)) | (np.isnan(a) & np.isnan(b))
    return same | ((a == 0) & (b == 0)) if zeros else same


def every_operation() -> tuple[ca.Function, list[bool]]:
    """A step using every operation the lanes translate, the sine and cosine of one value (one
    ``sincos``) and in place; which outputs are an ``fmin``/``fmax``."""
    x, t, w, p = ca.SX.sym("x", 3), ca.SX.sym("t"), ca.SX.sym("w"), ca.SX.sym("p", 2)
    a, b, c = x[0], x[1], x[2]
    exprs = [
        a + b, a - b, a * b, a / b, -a, 2 * a, a * a, 1 / a, ca.fabs(a), a < b, a <= b, a == b, a != b,
        ca.logic_not(c), ca.logic_and(a, b), ca.logic_or(a, b), ca.if_else(c, a, b, True), ca.sqrt(a),
        ca.sin(a), ca.cos(a), ca.tan(a), ca.asin(a), ca.acos(a), ca.atan(a), ca.exp(a), ca.log(a), ca.sinh(a),
        ca.cosh(a), ca.tanh(a), ca.asinh(a), ca.acosh(a), ca.atanh(a), ca.erf(a), ca.floor(a), ca.ceil(a),
        ca.sign(a), ca.log1p(a), ca.expm1(a), a**b, a**3, ca.atan2(a, b), ca.fmod(a, b), ca.copysign(a, b),
        ca.hypot(a, b), ca.sin(b * t) + ca.cos(b * t), ca.cos(ca.sin(c)), a * w + p[0] - p[1] * t, a**2.5,
        ca.sin(a * b), ca.cos(ca.sqrt(a * b)),  # (the cosine of another value in the sine's register)
        ca.fmin(a, b), ca.fmax(a, b),
    ]  # fmt: skip
    minmax = [False] * (len(exprs) - 2) + [True, True]
    return ca.Function("every_op", [x, t, w, p], [0.5 * x + w, ca.vertcat(*exprs)]), minmax


def check_every_operation(width: int, trials: int = 400) -> None:
    """Random and special inputs (±0, ±inf, NaN, subnormal, equal operands) in 1 to ``width``
    lanes, against CasADi's compiled code."""
    step, minmax = every_operation()
    ops = {step.instruction_id(k) for k in range(step.n_instructions())}
    assert {ca.OP_CONSTPOW, ca.OP_POW, ca.OP_IF_ELSE_ZERO, ca.OP_SIN, ca.OP_COS} <= ops
    assert lanes._sincos_pairs(step)  # the sine and cosine of one value go in one call
    (scalar,), lib = compile_functions([step])
    assert lib is not None
    driver = lanes.LaneDriver(lanes.lane_library([step], width), step.name(), width)
    rng = np.random.default_rng(width)
    special = np.array([0.0, -0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 0.5, 2.0, -2.5, 1e-310, 3e300])
    n_y = step.nnz_out(1)
    for trial in range(trials):
        m = int(rng.integers(1, width + 1))
        xs = [rng.choice(special, 3) if rng.random() < 0.5 else rng.normal(size=3) * 3 for _ in range(m)]
        if trial % 5 == 0:
            for x in xs:
                x[1] = x[0]
        ps, ws = [rng.normal(size=2) for _ in range(m)], [rng.normal(size=1) for _ in range(m)]
        t = rng.normal(size=1)
        ys = [np.empty(n_y) for _ in range(m)]
        driver(xs, t, ws, ps, ys)
        for x, w, p, y in zip(xs, ws, ps, ys, strict=True):
            ref = np.asarray(scalar(x, t[0], w, p)[1], dtype=float).ravel()
            exact = same_bits(y, ref)
            assert (exact | (same_bits(y, ref, zeros=True) & minmax)).all(), (x, np.flatnonzero(~exact))


@pytest.mark.parametrize("width", [2, 4, 8])
def test_every_operation_equals_casadis_compiled_code_bit_for_bit(width):
    check_every_operation(width)


def has_fma() -> bool:
    try:
        return "fma" in open("/proc/cpuinfo").read().split()
    except OSError:
        return False


@pytest.mark.skipif(not has_fma(), reason="no FMA on this CPU")
def test_bit_for_bit_with_a_compiler_that_has_fma(monkeypatch, tmp_path):
    """$CC with -mfma: gcc at the lanes' -O2 would fuse a*b+c into one rounding (first shown to
    change a result here; gcc's -O1, the scalar code's, does not fuse, clang's does); the flags
    keep both codes from it, so the lanes still give the scalar bits."""
    from elsync.sim import compile as jit

    monkeypatch.setenv("CC", "cc -mfma")
    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(jit, "_memory", {})
    a, b, c = ca.SX.sym("a"), ca.SX.sym("b"), ca.SX.sym("c")
    fused = ca.Function("fused", [a, b, c], [a * b + c])
    cg = ca.CodeGenerator("fused.c", {"with_header": False})
    cg.add(fused)
    contracting = tuple(f for f in lanes.LANE_FLAGS if f != "-ffp-contract=off")
    lib = jit.build_library("fused", cg.dump(), contracting)
    assert float(ca.external("fused", str(lib))(0.1, 10.0, -1.0)) != 0.0  # the fused rounding
    (plain,), _ = jit.compile_functions([fused])
    assert float(plain(0.1, 10.0, -1.0)) == 0.1 * 10.0 - 1.0
    check_every_operation(4, trials=100)


def test_a_cosine_of_another_value_in_the_sines_register_is_not_paired_with_it():
    """``sin(v)``, then ``cos(sqrt(v))``: CasADi computes ``sqrt(v)`` into ``v``'s register, so
    the cosine reads the sine's register but not its value (one ``sincos`` would give cos(v))."""
    x, t, w, p = ca.SX.sym("x", 2), ca.SX.sym("t"), ca.SX.sym("w", 0), ca.SX.sym("p", 0)
    v = x[0] * x[1]
    step = ca.Function("trap", [x, t, w, p], [x, ca.vertcat(ca.sin(v), ca.cos(ca.sqrt(v)))])
    ops = [step.instruction_id(k) for k in range(step.n_instructions())]
    k, j = ops.index(ca.OP_SIN), ops.index(ca.OP_COS)
    assert step.instruction_input(k) == step.instruction_input(j)  # the trap is there
    assert not lanes._sincos_pairs(step)
    (scalar,), _ = compile_functions([step])
    driver = lanes.LaneDriver(lanes.lane_library([step], 4), step.name(), 4)
    xs = [np.array([0.3, 2.0]), np.array([1.5, -1.1]), np.array([4.0, 4.0])]
    ys = [np.empty(2) for _ in xs]
    driver(xs, np.zeros(1), [np.empty(0)] * 3, [np.empty(0)] * 3, ys)
    for x0, y in zip(xs, ys, strict=True):
        assert same_bits(y, np.asarray(scalar(x0, 0.0, [], [])[1], dtype=float).ravel()).all()


def test_a_step_that_is_not_an_sx_function_is_not_laned():
    x = ca.MX.sym("x")
    with pytest.raises(lanes.NotLaneable, match="MXFunction"):
        lanes.lane_step_source(ca.Function("f", [x], [2 * x]), 4)


@pytest.fixture(scope="module")
def noisy_runs():
    """A ship loop with noise and wild points: each run its own streams."""
    sc = load_scenario("paper/noise", {"t_end": 4.0, "steady_window": [2.0, 4.0], "noise.wild_probability": 0.02})
    prepared = [prepare(sc, "kinematic", seed) for seed in range(7)]
    return prepared[0][0], [(x0, p, w) for _, x0, p, w in prepared]


@pytest.mark.parametrize("width", [2, 4, 8])
def test_lanes_equal_the_scalar_runs_bit_for_bit(noisy_runs, width):
    """7 runs of different noise: full lanes and a ragged last batch."""
    loop, runs = noisy_runs
    assert loop.lane_driver(width) is not None
    scalar = [loop.simulate(*run) for run in runs]
    laned = loop.simulate_many(runs, lanes=width)
    assert len({y.tobytes() for y in scalar}) == len(runs)  # (the runs do differ)
    for y, ref in zip(laned, scalar, strict=True):
        assert np.isfinite(ref).all()
        assert y.tobytes() == ref.tobytes()


@pytest.mark.parametrize(("scenario", "scheme"), [
    ("paper/nominal", "dynamic"), ("robot/planar-nominal", "kinematic"), ("paper/nominal-sampled", "kinematic"),
])  # fmt: skip
def test_lanes_over_gains_and_initial_states(scenario, scheme):
    """Runs that differ in every parameter (gains, models, the leader's: its pass per lane) and
    initial state, in a split loop, an arm, and a sampled loop (its joint step)."""
    runs, loop = [], None
    for i in range(3):
        sc = load_scenario(scenario, {"t_end": 2.0, "steady_window": [1.0, 2.0]})
        loop, x0, p, w = prepare(sc, scheme, i)
        runs.append((x0 * (1 + 0.05 * i), p * (1 + 0.02 * i), w))
    assert loop.lane_driver(4) is not None
    for y, run in zip(loop.simulate_many(runs, lanes=4), runs, strict=True):
        ref = loop.simulate(*run)
        assert np.isfinite(ref).all()
        assert y.tobytes() == ref.tobytes()


def test_lanes_that_diverge_stop_where_their_scalar_runs_do():
    """Runs whose gains make them blow up (dynamic Kp = 1e12: beyond RK4's stability) and one
    that starts non-finite, in lane 0 and beside finite runs, and a group of lanes that all
    diverge: each recorded to the step its scalar run is, NaN after; the others go on."""
    fields = {"t_end": 4.0, "steady_window": [2.0, 4.0]}
    ok = load_scenario("paper/noise", fields)
    wild = load_scenario("paper/noise", fields | {"schemes.dynamic.gains.Kp": 1e12})
    prepared = [prepare(wild, "dynamic", 1), prepare(ok, "dynamic", 0), prepare(ok, "dynamic", 2),
                prepare(wild, "dynamic", 3)]  # fmt: skip
    loop = prepared[0][0]
    assert all(q[0] is loop for q in prepared)
    runs = [(x0, p, w) for _, x0, p, w in prepared]
    start_nan = runs[2][0].copy()
    start_nan[-1] = np.nan  # (a follower's controller state: the leader's pass is not touched)
    runs.insert(2, (start_nan, runs[2][1], runs[2][2]))
    for group in (runs[:4], [runs[0], runs[2], runs[4]]):
        laned = loop.simulate_many(group, lanes=4)
        for y, run in zip(laned, group, strict=True):
            ref = loop.simulate(*run)
            assert same_bits(y, ref).all()
    stops = [int(np.argmax(~np.isfinite(loop.simulate(*run)).all(axis=0))) for run in runs]
    assert stops[2] == 0 and 0 < stops[0] < loop.steps - 2 and 0 < stops[4] < loop.steps - 2
    assert np.isfinite(loop.simulate(*runs[1])).all()


def test_runs_whose_lanes_fail_are_run_one_at_a_time(monkeypatch):
    """An error of the lanes themselves (a library that does not load) costs no run: each is
    run alone, with its own result."""
    from elsync.sim.loop import CompiledLoop

    sc = load_scenario("paper/noise", {"t_end": 4.0, "steady_window": [2.0, 4.0]})
    expected = json.dumps([run_metrics(sc, "kinematic", seed) for seed in range(3)])

    def broken(self, runs, lanes=None):
        raise OSError("file too short")

    monkeypatch.setattr(CompiledLoop, "simulate_many", broken)
    assert json.dumps(run_metrics_many([(sc, "kinematic", seed) for seed in range(3)], lanes=4)) == expected


def test_metrics_batch_and_sweep_records_are_the_scalar_ones(noisy_runs, tmp_path):
    """The paths users take: run_metrics_many, run_batch and a sweep's worker, lanes against
    one run at a time; a refused task in the middle is recorded, the others run."""
    sc = load_scenario("paper/noise", {"t_end": 4.0, "steady_window": [2.0, 4.0]})
    runs = [(sc, "dynamic", seed) for seed in range(5)]
    laned = run_metrics_many(runs, lanes=4)
    assert json.dumps(laned) == json.dumps([run_metrics(sc, "dynamic", seed) for seed in range(5)])  # (NaN == NaN)
    grid = {"schemes.kinematic.gains.L2": [0.5, 1.0]}
    a = run_batch("paper/noise", seeds=3, grid=grid, lanes=1).load()
    b = run_batch("paper/noise", seeds=3, grid=grid, lanes=4).load()
    assert a.identical(b)
    source = str(tmp_path / "s.toml")
    (tmp_path / "s.toml").write_text(sc.to_toml())
    tasks = [Task(source, "kinematic", seed) for seed in range(3)]
    tasks.insert(1, Task(source, "kinematic", 0, (("schemes.kinematic.gains.L2", -1.0),)))
    records = {}
    for width in (1, 4):
        out = tmp_path / f"w{width}"
        assert sorted(execute(tasks, str(out), lanes=width)) == sorted(t.run_id for t in tasks)
        failed = json.loads((out / "runs" / tasks[1].run_id / "failed.json").read_text())
        assert "L2" in failed["reason"]
        records[width] = [json.loads((out / "runs" / t.run_id / "metrics.json").read_text()) for t in tasks[::2]]
        for r in records[width]:
            r.pop("worker_pid")
    assert json.dumps(records[1]) == json.dumps(records[4])


def test_a_diverging_run_in_a_batch_is_its_own_failure():
    sc = load_scenario("paper/noise", {"t_end": 4.0, "steady_window": [2.0, 4.0]})
    wild = load_scenario("paper/noise", {"t_end": 4.0, "steady_window": [2.0, 4.0], "schemes.dynamic.gains.Kp": 1e12})
    results = run_metrics_many([(sc, "dynamic", 0), (wild, "dynamic", 0), (sc, "dynamic", 1)], lanes=4)
    assert isinstance(results[1], SimulationDiverged)
    assert json.dumps([results[0], results[2]]) == json.dumps([run_metrics(sc, "dynamic", s) for s in (0, 1)])


@pytest.mark.parametrize("bad", [0, 3, 32, True, 2.0, "4"])
def test_a_lane_width_that_is_not_a_power_of_two_is_refused(bad):
    with pytest.raises(InputError, match="lanes must be a power of two from 1 to 16"):
        lanes.check_lanes(bad)


def test_elsync_lanes_sets_the_default_width(monkeypatch):
    monkeypatch.setenv("ELSYNC_LANES", "2")
    assert lanes.default_lanes() == 2
    monkeypatch.setenv("ELSYNC_LANES", "three")
    with pytest.raises(InputError, match="ELSYNC_LANES must be a power of two"):
        lanes.default_lanes()
    monkeypatch.delenv("ELSYNC_LANES")
    assert lanes.default_lanes() == lanes.isa()[0] in (2, 4, 8)
