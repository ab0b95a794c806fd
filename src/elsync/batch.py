"""Many runs of one scenario: seeds × a grid of overrides, compiled once per structure.

``run_batch`` returns the metrics of every run as one ``xarray.Dataset`` with a ``run``
dimension (per-DOF metrics as ``(run, dof)``), and the full signals only on request, so a large
batch holds no per-step arrays beyond the run in progress.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from elsync._arrays import is_whole
from elsync.analysis.metrics import PER_DOF, SCALAR, coordination_metrics, run_metrics_many
from elsync.errors import InputError
from elsync.scenario.schema import Scenario, load_scenario, parse_value
from elsync.sim.lanes import lane_width
from elsync.sim.loop import lane_groups
from elsync.sim.run import prepare, run_dataset


def parse_grid(items: Iterable[str]) -> dict[str, list[Any]]:
    """``["schemes.kinematic.gains.L2=0.5,1,2"]`` → ``{"schemes.kinematic.gains.L2": [0.5, 1, 2]}``."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key.strip() or not values.strip():
            raise InputError(f"--grid expects KEY=V1,V2,..., got {item!r}")
        if key.strip() in grid:
            raise InputError(f"--grid {key.strip()} given twice (one --grid per key, its values comma-separated)")
        text = values.strip()
        if text.startswith("[") and text.endswith("]"):  # a TOML array: the values may be lists themselves
            parsed = parse_value(text)
            if not isinstance(parsed, list) or not parsed:
                raise InputError(f"--grid {key.strip()}: {text!r} is not a non-empty TOML array of values")
            grid[key.strip()] = parsed
        else:
            grid[key.strip()] = [parse_value(v.strip()) for v in values.split(",")]
    return grid


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def check_grid_scheme(grid: Mapping[str, Any] | None, scheme: str | None) -> None:
    """A grid key that sets another scheme's table (``schemes.luenberger.gains.w`` in a sweep of
    the kinematic scheme) changes no run: refused, naming the scheme the runs use."""
    if scheme is None:  # (each follower its own scheme, or the default: which one is not this check's to say)
        return
    for key in grid or {}:
        parts = key.split(".") if isinstance(key, str) else []
        if len(parts) > 1 and parts[0] == "schemes" and parts[1] != scheme:
            raise InputError(f"grid {key}: sets the scheme {parts[1]!r}, but the runs are of the {scheme!r} scheme "
                             f"(give scheme {parts[1]!r}, --scheme on the command line)")  # fmt: skip


def grid_points(grid: Mapping[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """Every combination of the grid's values (one empty point when there is no grid)."""
    if not grid:
        return [{}]
    if not isinstance(grid, Mapping):
        raise InputError(f"grid must map scenario fields to lists of values, got {grid!r}")
    grid = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in grid.items()}
    for key, values in grid.items():
        if not isinstance(key, str) or isinstance(values, str | bytes) or not isinstance(values, Sequence):
            raise InputError(f"grid[{key!r}] must be a list of values, got {values!r}")
        if not values:
            raise InputError(f"grid[{key!r}] is empty: give at least one value")
    # (numpy values as Python's, at any depth: an array among a vector's values was lost from the
    # coordinates after every run, a numpy number in a vector stopped a sweep's JSON records)
    grid = {k: [_plain(x) for x in v] for k, v in grid.items()}
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))]


def metrics_dataset(records: list[dict], grid_keys: Sequence[str]) -> xr.Dataset:
    """Stack per-run metrics records (the ``metrics.json`` schema) along a ``run`` dimension."""
    from elsync._xarray import defer_dask

    if not records:
        raise InputError("no runs to collect")
    defer_dask()
    n = len(records[0]["dof"])
    # (a record from an earlier elsync, resumed, may lack a metric added since: NaN, not a KeyError)
    data = {m: (("run", "dof"), np.array([r.get(m, [np.nan] * n) for r in records], dtype=float)) for m in PER_DOF}
    data.update({m: (("run",), np.array([r.get(m, np.nan) for r in records], dtype=float)) for m in SCALAR})
    coords = {"dof": records[0]["dof"], "seed": ("run", [r["seed"] for r in records])}
    for key in grid_keys:
        values = [r["overrides"][key] for r in records]
        if not any(isinstance(v, list | tuple) for v in values):
            coords[key] = ("run", values)
            continue
        try:  # a vector's grid (gains per DOF, an initial state): one row of its components a run
            rows = np.array(values, dtype=float)
        except (TypeError, ValueError):
            rows = None
        if rows is not None and rows.ndim == 2:
            coords[key] = (("run", f"{key}.component"), rows)
        else:  # (ragged or nested: as its TOML-like text, which still tells the runs apart)
            coords[key] = ("run", [json.dumps(v) for v in values])
    return xr.Dataset(data, coords=coords, attrs={"scenario": records[0]["scenario"], "scheme": records[0]["scheme"]})


def run_batch(
    scenario: str | Path | Scenario,
    scheme: str = "kinematic",
    seeds: int | Sequence[int] = 1,
    grid: Mapping[str, Sequence[Any]] | None = None,
    signals: bool = False,
    progress: Callable[[int, int], None] | None = None,
    lanes: int | None = None,
) -> xr.Dataset:
    """Run ``seeds`` (a count or a list) for every grid point; metrics per run with dim ``run``.

    With ``signals=True`` every run's signals are added as ``(run, time, …)`` variables, split by
    unit as a run's are (:func:`elsync.per_dof` gives one over ``(run, time, dof)``). Runs of
    one structure go ``lanes`` at a time in SIMD lanes (:mod:`elsync.sim.lanes`; default: this
    CPU's width; 1: one at a time), with the same numbers bit for bit. A run that fails (refused,
    diverged) raises, the first in order, after every run: without signals, its message names its
    seed and grid point, ``.completed`` holds the metrics of the runs that finished and
    ``.failures`` each failure's seed, overrides and reason.
    """
    refused = InputError(f"seeds must be a positive count or a list of seeds (whole numbers ≥ 0), got {seeds!r}")
    if is_whole(seeds):
        if seeds < 1:
            raise refused
        seed_list = list(range(seeds))
    elif isinstance(seeds, Iterable) and not isinstance(seeds, str | bytes):
        seed_list = list(seeds)
        if not all(is_whole(s) and s >= 0 for s in seed_list):
            raise refused
        seed_list = [int(s) for s in seed_list]
    else:
        raise refused
    if not seed_list:
        raise InputError("seeds: the list of seeds is empty")
    if len(set(seed_list)) != len(seed_list):
        raise InputError(f"seeds: {seed_list} has a seed twice (the same run, not another sample)")
    width = lane_width(lanes)
    check_grid_scheme(grid, scheme)
    points = grid_points(grid)
    scenarios = [load_scenario(scenario, overrides) for overrides in points]
    runs = [(sc, overrides, seed) for sc, overrides in zip(scenarios, points, strict=True) for seed in seed_list]
    total = len(runs)
    counted = iter(range(1, total + 1))

    def tick(*_: Any) -> None:
        if progress:
            progress(next(counted), total)

    if signals:
        records, full = _with_signals(runs, scheme, width, tick)
    else:
        results = run_metrics_many([(sc, scheme, seed) for sc, _, seed in runs], lanes=width, done=tick)
        records = [rec | {"overrides": overrides} for (_, overrides, _), rec in zip(runs, results, strict=True)
                   if not isinstance(rec, Exception)]  # fmt: skip
        failed = [(o, seed, rec) for (_, o, seed), rec in zip(runs, results, strict=True) if isinstance(rec, Exception)]
        if failed:  # (the first failure raised, naming its run, with what finished: nothing computed is lost)
            overrides, seed, first = failed[0]
            point = ", ".join(f"{k}={v}" for k, v in overrides.items()) or "no grid"
            first.completed = metrics_dataset(records, list(grid or {})) if records else None
            first.failures = [{"seed": s, "overrides": o, "reason": f"{type(e).__name__}: {e}"} for o, s, e in failed]
            first.args = (f"run_batch: {len(failed)} of {total} runs failed; the first, seed {seed} ({point}): "
                          f"{first} (the {len(records)} that finished: this exception's .completed; every failure: "
                          ".failures)",)  # fmt: skip
            raise first
    out = metrics_dataset(records, list(grid or {}))
    if signals:
        out = out.merge(xr.concat(full, dim="run"))
    return out


def _with_signals(runs: list[tuple[Scenario, dict, int]], scheme: str, lanes: int,
                  tick: Callable[..., None]) -> tuple[list[dict], list[xr.Dataset]]:  # fmt: skip
    """Every run's metrics and dataset (consecutive runs of one structure ``lanes`` at a time)."""
    records, full = [], []
    prepared = ((run, prepare(run[0], scheme, run[2])) for run in runs)
    for group in lane_groups(prepared, lambda item: item[1][0], lanes):
        loop = group[0][1][0]
        ys = loop.simulate_many([(x0, p, w) for _, (_, x0, p, w) in group], lanes=lanes)
        for ((sc, overrides, seed), _), y in zip(group, ys, strict=True):
            ds = run_dataset(loop, y, sc, scheme, seed)
            records.append(coordination_metrics(ds, sc, scheme, seed) | {"overrides": overrides})
            full.append(ds.drop_attrs(deep=False))  # (the variables keep theirs: units, dof_signal)
            tick()
    return records, full
