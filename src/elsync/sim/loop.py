"""Closed loops: one CasADi right-hand side, a fixed-step RK4 step, compiled over the horizon.

A loop is described by a :class:`LoopSpec` (symbols, right-hand side, recorded signals, the
parameter and per-step input slots). :func:`compiled_loop` turns it into a native function of
``(x0, t_grid, w, p)`` that returns every recorded signal at every step: the RK4 step, compiled
with a C loop over the horizon (:func:`driver_source`), so the whole run is one C call — two
where the loop has a leader of its own, whose pass the runs with the same leader share
(:class:`_Split`). Per-step inputs ``w`` (noise samples, force bias noise) are held constant
over each step.
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import casadi as ca
import numpy as np

from elsync._caches import register, register_mapping
from elsync.errors import InputError, SimulationDiverged
from elsync.sim import cf
from elsync.sim import lanes as lanes_mod
from elsync.sim.compile import compile_functions, compile_many, jit_enabled, load_tagged, store_tagged, tagged_library
from elsync.sim.integrate import rk4, rk4_stages, rk4_tableau
from elsync.sim.params import Slots

if TYPE_CHECKING:  # (xarray costs 0.3 s to import: where a dataset is built)
    import xarray as xr

T = TypeVar("T")


@dataclass(frozen=True)
class Signal:
    """A recorded signal: ``dims`` is ``("dof",)`` for per-DOF vectors, ``("joint",)`` for an
    arm's joint-space vectors, ``("pose",)`` for a pose that is not a vector of the DOFs (an
    arm's position and quaternion), or ``()`` for scalars; ``follower``: whose it is, in a loop of
    several followers (their signals of one name are stacked along a ``follower`` dimension)."""

    name: str
    size: int
    units: tuple[str, ...] | str
    description: str
    dims: tuple[str, ...] = ("dof",)
    follower: str = ""


@dataclass
class HeldStep:
    """A sampled-data step: the plants (``Xp``, the first entries of the state) advanced by RK4 of
    ``rhs`` under the input ``u`` held at ``value`` (computed at t_k), the controller's states set
    to ``controller_next``. ``rhs`` is written in ``t``, ``Xp``, ``u`` and the loop's parameter and
    per-step-input symbols; ``value`` and ``controller_next`` in the loop's ``t`` and ``X``."""

    Xp: ca.SX
    u: ca.SX
    rhs: ca.SX
    value: ca.SX
    controller_next: ca.SX


@dataclass
class LeadView:
    """How the rest of a loop reads its leading states (:attr:`LoopSpec.lead`): through ``u``, a
    symbol standing for ``value``, an expression of them (an arm leader's pose from its joints).
    ``rhs`` and ``signals`` are the loop's right-hand side and recorded signals written in ``u``
    (the loop's own are the same with ``value`` substituted), so that a compiled loop computes
    ``value`` in the leader's own pass (:class:`_Split`)."""

    u: ca.SX
    value: ca.SX
    rhs: ca.SX
    signals: list[ca.SX]


@dataclass
class LoopSpec:
    """Everything a compiled loop is made of. ``rhs`` and each recorded expression are written
    in the symbols ``t``, ``X`` (the stacked state), ``params.symbol()`` and ``exo.symbol()``."""

    name: str
    key: str
    t: ca.SX
    X: ca.SX
    states: list[tuple[str, int]]
    rhs: ca.SX
    signals: list[tuple[Signal, ca.SX]]
    params: Slots
    exo: Slots
    dof_names: tuple[str, ...]
    attrs: dict = field(default_factory=dict)
    step: ca.SX | None = None  # the next state, when the loop is not one RK4 step of ``rhs``
    joint_names: tuple[str, ...] = ()  # an arm's joints (the "joint" dimension)
    pose_names: tuple[str, ...] = ()  # a pose's components where it is not a vector of the DOFs ("pose")
    held: HeldStep | None = None  # what ``step`` is made of, for a sampled loop
    # the leading states that form a system of their own (the leader: its right-hand side reads
    # no other state and no per-step input): compiled loops step it apart, once per leader
    lead: tuple[str, ...] = ()
    lead_view: LeadView | None = None  # the rest written in the leader's output (else in its states)
    lead_key: str = ""  # the leading block's own structure: loops that agree on it share its passes
    streams: dict[str, int] = field(default_factory=dict)  # per-step input slot -> its random stream
    followers: tuple[str, ...] = ()  # the followers' names, in a loop of several
    parts: Any = None  # the assembly's typed parts (elsync.sim.assemble.LoopParts)

    def state_index(self, name: str) -> slice:
        offset = 0
        for nm, size in self.states:
            if nm == name:
                return slice(offset, offset + size)
            offset += size
        raise KeyError(name)

    def pack_state(self, values: dict[str, np.ndarray]) -> np.ndarray:
        parts = []
        for nm, size in self.states:
            if nm not in values:
                raise InputError(f"initial state of {self.name}: no value for {nm}")
            arr = np.asarray(values[nm], dtype=float).reshape(-1)
            if arr.size != size:
                raise InputError(f"initial state {nm} must have length {size}, got {arr.size}")
            parts.append(arr)
        return np.concatenate(parts)


def check_memory(spec: LoopSpec, dt: float, steps: int) -> None:
    """Refuse a horizon whose recorded signals and per-step inputs would not fit in half of this
    machine's memory, with the size it would need (before anything is compiled or allocated)."""
    per_step = sum(sig.size for sig, _ in spec.signals) + spec.exo.size + spec.X.numel() + 1
    need = 8.0 * per_step * (steps + 1)
    try:
        have = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # (not a POSIX system)
        have = 16 << 30
    if need > 0.5 * have:
        raise InputError(f"t_end / dt: {steps:.3g} steps of dt = {dt:g} s ({steps * dt:g} s) would need "
                         f"{need / 2**30:.3g} GiB for the {per_step} numbers recorded a step, more than half of "
                         f"this machine's {have / 2**30:.1f} GiB: shorten t_end or lengthen dt")  # fmt: skip


def horizon_steps(t_end: float, dt: float) -> int:
    """Number of RK4 steps; refuses ``dt ≤ 0`` and a horizon that is not a whole number of steps."""
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be a positive number of seconds, got {dt!r}")
    if not (isinstance(t_end, int | float) and math.isfinite(t_end) and t_end > 0):
        raise InputError(f"t_end must be a positive number of seconds, got {t_end!r}")
    steps = round(t_end / dt)
    if steps < 1 or abs(steps * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise InputError(f"t_end = {t_end} s is not a whole number of steps of dt = {dt} s")
    return steps


INLINE_LIMIT = 5_000  # right-hand sides larger than this (instructions; a ship has ~600) are called, not inlined
CHUNK = 1000  # steps per virtual-machine call: mapaccum builds in 0.03 s for 10³ steps, 0.6 s for 10⁴


class _Call:
    """A native function called through CasADi's zero-copy ``Function.buffer``: converting
    results from DM cost four times the simulation itself (39 ms against 9 ms a run)."""

    def __init__(self, fun: ca.Function) -> None:
        self.fun = fun
        self.buf, self.trigger = fun.buffer()

    def __call__(self, args: list[np.ndarray], results: list[np.ndarray]) -> None:
        for i, a in enumerate(args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(results):
            self.buf.set_res(i, memoryview(r))
        self.trigger()


def step_function(spec: LoopSpec, dt: float) -> ca.Function:
    """The RK4 step ``(X, t, w, p) -> (X⁺, y)``, symbolic."""
    p, w = spec.params.symbol(), spec.exo.symbol()
    y = ca.vertcat(*(expr for _, expr in spec.signals))
    n_x = spec.X.numel()
    name = f"elsync_{spec.name}_step"
    X, t, W, P = ca.MX.sym("X", n_x), ca.MX.sym("t"), ca.MX.sym("w", w.numel()), ca.MX.sym("p", p.numel())

    def signals() -> ca.MX:
        return ca.Function(f"elsync_{spec.name}_signals", [spec.X, spec.t, w, p], [ca.cse(y)])(X, t, W, P)

    # Large right-hand sides (an arm's) are called by the four RK4 stages, not inlined in them: a
    # quarter of the C code to compile, and the stages shared little anyway.
    held = spec.held
    if held is not None:  # a sampled loop: the plants under the input held at its t_k value
        plants = ca.Function(f"elsync_{spec.name}_plants", [spec.t, held.Xp, held.u, w, p], [ca.cse(held.rhs)])
        if plants.n_instructions() > INLINE_LIMIT:
            at_k = ca.Function(f"elsync_{spec.name}_held", [spec.X, spec.t, w, p],
                               [ca.cse(ca.vertcat(held.value, held.controller_next))])(X, t, W, P)  # fmt: skip
            n_u, n_p = held.u.numel(), held.Xp.numel()
            x_next = ca.vertcat(_rk4_calls(plants, t, X[:n_p], dt, at_k[:n_u], W, P)[0], at_k[n_u:])
            return ca.Function(name, [X, t, W, P], [x_next, signals()])
    else:
        rhs = ca.Function(f"elsync_{spec.name}_rhs", [spec.t, spec.X, w, p], [ca.cse(spec.rhs)])
        if rhs.n_instructions() > INLINE_LIMIT:
            return ca.Function(name, [X, t, W, P], [_rk4_calls(rhs, t, X, dt, W, P)[0], signals()])
    x_next = rk4(spec.rhs, spec.t, spec.X, dt) if spec.step is None else spec.step
    # one graph for the step and the recorded signals, common subexpressions merged: the
    # signals at t_k share most of their terms with the first RK4 stage
    both = ca.cse(ca.vertcat(x_next, y))
    return ca.Function(name, [spec.X, spec.t, w, p], [both[:n_x], both[n_x:]])


def _rk4_calls(f: ca.Function, t: ca.MX, z: ca.MX, h: float, *held: ca.MX,
               given: list[ca.MX] | None = None) -> tuple[ca.MX, list[ca.MX]]:  # fmt: skip
    """:func:`~elsync.sim.integrate.rk4_stages` of ``ż = f(t, z, [u_i,] *held)`` by four calls to
    ``f`` (the ``held`` arguments constant over the step, ``given`` one value a stage), not
    inlining ``f``."""

    def stage(i: int, tt: ca.MX, zz: ca.MX) -> ca.MX:
        return f(tt, zz, *([] if given is None else [given[i]]), *held)

    return rk4_tableau(stage, t, z, h)


def _chunked(spec: LoopSpec, step: ca.Function) -> ca.Function:
    """The ``CHUNK``-step accumulation ``(X0, T, W, p) -> (X_end, Y)`` of ``step``: the horizon
    in CasADi's virtual machine, where no compiler is (compiled loops use :func:`driver_source`)."""
    p, w = spec.params.symbol(), spec.exo.symbol()
    n_x = spec.X.numel()
    horizon = step.mapaccum("horizon", CHUNK)
    X0 = ca.MX.sym("X0", n_x)
    T = ca.MX.sym("T", 1, CHUNK)
    W = ca.MX.sym("W", w.numel(), CHUNK)
    P = ca.MX.sym("P", p.numel())
    Xs, Y = horizon(X0, T, W, P)
    return ca.Function(f"elsync_{spec.name}_chunk", [X0, T, W, P], [Xs[:, -1], Y])


def driver_source(step: ca.Function) -> str:
    """C for the whole horizon, appended to the step's generated code:
    ``NAME_run(x0, t, W, p, n, Y, x_end, iw, w, S)`` steps ``n`` times, writing each step's signals
    straight into ``Y`` (``mapaccum``'s nested copies made a ship run 1.27× slower) and stopping
    after the first non-finite state has been recorded; ``S``: a second per-step input, for a
    step with five inputs (:class:`_Split`'s ``rest``). Returns the steps done, −1 on an error."""
    name = step.name()
    n_x, n_w, n_y = step.nnz_in(0), step.nnz_in(2), step.nnz_out(1)
    second = f"arg[4] = S + k * {step.nnz_in(4)};" if step.n_in() == 5 else ""
    return f"""
CASADI_SYMBOL_EXPORT long long {name}_run(const casadi_real* x0, const casadi_real* t, const casadi_real* W,
    const casadi_real* p, long long n, casadi_real* Y, casadi_real* x_end, casadi_int* iw, casadi_real* w,
    const casadi_real* S) {{
  const casadi_real* arg[{step.sz_arg()}];
  casadi_real* res[{step.sz_res()}];
  casadi_real xa[{max(n_x, 1)}], xb[{max(n_x, 1)}];
  casadi_real *x = xa, *xn = xb, *swap;
  long long k, i;
  int bad;
  for (i = 0; i < {n_x}; ++i) x[i] = x0[i];
  for (k = 0; k < n; ++k) {{
    bad = 0;
    for (i = 0; i < {n_x}; ++i) bad |= !isfinite(x[i]);
    arg[0] = x; arg[1] = t + k; arg[2] = W + k * {n_w}; arg[3] = p; {second}
    res[0] = xn; res[1] = Y + k * {n_y};
    if ({name}(arg, res, iw, w, 0)) return -1;
    swap = x; x = xn; xn = swap;
    if (bad) {{ ++k; break; }}
  }}
  for (i = 0; i < {n_x}; ++i) x_end[i] = x[i];
  return k;
}}
"""


class _Driver:
    """:func:`driver_source`'s function, called through ctypes on numpy buffers."""

    def __init__(self, lib: Path, step: ca.Function) -> None:
        self._lib = ctypes.CDLL(str(lib))
        self.fun = getattr(self._lib, f"{step.name()}_run")
        self.fun.restype = ctypes.c_longlong
        self.fun.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_longlong] + [ctypes.c_void_p] * 5
        self.sz_iw, self.sz_w = step.sz_iw(), step.sz_w()

    def __call__(self, x0: np.ndarray, t: np.ndarray, w: np.ndarray, p: np.ndarray, y: np.ndarray,
                 s: np.ndarray | None = None) -> int:  # fmt: skip
        x_end = np.empty_like(x0)
        iw, work = np.zeros(self.sz_iw + 1, dtype=np.int64), np.zeros(self.sz_w + 1)
        args = (x0, t, w, p)
        k = self.fun(*(a.ctypes.data for a in args), t.size, y.ctypes.data, x_end.ctypes.data,
                     iw.ctypes.data, work.ctypes.data, None if s is None else s.ctypes.data)  # fmt: skip
        if k < 0:
            raise RuntimeError(f"{self.fun.__name__} failed")
        return int(k)


@dataclass(frozen=True)
class _Split:
    """A loop whose leading states (``spec.lead``, the leader) form a system of their own, run
    as two compiled steps: ``lead (XL, t, w0, pL) -> (XL⁺, s)`` steps that system alone (``pL``:
    ``p[plan.p_index]``, the parameters it reads), ``s`` being what the rest reads of it (its
    output, :class:`LeadView`) at each of the four RK4 stages, then its own recorded signals;
    ``rest (XF, t, w, p, s) -> (XF⁺, y)`` steps the rest with those as per-step inputs and
    records every signal (the leader's copied from ``s``). The same arithmetic as the joint
    step, so the same numbers; the leader's pass depends only on ``pL`` and its initial state,
    so the runs of a Monte Carlo compute it once (:func:`_lead_pass`)."""

    plan: _Plan
    lead: _Driver
    rest: _Driver


@dataclass(frozen=True)
class _Plan:
    """How a loop splits (:class:`_Split`): ``n_lead`` leading states; ``own[i]``: signal i is
    the leader's alone; the rest reads ``view.u[needed_u]`` and the leading states
    ``needed_x``; ``p_index``: the parameters the leader's pass reads; ``n_s``: the numbers it
    passes to the rest a step."""

    view: LeadView
    n_lead: int
    own: tuple[bool, ...]
    needed_u: tuple[int, ...]
    needed_x: tuple[int, ...]
    p_index: tuple[int, ...]
    n_s: int


def _reads(expr: ca.SX, v: ca.SX) -> tuple[set[int], set[int]]:
    """Which entries of ``expr`` depend on which entries of the symbols ``v``: (rows, columns)
    of its Jacobian's sparsity (one pass over the graph; ``depends_on`` element by element took
    0.25 s on a Puma loop)."""
    if expr.numel() == 0 or v.numel() == 0:
        return set(), set()
    sp = ca.jacobian_sparsity(expr, v)
    return set(sp.row()), set(sp.get_col())


def _split_plan(spec: LoopSpec) -> _Plan | None:
    """The :class:`_Plan` of a loop, or None where it does not split (no ``lead``, a sampled
    loop, or a leading block that reads the other states or the per-step inputs)."""
    if not spec.lead or spec.step is not None or tuple(nm for nm, _ in spec.states[: len(spec.lead)]) != spec.lead:
        return None
    view = spec.lead_view or LeadView(ca.SX(0, 1), ca.SX(0, 1), spec.rhs, [expr for _, expr in spec.signals])
    n_lead = sum(size for _, size in spec.states[: len(spec.lead)])
    XL, XF = spec.X[:n_lead], spec.X[n_lead:]
    others = ca.vertcat(XF, spec.exo.symbol())
    if _reads(spec.rhs[:n_lead], others)[0]:
        return None
    rows, _ = _reads(ca.vertcat(*view.signals), others)
    bounds = np.cumsum([0] + [e.numel() for e in view.signals])
    own = tuple(not any(lo <= r < hi for r in rows) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True))
    reads = ca.vertcat(view.rhs[n_lead:], *(expr for expr, o in zip(view.signals, own, strict=True) if not o))
    needed_u = tuple(sorted(_reads(reads, view.u)[1]))
    needed_x = tuple(sorted(_reads(reads, XL)[1]))
    y_lead = [expr for (_, expr), o in zip(spec.signals, own, strict=True) if o]
    p_index = tuple(sorted(_reads(ca.vertcat(spec.rhs[:n_lead], view.value, *y_lead), spec.params.symbol())[1]))
    n_s = 4 * (len(needed_u) + len(needed_x)) + sum(e.numel() for e in y_lead)
    return _Plan(view, n_lead, own, needed_u, needed_x, p_index, n_s)


def _split_functions(spec: LoopSpec, dt: float, plan: _Plan) -> tuple[ca.Function, ca.Function]:
    """The two steps of :class:`_Split`, symbolic."""
    p, w, t = spec.params.symbol(), spec.exo.symbol(), spec.t
    view, n_lead, own = plan.view, plan.n_lead, plan.own
    XL, XF = spec.X[:n_lead], spec.X[n_lead:]
    fL, fF = spec.rhs[:n_lead], view.rhs[n_lead:]
    y_lead = ca.vertcat(*(expr for (_, expr), o in zip(spec.signals, own, strict=True) if o))
    # what the rest reads of the leader, as symbols and as a function of the leading states
    u = ca.vertcat(*(view.u[i] for i in plan.needed_u), *(XL[i] for i in plan.needed_x))
    value = ca.Function("lead_value", [XL, p], [ca.vertcat(*(view.value[i] for i in plan.needed_u),
                                                         *(XL[i] for i in plan.needed_x))])  # fmt: skip
    m = u.numel()
    S = ca.SX.sym("s", plan.n_s)
    given = [S[i * m : (i + 1) * m] for i in range(4)]
    rows, offset = [], 4 * m
    for expr, o in zip(view.signals, own, strict=True):
        if o:  # the leader's own signal, from its pass
            rows.append(S[offset : offset + expr.numel()])
            offset += expr.numel()
        else:
            rows.append(ca.substitute(expr, u, given[0]))
    y = ca.vertcat(*rows)
    w0 = ca.SX.sym("w0", 0)
    # the leader's pass reads p[plan.p_index] alone, given to it as a vector of its own: its code
    # is then the same in every loop of the same leader, whatever the followers' slots, and one
    # library serves them all (build_library's cache is by the source: a Puma's leader is half
    # of its loop's C, 4 s of gcc)
    p_lead = ca.SX.sym("p", len(plan.p_index))
    p_at = ca.SX.zeros(p.numel())
    for i, k in enumerate(plan.p_index):
        p_at[k] = p_lead[i]
    fL, y_lead, value = ca.substitute([fL, y_lead, value(XL, p)], [p], [p_at])
    value = ca.Function("lead_value", [XL, p_lead], [value])
    names = LEAD, f"elsync_{spec.name}_rest"
    lead_rhs = ca.Function(f"{names[0]}_rhs", [t, XL, p_lead], [ca.cse(fL)])
    rest_rhs = ca.Function(f"{names[1]}_rhs", [t, XF, u, w, p], [ca.cse(fF)])
    if lead_rhs.n_instructions() > INLINE_LIMIT:  # an arm: the stages call the right-hand side
        XLm, Tm, W0m = ca.MX.sym("XL", n_lead), ca.MX.sym("t"), ca.MX.sym("w0", 0)
        Pm = ca.MX.sym("p", p_lead.numel())
        XL_next, stages = _rk4_calls(lead_rhs, Tm, XLm, dt, Pm)
        own_y = ca.Function(f"{names[0]}_signals", [XL, t, p_lead], [ca.cse(y_lead)])(XLm, Tm, Pm)
        passed = ca.vertcat(*(value(z, Pm) for z in stages), own_y)
        lead = ca.Function(names[0], [XLm, Tm, W0m, Pm], [XL_next, passed])
    else:
        XL_next, stages = rk4_stages(fL, t, XL, dt)
        both = ca.cse(ca.vertcat(XL_next, *(value(z, p_lead) for z in stages), y_lead))
        lead = ca.Function(names[0], [XL, t, w0, p_lead], [both[:n_lead], both[n_lead:]])
    n_rest = XF.numel()
    if rest_rhs.n_instructions() > INLINE_LIMIT:
        XFm, Tm, Wm = ca.MX.sym("XF", n_rest), ca.MX.sym("t"), ca.MX.sym("w", w.numel())
        Pm, Sm = ca.MX.sym("p", p.numel()), ca.MX.sym("s", S.numel())
        given_m = [Sm[i * m : (i + 1) * m] for i in range(4)]
        XF_next, _ = _rk4_calls(rest_rhs, Tm, XFm, dt, Wm, Pm, given=given_m)
        y_m = ca.Function(f"{names[1]}_signals", [XF, t, w, p, S], [ca.cse(y)])(XFm, Tm, Wm, Pm, Sm)
        rest = ca.Function(names[1], [XFm, Tm, Wm, Pm, Sm], [XF_next, y_m])
    else:
        both = ca.cse(ca.vertcat(rk4(fF, t, XF, dt, given=(u, given)), y))
        rest = ca.Function(names[1], [XF, t, w, p, S], [both[:n_rest], both[n_rest:]])
    return lead, rest


@dataclass
class _Native:
    """A compiled structure: a :class:`_Split`, or the joint step with its horizon driver, or
    (in the virtual machine) the joint step with its ``mapaccum`` chunk."""

    split: _Split | None = None
    step: ca.Function | None = None
    driver: _Driver | None = None
    chunk: ca.Function | None = None


_compiled: dict[tuple, _Native] = {}
register_mapping(_compiled)


LEAD = "elsync_lead"  # (one name for every leader's pass: the same code, the same library)


def _libraries(spec: LoopSpec, tag: str, split: bool) -> list[tuple[list[str], str]]:
    """The libraries of a compiled structure: the functions each holds and the tag it is stored
    under (a split loop's leader's pass and rest in two: the first shared by the loops of one
    leader)."""
    if split:
        return [([LEAD], f"{tag}|lead"), ([f"elsync_{spec.name}_rest"], f"{tag}|rest")]
    return [([f"elsync_{spec.name}_step"], tag)]


def _native(spec: LoopSpec, dt: float, tag: str) -> _Native:
    """Compile (or load, by ``tag``: building the steps costs more than loading) a structure."""
    plan = _split_plan(spec) if jit_enabled() else None
    if plan is not None:
        tagged = _libraries(spec, tag, split=True)
        libs = [load_tagged(*lib) for lib in tagged]
        if None in libs:
            steps = _split_functions(spec, dt, plan)
            missing = [([step], t, driver_source(step))
                       for lib, step, (_, t) in zip(libs, steps, tagged, strict=True) if lib is None]  # fmt: skip
            compiled = iter(compile_many(missing))  # (the leader's and the rest's gcc side by side)
            libs = [lib or next(compiled) for lib in libs]
        ((lead,), lead_lib), ((rest,), rest_lib) = libs
        if lead_lib is not None and rest_lib is not None:
            return _Native(split=_Split(plan, _Driver(lead_lib, lead), _Driver(rest_lib, rest)))
    (cached,) = (load_tagged(*lib) for lib in _libraries(spec, tag, split=False))
    if cached is not None:
        (step,), lib = cached
    else:
        step = step_function(spec, dt)
        (step,), lib = compile_functions([step], tag=tag, extra=driver_source(step))
    if lib is not None:
        return _Native(step=step, driver=_Driver(lib, step))
    return _Native(step=step, chunk=_chunked(spec, step))


_laned: dict[tuple, lanes_mod.LaneDriver | None] = {}
register_mapping(_laned)
_laned_lock = threading.Lock()  # (a Dask worker may run several threads: one build a structure)


def _lane_native(spec: LoopSpec, dt: float, tag: str, native: _Native, lanes: int) -> lanes_mod.LaneDriver | None:
    """The loop's step over ``lanes`` lanes (:mod:`elsync.sim.lanes`): the rest's step of a split
    loop (the leader's pass stays shared and scalar), else the joint step; None where it cannot
    be written so (a large arm's step of calls, the virtual machine), whose runs go one at a
    time. Loaded by ``tag`` where it was built before (building the steps costs more)."""
    if native.chunk is not None:
        return None
    name = f"elsync_{spec.name}_rest" if native.split is not None else f"elsync_{spec.name}_step"
    lane_tag = f"{tag}|lanes={lanes}|{' '.join(lanes_mod.lane_flags())}"
    lib = tagged_library(f"{name}_lanes", lane_tag)
    if not lib.exists():  # (the steps built again: the native ones are compiled, not SX)
        if native.split is not None:  # (its plan from this spec: the native may be another build's of the structure)
            step = _split_functions(spec, dt, _split_plan(spec))[1]
        else:
            step = step_function(spec, dt)
        try:
            built = lanes_mod.lane_library([step], lanes)
        except lanes_mod.NotLaneable:
            return None
        if built is None:
            return None
        store_tagged(built, f"{name}_lanes", lane_tag)
    return lanes_mod.LaneDriver(lib, name, lanes)


# leader passes kept per process, the latest first (a 100 s ship run: 2.5 MB, a 20 s Puma: 6.7 MB)
LEAD_BYTES = 128 << 20
_lead_runs: OrderedDict[tuple, np.ndarray] = OrderedDict()
_lead_lock = threading.Lock()


def _lead_pass(lead_key: tuple, split: _Split, x0: np.ndarray, p: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """The leader's pass of a split loop, computed once per leader structure (``lead_key``),
    horizon, leader parameters and initial state (its output is read-only)."""
    p_lead = p[list(split.plan.p_index)]  # (what the pass reads, and all it is given)
    key = (lead_key, t_grid.size, p_lead.tobytes(), x0.tobytes())
    with _lead_lock:
        s = _lead_runs.get(key)
        if s is not None:
            _lead_runs.move_to_end(key)
            return s
    n_s = split.plan.n_s
    s = np.empty(n_s * t_grid.size)
    done = split.lead(x0, t_grid, np.empty(0), p_lead, s)
    s[done * n_s :] = np.nan  # a leader that diverged: the rest's inputs are NaN from there
    s.flags.writeable = False
    with _lead_lock:  # (a Dask worker may run several threads)
        _lead_runs[key] = s
        while _lead_runs and sum(a.nbytes for a in _lead_runs.values()) > LEAD_BYTES:
            _lead_runs.popitem(last=False)  # the oldest; a pass larger than the budget is not kept
    return s


@register
def clear_lead_runs() -> None:
    """Forget every cached leader pass (what a first run of a scenario costs is then measured)."""
    with _lead_lock:
        _lead_runs.clear()


class CompiledLoop:
    """A :class:`LoopSpec` compiled for a step ``dt``, run for ``steps`` steps.

    Compiled, the whole horizon is one native call (:func:`driver_source`) that stops after the
    first non-finite state; a loop with a leader of its own (``spec.lead``) is two such calls,
    the leader's pass shared by every run with the same leader (:class:`_Split`). In the
    virtual machine the step is ``mapaccum``-ed over ``CHUNK`` steps a call, and a run stops at
    the end of the chunk that became non-finite. None depends on the horizon: one compile
    serves every ``t_end``."""

    def __init__(self, spec: LoopSpec, dt: float, steps: int) -> None:
        check_memory(spec, dt, steps)
        self.spec, self.dt, self.steps = spec, dt, steps
        self.time = np.arange(steps + 1) * dt  # record t_0 … t_N
        self.tag = f"{spec.key}|{spec.params.structure()}|{spec.exo.structure()}|dt={dt!r}|driver"
        key = (self.tag, jit_enabled())
        if key not in _compiled:
            _compiled[key] = _native(spec, dt, self.tag)
        self.native = _compiled[key]
        self.compiled = self.native.chunk is None
        if self.native.split is not None:
            # what the leader's pass is: the leader's structure and step, what it passes on (the
            # same for every scheme, baseline or follower of one leader; else the loop's own tag)
            plan = self.native.split.plan
            own = tuple(sig.name for (sig, _), o in zip(spec.signals, plan.own, strict=True) if o)
            read = spec.params.names_of(plan.p_index)
            self.lead_key = (spec.lead_key or self.tag, repr(dt), INLINE_LIMIT, own, read, plan.needed_u,
                             plan.needed_x, plan.n_s)  # fmt: skip
        self.n_x, self.n_p = spec.X.numel(), spec.params.symbol().numel()
        self.n_w, self.n_y = spec.exo.symbol().numel(), sum(sig.size for sig, _ in spec.signals)

    def libraries(self) -> list[Path]:
        """The compiled libraries this structure is loaded from by its tag (none in the virtual
        machine): what a later process needs on disk to skip compiling it."""
        if not self.compiled:
            return []
        return [tagged_library(names[0], tag)  # (load_tagged's: the first name's)
                for names, tag in _libraries(self.spec, self.tag, split=self.native.split is not None)]

    def simulate(self, x0: np.ndarray, p: np.ndarray, w: np.ndarray) -> np.ndarray:
        """All recorded signals stacked, shape (n_signals_total, steps + 1). Stops after the
        first non-finite state (the chunk, in the virtual machine); the rest is NaN."""
        n_rec, n_y, n_x, n_w = self.steps + 1, self.n_y, self.n_x, self.n_w
        x, p, w_flat = self._inputs(x0, p, w)
        nat = self.native
        if nat.split is not None or nat.driver is not None:
            out = np.empty(n_y * n_rec)  # written by the driver: no NaN pass over all of it (4 % of a run)
            if nat.split is not None:
                n_lead = nat.split.plan.n_lead
                s = _lead_pass(self.lead_key, nat.split, x[:n_lead], p, self.time)
                done = nat.split.rest(x[n_lead:], self.time, w_flat, p, out, s)
            else:
                done = nat.driver(x, self.time, w_flat, p, out)
            out[done * n_y :] = np.nan
            return out.reshape(n_y, n_rec, order="F")
        out = np.full(n_y * n_rec, np.nan)
        chunk, step = _Call(nat.chunk), _Call(nat.step)
        x_next = np.empty(n_x)
        k = 0
        while k + CHUNK <= n_rec:
            chunk([x, self.time[k : k + CHUNK], w_flat[k * n_w : (k + CHUNK) * n_w], p],
                  [x_next, out[k * n_y : (k + CHUNK) * n_y]])  # fmt: skip
            x, x_next = x_next, x
            k += CHUNK
            if not np.isfinite(x).all():
                return out.reshape(n_y, n_rec, order="F")
        t = np.empty(1)
        while k < n_rec:
            t[0] = self.time[k]
            step([x, t, w_flat[k * n_w : (k + 1) * n_w], p], [x_next, out[k * n_y : (k + 1) * n_y]])
            x, x_next = x_next, x
            k += 1
        return out.reshape(n_y, n_rec, order="F")

    def _inputs(self, x0: np.ndarray, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A run's initial state, parameters and per-step inputs checked and laid out as the
        drivers read them (contiguous; ``w`` step after step)."""
        x = np.array(x0, dtype=float).reshape(-1)
        p = np.ascontiguousarray(p, dtype=float).reshape(-1)
        w = np.asfortranarray(w, dtype=float)
        for label, arr, size in (("x0", x, self.n_x), ("p", p, self.n_p)):
            if arr.size != size:
                raise InputError(f"{label} needs {size} numbers, got {arr.size}")
        if w.shape != (self.n_w, self.steps + 1):
            raise InputError(f"w must have shape ({self.n_w}, {self.steps + 1}), got {w.shape}")
        return x, p, np.ascontiguousarray(w.reshape(-1, order="F"))

    def lane_driver(self, lanes: int) -> lanes_mod.LaneDriver | None:
        """This loop's step over ``lanes`` lanes, compiled on first use; None where its runs go
        one at a time (``lanes`` 1, a step that is not an SX function, no compiler)."""
        if lanes == 1:
            return None
        key = (self.tag, jit_enabled(), lanes)
        with _laned_lock:
            if key not in _laned:
                _laned[key] = _lane_native(self.spec, self.dt, self.tag, self.native, lanes)
            return _laned[key]

    def simulate_many(self, runs: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                      lanes: int | None = None) -> list[np.ndarray]:  # fmt: skip
        """:meth:`simulate` of each ``(x0, p, w)``, ``lanes`` runs at a time in SIMD lanes
        (:mod:`elsync.sim.lanes`; default: this CPU's width, ``ELSYNC_LANES``; 1: one run at a
        time). Each run's signals are its scalar run's, bit for bit (the exceptions C allows:
        :mod:`elsync.sim.lanes`); a run that diverges stops where its scalar run does, the others
        go on. A loop the lanes do not take (:meth:`lane_driver` None) runs one at a time."""
        width = lanes_mod.lane_width(lanes)
        driver = self.lane_driver(width) if len(runs) > 1 else None
        if driver is None:
            return [self.simulate(*run) for run in runs]
        n_rec, n_y = self.steps + 1, self.n_y
        split = self.native.split
        out: list[np.ndarray] = []
        for start in range(0, len(runs), width):
            if start + 1 == len(runs):  # a last run alone: no lanes to fill with copies of it
                out.append(self.simulate(*runs[start]))
                break
            group = [self._inputs(*run) for run in runs[start : start + width]]
            ys = [np.empty(n_y * n_rec) for _ in group]
            if split is not None:
                n_lead = split.plan.n_lead
                s = [_lead_pass(self.lead_key, split, x[:n_lead], p, self.time) for x, p, _ in group]
                x0 = [np.ascontiguousarray(x[n_lead:]) for x, _, _ in group]
            else:
                s, x0 = None, [x for x, _, _ in group]
            done = driver(x0, self.time, [w for _, _, w in group], [p for _, p, _ in group], ys, s)
            for y, k in zip(ys, done, strict=True):  # (written signal by signal: what the metrics read)
                y = y.reshape(n_y, n_rec)
                y[:, int(k) :] = np.nan
                out.append(y)
        return out

    def dataset(self, y: np.ndarray, attrs: dict) -> xr.Dataset:
        """Split the stacked output into a labelled dataset; raise on the first non-finite value,
        carrying the finite part."""
        bad = ~np.isfinite(y)
        stop = y.shape[1]
        bad_signal = None
        if bad.any():
            stop = int(np.argmax(bad.any(axis=0)))
            row = int(np.argmax(bad[:, stop]))
            bad_signal, whose = self._signal_of_row(row)
            detail = f" (follower {whose})" if whose else ""
            if stop > 0:  # what had grown most the step before: the cause, more often than the first signal named
                last = np.abs(y[:, stop - 1])
                name, of = self._signal_of_row(int(np.argmax(last)))
                detail += (f"; at t = {self.time[stop - 1]:.6g} s the largest was '{name}'"
                           f"{f' (follower {of})' if of else ''}, {last.max():.3g}")  # fmt: skip
        ds = self._to_dataset(y[:, :stop], attrs)
        if bad_signal is not None:
            raise SimulationDiverged(float(self.time[stop]), bad_signal, partial=ds, detail=detail)
        return ds

    def arrays(self, y: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Named per-DOF signals of a finite run as (time × dof) views of ``y`` (no dataset);
        a non-finite run raises with its dataset, as :meth:`dataset` does."""
        if not np.isfinite(y).all():
            self.dataset(y, {})
        rows, offset = {}, 0
        for sig, _ in self.spec.signals:
            rows[sig.name] = slice(offset, offset + sig.size)
            offset += sig.size
        return {n: y[rows[n]].T for n in names}

    def units(self, name: str) -> tuple[str, ...]:
        """The unit of each DOF of signal ``name`` (UDUNITS)."""
        sig = next(sig for sig, _ in self.spec.signals if sig.name == name)
        return _units_of(sig)

    def _signal_of_row(self, row: int) -> tuple[str, str]:
        """The name of the signal a row of the stacked output belongs to, and its follower's
        (empty in a loop of one)."""
        offset = 0
        for sig, _ in self.spec.signals:
            if row < offset + sig.size:
                return sig.name, sig.follower
            offset += sig.size
        raise IndexError(row)

    def _to_dataset(self, y: np.ndarray, attrs: dict) -> xr.Dataset:
        """The run as a CF dataset (:mod:`elsync.sim.cf`): a signal over DOFs of different units
        recorded as one variable per unit."""
        import xarray

        from elsync._xarray import defer_dask

        defer_dask()  # (xarray imports dask.array for its type otherwise: most of a first dataset's time)

        blocks: dict[str, list[tuple[Signal, np.ndarray]]] = {}
        offset = 0
        for sig, _ in self.spec.signals:
            blocks.setdefault(sig.name, []).append((sig, y[offset : offset + sig.size]))
            offset += sig.size
        followers = list(self.spec.followers)
        dof_names, pose_names = list(self.spec.dof_names), list(self.spec.pose_names)
        data, coords = {}, {}
        for name, blocks_of in blocks.items():
            first = blocks_of[0][0]
            stacked = first.follower and [s.follower for s, _ in blocks_of] == followers  # one per follower
            named = [(name, blocks_of)] if stacked else [(f"{s.follower}_{name}" if s.follower else name, [(s, b)])
                                                         for s, b in blocks_of]  # fmt: skip
            for key, group in named:
                sig = group[0][0]  # (each follower's own units and description, where they are not stacked)
                units = _units_of(sig)
                pose = sig.dims == ("pose",)
                split = sig.dims in (("dof",), ("pose",)) and len(set(units)) > 1
                for part in cf.parts(key, units, pose) if split else [cf.Part(key, "", (), "")]:
                    rows = list(part.index) if split else slice(None)
                    dims = (part.dim,) if split else sig.dims
                    values = [b[rows].T if sig.dims else b[0] for _, b in group]
                    meta = {"long_name": sig.description}
                    if split:
                        names = [(pose_names if pose else dof_names)[i] for i in part.index]
                        meta = {"long_name": f"{sig.description}, {' '.join(names)}", "units": part.units,
                                "dof_signal": key}  # fmt: skip
                        if standard := cf.standard_name(name, names):
                            meta["standard_name"] = standard
                        coords[part.dim] = (part.dim, names, cf.COORDINATES.get(part.dim, {}))
                    elif len(set(units)) == 1 and units[0] != "1":
                        meta["units"] = units[0]
                    elif len(set(units)) > 1:
                        meta["component_units"] = " ".join(units)
                    if stacked:
                        data[part.name] = (("follower", "time", *dims), np.stack(values), meta)
                    else:
                        data[part.name] = (("time", *dims), values[0], meta)
        coords |= {"time": ("time", self.time[: y.shape[1]], cf.COORDINATES["time"]),
                   "dof": ("dof", dof_names, cf.COORDINATES["dof"])}  # fmt: skip
        if self.spec.joint_names:
            coords["joint"] = ("joint", list(self.spec.joint_names), cf.COORDINATES["joint"])
        if pose_names:
            coords["pose"] = ("pose", pose_names, cf.COORDINATES["pose"])
        if followers:
            coords["follower"] = ("follower", followers, cf.COORDINATES["follower"])
        meta = {"Conventions": "CF-1.11", **self.spec.attrs, **attrs, "dt": self.dt, "compiled": int(self.compiled)}
        return xarray.Dataset(data, coords=coords, attrs=meta)


def _units_of(sig: Signal) -> tuple[str, ...]:
    """The UDUNITS unit of each component of ``sig`` (``"1"`` where it has none)."""
    units = (sig.units,) * sig.size if isinstance(sig.units, str) else sig.units
    return tuple(cf.udunits(u) for u in units)


def lane_groups(items: Iterable[T], loop_of: Callable[[T], CompiledLoop | None], width: int) -> Iterator[list[T]]:
    """``items`` in order, in groups of consecutive ones of one compiled loop, ``width`` at most:
    what :meth:`CompiledLoop.simulate_many` steps together (an item whose loop is None, a run
    that could not be prepared, is a group of its own)."""
    group: list[T] = []
    for item in items:
        loop = loop_of(item)
        if group and (loop is None or loop is not loop_of(group[0]) or len(group) == width):
            yield group
            group = []
        group.append(item)
        if loop is None:
            yield group
            group = []
    if group:
        yield group


_cache: dict[tuple, CompiledLoop] = {}
register_mapping(_cache)


def compiled_loop(key: str, builder: Callable[[], LoopSpec], dt: float, steps: int) -> CompiledLoop:
    """The compiled loop for a structure ``key``, building and compiling it on first use."""
    full_key = (key, float(dt), int(steps), jit_enabled())
    if full_key not in _cache:
        _cache[full_key] = CompiledLoop(builder(), dt, steps)
    return _cache[full_key]
