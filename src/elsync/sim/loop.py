"""Closed loops: one CasADi right-hand side, a fixed-step RK4 step, compiled over the horizon.

A loop is described by a :class:`LoopSpec` (symbols, right-hand side, recorded signals, the
parameter and per-step input slots). :func:`compiled_loop` turns it into a native function of
``(x0, t_grid, w, p)`` that returns every recorded signal at every step: the RK4 step is
``mapaccum``-ed over the horizon inside one MX function, so the whole run is one C call.
Per-step inputs ``w`` (noise samples, force bias noise) are held constant over each step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import xarray as xr

from elsync.errors import InputError, SimulationDiverged
from elsync.sim.compile import compile_function, jit_enabled, load_tagged
from elsync.sim.params import Slots


@dataclass(frozen=True)
class Signal:
    """A recorded signal: ``dims`` is ``("dof",)`` for per-DOF vectors or ``()`` for scalars."""

    name: str
    size: int
    units: tuple[str, ...] | str
    description: str
    dims: tuple[str, ...] = ("dof",)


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
    helpers: dict = field(default_factory=dict)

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


def rk4_step(f: ca.Function, t, x, w, p, h: float):
    """One classical Runge–Kutta step of ``ẋ = f(t, x, w, p)`` with ``w`` held over the step."""
    k1 = f(t, x, w, p)
    k2 = f(t + h / 2, x + h / 2 * k1, w, p)
    k3 = f(t + h / 2, x + h / 2 * k2, w, p)
    k4 = f(t + h, x + h * k3, w, p)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class CompiledLoop:
    """A :class:`LoopSpec` compiled for a step ``dt`` and a number of steps."""

    def __init__(self, spec: LoopSpec, dt: float, steps: int) -> None:
        self.spec, self.dt, self.steps = spec, dt, steps
        n_rec = steps + 1  # record t_0 … t_N; the state after the last step is not needed
        self.time = np.arange(n_rec) * dt
        name = f"elsync_{spec.name}"
        tag = f"{spec.key}|{spec.params.structure()}|{spec.exo.structure()}|dt={dt!r}|n={steps}"
        cached = load_tagged(name, tag)  # building the mapaccum costs more than loading
        if cached is not None:
            self.function, self.compiled = cached, True
            return
        p, w = spec.params.symbol(), spec.exo.symbol()
        f = ca.Function("f", [spec.t, spec.X, w, p], [spec.rhs])
        y = ca.vertcat(*(expr for _, expr in spec.signals))
        step = ca.Function(
            "step", [spec.X, spec.t, w, p], [rk4_step(f, spec.t, spec.X, w, p, dt), y]
        )
        horizon = step.mapaccum("horizon", n_rec)
        X0 = ca.MX.sym("X0", spec.X.numel())
        T = ca.MX.sym("T", 1, n_rec)
        W = ca.MX.sym("W", w.numel(), n_rec)
        P = ca.MX.sym("P", p.numel())
        _, Y = horizon(X0, T, W, P)
        self.function, self.compiled = compile_function(ca.Function(name, [X0, T, W, P], [Y]), tag=tag)

    def simulate(self, x0: np.ndarray, p: np.ndarray, w: np.ndarray) -> np.ndarray:
        """All recorded signals stacked, shape (n_signals_total, steps + 1).

        Arguments and result go through CasADi's zero-copy ``Function.buffer``: converting the
        result from a DM cost four times the simulation itself (39 ms against 9 ms)."""
        args = [np.ascontiguousarray(a, dtype=float).reshape(-1, order="F") for a in (x0, self.time, w, p)]
        for i, a in enumerate(args):
            if a.size != self.function.nnz_in(i):
                raise InputError(f"{self.function.name_in(i)} needs {self.function.nnz_in(i)} numbers, got {a.size}")
        rows, cols = self.function.size_out(0)
        out = np.empty(rows * cols)
        buf, trigger = self.function.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(out))
        trigger()
        return out.reshape(rows, cols, order="F")

    def dataset(self, y: np.ndarray, attrs: dict) -> xr.Dataset:
        """Split the stacked output into a labelled dataset; raise on the first non-finite value,
        carrying the finite part."""
        bad = ~np.isfinite(y)
        stop = y.shape[1]
        bad_signal = None
        if bad.any():
            stop = int(np.argmax(bad.any(axis=0)))
            row = int(np.argmax(bad[:, stop]))
            bad_signal = self._signal_of_row(row)
        ds = self._to_dataset(y[:, :stop], attrs)
        if bad_signal is not None:
            raise SimulationDiverged(float(self.time[stop]), bad_signal, partial=ds)
        return ds

    def _signal_of_row(self, row: int) -> str:
        offset = 0
        for sig, _ in self.spec.signals:
            if row < offset + sig.size:
                return sig.name
            offset += sig.size
        raise IndexError(row)

    def _to_dataset(self, y: np.ndarray, attrs: dict) -> xr.Dataset:
        data = {}
        offset = 0
        for sig, _ in self.spec.signals:
            block = y[offset : offset + sig.size]
            offset += sig.size
            units = sig.units if isinstance(sig.units, str) else " ".join(
                f"[{u}]" for u in sig.units
            )
            if sig.dims == ("dof",):
                data[sig.name] = (("time", "dof"), block.T, {"units": units,
                                                             "description": sig.description})
            else:
                data[sig.name] = (("time",), block[0], {"units": units,
                                                        "description": sig.description})
        ds = xr.Dataset(
            data,
            coords={"time": ("time", self.time[: y.shape[1]], {"units": "s"}),
                    "dof": ("dof", list(self.spec.dof_names))},
            attrs={**self.spec.attrs, **attrs, "dt": self.dt,
                   "compiled": int(self.compiled)},
        )  # fmt: skip
        return ds


_cache: dict[tuple, CompiledLoop] = {}


def compiled_loop(key: str, builder: Callable[[], LoopSpec], dt: float, steps: int) -> CompiledLoop:
    """The compiled loop for a structure ``key``, building and compiling it on first use."""
    full_key = (key, float(dt), int(steps), jit_enabled())
    if full_key not in _cache:
        _cache[full_key] = CompiledLoop(builder(), dt, steps)
    return _cache[full_key]
