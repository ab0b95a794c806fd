"""Running scenarios: the leader alone, or a full coordination loop with either scheme."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from elsync import schemes
from elsync._arrays import is_whole
from elsync._files import atomic
from elsync._version import __version__
from elsync.errors import InputError, SimulationDiverged
from elsync.scenario.schema import Scenario, keyword_overrides, load_scenario
from elsync.sim.assemble import build_loop, initial_leader, leader_spec
from elsync.sim.loop import CompiledLoop, compiled_loop, horizon_steps
from elsync.sim.parts import STREAMS
from elsync.sim.resolve import LoopStructure, leader_structure, leader_values, loop_values, resolve

if TYPE_CHECKING:  # (xarray costs 0.3 s to import: where a dataset is built)
    import xarray as xr


def exogenous_samples(seed: int, steps: int, streams: dict[str, int] | None = None,
                      n: int = 3) -> dict[str, np.ndarray]:  # fmt: skip
    """Per-step standard normal samples of the declared streams (slot name → stream index, as
    the loop's parts declare them; default: the first follower's :data:`~elsync.sim.parts.STREAMS`).
    Each stream has its own generator, seeded with ``(seed, stream index)``: the same seed gives
    a stream the same numbers whatever else is switched on, and streams nobody uses are not
    drawn. ``n``: the number of DOFs."""
    if not is_whole(seed) or not 0 <= seed < 2**63:
        raise InputError(f"seed must be an integer from 0 to 2**63 - 1, got {seed!r}")
    streams = {name: i for i, name in enumerate(STREAMS)} if streams is None else streams
    return {name: np.random.default_rng([int(seed), index]).standard_normal((steps + 1, n))
            for name, index in streams.items()}  # fmt: skip


def _attrs(sc: Scenario, **extra: Any) -> dict:
    """A run's dataset attributes: its resolved scenario, name, elsync's version and ``extra``."""
    return {"scenario": sc.to_toml(), "scenario_name": sc.name, "elsync_version": __version__, **extra}


def run_leader(scenario: str | Path | Scenario, **overrides: Any) -> xr.Dataset:
    """The leader ship alone under its tracking controller."""
    sc = load_scenario(scenario, keyword_overrides(overrides))
    steps = horizon_steps(sc.t_end, sc.dt)
    cfg = LoopStructure(leader_structure(sc), (), sc.n, float(sc.dt))
    loop = compiled_loop(repr(cfg.leader), lambda: leader_spec(cfg), sc.dt, steps)
    p = loop.spec.params.pack(leader_values(sc))
    xm0, vm0 = initial_leader(loop.spec, sc, p)
    x0 = loop.spec.pack_state({"xm": xm0, "vm": vm0})
    y = loop.simulate(x0, p, np.zeros((0, steps + 1)))
    return loop.dataset(y, _attrs(sc, run="leader"))


def coordination_loop(sc: Scenario, scheme: str | None = None, names: tuple[str, ...] | None = None) -> CompiledLoop:
    """The compiled closed loop of a scenario and scheme (cached per structure), recording
    only the signals ``names`` when given."""
    if scheme is not None:
        schemes.get(scheme)  # a scheme that is not a registered name is refused here, by name
    steps = horizon_steps(sc.t_end, sc.dt)
    cfg = sc.memo(("structure", scheme, names), lambda: resolve(sc, scheme, names))
    return compiled_loop(cfg.key, lambda: build_loop(cfg), sc.dt, steps)


def prepare(
    sc: Scenario, scheme: str | None, seed: int, names: tuple[str, ...] | None = None
) -> tuple[CompiledLoop, np.ndarray, np.ndarray, np.ndarray]:
    """Compiled loop, initial state, parameters and per-step inputs of one run."""
    loop = coordination_loop(sc, scheme, names)
    spec = loop.spec
    p = spec.params.pack(sc.memo(("values", scheme), lambda: loop_values(sc, scheme)))
    n = sc.n
    w = spec.exo.pack_steps(exogenous_samples(seed, loop.steps, spec.streams, n), loop.steps + 1)
    xm0, vm0 = initial_leader(spec, sc, p)

    def size(state: str) -> int:  # (a pose state of a quaternion arm has 7 components)
        return spec.state_index(state).stop - spec.state_index(state).start

    values = {"xm": xm0, "vm": vm0}
    for fp, view in zip(spec.parts.followers, sc.follower_views(scheme), strict=True):
        x0 = np.asarray(view.table.x0, dtype=float)
        v0 = np.zeros(n) if view.table.v0 is None else np.asarray(view.table.v0, dtype=float)
        values |= {fp.states[0]: x0, fp.states[1]: v0} | {s: np.zeros(size(s)) for s in fp.states[2:]}
    X0 = spec.pack_state(values)
    for fp in spec.parts.followers:  # each controller starts from its first measurements
        measured = fp.measure(0.0, X0, w[:, 0], p)
        state0 = np.asarray(fp.controller.initial_function(spec.params.symbol())(*measured, p), dtype=float)
        ends = np.cumsum([size(s) for s in fp.states[2:]])
        values |= dict(zip(fp.states[2:], np.split(state0.reshape(-1), ends[:-1]), strict=True))
    return loop, spec.pack_state(values), p, w


def run(
    scenario: str | Path | Scenario, scheme: str | None = None, seed: int = 0, **overrides: Any
) -> xr.Dataset:
    """One coordination run: ``elsync.run("paper/nominal", scheme="dynamic", seed=3, t_end=50)``.

    ``scheme``: a registered scheme (:mod:`elsync.schemes`); None: ``kinematic``, or in a
    scenario of several followers each its own. Nested fields are overridden with
    ``**{"schemes.kinematic.gains.L2": 0.8}`` or ``schemes__kinematic__gains__L2=0.8``. Returns the
    signals as an ``xarray.Dataset`` in CF conventions (:mod:`elsync.sim.cf`: a signal over DOFs
    of different units split by unit over ``axis`` and ``angle``, :func:`~elsync.sim.cf.per_dof`
    puts it back over ``dof``; a ``follower`` dimension for several followers); raises
    :class:`~elsync.errors.SimulationDiverged` (with the finite part of the run) when a signal
    becomes non-finite.
    """
    sc = load_scenario(scenario, keyword_overrides(overrides))
    loop, X0, p, w = prepare(sc, scheme, seed)
    try:
        return run_dataset(loop, loop.simulate(X0, p, w), sc, scheme, seed)
    except SimulationDiverged as exc:
        # (within its first steps: the start, not the run; a Puma's first step from a singular
        # configuration is finite, 1e90 N m, and its second not)
        if exc.time <= 10 * sc.dt and (where := singular_start(sc)):
            raise InputError(where) from exc
        raise


def singular_start(sc: Scenario) -> str | None:
    """Why an arm's run cannot start, where it starts at a singular configuration with its
    model undamped (``singular_threshold = 0``: the operational inverse is undefined there):
    the sentence naming the field; None where that is not it."""
    from elsync.plants.arm import Arm
    from elsync.plants.registry import make_plant

    if not sc.is_arm:
        return None
    starts = [((f"followers.{v.index}.x0" if sc.followers else "follower.x0"), v.table.x0, v.table.plant, v.control)
              for v in sc.follower_views(None)] + [("leader.x0", sc.leader.x0, sc.leader.plant, sc.leader.plant)]
    for field, x0, plant, control in starts:
        arm = make_plant(plant)
        if x0 is None or not isinstance(arm, Arm) or control.singular_threshold > 0:
            continue
        J = np.asarray(arm.jacobian(ca.DM(np.asarray(x0, dtype=float))), dtype=float)  # noqa: N806
        if J.shape[0] == J.shape[1] and abs(np.linalg.det(J)) < 1e-12 * max(1.0, np.abs(J).max()) ** J.shape[0]:
            table = "leader.plant" if field == "leader.x0" else "control_model"
            return (f"{field}: {list(x0)} is a singular configuration of the arm (|det J| = 0), where its undamped "
                    "model's operational inverse is undefined: start it elsewhere, or damp the model near "
                    f"singularities ({table}.singular_threshold > 0)")
    return None


def run_dataset(loop: CompiledLoop, y: np.ndarray, sc: Scenario, scheme: str | None, seed: int) -> xr.Dataset:
    """A coordination run's dataset from its recorded signals ``y`` (:meth:`CompiledLoop.dataset`:
    raises where the run diverged), with its scenario, scheme and seed as attributes."""
    return loop.dataset(y, _attrs(sc, scheme=scheme_label(sc, scheme), seed=int(seed)))


def scheme_label(sc: Scenario, scheme: str | None) -> str:
    """The scheme a run used: its name, or the followers' in order (comma-separated)."""
    return ",".join(v.scheme for v in sc.follower_views(scheme))


def save(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a dataset as netCDF-4 (the netCDF C library, through netCDF4-python), atomically.

    Through xarray's netCDF4 store with its lock: ``to_netcdf`` asks dask which scheduler is
    running to choose a lock, and that imports dask.distributed where no array is a dask one.
    (h5netcdf, used before, spent 0.48 s a ship run's file in its Python bookkeeping of
    dimension scales; the C library 0.08 s. The file reads back identical either way, tested.)"""
    import xarray as xr

    if not isinstance(ds, xr.Dataset):
        raise InputError(f"save: writes a run's dataset (of elsync.run), got {type(ds).__name__}")
    if not isinstance(path, str | os.PathLike):
        raise InputError(f"save: path must be the file to write, got {path!r}")
    if Path(path).is_dir():
        raise InputError(f"save: {path} is a folder; give the file to write (for example {Path(path) / 'result.nc'})")
    try:
        from xarray.backends.locks import NETCDFC_LOCK
        from xarray.backends.netCDF4_ import NetCDF4DataStore
    except ImportError:  # (an xarray that moved them)
        NetCDF4DataStore = None
    if NetCDF4DataStore is None or any(v.chunks is not None for v in ds.variables.values()):
        with atomic(path) as tmp:  # (dask arrays: to_netcdf computes and writes them)
            ds.to_netcdf(tmp, engine="netcdf4")
        return Path(path)
    with atomic(path) as tmp:
        store = NetCDF4DataStore.open(str(tmp), mode="w", lock=NETCDFC_LOCK)
        try:
            ds.dump_to_store(store)
        finally:
            store.close()
    return Path(path)
