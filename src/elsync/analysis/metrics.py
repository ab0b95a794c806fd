"""Metrics of a coordination run (the schema of ``metrics.json``; the README defines each).

Errors are taken against the *coordination target* (the leader's position, shifted by the
separation when one is set): ``e = x − x_target``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elsync.errors import InputError
from elsync.scenario.schema import Scenario, keyword_overrides, load_scenario
from elsync.sim.lanes import lane_width
from elsync.sim.loop import lane_groups
from elsync.sim.run import prepare

if TYPE_CHECKING:  # (xarray costs 0.3 s to import: where a dataset is built)
    import xarray as xr

    from elsync.sim.loop import CompiledLoop

PER_DOF = (
    "coordination_error_bound",
    "coordination_error_rms",
    "coordination_velocity_error_bound",
    "estimation_position_bound",
    "estimation_velocity_bound",
    "tau_peak",
    "tau_rms",
    "tau_command_peak",
)
# one number a run; errors in metres and in radians kept apart (a ship's x, y and yaw; an arm's
# position and roll–pitch–yaw): the orientation ones are NaN where there is no angle beside a length
SCALAR = (
    "settling_time",
    "coordination_error_region",
    "coordination_error_region_late",
    "coordination_error_region_time",
    "orientation_settling_time",
    "orientation_error_region",
    "saturated_fraction",
)


def settling(time: np.ndarray, err_norm: np.ndarray, level: float) -> tuple[float, str]:
    """``(time, status)``: the first time after which ``err_norm`` stays at or below ``level``,
    status ``"settled"``; or NaN, status ``"above at the end"`` (it never stays below), or
    ``"no transient"`` (it never rises above ``level``: with ``level`` twice the steady-window
    maximum, the error in the steady window is at least half the largest of the run, so there is
    no transient to time, and 0 would read as settled at once)."""
    above = np.nonzero(err_norm > level)[0]
    if above.size == 0:
        return float("nan"), "no transient"
    if above[-1] == time.size - 1:
        return float("nan"), "above at the end"
    return float(time[above[-1] + 1]), "settled"


# the levels [m] of a run's settling curve: 20 a decade from 0.1 mm to 100 m
SETTLING_LEVELS = np.geomspace(1e-4, 1e2, 121)
# an error has converged by the steady window's start where its region over the window's second
# half is at least this share of the whole window's (still converging as the window opens, its
# region is at the window's first instant: the transient's tail)
CONVERGED = 0.9


def settling_curve(time: np.ndarray, err_norm: np.ndarray) -> list[float]:
    """For each of :data:`SETTLING_LEVELS`, the first time after which ``err_norm`` stays at or
    below it (NaN where it is above it at the end): settling against any band, another run's
    included (:func:`settling_at`)."""
    tail_max = np.maximum.accumulate(err_norm[::-1])[::-1]  # max of the error from each sample on
    first = np.searchsorted(-tail_max, -SETTLING_LEVELS, side="left")  # (tail_max does not increase)
    return [float(time[i]) if i < time.size else float("nan") for i in first]


def settling_at(curve: list[float], level: float) -> float:
    """A settling curve read at ``level`` (the nearest grid level at or above it)."""
    i = int(np.searchsorted(SETTLING_LEVELS, level * (1 - 1e-12)))
    return float(curve[i]) if i < len(curve) else float(curve[-1])


def settling_time(time: np.ndarray, err_norm: np.ndarray, level: float) -> float:
    """:func:`settling`'s time alone (NaN where the error does not settle)."""
    return settling(time, err_norm, level)[0]


NEEDED = ("follower_position", "coordination_target", "follower_velocity", "coordination_target_velocity",
          "leader_position_estimate", "leader_velocity_estimate", "tau", "tau_command")
# where a loop records them (an arm with quaternion orientation), the errors themselves: a pose of
# position and quaternion is not a vector, and its difference is not that of its components
ERRORS = ("coordination_error", "estimation_error")


def coordination_metrics(ds: xr.Dataset, sc: Scenario | str, scheme: str, seed: int, gains: dict | None = None) -> dict:
    """The metrics of one run, as plain JSON-ready values (per-DOF lists in dof order);
    ``gains``: the scheme's (default: the scenario's table for it); ``sc``: the scenario, or its
    name or file."""
    import xarray as xr

    from elsync import schemes
    from elsync._arrays import is_whole
    from elsync.sim.cf import per_dof, signal_names

    if not isinstance(ds, xr.Dataset):
        raise InputError(f"coordination_metrics: takes a run's dataset (of elsync.run), got {type(ds).__name__}")
    if not is_whole(seed) or seed < 0:
        raise InputError(f"coordination_metrics: seed must be a whole number ≥ 0, got {seed!r}")
    if gains is not None and not isinstance(gains, dict):
        raise InputError(f"coordination_metrics: gains must be a table of the scheme's gains, got {gains!r}")
    # (the record says which run it is: a dataset of another seed or scheme was labelled as asked)
    if "seed" in ds.attrs and int(ds.attrs["seed"]) != int(seed):
        raise InputError(f"coordination_metrics: the dataset is seed {ds.attrs['seed']}'s run, not seed {seed}'s")
    if ds.attrs.get("scheme") in schemes.names() and ds.attrs["scheme"] != scheme:
        raise InputError(f"coordination_metrics: the dataset is a run of the {ds.attrs['scheme']} scheme, not of "
                         f"{scheme!r}")  # fmt: skip
    if not isinstance(sc, Scenario):
        sc = load_scenario(sc)

    recorded = signal_names(ds)
    signals = {name: per_dof(ds, name) for name in NEEDED + tuple(e for e in ERRORS if e in recorded)}
    arrays = {name: da.values for name, da in signals.items()}
    tau = signals["tau"]
    units = signals["coordination_error" if "coordination_error" in signals else "follower_position"].attrs["dof_units"]
    force_names = tau.joint.values.tolist() if "joint" in tau.dims else None
    force_units = tau.attrs.get("dof_units") or (tau.attrs.get("units", ""),) * tau.shape[-1]
    return metrics_from_arrays(arrays, ds.time.values, ds.dof.values.tolist(), units, sc, scheme, seed, gains,
                               force_names=force_names, force_units=force_units)  # fmt: skip


def metrics_from_arrays(
    v: dict[str, np.ndarray], t: np.ndarray, dof: list[str], position_units: tuple[str, ...], sc: Scenario,
    scheme: str, seed: int, gains: dict | None = None, force_names: list[str] | None = None,
    force_units: tuple[str, ...] = (),
) -> dict:
    """:func:`coordination_metrics` on plain arrays (time × dof), the path batches take
    without building a dataset (the xarray version took as long as the run itself).
    ``position_units``: each DOF's unit; ``force_names``, ``force_units``: the components of ``τ``
    and their units (an arm's joints; default the DOFs)."""
    # column-major copies: reducing a row-major (time × 3) array over time runs an inner loop of
    # 3 per step (155 µs a reduction here against 4 µs), which made the metrics a fifth of a run
    if isinstance(position_units, str) or len(position_units) != len(dof):
        raise ValueError(f"position_units: one unit per DOF of {dof}, got {position_units!r}")
    v = {k: np.asfortranarray(a) for k, a in v.items()}
    lo, hi = sc.window
    # within the rounding the scenario allows t_end (a whole number of steps to 1e-9 of it): t = k dt
    # falls short of the window's end by that much (dt = 0.03333333333, t_end = 100: 99.99999999)
    tol = 1e-9 * max(1.0, sc.t_end)
    if t.size == 0 or t[-1] < hi - tol:  # (a diverged run's finite part, or another scenario's run)
        end = f"ends at t = {t[-1]:.10g} s" if t.size else "has no sample"
        raise InputError(f"metrics: the run {end}, before the end of its steady window [{lo:g}, {hi:g}] s "
                         f"(a diverged run's partial data have no steady state to measure)")  # fmt: skip
    steady = slice(int(np.searchsorted(t, lo - 1e-9)), int(np.searchsorted(t, hi + 1e-9, side="right")))
    target, target_dot = v["coordination_target"], v["coordination_target_velocity"]
    e_full = v["coordination_error"] if "coordination_error" in v else v["follower_position"] - target
    e = e_full[steady]
    ev = v["follower_velocity"][steady] - target_dot[steady]
    ep = (v["estimation_error"] if "estimation_error" in v else v["leader_position_estimate"] - target)[steady]
    evv = v["leader_velocity_estimate"][steady] - target_dot[steady]

    def bound(a: np.ndarray) -> list[float]:
        return np.abs(a).max(axis=0).tolist()

    def rms(a: np.ndarray) -> list[float]:
        return np.sqrt((a**2).mean(axis=0)).tolist()

    lengths = np.array([u == "m" for u in position_units])
    angles = ~lengths if lengths.any() else np.zeros_like(lengths)
    lengths = lengths if lengths.any() else ~lengths  # no DOF in metres: all of them

    def norm_of(columns: np.ndarray) -> np.ndarray:  # (over the whole run: its steady part is norm[steady])
        return np.sqrt((e_full[:, columns] ** 2).sum(axis=1))

    def settles(norm: np.ndarray | None) -> tuple[float, str]:
        if norm is None:
            return float("nan"), "no such DOF"
        return settling(t, norm, 2.0 * float(norm[steady].max()))

    # the position error's norm once: the settling, its curve, the regions and their instant read it
    length_norm = norm_of(lengths)
    position_settling, angle_settling = settles(length_norm), settles(norm_of(angles) if angles.any() else None)
    curve = settling_curve(t, length_norm)
    in_window = length_norm[steady]

    saturated = np.abs(v["tau_command"] - v["tau"]).max(axis=1) > 0
    return {
        "scenario": sc.name,
        "scheme": scheme,
        "seed": int(seed),
        "gains": {k: np.asarray(g).tolist() for k, g in (sc.gains(scheme) if gains is None else gains).items()},
        "steady_window": [lo, hi],
        "dof": dof,
        "dof_units": list(position_units),
        "force_dof": list(force_names or dof),
        "force_units": list(force_units),
        "coordination_error_bound": bound(e),
        "coordination_error_rms": rms(e),
        "coordination_velocity_error_bound": bound(ev),
        "estimation_position_bound": bound(ep),
        "estimation_velocity_bound": bound(evv),
        "tau_peak": bound(v["tau"]),
        "tau_rms": rms(v["tau"]),
        "tau_command_peak": bound(v["tau_command"]),
        "settling_time": position_settling[0],
        "settling_status": position_settling[1],
        "settling_curve": curve,
        "coordination_error_region": float(in_window.max()),  # (error_region of the lengths)
        # the same over the window's second half, and when the region is reached: an error still
        # converging as the window opens has its region at the window's first instant, the tail
        # of its transient; the late one is then what it converges to
        "coordination_error_region_late": float(in_window[in_window.size // 2 :].max()),
        "coordination_error_region_time": float(t[steady][np.argmax(in_window)]),
        "orientation_settling_time": angle_settling[0],
        "orientation_settling_status": angle_settling[1],
        "orientation_error_region": error_region(e, angles) if angles.any() else float("nan"),
        "saturated_fraction": float(saturated.mean()),
    }


def error_region(e: np.ndarray, columns: np.ndarray) -> float:
    """Radius of the region the error ``e`` (time × dof) stays in: max over time of the Euclidean
    norm of the DOFs in ``columns`` (those in metres: x and y for a ship; or those in radians),
    so that metres and radians are never mixed."""
    return float(np.sqrt((e[:, columns] ** 2).sum(axis=1)).max())


def run_metrics(scenario: str | Path | Scenario, scheme: str | None = None, seed: int = 0, **overrides: Any) -> dict:
    """The metrics of one run (the ``metrics.json`` schema) without building its dataset: the
    path of batches and sweeps."""
    result = run_metrics_many([(load_scenario(scenario, keyword_overrides(overrides)), scheme, seed)], lanes=1)[0]
    if isinstance(result, Exception):
        raise result
    return result


def run_metrics_many(
    runs: Sequence[tuple[Scenario, str | None, int]],
    lanes: int | None = None,
    done: Callable[[int, dict | Exception], None] | None = None,
    whole: bool = False,
) -> list[dict | Exception]:
    """:func:`run_metrics` of each ``(scenario, scheme, seed)``, in order: its metrics, or the
    exception that stopped it (refused, diverged: :class:`~elsync.errors.ElsyncError`), so that
    one bad run does not stop the others. Consecutive runs of one compiled structure are
    stepped ``lanes`` at a time in SIMD lanes (:meth:`~elsync.sim.loop.CompiledLoop.simulate_many`;
    default: this CPU's width; 1: one at a time): the same numbers, bit for bit; if the lanes
    fail, each run goes alone. ``done(i, result)`` as each run's result is known. The runs
    record only the signals the metrics read (another compiled loop than a whole run's), or
    with ``whole`` every signal (the whole run's loop: the same metrics, bit for bit, without
    compiling another loop where there are few runs of a large one)."""
    width = lane_width(lanes)
    results: list[dict | Exception | None] = [None] * len(runs)

    def prepared() -> Iterator[tuple[int, Any]]:  # (index, the prepared run or what stopped it)
        for i, (sc, scheme, seed) in enumerate(runs):
            try:
                view = _only_follower(sc, scheme, "batches, sweeps and tuning take scenarios of one (elsync.run "
                                      "and follower_metrics give each follower's metrics)")  # fmt: skip
                loop, X0, p, w = prepare(sc, scheme, seed, None if whole else NEEDED + ERRORS)
            except Exception as exc:
                yield i, exc
                continue
            yield i, (loop, X0, p, w, (sc, view, seed))

    def settle(i: int, result: dict | Exception) -> None:
        results[i] = result
        if done:
            done(i, result)

    for group in lane_groups(prepared(), lambda item: None if isinstance(item[1], Exception) else item[1][0], width):
        if isinstance(group[0][1], Exception):
            settle(*group[0])
            continue
        loop = group[0][1][0]
        inputs = [(x0, p, w) for _, (_, x0, p, w, _) in group]
        try:
            ys: list[Any] = loop.simulate_many(inputs, lanes=width)
        except Exception:  # (the lanes failed: each run alone, its own error its own record)
            ys = [None] * len(inputs)
        for (i, (_, _, _, _, context)), run, y in zip(group, inputs, ys, strict=True):
            result: dict | Exception
            try:
                result = _metrics_of(loop, loop.simulate(*run) if y is None else y, *context)
            except Exception as exc:  # (the caller raises it or records it)
                result = exc
            settle(i, result)
    return results  # type: ignore[return-value]


def run_with_metrics(sc: Scenario, scheme: str | None, seed: int) -> tuple[xr.Dataset, dict]:
    """One run's dataset (:func:`elsync.sim.run.run`'s) and its metrics (:func:`coordination_metrics`'s,
    bit for bit, with the gains the follower ran with: a single ``[[followers]]`` entry's own,
    where it has them), the metrics taken from the recorded signals, not from the dataset:
    through the dataset's signals they took ten times as long (split by unit, joined again)."""
    from elsync.sim.run import run_dataset

    view = _only_follower(sc, scheme, "follower_metrics gives each one's metrics")
    loop, X0, p, w = prepare(sc, scheme, seed)
    y = loop.simulate(X0, p, w)
    ds = run_dataset(loop, y, sc, scheme, seed)  # (raises where the run diverged)
    return ds, _metrics_of(loop, y, sc, view, seed)


def _only_follower(sc: Scenario, scheme: str | None, instead: str) -> Any:
    """The view of ``sc``'s one follower; a scenario of several refused, saying ``instead``."""
    views = sc.follower_views(scheme)
    if len(views) > 1:
        raise InputError(f"scenario {sc.name} has {len(views)} followers; {instead}")
    return views[0]


def _metrics_of(loop: CompiledLoop, y: np.ndarray, sc: Scenario, view: Any, seed: int) -> dict:
    """The metrics of one run's recorded signals ``y`` (raises where it diverged)."""
    names = tuple(sig.name for sig, _ in loop.spec.signals)
    errors = "coordination_error" in names
    return metrics_from_arrays(loop.arrays(y, names), loop.time, list(loop.spec.dof_names),
                               loop.units("coordination_error" if errors else "follower_position"), sc, view.scheme,
                               seed, view.gains,
                               force_names=list(loop.spec.joint_names) or None,
                               force_units=loop.units("tau"))  # fmt: skip


def follower_metrics(ds: xr.Dataset, sc: Scenario | str, seed: int = 0) -> dict[str, dict]:
    """Each follower's metrics of a run of several (``ds`` with a ``follower`` dimension, from
    :func:`elsync.run`), by follower name."""
    if "follower" not in ds.dims:
        raise InputError("follower_metrics: the run has one follower (no follower dimension): its metrics are "
                         "elsync.metrics(ds)")  # fmt: skip
    if not isinstance(sc, Scenario):
        sc = load_scenario(sc)
    views = {v.name: v for v in sc.follower_views(None)}
    schemes = ds.attrs["scheme"].split(",")
    out = {}
    for name, scheme in zip(ds.follower.values.tolist(), schemes, strict=True):
        view = views[name]
        gains = view.gains if view.scheme == scheme else sc.gains(scheme)  # (a scheme for all: its table's)
        out[name] = coordination_metrics(ds.sel(follower=name), sc, scheme, seed, gains) | {"follower": name}
    return out


def run_scenario(ds: xr.Dataset, what: str = "metrics") -> Scenario:
    """The resolved scenario a run of :func:`elsync.run` (or its ``result.nc``) was made from,
    read back from its attributes; ``what`` names the caller in the sentence that refuses a
    dataset without them."""
    import tomllib

    import xarray as xr

    from elsync.scenario.schema import validate

    if not isinstance(ds, xr.Dataset):
        raise InputError(f"{what}: takes a run's dataset (of elsync.run, or its result.nc), got {type(ds).__name__}")
    missing = [k for k in ("scenario", "scheme", "seed") if k not in ds.attrs]
    if missing:
        raise InputError(f"{what}: the dataset has no {', '.join(missing)} attribute: it is not a run of elsync.run "
                         "(or its result.nc)")  # fmt: skip
    text = ds.attrs["scenario"]
    try:
        data = tomllib.loads(text) if isinstance(text, str) else None
    except tomllib.TOMLDecodeError as exc:
        data, text = None, f"{text[:40]!r}… ({exc})"
    else:
        text = repr(text)
    if data is None:
        raise InputError(f"{what}: the dataset's scenario attribute is not a scenario's TOML, as elsync.run writes "
                         f"it: {text}"[:300])  # fmt: skip
    return validate(data)


def metrics(ds: xr.Dataset) -> dict:
    """The metrics of a run from its dataset alone (one of :func:`elsync.run`, or its
    ``result.nc`` loaded with xarray): its scenario, scheme and seed are in its attributes. The
    ``metrics.json`` schema (a run of several followers: each one's, by name, under
    ``"followers"``)."""
    sc = run_scenario(ds)
    if "follower" in ds.dims:
        return {"followers": follower_metrics(ds, sc, int(ds.attrs["seed"]))}
    if ds.sizes.get("time", 0) < 2:
        raise InputError(f"metrics: the run has {ds.sizes.get('time', 0)} samples; it needs two at least")
    scheme = ds.attrs["scheme"]
    return coordination_metrics(ds, sc, scheme, int(ds.attrs["seed"]), sc.follower_views(scheme)[0].gains)
