"""Running scenarios: the leader alone, or a full coordination loop with either scheme."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from elsync._version import __version__
from elsync.errors import InputError
from elsync.scenario.schema import Scenario, load_scenario
from elsync.sim.assemble import (
    coordination_spec,
    coordination_structure,
    coordination_values,
    initial_leader,
    leader_spec,
    leader_structure,
    leader_values,
)
from elsync.sim.loop import CompiledLoop, compiled_loop, horizon_steps

EXO_STREAMS = ("noise.leader", "noise.follower", "force.white", "wild.leader", "wild.follower")


def _cache_clear() -> None:
    """Forget every compiled loop of this process (tests of the compile path use it)."""
    from elsync.sim import loop

    loop._cache.clear()


def _overrides(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``schemes__kinematic__gains__L2=0.8`` and ``**{"schemes.kinematic.gains.L2": 0.8}`` alike."""
    return {k.replace("__", "."): v for k, v in kwargs.items()}


def exogenous_samples(seed: int, steps: int, names: list[str] | None = None, n: int = 3) -> dict[str, np.ndarray]:
    """Per-step standard normal samples of the named streams (all by default). Each stream has
    its own generator, seeded with ``(seed, stream index)``: the same seed gives a stream the
    same numbers whatever else is switched on, and streams nobody uses are not drawn. ``n``:
    the number of DOFs."""
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    wanted = EXO_STREAMS if names is None else [s for s in EXO_STREAMS if s in names]
    return {name: np.random.default_rng([int(seed), EXO_STREAMS.index(name)]).standard_normal((steps + 1, n))
            for name in wanted}  # fmt: skip


def _attrs(sc: Scenario, **extra: Any) -> dict:
    return {"scenario": sc.to_toml(), "scenario_name": sc.name, "elsync_version": __version__, **extra}


def run_leader(scenario: str | Path | Scenario, **overrides: Any) -> xr.Dataset:
    """The leader ship alone under its tracking controller."""
    sc = load_scenario(scenario, _overrides(overrides))
    steps = horizon_steps(sc.t_end, sc.dt)
    loop = compiled_loop(leader_structure(sc), lambda: leader_spec(sc), sc.dt, steps)
    p = loop.spec.params.pack(leader_values(sc))
    xm0, vm0 = initial_leader(loop.spec, sc, p)
    x0 = loop.spec.pack_state({"xm": xm0, "vm": vm0})
    y = loop.simulate(x0, p, np.zeros((0, steps + 1)))
    return loop.dataset(y, _attrs(sc, run="leader"))


def coordination_loop(sc: Scenario, scheme: str, names: tuple[str, ...] | None = None) -> CompiledLoop:
    """The compiled closed loop of a scenario and scheme (cached per structure), recording
    only the signals ``names`` when given."""
    sc.gains(scheme)  # refuses an unknown scheme, or one the scenario has no gains for
    steps = horizon_steps(sc.t_end, sc.dt)
    key = sc.memo(("structure", scheme), lambda: coordination_structure(sc, scheme))
    key += "" if names is None else "|" + ",".join(names)
    return compiled_loop(key, lambda: coordination_spec(sc, scheme, names), sc.dt, steps)


def prepare(
    sc: Scenario, scheme: str, seed: int, names: tuple[str, ...] | None = None
) -> tuple[CompiledLoop, np.ndarray, np.ndarray, np.ndarray]:
    """Compiled loop, initial state, parameters and per-step inputs of one run."""
    loop = coordination_loop(sc, scheme, names)
    spec = loop.spec
    p = spec.params.pack(sc.memo(("values", scheme), lambda: coordination_values(sc, scheme)))
    n = sc.n
    w = spec.exo.pack_steps(exogenous_samples(seed, loop.steps, spec.exo.names, n), loop.steps + 1)
    xm0, vm0 = initial_leader(spec, sc, p)
    x0 = np.asarray(sc.follower.x0, dtype=float)
    v0 = np.zeros(n) if sc.follower.v0 is None else np.asarray(sc.follower.v0, dtype=float)
    plants = {"xm": xm0, "vm": vm0, "x": x0, "v": v0}
    controller = [name for name, _ in spec.states if name not in plants]
    X0 = spec.pack_state({**plants, **{s: np.zeros(n) for s in controller}})
    y_m, _, own_p, own_v = spec.helpers["measure"](0.0, X0, w[:, 0], p)
    state0 = np.asarray(spec.helpers["follower_init"](y_m, own_p, own_v, p), dtype=float).reshape(-1)
    obs0 = {s: state0[i * n : (i + 1) * n] for i, s in enumerate(controller)}
    return loop, spec.pack_state({**plants, **obs0}), p, w


def run(
    scenario: str | Path | Scenario, scheme: str = "kinematic", seed: int = 0, **overrides: Any
) -> xr.Dataset:
    """One coordination run: ``elsync.run("paper/nominal", scheme="dynamic", seed=3, t_end=50)``.

    Nested fields are overridden with ``**{"schemes.kinematic.gains.L2": 0.8}`` or
    ``schemes__kinematic__gains__L2=0.8``. Returns the signals as an ``xarray.Dataset``
    (dims ``time``, ``dof``); raises :class:`~elsync.errors.SimulationDiverged` (with the
    finite part of the run) when a signal becomes non-finite.
    """
    sc = load_scenario(scenario, _overrides(overrides))
    loop, X0, p, w = prepare(sc, scheme, seed)
    y = loop.simulate(X0, p, w)
    return loop.dataset(y, _attrs(sc, scheme=scheme, seed=int(seed)))


def save(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a dataset as netCDF (h5netcdf engine), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    ds.to_netcdf(tmp, engine="h5netcdf")
    tmp.replace(path)
    return path
