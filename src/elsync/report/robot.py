"""The robot section of the report: the arms' figures and the HTML section."""

from __future__ import annotations

import html
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr

from elsync.plants import make_plant
from elsync.report.figures import SCHEME_COLORS, new_figure, save_figure
from elsync.scenario import load_scenario
from elsync.sim.cf import component, error, orientation_error_angle, per_dof
from elsync.study.robot import ARMS, CASES, MAX_SEEDS, SCHEMES, TURNING, cases, comparison, rpy_refusal, table


def _position_error(ds: xr.Dataset) -> xr.DataArray:
    e = error(ds)
    pos = [d for d, u in zip(ds.dof.values, e.attrs["dof_units"], strict=True) if u == "m"]
    return np.sqrt((e.sel(dof=pos) ** 2).sum("dof"))


def arm_figure(first: dict, arm: str, path: Path) -> Path:
    """Left: the workspace (the leader's path and both followers' tips, nominal, seed 0, with
    the arms drawn at t = 0); right: the position error norm of every case, both schemes, and
    for a 6-DOF arm below it the orientation error as an angle [°] (either representation)."""

    nominal = f"robot/{arm}-nominal"
    sc = load_scenario(nominal)
    plant = make_plant(sc.follower.plant)
    a, b = ("x", "y") if plant.n == 6 else tuple(sc.follower.plant.outputs or ("x", "z"))  # the path's plane
    six = plant.n == 6
    fig = new_figure(figsize=(13, 8.5) if six else (14.5, 5))
    grid = fig.add_gridspec(2 if six else 1, 2, width_ratios=[1, 1.5])
    # (a Puma's workspace is wide and flat: on top, the cases' legend in the cell under it)
    ax, ax2 = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    ax3 = fig.add_subplot(grid[1, 1], sharex=ax2) if six else None
    ref = per_dof(first[(nominal, "kinematic")], "leader_reference")
    ax.plot(component(ref, a), component(ref, b), color="0.5", lw=3, alpha=0.4, label="leader's path (its reference)")
    for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
        ds = first[(nominal, scheme)]
        tip = per_dof(ds, "follower_position")
        ax.plot(component(tip, a), component(tip, b), style, lw=1, label=f"follower tip, {scheme}")
    ds = first[(nominal, "kinematic")]
    for who, q, color in (("leader", ds.leader_joints.isel(time=0), "0.3"),
                          ("follower", ds.follower_joints.isel(time=0), "tab:red")):  # fmt: skip
        pts = plant.joint_positions(q.values)
        axes3 = {"x": 0, "y": 1, "z": 2}
        ax.plot(pts[axes3[a]], pts[axes3[b]], "o-", color=color, lw=2, ms=4, alpha=0.8, label=f"{who} arm at t = 0")
    ax.set(xlabel=f"{a} [m]", ylabel=f"{b} [m]", title=f"{nominal}: workspace", aspect="equal")
    ax.legend(fontsize=7, loc="best")
    for i, case in enumerate(cases((arm,))):
        # the nominal case a broad grey band under the others: visible where a case departs from
        # it, and under a case that does not (drawn first in C0, it was hidden by the last)
        look = (dict(color="0.25", lw=2.4, alpha=0.35, zorder=1) if case.scenario == nominal
                else dict(color=CASE_COLORS[(i - 1) % len(CASE_COLORS)], lw=0.9, zorder=2))  # fmt: skip
        for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
            ds = first[(case.scenario, scheme)]
            step = max(1, ds.sizes["time"] // 2000)
            e = _position_error(ds).isel(time=slice(None, None, step))
            label = f"{case.scenario.split('-', 1)[1]} · {scheme}"
            ax2.plot(e.time, e, style, label=label, **look)
            if ax3 is not None:
                angle = orientation_error_angle(ds).isel(time=slice(None, None, step))
                ax3.plot(angle.time, angle, style, label=label, **look)
    lo, hi = sc.window  # (the metrics' window, shaded as in the ships' figures)
    for panel in filter(None, (ax2, ax3)):
        panel.axvspan(lo, hi, color="0.94", lw=0, zorder=0)
    ax2.set(yscale="log", ylabel="|position error| [m]",
            title=f"{arm}: coordination error, every case (solid dynamic, dashed kinematic; seed 0; grey: the "
                  f"metrics' window, {lo:g}–{hi:g} s)")  # fmt: skip
    ax2.grid(alpha=0.3, which="both")
    if ax3 is None:
        ax2.set(xlabel="time [s]")
        # beside the panel: a log scale's dips reach every corner (inside, it hid the model-error dips)
        fig.legend(*ax2.get_legend_handles_labels(), loc="outside right center", fontsize=7, title="case · scheme")
    else:  # (every case of a Puma: the legend under the workspace, off the data)
        key = fig.add_subplot(grid[1, 0])
        key.axis("off")
        key.legend(*ax2.get_legend_handles_labels(), loc="center", ncol=2, fontsize=8, title="case · scheme")
        ax3.set(yscale="log", xlabel="time [s]", ylabel="orientation error, rotation angle [°]",
                title="the angle of the rotation from the follower's orientation to its target's")  # fmt: skip
        ax3.grid(alpha=0.3, which="both")
    return save_figure(fig, path)


def orientation_figure(first: dict, path: Path) -> Path:
    """The turning cases (unit quaternions, Remark 3): per case, the leader's tool turning (the
    angle it has turned through, and the roll–pitch–yaw angle that fails: the pitch at ±90°, or
    the angle that wraps at ±180°) and both schemes' orientation
    error as an angle [°] over time."""
    from scipy.spatial.transform import Rotation

    fig = new_figure(figsize=(13, 7))
    axes = fig.subplots(2, len(TURNING), sharex=True, squeeze=False)
    for j, name in enumerate(TURNING):
        top, bottom = axes[0, j], axes[1, j]
        ds = first[(name, "kinematic")]
        q = per_dof(ds, "leader_position").sel(pose=["qx", "qy", "qz", "qw"]).values  # (scipy: scalar last)
        rotation = Rotation.from_quat(q)
        turned = np.degrees(np.linalg.norm((rotation * rotation[0].inv()).as_rotvec(), axis=1))
        joint6 = np.degrees(ds.leader_joints.isel(joint=-1).values - float(ds.leader_joints.isel(joint=-1, time=0)))
        euler = np.degrees(rotation.as_euler("xyz"))
        # the angle roll–pitch–yaw fails on: the pitch where it reaches ±90° (a singularity), else
        # the one that wraps at ±180° as the tool turns (the largest jump between samples)
        jumps = np.abs(np.diff(euler, axis=0)).max(axis=0)
        k = 1 if np.abs(euler[:, 1]).max() > 80.0 else int(np.argmax(np.where([True, False, True], jumps, -1.0)))
        which = ("roll", "pitch", "yaw")[k]
        top.plot(ds.time, joint6, color="k", lw=1.2, label="leader's last joint, from its start [°]")
        top.plot(ds.time, turned, color="0.5", lw=1, ls="--",
                 label="angle of the tool's rotation from its start (0–180°) [°]")
        top.plot(ds.time, euler[:, k], color="C3", lw=1, label=f"the tool's roll–pitch–yaw {which} [°]")
        limit = 90 if which == "pitch" else 180
        for level in (limit, -limit):
            top.axhline(level, color="C3", lw=0.6, ls=":", label=f"±{limit}°: where roll–pitch–yaw "
                        + ("is singular" if limit == 90 else "wraps") if level > 0 else None)
        top.set(title=f"{name}: the leader's tool", ylabel="[°]")
        top.legend(fontsize=7)
        for scheme, style in zip(SCHEMES, ("-", "--"), strict=True):
            angle = orientation_error_angle(first[(name, scheme)])
            bottom.plot(angle.time, angle, style, lw=1, label=scheme)
        bottom.set(yscale="log", xlabel="time [s]", ylabel="orientation error, rotation angle [°]",
                   title="both followers' orientation error (quaternion schemes)")  # fmt: skip
        bottom.legend(fontsize=8)
        for ax in (top, bottom):
            ax.grid(alpha=0.3, which="both")
    fig.suptitle("Remark 3: the tool through more than a full turn and through pitch 90°, orientation as unit "
                 "quaternions (a roll–pitch–yaw pose is refused for both: it wraps at ±180° and is singular at 90°)",
                 fontsize=10)  # fmt: skip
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
    # the first command's kick (the kinematic virtual system starts on the leader) lasts milliseconds:
    # the scale is the rest of the run's, the kick's peak written where it is cut
    later = [float(np.sqrt((first[("robot/planar-singular", s)].tau ** 2).sum("joint")).sel(time=slice(0.5, None))
                   .max()) for s in SCHEMES]  # fmt: skip
    top = 1.3 * max(later + [float(np.sqrt((ds.leader_tau**2).sum("joint")).max())])
    for scheme in SCHEMES:
        norm = np.sqrt((first[("robot/planar-singular", scheme)].tau ** 2).sum("joint"))
        if (peak := float(norm.max())) > top:
            at = float(norm.time[int(np.argmax(norm.values))])
            axes[2].annotate(f"{scheme}: {peak:.3g} N m at t = {at:.2g} s (cut)", (at, top), xytext=(0.25, top * 0.85),
                             fontsize=8, arrowprops={"arrowstyle": "->", "lw": 0.6})  # fmt: skip
    axes[2].set_ylim(0, top)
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
        for scheme in SCHEMES:
            color = SCHEME_COLORS[scheme]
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


def write_figures(first: dict, folder: Path, pool, arms: tuple[str, ...] = ARMS, done: set[str] | None = None,
                  submitted: dict | None = None) -> dict:  # fmt: skip
    """The section's figures, each rendered by ``pool`` (a ``concurrent.futures`` executor):
    futures of their paths by figure name. Each is sent the runs it draws, no more (a Puma
    run's dataset is 30 MB: all of them to every figure was 2 GB pickled). ``done``: the
    scenarios whose runs are over (None: every one), the figures of which alone are submitted
    now (the rest of the section still running); ``submitted``: those submitted before, not again."""
    def of(*scenarios: str) -> dict:
        return {k: ds for k, ds in first.items() if k[0] in scenarios}

    figures = {f"robot_{arm}": (arm_figure, tuple(c.scenario for c in cases((arm,))), (arm,)) for arm in arms}
    if "planar" in arms:
        figures["robot_singular"] = (singular_figure, ("robot/planar-singular",), ())
    if "puma" in arms:
        figures["robot_saturation"] = (saturation_figure, ("robot/puma-saturation",), ())
        figures["robot_orientation"] = (orientation_figure, TURNING, ())
    whole = {"robot_saturation", "robot_orientation"}  # (drawn only with every one of their runs)
    out = {}
    for name, (draw, scenarios, extra) in figures.items():
        if name in (submitted or {}) or (done is not None and not set(scenarios) <= done):
            continue
        if name in whole and not all((c, s) in first for c in scenarios for s in SCHEMES):
            continue
        out[name] = pool.submit(draw, of(*scenarios), *extra, folder / f"{name}.png")
    return out


CASE_COLORS = ("C2", "C3", "C4", "C5", "C6", "C8", "C9")  # (not C0, C1: the schemes'; not C7: the nominal's grey)
COLUMN_TITLES = {  # the table's columns as the report heads them (the names are study.robot.table's)
    "region_m": "error region [m]", "orientation_deg": "orientation error bound [°]",
    "velocity_estimate_m_s": "velocity estimate error bound [m/s]", "settling_s": "settling time [s]",
    "orientation_settling_s": "orientation settling time [s]", "orientation_at_s": "orientation bound reached at [s]",
    "tau_peak_Nm": "largest joint torque peak [N m]",
    "tau_command_x_limit": "peak commanded torque / limit (worst joint)", "saturated": "saturated (share)",
    "tau_rms_Nm": "torque rms, norm over joints [N m]", "dls_active": "model damped (share)",
    "manipulability_min": "min |det J|",
    "leader_miss_m": "leader's miss of its path [m]", "seeds": "seeds", "region_x_nominal": "region × nominal",
}
FIGURE_TITLES = {  # (each figure's heading in the report, its file's name the figure's key)
    "robot_planar": "The planar arm: workspace and every case's error",
    "robot_puma": "The Puma 560: workspace and every case's position and orientation error",
    "robot_saturation": "The Puma 560 at its joints' peak torques: the torques over the first seconds",
    "robot_singular": "The planar arm through the stretched configuration: det J, the damping and the torque",
}


def section_html(records: list[dict], figures: dict[str, Path], img: Callable[[Path], str]) -> str:
    tab = table(records)
    shown = tab.rename(columns=COLUMN_TITLES).to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0,
                                                      na_rep="—")  # fmt: skip
    items = "".join(f"<li>{s}</li>" for s in comparison(tab))
    figs = "".join(f"<h3>{title}</h3>{img(figures[k])}" for k, title in FIGURE_TITLES.items() if k in figures)
    turning = _turning_html(tab, figures, img) if "robot_orientation" in figures else ""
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
settling times are of the position error [m]; a 6-DOF arm's orientation error (the rotation angle, in degrees) is
a column of its own.</p>
<p>Near a singularity both arms' models are damped: the operational mobility J Mq⁻¹ Jᵀ gains λ² I, so that Mx
stays bounded and positive definite, the observer's Mx⁻¹ is the exact inverse of the law's Mx and Ṁx − 2 Cx stays
skew along the arm's measured motion (the Cx that makes it so carries the terms of dλ²/dt); outside the band the
model is the exact one. Inside it the model differs from the arm by a force that vanishes at the band's edge
(measured on the recorded runs by the tests of (21) and (35) in tests/test_robot.py). Without the damping
(<code>--set control_model.singular_threshold=0</code> and the same for <code>leader.plant</code>,
<code>follower.plant</code>) the dynamic follower of robot/planar-singular diverges as it nears the stretched
configuration (a test checks it does, within 5 s).
robot/puma-saturation clips each joint at the Puma 560's maximum torque (97.6, 186.4, 89.4, 24.2, 20.1, 21.3
N m): "peak commanded torque / limit" in the table is the largest ratio of a joint's commanded peak to its limit,
"saturated" the share of the run with some joint clipped; "asks for" in the sentence below is the nominal
(unlimited) run's.</p>
<table><tr><th>scenario</th><th>definition</th></tr>{desc}</table>
<ul>{items}</ul>{shown}{figs}{turning}"""


def _turning_html(tab, figures: dict[str, Path], img: Callable[[Path], str]) -> str:
    """Remark 3's cases: the quaternion runs' orientation bounds beside roll–pitch–yaw's refusal."""
    indexed = tab.set_index(["scenario", "scheme"])
    rows = "".join(
        f"<tr><th>{name}</th>" + "".join(f"<td>{indexed.loc[(name, s), 'orientation_deg']:.3g}°, "
                                         f"{1000 * indexed.loc[(name, s), 'region_m']:.3g} mm</td>" for s in SCHEMES)
        + f"<td>refused: {html.escape(rpy_refusal(name))}</td></tr>"
        for name in TURNING if (name, SCHEMES[0]) in indexed.index)  # fmt: skip
    head = "".join(f"<th>quaternion, {s}: orientation bound, region</th>" for s in SCHEMES)
    return f"""<h3>Orientation without singularities (Remark 3)</h3>
<p>Roll–pitch–yaw is a minimal representation of orientation, not a singularity-free one: at pitch ±90° roll and
yaw are not defined (its rate map is singular) and each angle wraps at ±π. With <code>orientation =
"quaternion"</code> an arm's pose is its position and unit quaternion, its velocity the linear and angular
velocity [ṗ; ω], J the geometric Jacobian; orientation errors are e = 2 sgn(η) ε of q ⊗ q_target* (the shorter of
the two rotations, |e| = 2 sin(θ/2)), the kinematic observer's virtual system integrates q̇ = ½ ω ⊗ q, and the
dynamic observer's states stay vectors (error estimates). Below, the leader's tool turns through 1.4 revolutions
(robot/puma-wrist-turn) and pitches through 90° and back (robot/puma-pitch) while it draws the nominal circle;
the bounds are over the steady window (6–12 s), as angles of the rotation between the follower's orientation and
its target's. The paper's proofs are written on a vector space; on SO(3) the orientation error's rate is
ė = |η| Δω + ω_target × e − ½ e × Δω, not Δω: the middle term turns the error with the target and is first order
in it, so the proofs do not carry over as they stand (they do with isotropic rotational gains large against the
target's rate, the perturbation dominated; the docs' theory page says which terms); what holds is checked instead:
both schemes' laws and observers on these recorded signals, and that rate itself.</p>
<table><tr><th>scenario</th>{head}<th>roll–pitch–yaw</th></tr>{rows}</table>
<h3>The tool through a full turn and through pitch 90°: the leader's tool and the orientation errors</h3>
{img(figures["robot_orientation"])}"""
