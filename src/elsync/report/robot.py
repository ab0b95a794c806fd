"""The robot section of the report: the arms' figures and the HTML section."""

from __future__ import annotations

import html
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr

from elsync.plants import make_plant
from elsync.report.figures import plt, save_figure
from elsync.scenario import load_scenario
from elsync.study.robot import ARMS, CASES, MAX_SEEDS, SCHEMES, cases, comparison, table


def _position_error(ds: xr.Dataset) -> xr.DataArray:
    units = ds.follower_position.attrs["units"].split()
    pos = [d for d, u in zip(ds.dof.values, units, strict=True) if u == "[m]"]
    e = (ds.follower_position - ds.coordination_target).sel(dof=pos)
    return np.sqrt((e**2).sum("dof"))


def arm_figure(first: dict, arm: str, path: Path) -> Path:
    """Left: the workspace (the leader's path and both followers' tips, nominal, seed 0, with
    the arms drawn at t = 0); right: the position error norm of every case, both schemes."""

    nominal = f"robot/{arm}-nominal"
    sc = load_scenario(nominal)
    plant = make_plant(sc.follower.plant)
    a, b = (0, 1)  # the path's plane: the first two operational coordinates
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True,
                                  gridspec_kw={"width_ratios": [1, 1.5]})  # fmt: skip
    ref = first[(nominal, "kinematic")].leader_reference
    ax.plot(ref.isel(dof=a), ref.isel(dof=b), color="0.5", lw=3, alpha=0.4, label="leader's path (its reference)")
    for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
        ds = first[(nominal, scheme)]
        tip = ds.follower_position
        ax.plot(tip.isel(dof=a), tip.isel(dof=b), style, lw=1, label=f"follower tip, {scheme}")
    ds = first[(nominal, "kinematic")]
    for who, q, color in (("leader", ds.leader_joints.isel(time=0), "0.3"),
                          ("follower", ds.follower_joints.isel(time=0), "tab:red")):  # fmt: skip
        pts = plant.joint_positions(q.values)
        axes3 = {"x": 0, "y": 1, "z": 2}
        ia, ib = axes3[str(ds.dof.values[a])], axes3[str(ds.dof.values[b])]
        ax.plot(pts[ia], pts[ib], "o-", color=color, lw=2, ms=4, alpha=0.8, label=f"{who} arm at t = 0")
    ax.set(xlabel=f"{ds.dof.values[a]} [m]", ylabel=f"{ds.dof.values[b]} [m]", title=f"{nominal}: workspace",
           aspect="equal")  # fmt: skip
    ax.legend(fontsize=7, loc="best")
    for i, case in enumerate(cases((arm,))):
        for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
            e = _position_error(first[(case.scenario, scheme)])
            shown = e.isel(time=slice(None, None, max(1, e.sizes["time"] // 2000)))
            ax2.plot(shown.time, shown, style, color=f"C{i}", lw=0.9,
                     label=f"{case.scenario.split('-', 1)[1]} · {scheme}")  # fmt: skip
    ax2.set(yscale="log", xlabel="time [s]", ylabel="|position error| [m]",
            title=f"{arm}: coordination error, every case (solid dynamic, dashed kinematic; seed 0)")  # fmt: skip
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(ncol=2, fontsize=7)
    return save_figure(fig, path)


def singular_figure(first: dict, path: Path) -> Path:
    """robot/planar-singular: manipulability, the damped inverse's λ² and the torques."""

    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True, constrained_layout=True)
    for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
        ds = first[("robot/planar-singular", scheme)]
        axes[0].plot(ds.time, ds.manipulability, style, lw=0.9, label=f"follower |det J|, {scheme}")
        axes[1].plot(ds.time, ds.dls_lambda2, style, lw=0.9, label=f"λ², {scheme}")
        axes[2].plot(ds.time, np.sqrt((ds.tau**2).sum("joint")), style, lw=0.9, label=f"|τ| follower, {scheme}")
    ds = first[("robot/planar-singular", "kinematic")]
    q2 = ds.leader_joints.sel(joint="joint2")
    axes[0].plot(ds.time, 0.25 * np.abs(np.sin(q2)), color="0.4", lw=2, alpha=0.5, label="leader |det J|")
    axes[0].axhline(load_scenario("robot/planar-singular").control.singular_threshold, color="k", lw=0.7, ls=":",
                    label="damping threshold")  # fmt: skip
    axes[2].plot(ds.time, np.sqrt((ds.leader_tau**2).sum("joint")), color="0.4", lw=1, alpha=0.6, label="|τ| leader")
    axes[0].set(ylabel="manipulability", title="robot/planar-singular: through the stretched configuration")
    axes[1].set(ylabel="λ² of J# (follower's controller)")
    axes[2].set(ylabel="|τ| [N m]", xlabel="time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=3)
    return save_figure(fig, path)


def write_figures(first: dict, folder: Path, pool, arms: tuple[str, ...] = ARMS) -> dict:
    out = {f"robot_{arm}": pool.submit(arm_figure, first, arm, folder / f"robot_{arm}.png") for arm in arms}
    if "planar" in arms:
        out["robot_singular"] = pool.submit(singular_figure, first, folder / "robot_singular.png")
    return out




def section_html(records: list[dict], figures: dict[str, Path], img: Callable[[Path], str]) -> str:
    tab = table(records)
    shown = tab.to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0)
    items = "".join(f"<li>{s}</li>" for s in comparison(tab))
    figs = "".join(f"<h3>{k}</h3>{img(figures[k])}" for k in ("robot_planar", "robot_puma", "robot_singular")
                   if k in figures)  # fmt: skip
    shown_cases = {r["scenario"] for r in records}
    n_seeds = min(max(r["seed"] for r in records) + 1, MAX_SEEDS) if records else 0
    desc = "".join(f"<tr><th>{c.scenario}</th><td>{html.escape(load_scenario(c.scenario).description)}</td></tr>"
                   for c in CASES if c.scenario in shown_cases)  # fmt: skip
    return f"""<h2>Robot manipulators (Section 3.1, simulated)</h2>
<p>The paper describes leader–follower synchronization of two arms in operational space without simulating it.
Here: a planar two-link arm (x–z tip position) and the Puma 560 (flange position and roll–pitch–yaw), RK4 at
1 kHz over 20 s (planar) or 12 s (Puma), the leader under its own operational-space computed torque on a model
the follower does not know (a payload), only its pose measured. Gains by the same protocol as the ships (equal
nominal regions; see the scenario files). Region: max over the steady window (8–20 s, 6–12 s) of the position
error norm; medians over {n_seeds} seeds for the noise cases.</p>
<table><tr><th>scenario</th><th>definition</th></tr>{desc}</table>
<ul>{items}</ul>{shown}{figs}"""
