"""Metrics of a coordination run (the schema of ``metrics.json``; the README defines each).

Errors are taken against the *coordination target* (the leader's position, shifted by the
separation when one is set): ``e = x − x_target``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elsync.errors import InputError
from elsync.scenario.schema import Scenario, keyword_overrides, load_scenario
from elsync.sim.run import prepare

if TYPE_CHECKING:  # (xarray costs 0.3 s to import: where a dataset is built)
    import xarray as xr

PER_DOF = (
    "coordination_error_bound",
    "coordination_error_rms",
    "coordination_velocity_error_bound",
    "estimation_position_bound",
    "estimation_velocity_bound",
    "tau_peak",
    "tau_rms",
)


def settling_time(time: np.ndarray, err_norm: np.ndarray, level: float) -> float:
    """First time after which ``err_norm`` stays at or below ``level`` (NaN if it never does)."""
    above = np.nonzero(err_norm > level)[0]
    if above.size == 0:
        return float(time[0])
    if above[-1] == time.size - 1:
        return float("nan")
    return float(time[above[-1] + 1])


NEEDED = ("follower_position", "coordination_target", "follower_velocity", "coordination_target_velocity",
          "leader_position_estimate", "leader_velocity_estimate", "tau")


def coordination_metrics(ds: xr.Dataset, sc: Scenario, scheme: str, seed: int, gains: dict | None = None) -> dict:
    """The metrics of one run, as plain JSON-ready values (per-DOF lists in dof order);
    ``gains``: the scheme's (default: the scenario's table for it)."""
    arrays = {name: ds[name].values for name in NEEDED}
    units = ds.follower_position.attrs["units"]
    return metrics_from_arrays(arrays, ds.time.values, ds.dof.values.tolist(), units, sc, scheme, seed, gains)


def metrics_from_arrays(
    v: dict[str, np.ndarray], t: np.ndarray, dof: list[str], position_units: str, sc: Scenario, scheme: str,
    seed: int, gains: dict | None = None,
) -> dict:
    """:func:`coordination_metrics` on plain arrays (time × dof), the path batches take
    without building a dataset (the xarray version took as long as the run itself)."""
    # column-major copies: reducing a row-major (time × 3) array over time runs an inner loop of
    # 3 per step (155 µs a reduction here against 4 µs), which made the metrics a fifth of a run
    v = {k: np.asfortranarray(a) for k, a in v.items()}
    lo, hi = sc.window
    steady = slice(int(np.searchsorted(t, lo - 1e-9)), int(np.searchsorted(t, hi + 1e-9, side="right")))
    target, target_dot = v["coordination_target"], v["coordination_target_velocity"]
    e_full = v["follower_position"] - target
    e = e_full[steady]
    ev = v["follower_velocity"][steady] - target_dot[steady]
    ep = v["leader_position_estimate"][steady] - target[steady]
    evv = v["leader_velocity_estimate"][steady] - target_dot[steady]

    def bound(a: np.ndarray) -> list[float]:
        return np.abs(a).max(axis=0).tolist()

    def rms(a: np.ndarray) -> list[float]:
        return np.sqrt((a**2).mean(axis=0)).tolist()

    norm = np.sqrt((e_full**2).sum(axis=1))
    level = 2.0 * float(norm[steady].max())
    lengths = [u.strip("[]") == "m" for u in position_units.split()]
    lengths = lengths if any(lengths) else [True] * len(lengths)  # no DOF in metres: all of them
    return {
        "scenario": sc.name,
        "scheme": scheme,
        "seed": int(seed),
        "gains": {k: np.asarray(g).tolist() for k, g in (sc.gains(scheme) if gains is None else gains).items()},
        "steady_window": [lo, hi],
        "dof": dof,
        "coordination_error_bound": bound(e),
        "coordination_error_rms": rms(e),
        "coordination_velocity_error_bound": bound(ev),
        "estimation_position_bound": bound(ep),
        "estimation_velocity_bound": bound(evv),
        "tau_peak": bound(v["tau"]),
        "tau_rms": rms(v["tau"]),
        "settling_time": settling_time(t, norm, level),
        "coordination_error_region": error_region(e, lengths),
    }


def error_region(e: np.ndarray, lengths: list[bool]) -> float:
    """Radius of the region the position error ``e`` (time × dof) stays in: max over time of the
    Euclidean norm of the DOFs measured in metres (``lengths``: x and y for a ship), so that
    metres and radians are not mixed (a plant without a DOF in metres: all of them)."""
    return float(np.sqrt((e[:, lengths] ** 2).sum(axis=1)).max())


def run_metrics(scenario: str | Path | Scenario, scheme: str | None = None, seed: int = 0, **overrides: Any) -> dict:
    """The metrics of one run (the ``metrics.json`` schema) without building its dataset: the
    path of batches and sweeps."""
    sc = load_scenario(scenario, keyword_overrides(overrides))
    if sc.followers and len(sc.followers) > 1:
        raise InputError(f"scenario {sc.name} has {len(sc.followers)} followers; batches, sweeps and tuning take "
                         "scenarios of one (elsync.run and follower_metrics give each follower's metrics)")  # fmt: skip
    (view,) = sc.follower_views(scheme)
    loop, X0, p, w = prepare(sc, scheme, seed, NEEDED)  # records only what the metrics use
    y = loop.simulate(X0, p, w)
    return metrics_from_arrays(loop.arrays(y, NEEDED), loop.time, list(loop.spec.dof_names),
                               loop.units("follower_position"), sc, view.scheme, seed, view.gains)  # fmt: skip


def follower_metrics(ds: xr.Dataset, sc: Scenario, seed: int = 0) -> dict[str, dict]:
    """Each follower's metrics of a run of several (``ds`` with a ``follower`` dimension, from
    :func:`elsync.run`), by follower name."""
    views = {v.name: v for v in sc.follower_views(None)}
    schemes = ds.attrs["scheme"].split(",")
    out = {}
    for name, scheme in zip(ds.follower.values.tolist(), schemes, strict=True):
        view = views[name]
        gains = view.gains if view.scheme == scheme else sc.gains(scheme)  # (a scheme for all: its table's)
        out[name] = coordination_metrics(ds.sel(follower=name), sc, scheme, seed, gains) | {"follower": name}
    return out
