"""The robot cases of ``elsync paper`` (Section 3.1, which the paper describes but does not
simulate): two planar arms and two Puma 560s synchronized in operational space by both schemes,
nominal and with measurement noise, a model error and joint friction, the Puma with its real
torque limits (like the ship's Section 4.5), and the planar arms through a singular
configuration. Runs, metrics and the table (the figures and the report's section:
:mod:`elsync.report.robot`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from elsync.scenario import load_scenario
from elsync.sim.cf import error, orientation_error_angle, pose_error
from elsync.study.findings import which_is_affected
from elsync.study.records import record_metrics, record_run

SCHEMES = ("dynamic", "kinematic")
MAX_SEEDS = 5  # the noise cases' seeds: at most this many (a Puma run is 0.3 s, a ship's 10 ms)
ARMS = ("planar", "puma")
VARIANTS = ("nominal", "noise", "model-error", "friction")


@dataclass(frozen=True)
class RobotCase:
    scenario: str
    random: bool  # measurement noise: over seeds


# the Puma's tool turning through a full revolution and pitching through 90°, with unit
# quaternions (Remark 3): roll–pitch–yaw refuses both (rpy_refusal says why, in the report)
TURNING = ("robot/puma-wrist-turn", "robot/puma-pitch")
CASES = tuple(RobotCase(f"robot/{arm}-{v}", v == "noise") for arm in ARMS for v in VARIANTS) + (
    RobotCase("robot/puma-saturation", False),
    RobotCase("robot/planar-singular", False),
    *(RobotCase(name, False) for name in TURNING),
)


def nominal_of(scenario: str) -> str:
    """The nominal scenario a case is compared with (``robot/puma-noise`` → ``robot/puma-nominal``)."""
    if scenario.startswith("robot/"):
        return f"robot/{scenario.split('/')[1].split('-')[0]}-nominal"
    return "paper/nominal"


def cases(arms: tuple[str, ...] = ARMS) -> list[RobotCase]:
    return [c for c in CASES if c.scenario.split("/")[1].split("-")[0] in arms]


def total_runs(seeds: int, arms: tuple[str, ...] = ARMS) -> int:
    return sum(len(SCHEMES) * (min(seeds, MAX_SEEDS) if c.random else 1) for c in cases(arms))


def pairs(arms: tuple[str, ...] = ARMS) -> list[tuple[str, str]]:
    """Every (scenario, scheme) loop of the section (for precompiling)."""
    return [(c.scenario, s) for c in cases(arms) for s in SCHEMES]


def extra_metrics(ds: xr.Dataset, window: tuple[float, float]) -> dict:
    """What the arms add to a run's metrics: the orientation error bound over the steady
    ``window`` (6-DOF arms), how often the follower's model was damped, the smallest
    manipulability met, and how far the leader's position got from its own reference."""
    lo, hi = window
    miss = pose_error(ds, "leader_position", "leader_reference").sel(dof=[d for d in ds.dof.values
                                                                           if d in ("x", "y", "z")])  # fmt: skip
    out = {"dls_active_fraction": float((ds.dls_lambda2.values > 0).mean()),
           "manipulability_min": float(ds.manipulability.min()),
           "leader_reference_miss": float(np.sqrt((miss**2).sum("dof")).max())}  # fmt: skip
    angle = orientation_error_angle(ds, degrees=False)
    if angle is None and (angles := [d for d in ("roll", "pitch", "yaw") if d in ds.dof.values]):
        angle = np.abs(error(ds).sel(dof=angles)).max("dof")  # (some angles: the largest one's error)
    if angle is not None:  # the rotation angle between the follower's orientation and its target's
        steady = angle.sel(time=slice(lo - 1e-9, hi))
        out["orientation_error_bound"] = float(steady.max())
        # (reached at the window's last instant: the error was still growing, the bound is the run's end)
        out["orientation_error_bound_time"] = float(steady.time[int(np.argmax(steady.values))])
    return out


def run_robots(out: Path, seeds: int, pool, writes: list, progress: Callable[[str], None] | None = None,
               arms: tuple[str, ...] = ARMS, ready: Callable[[dict, set[str]], None] | None = None,
               ) -> tuple[list[dict], dict]:  # fmt: skip
    """Every robot case of ``arms`` for both schemes, the noise cases over ``min(seeds,
    MAX_SEEDS)`` seeds: ``runs/…/result.nc`` of seed 0 (written by ``pool``) and every
    ``metrics.json``; returns the metric records (in the order of ``CASES``) and the seed-0
    datasets. One arm's cases run before the next's, and after each case ``ready(datasets so
    far, scenarios done)`` (the figures of an arm's cases drawn while the other's run)."""
    records, first, done = [], {}, set()
    order = {c.scenario: i for i, c in enumerate(cases(arms))}
    for case in sorted(cases(arms), key=lambda c: ARMS.index(c.scenario.split("/")[1].split("-")[0])):
        sc = load_scenario(case.scenario)
        for scheme in SCHEMES:
            for seed in range(min(seeds, MAX_SEEDS) if case.random else 1):
                if seed == 0:  # the figures' run, with its signals
                    ds, m = record_run(out, sc, scheme, seed, pool, writes, lambda ds: extra_metrics(ds, sc.window))  # noqa: B023
                    if ds is not None:
                        first[(case.scenario, scheme)] = ds
                else:  # the other seeds feed the table: metrics only (a Puma run's signals are 30 MB),
                    # in seed 0's loop (a metrics-only Puma loop was 13 s of compiling for 8 runs of 0.3 s)
                    m = record_metrics(out, sc, scheme, seed, whole=True)
                if m is not None:
                    records.append(m)
                if progress:
                    progress(f"{case.scenario} {scheme} seed {seed}")
        done.add(case.scenario)
        if ready:
            ready(first, done)
    return sorted(records, key=lambda r: order[r["scenario"]]), first


# ---- the report's section -------------------------------------------------------------------
def table(records: list[dict]) -> pd.DataFrame:
    """One row per case and scheme: medians over seeds of the headline metrics, and the error
    region as a multiple of the same scheme's nominal one."""
    rows, limits = [], {}
    for r in records:
        if not r["scenario"].startswith("robot/"):
            continue
        if r["scenario"] not in limits:  # the joints' torque limits (the URDF's, whether on or not)
            limits[r["scenario"]] = np.asarray(load_scenario(r["scenario"]).saturation_limits, dtype=float)
        pos = [i for i, d in enumerate(r["dof"]) if d in ("x", "y", "z")]
        rows.append({"scenario": r["scenario"], "scheme": r["scheme"], "seed": r["seed"],
                     "region_m": r["coordination_error_region"],
                     "orientation_deg": np.degrees(r.get("orientation_error_bound", np.nan)),
                     "velocity_estimate_m_s": max(r["estimation_velocity_bound"][i] for i in pos),
                     "settling_s": r["settling_time"],
                     "orientation_settling_s": r.get("orientation_settling_time", np.nan),
                     "orientation_at_s": r.get("orientation_error_bound_time", np.nan),
                     "tau_peak_Nm": max(r["tau_peak"]),
                     "tau_command_x_limit": float(np.max(np.asarray(r["tau_command_peak"]) / limits[r["scenario"]])),
                     "saturated": r.get("saturated_fraction", 0.0),
                     "tau_rms_Nm": float(np.linalg.norm(r["tau_rms"])),
                     "dls_active": r.get("dls_active_fraction", 0.0),
                     "manipulability_min": r.get("manipulability_min", np.nan),
                     "leader_miss_m": r.get("leader_reference_miss", np.nan)})  # fmt: skip
    df = pd.DataFrame(rows)
    med = df.groupby(["scenario", "scheme"], sort=False).median(numeric_only=True).reset_index()
    med["seeds"] = df.groupby(["scenario", "scheme"], sort=False).size().values
    nominal = med.set_index(["scenario", "scheme"])["region_m"]
    med["region_x_nominal"] = [r.region_m / nominal[(nominal_of(r.scenario), r.scheme)] for r in med.itertuples()]
    return med.drop(columns="seed")


def comparison(tab: pd.DataFrame) -> list[str]:
    """Sentences generated from the table: per variant, which scheme's headline grew more over
    its nominal value (the error region; for noise, as for the ship, the leader-velocity estimate)."""
    out = []
    indexed = tab.set_index(["scenario", "scheme"])
    for arm in ARMS:
        for v in VARIANTS[1:]:
            name = f"robot/{arm}-{v}"
            if (name, "kinematic") not in indexed.index:
                continue
            metric, label = (("velocity_estimate_m_s", "leader-velocity estimate bound") if v == "noise"
                             else ("region_m", "error region"))  # fmt: skip
            ratio = {s: indexed.loc[(name, s), metric] / indexed.loc[(nominal_of(name), s), metric] for s in SCHEMES}
            k, d = ratio["kinematic"], ratio["dynamic"]
            out.append(f"<b>{name}</b>: {label} × {k:.2f} of nominal (kinematic), × {d:.2f} (dynamic): "
                       f"{which_is_affected(k, d)}.")  # fmt: skip
    name = "robot/planar-singular"
    if (name, "kinematic") in indexed.index:
        parts = [f"{s}: model damped for {100 * indexed.loc[(name, s), 'dls_active']:.3g} % of the run, smallest "
                 f"|det J| {indexed.loc[(name, s), 'manipulability_min']:.2g} m², region "
                 f"× {indexed.loc[(name, s), 'region_m'] / indexed.loc[(nominal_of(name), s), 'region_m']:.3g} "
                 "of nominal" for s in SCHEMES]  # fmt: skip
        miss = indexed.loc[(name, "kinematic"), "leader_miss_m"]
        out.append(f"<b>{name}</b>: {'; '.join(parts)}; the leader stays within {1000 * miss:.2g} mm of its path.")
    name = "robot/puma-saturation"
    if (name, "kinematic") in indexed.index:
        nominal = indexed.loc[nominal_of(name)]
        parts = []
        for s in SCHEMES:
            row, nom = indexed.loc[(name, s)], nominal.loc[s]
            parts.append(f"{s}: asks for up to × {nom.tau_command_x_limit:.2f} of a joint's limit, clipped for "
                         f"{100 * row.saturated:.2g} % of the run; settling {row.settling_s:.3g} s (nominal "
                         f"{nom.settling_s:.3g} s), region × {row.region_m / nom.region_m:.3g} of nominal")  # fmt: skip
        out.append(f"<b>{name}</b> (the Puma's peak joint torques): " + "; ".join(parts) + ".")
    for name in TURNING:
        if (name, "kinematic") not in indexed.index:
            continue
        end = load_scenario(name).window[1]
        parts = [f"{s}: orientation error ≤ {indexed.loc[(name, s), 'orientation_deg']:.2g}° over the steady window"
                 + (f" (reached at its last instant, t = {end:g} s: still growing there, a bound of this run's length "
                    "only)" if indexed.loc[(name, s), "orientation_at_s"] >= end - 1e-9 else "")
                 + f" (nominal {indexed.loc[(nominal_of(name), s), 'orientation_deg']:.2g}°), region "
                 f"× {indexed.loc[(name, s), 'region_x_nominal']:.3g} of nominal" for s in SCHEMES]  # fmt: skip
        out.append(f"<b>{name}</b> (unit quaternions): {'; '.join(parts)}.")
    return out


def rpy_refusal(name: str) -> str:
    """Why ``name`` is refused with roll–pitch–yaw (the scenario check's sentence), or ``""``."""
    from elsync.errors import InputError

    try:
        load_scenario(name, {"orientation": "rpy"})
    except InputError as exc:
        return str(exc).split(": ", 1)[-1]
    return ""


