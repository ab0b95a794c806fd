"""The robot section of the report: the arms' figures and the HTML section."""

from __future__ import annotations

import html
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr

from elsync.plants import make_plant
from elsync.report.figures import new_figure, save_figure
from elsync.scenario import load_scenario
from elsync.sim.cf import per_dof
from elsync.study.robot import ARMS, CASES, MAX_SEEDS, SCHEMES, cases, comparison, table


def _position_error(ds: xr.Dataset) -> xr.DataArray:
    units = per_dof(ds, "follower_position").attrs["dof_units"]
    pos = [d for d, u in zip(ds.dof.values, units, strict=True) if u == "m"]
    e = (per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")).sel(dof=pos)
    return np.sqrt((e**2).sum("dof"))


def arm_figure(first: dict, arm: str, path: Path) -> Path:
    """Left: the workspace (the leader's path and both followers' tips, nominal, seed 0, with
    the arms drawn at t = 0); right: the position error norm of every case, both schemes."""

    nominal = f"robot/{arm}-nominal"
    sc = load_scenario(nominal)
    plant = make_plant(sc.follower.plant)
    a, b = (0, 1)  # the path's plane: the first two operational coordinates
    fig = new_figure(figsize=(13, 5))
    (ax, ax2) = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.5]})  # fmt: skip
    ref = per_dof(first[(nominal, "kinematic")], "leader_reference")
    ax.plot(ref.isel(dof=a), ref.isel(dof=b), color="0.5", lw=3, alpha=0.4, label="leader's path (its reference)")
    for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
        ds = first[(nominal, scheme)]
        tip = per_dof(ds, "follower_position")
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
    """robot/planar-singular: manipulability, the damping λ² of the follower's model (and the
    share of the run it is on) and the torques."""

    fig = new_figure(figsize=(11, 8))
    axes = fig.subplots(3, 1, sharex=True)
    for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
        ds = first[("robot/planar-singular", scheme)]
        axes[0].plot(ds.time, ds.manipulability, style, lw=0.9, label=f"follower |det J|, {scheme}")
        share = float((ds.dls_lambda2 > 0).mean())
        axes[1].plot(ds.time, ds.dls_lambda2, style, lw=0.9,
                     label=f"λ², {scheme} (damped {100 * share:.0f} % of the run)")
        axes[2].plot(ds.time, np.sqrt((ds.tau**2).sum("joint")), style, lw=0.9, label=f"|τ| follower, {scheme}")
    ds = first[("robot/planar-singular", "kinematic")]
    q2 = ds.leader_joints.sel(joint="joint2")
    axes[0].plot(ds.time, 0.25 * np.abs(np.sin(q2)), color="0.4", lw=2, alpha=0.5, label="leader |det J|")
    axes[0].axhline(load_scenario("robot/planar-singular").control.singular_threshold, color="k", lw=0.7, ls=":",
                    label="damping threshold")  # fmt: skip
    axes[2].plot(ds.time, np.sqrt((ds.leader_tau**2).sum("joint")), color="0.4", lw=1, alpha=0.6, label="|τ| leader")
    axes[0].set(ylabel="|det J| [m²]", title="robot/planar-singular: into the damped band about the stretched "
                "configuration (det J = 0)")  # fmt: skip
    axes[1].set(ylabel="λ² [1/kg] (follower's model)")
    axes[2].set(ylabel="|τ| [N m]", xlabel="time [s]")
    for ax, where in zip(axes, ("lower center", "center", "upper right"), strict=True):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2, loc=where)
    return save_figure(fig, path)


def saturation_figure(first: dict, path: Path, scenario: str = "robot/puma-saturation", until: float = 3.0) -> Path:
    """Each joint's torque over the first ``until`` seconds with the limits on: what each scheme
    commands (dashed) and what the joint gets (solid), the region beyond the limit shaded."""
    limits = load_scenario(scenario).saturation_limits
    joints = first[(scenario, SCHEMES[0])].joint.values
    fig = new_figure(figsize=(13, 6.5))
    axes = fig.subplots(2, 3, sharex=True)
    for j, (ax, name, lim) in enumerate(zip(axes.flat, joints, limits, strict=False)):
        peak = lim
        for scheme, color in zip(SCHEMES, ("C0", "C3"), strict=True):
            ds = first[(scenario, scheme)].sel(time=slice(0, until))
            cmd, tau = ds.tau_command.isel(joint=j), ds.tau.isel(joint=j)
            ax.plot(ds.time, cmd, color=color, lw=0.8, ls="--", label=f"{scheme}: commanded")
            ax.plot(ds.time, tau, color=color, lw=1.8, alpha=0.8, label=f"{scheme}: applied")
            peak = max(peak, float(np.abs(cmd).max()))
        top = 1.1 * peak
        ax.axhspan(lim, top, color="0.6", alpha=0.25, lw=0)
        ax.axhspan(-top, -lim, color="0.6", alpha=0.25, lw=0, label="beyond the joint's limit")
        ax.set(ylim=(-top, top), title=f"{name}: limit ±{lim:g} N m", ylabel="τ [N m]")
        ax.grid(alpha=0.3)
    for ax in axes.flat:  # the kick at the start lasts milliseconds: linear to 20 ms, logarithmic after
        ax.set_xscale("symlog", linthresh=0.02, linscale=1.0)
        ax.set_xlim(0, until)
    for ax in axes[-1]:
        ax.set(xlabel="time [s] (linear to 0.02 s, logarithmic after)")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{scenario}: joint torques with the Puma 560's peak torques as limits (seed 0)")
    return save_figure(fig, path)


def write_figures(first: dict, folder: Path, pool, arms: tuple[str, ...] = ARMS) -> dict:
    out = {f"robot_{arm}": pool.submit(arm_figure, first, arm, folder / f"robot_{arm}.png") for arm in arms}
    if "planar" in arms:
        out["robot_singular"] = pool.submit(singular_figure, first, folder / "robot_singular.png")
    if "puma" in arms and all(("robot/puma-saturation", s) in first for s in SCHEMES):
        out["robot_saturation"] = pool.submit(saturation_figure, first, folder / "robot_saturation.png")
    return out




def section_html(records: list[dict], figures: dict[str, Path], img: Callable[[Path], str]) -> str:
    tab = table(records)
    shown = tab.to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0)
    items = "".join(f"<li>{s}</li>" for s in comparison(tab))
    figs = "".join(f"<h3>{k}</h3>{img(figures[k])}" for k in ("robot_planar", "robot_puma", "robot_saturation",
                                                               "robot_singular") if k in figures)  # fmt: skip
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
error norm; medians over {n_seeds} seeds for the noise cases. Lengths and angles are never mixed: regions and
settling times are of the position error [m]; a 6-DOF arm's orientation error [rad] is a column of its own.</p>
<p>Near a singularity both arms' models are damped: the operational mobility J Mq⁻¹ Jᵀ gains λ² I, so that Mx
stays bounded and positive definite, the observer's Mx⁻¹ is the exact inverse of the law's Mx and Ṁx − 2 Cx stays
skew along the arm's measured motion (the Cx that makes it so carries the terms of dλ²/dt); outside the band the
model is the exact one. Inside it the model differs from the arm by a force that vanishes at the band's edge
(measured on the recorded runs by the tests of (21) and (35) in tests/test_robot.py). Without the damping
(<code>--set control_model.singular_threshold=0</code> and the same for <code>leader.plant</code>,
<code>follower.plant</code>) the dynamic follower of robot/planar-singular diverges as it nears the stretched
configuration (a test checks it does, within 5 s).
robot/puma-saturation clips each joint at the Puma 560's maximum torque (97.6, 186.4, 89.4, 24.2, 20.1, 21.3
N m): τ commanded × limit in the table is the largest ratio of a joint's commanded peak to its limit, "saturated"
the share of the run with some joint clipped; "asks for" in the sentence below is the nominal (unlimited) run's.</p>
<table><tr><th>scenario</th><th>definition</th></tr>{desc}</table>
<ul>{items}</ul>{shown}{figs}"""
