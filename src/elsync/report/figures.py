"""Figures (matplotlib figures made without pyplot: no display needed, and the user's backend
and pyplot state left alone)."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib import rc_context
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from matplotlib.ticker import FuncFormatter

from elsync._files import atomic
from elsync.errors import ElsyncError, InputError
from elsync.sim.cf import component, error, orientation_error_angle, per_dof, pose_error


def new_figure(**kw) -> Figure:
    """A figure of its own (not registered with pyplot: nothing to close, no backend chosen),
    laid out with constrained layout."""
    return Figure(layout="constrained", **kw)

COLORS = {"x": "tab:blue", "y": "tab:green", "psi": "tab:red"}
LABELS = {"x": "x", "y": "y", "psi": "ψ"}
SCHEME_COLORS = {"dynamic": "C0", "kinematic": "C1"}  # a scheme's colour in every figure of several runs


def run_colors(labels) -> dict[str, str]:
    """A colour for each run's label: its scheme's (:data:`SCHEME_COLORS`) where the label names
    one scheme whose colour no earlier run took, else the next colour of the cycle no scheme has."""
    out, taken = {}, set()
    spare = (f"C{i % 10}" for i in itertools.count(len(SCHEME_COLORS)))
    for label in labels:
        named = [c for s, c in SCHEME_COLORS.items() if re.search(rf"\b{s}\b", str(label))]
        out[label] = named[0] if len(named) == 1 and named[0] not in taken else next(spare)
        taken.add(out[label])
    return out


def leader_figure(ds: xr.Dataset, path: str | Path) -> Path:
    """The leader's path in the plane and its tracking error over time."""
    fig = new_figure(figsize=(11, 4))
    (ax_path, ax_err) = fig.subplots(1, 2)
    ship = "psi" in ds.dof.values
    # a ship's path as a chart (east right, north up); an arm's in the plane of its first two coordinates
    a, b = ("y", "x") if ship else tuple(ds.dof.values[:2])
    reference, lead = per_dof(ds, "leader_reference"), per_dof(ds, "leader_position")
    ax_path.plot(component(reference, a), component(reference, b), "k--", lw=1, label="reference")
    ax_path.plot(component(lead, a), component(lead, b), lw=1.5, label="leader")
    labels = ("east E [m]", "north N [m]") if ship else (dof_label(lead, a), dof_label(lead, b))
    ax_path.set(xlabel=labels[0], ylabel=labels[1], title="leader path")
    ax_path.legend()
    err = pose_error(ds, "leader_position", "leader_reference")  # (a quaternion's on SO(3))
    for dof in err.dof.values:
        ax_err.plot(ds.time, err.sel(dof=dof), color=COLORS.get(dof), label=LABELS.get(dof, dof))
    units = ", ".join(f"[{u}]" for u in dict.fromkeys(err.attrs.get("dof_units") or ("m", "rad")))
    ax_err.set(xlabel="time [s]", ylabel=f"tracking error {units}", title="leader tracking error")
    ax_err.legend()
    return save_figure(fig, path)


def run_figure(ds: xr.Dataset, path: str | Path, title: str = "", degrees: bool = False,
               window: tuple[float, float] | None = None) -> Path:  # fmt: skip
    """:func:`errors_figure` written to ``path`` (PNG and SVG)."""
    return save_figure(errors_figure(ds, title, degrees, window), path)


def errors_figure(ds: xr.Dataset, title: str = "", degrees: bool = False, window: tuple[float, float] | None = None):
    """Coordination errors (position, velocity) and the commanded force of one run (of one
    follower: ``ds.sel(follower=NAME)`` of a run of several), per DOF: lengths on the left axis,
    angles (and moments) dashed on a right axis of their own unit, in degrees if ``degrees``;
    the position errors again over the steady ``window`` (the run's scenario's: :func:`steady_window`)
    where it is a part of the run, on their own scale."""
    if not isinstance(ds, xr.Dataset):
        raise InputError(f"errors: draws one run (a dataset of elsync.run), got a {type(ds).__name__}; for several "
                         "runs side by side, elsync.plot.trajectory or forces")  # fmt: skip
    if "follower" in ds.dims:
        raise InputError(f"errors: the run has {ds.sizes['follower']} followers "
                         f"({', '.join(map(str, ds.follower.values))}); draw one, ds.sel(follower=NAME)")  # fmt: skip
    _runs(ds)  # (a coordination run, two samples at least)
    angle = orientation_error_angle(ds) if "joint" in ds.dims else None  # (a 6-DOF arm: the rotation angle)
    window = _part_of(ds, window)
    fig = new_figure(figsize=(9, 8 + 2 * (angle is not None) + 2 * (window is not None)))
    axes = list(fig.subplots(3 + (angle is not None) + (window is not None), 1))
    zoom = axes.pop(1) if window is not None else None
    for ax in axes[1:]:  # (the steady window's panel its own time axis)
        ax.sharex(axes[0])
    for ax in axes[int(zoom is not None):-1]:  # (the time's labels once, as sharex=True had them; the top
        ax.tick_params(labelbottom=False)  # panel's kept above the steady window's own)
    velocity, tau = (per_dof(ds, k) for k in ("follower_velocity", "tau"))
    e = error(ds)
    ev = velocity - per_dof(ds, "coordination_target_velocity")
    ship = "psi" in ds.dof.values
    force = "τ, body frame" if ship else "τ, joints"
    tau_units = tau.attrs.get("dof_units") or (tau.attrs.get("units", ""),) * tau.shape[-1]
    angle_axes = []
    panels = [(axes[0], e, e.attrs["dof_units"], "position error"),
              (axes[1], ev, velocity.attrs["dof_units"], "velocity error"), (axes[2], tau, tau_units, force)]
    if zoom is not None:  # the steady error, on its own scale (the transient's hid it: the paper's figures split it)
        panels.insert(1, (zoom, e.sel(time=slice(*window)), e.attrs["dof_units"], "position error"))
    for ax, da, units, what in panels:
        dim = da.dims[-1]  # dof, or an arm's joints for τ
        names, twin = list(da[dim].values), None
        for i, (dof, unit) in enumerate(zip(names, units, strict=True)):
            angular = unit != units[0]
            if angular and twin is None:
                twin = ax.twinx()
            scale, shown = in_degrees(unit) if degrees else (1.0, unit)
            color = COLORS.get(dof) if ship else f"C{i}"  # an arm's: the default cycle
            (twin if angular else ax).plot(da.time, scale * da.sel({dim: dof}), color=color, lw=1,
                                           ls="--" if angular else "-", label=LABELS.get(dof, dof))  # fmt: skip
        first = [n for n, u in zip(names, units, strict=True) if u == units[0]]
        host = in_degrees(units[0])[1] if degrees else units[0]  # (a plant of angles only: its host in degrees too)
        ax.set_ylabel(f"{what} [{readable(host)}]" if twin is None else
                      f"{what}, {_listed(first)} [{readable(host)}]")  # fmt: skip
        if twin is not None:
            rest = [(n, u) for n, u in zip(names, units, strict=True) if u != units[0]]
            unit = in_degrees(rest[0][1])[1] if degrees else rest[0][1]
            twin.set_ylabel(f"{_listed([n for n, _ in rest])} (dashed) [{readable(unit)}]")
            align_zeros(ax, twin)
        angle_axes.append(twin)
        ax.grid(alpha=0.3)
    if zoom is not None:
        axes[0].axvspan(*window, color="0.94", zorder=0, lw=0)  # (where the panel below is)
        zoom.set_xlim(*window)
        zoom.set_title(f"over the steady window, {window[0]:g}–{window[1]:g} s", fontsize=9, loc="left")
    angles = angle_axes[0].get_lines() if angle_axes[0] else []
    handles = axes[0].get_lines() + angles
    # (the legend off the lengths and the dashed angles alike: the twin's in its host's coordinates,
    # with the host's limits applied first, as free_corner does)
    axes[0].get_xlim(), axes[0].get_ylim()
    to_host = (angle_axes[0].transData + axes[0].transData.inverted()) if angles else None
    curves = [(line.get_xdata(), line.get_ydata()) for line in axes[0].get_lines()] + [
        tuple(to_host.transform(np.column_stack([line.get_xdata(), line.get_ydata()])).T) for line in angles]
    width = min(0.95, 0.12 * len(handles))  # (a legend's entries in one row: about 0.1 of the width each)
    axes[0].legend(handles=handles, ncol=6, loc=free_corner(axes[0], curves, size=(width, 0.12)))
    if "joint" in tau.dims:
        axes[2].legend(ncol=6, fontsize=7)
    if angle is not None:
        axes[3].semilogy(ds.time, angle, color="k", lw=1)
        axes[3].set(ylabel="orientation error,\nrotation angle [°]")
        axes[3].grid(alpha=0.3, which="both")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    return fig


def steady_window(ds: xr.Dataset) -> tuple[float, float] | None:
    """The steady window of the scenario a run was made from (None: a dataset without it)."""
    if not all(k in ds.attrs for k in ("scenario", "scheme", "seed")):
        return None
    from elsync.analysis.metrics import run_scenario

    try:
        return run_scenario(ds, "errors").window
    except ElsyncError:  # (a file of an older elsync, a plant no longer found)
        return None


def _part_of(ds: xr.Dataset, window: tuple[float, float] | None) -> tuple[float, float] | None:
    """``window`` where it is a part of the run, not all of it (None: not given, or one that
    opens within a tenth of the run's start, or holds fewer than two samples)."""
    if window is None:
        return None
    lo, hi = (float(v) for v in window)
    t0, t1 = float(ds.time[0]), float(ds.time[-1])
    inside = int(((ds.time >= lo) & (ds.time <= hi)).sum())
    return (lo, min(hi, t1)) if lo > t0 + 0.1 * (t1 - t0) and inside > 1 else None


def in_degrees(unit: str) -> tuple[float, str]:
    """The factor and the unit that show an angular ``unit`` (UDUNITS: ``rad``, ``rad s-1``) in
    degrees; any other unit as it is."""
    if unit.split(" ")[0] == "rad":
        return 180.0 / np.pi, "degree" + unit[3:]
    return 1.0, unit


def readable(unit: str) -> str:
    """A UDUNITS unit as a label reads it: ``m s-1`` → ``m/s``, ``degree`` → ``°``."""
    unit = unit.replace("degree", "°")
    return re.sub(r"^(.*?) s-(\d)$", lambda m: f"{m[1]}/s" + ("" if m[2] == "1" else f"^{m[2]}"), unit)


def _listed(names) -> str:
    return ", ".join(LABELS.get(n, n) for n in names)


HULL = ((0.63, 0.0), (0.4, 0.145), (-0.63, 0.145), (-0.63, -0.145), (0.4, -0.145))  # Cybership II: 1.26 × 0.29 m


def hull(north: float, east: float, psi: float) -> np.ndarray:
    """The corners of a ship's hull at (north, east) with heading psi, as (north, east) points:
    on a chart turned a quarter (north to the right, east down) a ship heading north has its
    port side up."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([(north + c * x - s * y, east + s * x + c * y) for x, y in HULL])


def _outline(ax, north: float, east: float, psi: float, color) -> None:
    ax.add_patch(Polygon(hull(north, east, psi), closed=True, fill=False, ec=color, lw=0.8))


def _runs(runs) -> dict[str, xr.Dataset]:
    """One dataset, or several of the same leader by label, as ``{label: dataset}`` with one
    follower each (a dataset of several followers: one entry per follower, its label first where
    several datasets are given)."""
    single = isinstance(runs, xr.Dataset)
    if single:
        runs = {runs.attrs.get("scheme", "follower"): runs}
    if not runs:
        raise InputError("figures: no run to draw")
    out = {}
    for label, ds in runs.items():
        if not isinstance(ds, xr.Dataset):
            raise InputError(f"figures: {label!r} is a {type(ds).__name__}, not a run of elsync.run (a dataset)")
        missing = [v for v in ("follower_position", "coordination_target", "leader_position", "tau") if v not in ds]
        if missing:
            raise InputError(f"figures: {label!r} is not a coordination run of elsync.run (no {', '.join(missing)})")
        if ds.sizes.get("time", 0) < 2:
            raise InputError(f"figures: the run {label!r} has {ds.sizes.get('time', 0)} samples; it needs two at least")
        if "follower" in ds.dims:
            schemes = ds.attrs.get("scheme", "").split(",")
            for i, name in enumerate(ds.follower.values):
                scheme = schemes[i] if len(schemes) == ds.sizes["follower"] else ""
                own = f"{name} ({scheme})" if scheme else str(name)
                out[own if single or len(runs) == 1 else f"{label}: {own}"] = ds.sel(follower=name)
        else:
            out[str(label)] = ds
    kinds = {label: tuple(map(str, ds.dof.values)) for label, ds in out.items()}
    if len(set(kinds.values())) > 1:  # (a ship's run beside an arm's: no plane, no force axes in common)
        first, *_ = out
        other = next(k for k, v in kinds.items() if v != kinds[first])
        raise InputError(f"figures: the runs drawn together must have the same DOFs; {first!r} has "
                         f"{', '.join(kinds[first])}, {other!r} {', '.join(kinds[other])}")  # fmt: skip
    return out


def draw_chart(ax, runs: dict[str, xr.Dataset], every: float, t_end: float | None) -> None:
    """The leader's and each follower's path with hulls every ``every`` seconds (ships, on a
    chart turned a quarter: north to the right, east down; equal axes) or the paths in the
    plane of the first two coordinates (arms), each follower's target dotted."""
    first = next(iter(runs.values()))
    ship = "psi" in first.dof.values
    a, b = ("x", "y") if ship else tuple(first.dof.values[:2])
    window = {"time": slice(None, t_end)} if t_end is not None else {}
    times = first.time.sel(**window).values
    marks = [int(i) for i in np.searchsorted(times, np.arange(times[0], times[-1] + 1e-9, every))] if ship else []
    lead = per_dof(first, "leader_position").sel(**window)
    ax.plot(component(lead, a), component(lead, b), color="k", lw=1.2, label="leader")
    for k in marks:
        _outline(ax, *lead.isel(time=k).values, "k")
    colors = run_colors(runs)
    for label, ds in runs.items():
        color = colors[label]
        pos, tgt = per_dof(ds, "follower_position").sel(**window), per_dof(ds, "coordination_target").sel(**window)
        ax.plot(component(pos, a), component(pos, b), color=color, lw=1, label=label)
        if not np.allclose(tgt.values, lead.values):  # a separation: the station beside the leader
            # (a broad pale band under the path: a thin dotted line of the path's colour vanished under it)
            ax.plot(component(tgt, a), component(tgt, b), color=color, lw=4.0, alpha=0.2, solid_capstyle="butt",
                    zorder=1.5, label=f"{label}: its station")  # fmt: skip
        for k in marks:
            _outline(ax, *pos.isel(time=k).values, color)
        ax.plot(*(component(pos, d).values[0] for d in (a, b)), "o", color=color, ms=4)
    ax.plot(*(component(lead, d).values[0] for d in (a, b)), "ko", ms=4)
    if ship:
        ax.set(xlabel="north N [m]", ylabel="east E [m]")
        ax.invert_yaxis()
    else:
        ax.set(xlabel=dof_label(lead, a), ylabel=dof_label(lead, b))
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=len(runs) + 1, loc="best")


def trajectory_figure(runs, every: float = 10.0, t_end: float | None = None, title: str = ""):
    """The paths of a run (or of several runs of the same leader, ``{label: dataset}``): the
    leader and the followers, a ship's hull drawn at scale every ``every`` seconds, dots at the
    start, each follower's station a pale band where it keeps a separation; up to ``t_end``."""
    if not every > 0:
        raise InputError(f"trajectory: every must be a positive number of seconds (got {every})")
    runs = _runs(runs)
    first = next(iter(runs.values()))
    end = float(first.time[-1]) if t_end is None else min(t_end, float(first.time[-1]))
    lead = per_dof(first, "leader_position").sel(time=slice(None, end))
    ship = "psi" in first.dof.values
    a, b = ("x", "y") if ship else tuple(first.dof.values[:2])
    spans = [float(np.ptp(np.concatenate([component(lead, d).values] + [component(per_dof(ds, "follower_position").sel(
        time=slice(None, end)), d).values for ds in runs.values()]))) + 1.0 for d in (a, b)]  # fmt: skip
    width = 12.0 if ship else 7.5  # (a ship's path is long and narrow, an arm's circle round)
    height = float(np.clip(width * spans[1] / spans[0], 2.5, 7.0)) + 0.8
    fig = new_figure(figsize=(width, height))
    ax = fig.subplots()
    draw_chart(ax, runs, every, end)
    hulls = f", hulls every {every:g} s at scale" if ship else ""
    ax.set_title(f"{title + ': ' if title else ''}paths over 0–{end:g} s{hulls} (dots: the start)", fontsize=10)
    return fig


def formation_figure(ds: xr.Dataset, path: str | Path, title: str = "", every: float = 20.0) -> Path:
    """A run of several ships: their paths on a chart (north to the right, east down, equal axes)
    with the hulls every ``every`` seconds, and each follower's position error norm (x, y)."""
    fig = new_figure(figsize=(12, 7.5))
    (ax, ax_e) = fig.subplots(2, 1, gridspec_kw={"height_ratios": [1.2, 1]})  # fmt: skip
    runs = _runs(ds)
    draw_chart(ax, runs, every, None)
    ax.set_title(f"paths, hulls every {every:g} s (pale bands: each follower's station beside the leader)")
    colors = run_colors(runs)
    for label, one in runs.items():
        e = error(one).sel(dof=["x", "y"])
        ax_e.semilogy(one.time, np.sqrt((e**2).sum("dof")), color=colors[label], lw=1, label=label)
    ax_e.set(xlabel="time [s]", ylabel="|coordination error| (x, y) [m]", title="coordination error")
    ax_e.grid(alpha=0.3, which="both")
    ax_e.legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


def forces_figure(runs, limits=None, t_end: float | None = None, title: str = ""):
    """The follower's force over time, per DOF (or joint): the command before saturation thin,
    what the actuators gave thick, the actuator limits ``±limits`` shaded (None: the run's own
    saturation limits, if it has any; ``()``: none), on a scale linear within them and logarithmic beyond
    (where a command exceeds them five times over); several runs of the same case as
    ``{label: dataset}``; up to ``t_end``."""
    runs = _runs(runs)
    first = next(iter(runs.values()))
    n = per_dof(first, "tau").shape[-1]
    fig = new_figure(figsize=(10, 1.9 * n + 0.6))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    draw_forces(list(axes[:, 0]), runs, limits, t_end)
    frame = "body frame" if "psi" in first.dof.values else "joints"
    fig.suptitle(f"{title + ': ' if title else ''}the follower's force ({frame}): thick what the actuators "
                 "gave, thin the command before saturation", fontsize=10)  # fmt: skip
    return fig


def draw_forces(axes: list, runs: dict[str, xr.Dataset], limits=None, t_end: float | None = None) -> None:
    """:func:`forces_figure`'s panels, one per force component, on ``axes``."""
    first = next(iter(runs.values()))
    tau = per_dof(first, "tau")
    dim = tau.dims[-1]
    names = list(tau[dim].values)
    if limits is None and first.attrs.get("scenario"):  # the run's own: as given, or its plant's
        from elsync.analysis.metrics import run_scenario

        sc = run_scenario(first, "forces")
        limits = sc.saturation_limits if sc.saturation.enabled else None
    if limits is not None and np.size(limits) == 0:
        limits = None
    asked = limits  # (as given: the sentence below quotes it)
    if limits is not None:
        try:
            limits = np.broadcast_to(np.asarray(limits, dtype=float), np.shape(limits) or (len(names),))
        except (TypeError, ValueError):
            limits = np.array([np.nan])  # (refused below, in the sentence that says what is expected)
        if limits.shape != (len(names),) or not np.all(limits > 0):
            raise InputError(f"forces: limits must be {len(names)} positive numbers, one per force component "
                             f"({', '.join(map(str, names))}), or one for all; got {asked!r}")  # fmt: skip
    ship = "psi" in first.dof.values
    units = {"x": "surge [N]", "y": "sway [N]", "psi": "yaw [N m]"}
    window = {"time": slice(None, t_end)}
    # (a peak over a part of the run says which: the run's own is in its metrics)
    over = f" over 0–{t_end:g} s" if t_end is not None and t_end < float(first.time[-1]) else ""
    colors = run_colors(runs)
    for ax, name in zip(axes, names, strict=True):
        lim = float(limits[names.index(name)]) if limits is not None else None
        drawn = {}
        for label, ds in runs.items():
            command = per_dof(ds, "tau_command").sel({dim: name}).sel(**window)
            given = per_dof(ds, "tau").sel({dim: name}).sel(**window)
            peak, given_peak = float(np.abs(command).max()), float(np.abs(given).max())  # (over what is drawn)
            if lim is None:
                text = f"peak{over} {peak:.3g}"
            else:  # (the command's peak, and what the actuators gave where they cut it)
                text = f"command peak{over} {peak:.3g}, {peak / lim:.3g} × the limit"
                text += f"; given {given_peak:.3g}" if given_peak < peak * (1 - 1e-9) else ""
            drawn[label] = (command, given, text, peak)
        # the roughest force drawn lowest: a noisy command hid a smooth one drawn before it
        order = sorted(drawn, key=lambda k: -float(np.abs(np.diff(drawn[k][1].values)).sum()))
        for label, (command, given, text, _) in drawn.items():
            z = 2 + order.index(label) / len(order)
            ax.plot(command.time, command, color=colors[label], lw=0.6, alpha=0.6, zorder=z)
            # (a label that ends in its own parentheses, "port (kinematic)": the peak after a colon)
            shown = f"{label}: {text}" if label.endswith(")") else f"{label} ({text})"
            ax.plot(given.time, given, color=colors[label], lw=1.2, label=shown, zorder=z)
        if lim is not None:
            ax.axhspan(-lim, lim, color="0.85", zorder=0, label=f"±{lim:g}: the actuators' limits")
            ax.axhline(lim, color="0.4", lw=0.6)
            ax.axhline(-lim, color="0.4", lw=0.6)
            if max(d[3] for d in drawn.values()) > 5 * lim:
                lo, hi = ax.get_ylim()
                ax.set_yscale("symlog", linthresh=lim)
                ax.set_ylim(min(lo, -lim) * (1.6 if lo < -lim else 1.2), max(hi, lim) * (1.6 if hi > lim else 1.2))
                ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))  # (1, 10, -100: not −10⁰)
        ax.set_ylabel(units.get(name, f"{name} [N m]") if ship else f"{name} [N m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc=free_corner(ax, [(d[0].time.values, d[0].values) for d in drawn.values()]))
    axes[-1].set_xlabel("time [s]")


def align_zeros(ax, twin) -> None:
    """A twin axis' zero at the height of its host's (a yaw at 0 rad read as -0.5 m/s beside the
    lengths): both limits widened, the data of each still inside."""
    spans = [(min(lo, 0.0), max(hi, 0.0)) for lo, hi in (ax.get_ylim(), twin.get_ylim())]

    def span(f: float, lo: float, hi: float) -> float:  # an axis' height with its zero at height f
        return max(hi / (1 - f), -lo / f) or 1.0

    # the zero's height (from the bottom) that wastes least of the axis that loses most
    f = min(np.linspace(0.05, 0.95, 91), key=lambda f: max(span(f, lo, hi) / ((hi - lo) or 1.0) for lo, hi in spans))
    for axis, (lo, hi) in zip((ax, twin), spans, strict=True):
        axis.set_ylim(-f * span(f, lo, hi), (1 - f) * span(f, lo, hi))


def dof_label(arr: xr.DataArray, dof: str) -> str:
    """An axis label of one DOF in its own unit (a pan-tilt head's q1 in rad, not m)."""
    units = dict(zip(map(str, arr.dof.values), arr.attrs.get("dof_units") or (), strict=False))
    return f"{dof} [{units.get(dof, 'm')}]"


def free_corner(ax, curves: list[tuple[np.ndarray, np.ndarray]], size: tuple[float, float] = (0.45, 0.4)) -> str:
    """The corner of ``ax`` (a legend's ``loc``) whose box of ``size`` (axes fractions) the
    fewest points of ``curves`` (``(x, y)`` in data coordinates, the axes' limits and scales
    set) fall in: ``loc="best"`` without its cost over every segment of long lines."""
    ax.get_xlim(), ax.get_ylim()  # (limits left to autoscaling are applied lazily: 0..1 until asked)
    to_axes = ax.transData + ax.transAxes.inverted()
    pts = np.concatenate([to_axes.transform(np.column_stack([x, y])) for x, y in curves])
    w, h = size
    corners = {"upper right": (1 - w, 1 - h), "upper left": (0, 1 - h), "lower right": (1 - w, 0), "lower left": (0, 0)}

    def inside(x0: float, y0: float) -> int:
        x, y = pts[:, 0], pts[:, 1]
        return int(np.count_nonzero((x >= x0) & (x <= x0 + w) & (y >= y0) & (y <= y0 + h)))

    return min(corners, key=lambda c: inside(*corners[c]))  # (a tie: the first, upper right)


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """A figure as PNG (and SVG beside it), each file written atomically."""
    path = Path(path)
    try:
        if path.suffix == ".png":
            lay_out(fig, dpi)
        with atomic(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
        if path.suffix == ".png":
            # the same figure, the same bytes: no date, and element ids from a fixed salt (a
            # random uuid4 otherwise), as the PNG is
            with atomic(path.with_suffix(".svg")) as tmp, rc_context({"svg.hashsalt": "elsync"}):
                fig.savefig(tmp, format="svg", metadata={"Date": None})
    finally:
        fig.clear()  # (its memory freed now, not when the last reference goes)
    return path


def lay_out(fig: Figure, dpi: float) -> None:
    """The figure's layout engine (constrained layout) run once, as ``savefig(dpi=dpi)`` runs it,
    and then taken off: with an engine on, each ``savefig`` draws the whole figure once more with
    rendering off before drawing it, to lay it out (15–20 % of a figure's time, and again for its
    SVG). The files are byte for byte those of ``savefig`` with the engine on (tested)."""
    engine = fig.get_layout_engine()
    if engine is None:
        return
    before = fig.dpi
    fig.dpi = dpi  # (the engine measures the text as drawn at this dpi, as savefig's own run does)
    try:
        engine.execute(fig)
    finally:
        fig.dpi = before
    with rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)  # (None: no engine; "none" is one that savefig still draws for)
