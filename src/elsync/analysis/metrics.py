"""Metrics of a coordination run (the schema of ``metrics.json``; the README defines each).

Errors are taken against the *coordination target* (the leader's position, shifted by the
separation when one is set): ``e = x − x_target``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from elsync.scenario.schema import Scenario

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


def coordination_metrics(ds: xr.Dataset, sc: Scenario, scheme: str, seed: int) -> dict:
    """The metrics of one run, as plain JSON-ready values (per-DOF lists in dof order)."""
    lo, hi = sc.window
    steady = ds.sel(time=slice(lo, hi))
    e = steady.follower_position - steady.coordination_target
    ev = steady.follower_velocity - steady.coordination_target_velocity
    ep = steady.leader_position_estimate - steady.coordination_target
    evv = steady.leader_velocity_estimate - steady.coordination_target_velocity

    def bound(da: xr.DataArray) -> list[float]:
        return np.abs(da).max("time").values.tolist()

    out = {
        "scenario": sc.name,
        "scheme": scheme,
        "seed": int(seed),
        "gains": {k: v.tolist() for k, v in sc.gains(scheme).items()},
        "steady_window": [lo, hi],
        "dof": list(ds.dof.values.tolist()),
        "coordination_error_bound": bound(e),
        "coordination_error_rms": np.sqrt((e**2).mean("time")).values.tolist(),
        "coordination_velocity_error_bound": bound(ev),
        "estimation_position_bound": bound(ep),
        "estimation_velocity_bound": bound(evv),
        "tau_peak": bound(ds.tau),
        "tau_rms": np.sqrt((ds.tau**2).mean("time")).values.tolist(),
    }
    full_norm = np.linalg.norm((ds.follower_position - ds.coordination_target).values, axis=1)
    level = 2.0 * float(np.linalg.norm(e.values, axis=1).max())
    out["settling_time"] = settling_time(ds.time.values, full_norm, level)
    out["coordination_error_region"] = error_region(e, ds.follower_position.attrs["units"])
    return out


def error_region(e: xr.DataArray, units: str) -> float:
    """Radius of the region the position error stays in: max over time of the Euclidean norm of
    the DOFs measured in metres (``units`` as in the results, ``"[m] [m] [rad]"`` for a ship),
    so that metres and radians are not mixed."""
    per_dof = [u.strip("[]") for u in units.split()]
    lengths = [d for d, u in zip(e.dof.values, per_dof, strict=True) if u == "m"]
    return float(np.sqrt((e.sel(dof=lengths) ** 2).sum("dof")).max())
