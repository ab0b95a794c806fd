"""The public figures (elsync.plot) and metrics (elsync.metrics) of a run: what they draw is the
run's data, and the metrics of a dataset are those of the run."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from matplotlib.patches import Polygon

import elsync
from elsync.errors import InputError
from elsync.report.figures import HULL
from elsync.sim.cf import per_dof

shared = "module"


@pytest.fixture(scope=shared)
def ships():
    return {s: elsync.run("paper/nominal", scheme=s, t_end=20.0) for s in ("kinematic", "dynamic")}


def test_metrics_of_a_dataset_are_the_run_s_own_and_survive_its_file(ships, tmp_path):
    ds = ships["dynamic"]
    m = elsync.metrics(ds)
    ref = elsync.run_metrics("paper/nominal", "dynamic", 0, t_end=20.0)
    for key in ("coordination_error_region", "tau_rms", "estimation_velocity_bound", "settling_time"):
        assert m[key] == ref[key]
    elsync.save(ds, tmp_path / "r.nc")
    again = elsync.metrics(xr.load_dataset(tmp_path / "r.nc", engine="netcdf4"))
    assert again["coordination_error_region"] == m["coordination_error_region"]
    with pytest.raises(InputError, match="no scenario, scheme, seed attribute"):
        elsync.metrics(ds.drop_attrs())


def test_trajectory_draws_the_paths_and_each_hull_at_scale(ships):
    fig = elsync.plot.trajectory(ships, every=5.0)
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    lead = per_dof(ships["kinematic"], "leader_position")
    np.testing.assert_array_equal(lines["leader"].get_xdata(), lead.sel(dof="x").values)  # north to the right
    dynamic = per_dof(ships["dynamic"], "follower_position")
    np.testing.assert_array_equal(lines["dynamic"].get_ydata(), dynamic.sel(dof="y").values)
    hulls = [p for p in ax.patches if isinstance(p, Polygon)]
    assert len(hulls) == 3 * 5  # leader and two followers, at 0, 5, 10, 15, 20 s
    first = hulls[0].get_xy()[: len(HULL)]  # (the path is closed: its first point again at the end)
    n, e, psi = lead.isel(time=0).values
    length = max(x for x, _ in HULL) - min(x for x, _ in HULL)
    assert np.ptp((first[:, 0] - n) * np.cos(psi) + (first[:, 1] - e) * np.sin(psi)) == pytest.approx(length)
    assert ax.get_aspect() == 1.0 and ax.yaxis_inverted()  # equal axes, east down


def test_forces_shade_the_limits_and_go_logarithmic_beyond_them(ships):
    fig = elsync.plot.forces(ships, limits=[2.0, 1.5, 1.5])
    axes = fig.axes
    assert len(axes) == 3
    k = ships["kinematic"]
    sway = axes[1]
    assert sway.get_yscale() == "symlog"  # the kinematic command is tens of times the limit
    labels = [t.get_text() for t in sway.get_legend().get_texts()]
    peak = float(np.abs(per_dof(k, "tau_command").sel(dof="y")).max())
    assert f"kinematic (command peak {peak:.3g}, {peak / 1.5:.3g} × the limit)" in labels  # (none cut: no "given")
    assert "±1.5: the actuators' limits" in labels
    assert sway.yaxis.get_major_formatter()(-10.0, 0) == "-10"  # plain numbers on the symlog scale
    # each scheme its colour whatever the runs' order (kinematic first here), and the rougher
    # force under the smoother (a noisy command hid the other)
    lines = {line.get_label().split(" ")[0]: line for line in sway.get_lines() if "peak" in line.get_label()}
    assert lines["dynamic"].get_color() == "C0" and lines["kinematic"].get_color() == "C1"
    rough = {s: np.abs(np.diff(per_dof(ships[s], "tau").sel(dof="y").values)).sum() for s in ships}
    lower, upper = sorted(rough, key=rough.get, reverse=True)
    assert lines[lower].get_zorder() < lines[upper].get_zorder()
    plain = elsync.plot.forces(k)  # paper/nominal has no limits: nothing shaded, a linear scale
    assert all(ax.get_yscale() == "linear" and not ax.patches for ax in plain.axes)


def test_a_legend_goes_to_the_corner_the_data_leave_free():
    from matplotlib.figure import Figure

    from elsync.report.figures import free_corner, run_colors

    ax = Figure().subplots()
    x = np.linspace(0, 10, 200)
    ax.set(xlim=(0, 10), ylim=(-1, 1))
    upper = (x, 0.8 + 0.1 * np.sin(x))  # along the top
    assert free_corner(ax, [upper]) in ("lower left", "lower right")
    assert free_corner(ax, [upper, (x[x < 5], -0.8 + 0 * x[x < 5])]) == "lower right"  # the left bottom taken too
    ax.set_yscale("symlog", linthresh=0.1)  # in the axes' own scale, not the data's
    ax.set_ylim(-100, 100)
    assert free_corner(ax, [(x, 50 + 0 * x), (x[x > 5], -50 + 0 * x[x > 5])]) == "lower left"
    # limits left to autoscaling: the corner from the lines' own limits, not the axes' first 0..1
    ax = Figure().subplots()
    ax.plot(x, 100 + 10 * x)  # rising, from lower left to upper right
    assert free_corner(ax, [(x, 100 + 10 * x)]) in ("upper left", "lower right")
    # a scheme's colour by its name in the label, once; other runs the cycle's next free colours
    assert run_colors(["port (kinematic)", "starboard (dynamic)", "highgain"]) == {
        "port (kinematic)": "C1", "starboard (dynamic)": "C0", "highgain": "C2"}
    assert run_colors(["a: x (dynamic)", "b: y (dynamic)"]) == {"a: x (dynamic)": "C0", "b: y (dynamic)": "C2"}


def test_errors_figure_is_the_run_s_errors(ships):
    ds = ships["kinematic"]
    fig = elsync.plot.errors(ds)
    x = fig.axes[0].get_lines()[0]
    e = per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")
    np.testing.assert_array_equal(x.get_ydata(), e.sel(dof="x").values)
    # the steady window's errors on their own scale, in a panel below (the transient's hid them)
    from elsync.analysis.metrics import run_scenario

    lo, hi = run_scenario(ds).window
    zoom = fig.axes[1]
    assert zoom.get_xlim() == (lo, hi) and "steady window" in zoom.get_title(loc="left")
    np.testing.assert_array_equal(zoom.get_lines()[1].get_ydata(), e.sel(dof="y", time=slice(lo, hi)).values)
    bare = ds.copy()
    bare.attrs = {}  # (no scenario: no window known, no such panel)
    assert len(elsync.plot.errors(bare).axes) == 6
    # each angle axis' zero level with its host's (a yaw at 0 rad read as -0.5 m/s), every curve inside
    hosts, twins = fig.axes[:4], fig.axes[4:]
    assert len(twins) == 4
    for host, twin in zip(hosts, twins, strict=True):
        (a, b), (c, d) = host.get_ylim(), twin.get_ylim()
        assert -a / (b - a) == pytest.approx(-c / (d - c), abs=1e-9)
        for axis, (lo, hi) in ((host, (a, b)), (twin, (c, d))):
            y = np.concatenate([line.get_ydata() for line in axis.get_lines()])
            assert lo <= y.min() and y.max() <= hi


def test_an_arm_s_trajectory_is_in_its_plane_without_hulls():
    ds = elsync.run("robot/planar-nominal", scheme="kinematic")
    ax = elsync.plot.trajectory(ds).axes[0]
    assert not ax.patches and ax.get_xlabel() == "x [m]"
    assert len(elsync.plot.forces(ds).axes) == per_dof(ds, "tau").shape[-1]


def test_the_animation_moves_each_hull_along_its_path(ships):
    """Frame 3 of 5: each hull's bow 0.63 m ahead of its ship along its heading (north to the
    right, east down), its stern 0.63 m behind, at the sample the frame shows."""
    from elsync.report.animate import scene

    ds = ships["dynamic"]
    fig, index, draw = scene(ds, frames=5)
    k = int(index[3])
    draw(k)
    assert k == round(3 / 4 * (ds.sizes["time"] - 1))
    hulls = fig.axes[0].patches
    for hull, pose in ((hulls[0], per_dof(ds, "leader_position")), (hulls[1], per_dof(ds, "follower_position"))):
        n, e, psi = pose.isel(time=k).values
        xy = hull.get_xy()[: len(HULL)]
        along = (xy[:, 0] - n) * np.cos(psi) + (xy[:, 1] - e) * np.sin(psi)
        across = -(xy[:, 0] - n) * np.sin(psi) + (xy[:, 1] - e) * np.cos(psi)
        assert along.max() == pytest.approx(0.63) and along.min() == pytest.approx(-0.63)
        assert xy[np.argmax(along), :] == pytest.approx([n + 0.63 * np.cos(psi), e + 0.63 * np.sin(psi)])
        assert np.abs(across).max() == pytest.approx(0.145)
    assert fig.axes[0].yaxis_inverted()


def test_elsync_animate_writes_a_gif_and_refuses_what_it_cannot(ships, tmp_path):
    from PIL import Image
    from typer.testing import CliRunner

    from elsync.cli import app

    elsync.save(ships["kinematic"], tmp_path / "result.nc")
    runner = CliRunner()
    res = runner.invoke(app, ["animate", str(tmp_path), "--frames", "3"])
    assert res.exit_code == 0, res.output
    assert Image.open(tmp_path / "animation.gif").n_frames == 3
    assert not list(tmp_path.glob(".*partial*"))
    for args, message in ((["--out", str(tmp_path / "a.png")], "must end in .gif or .mp4"),
                          ([], "does not exist")):  # fmt: skip
        where = tmp_path if args else tmp_path / "nothing"
        res = runner.invoke(app, ["animate", str(where), *args])
        assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output, res.output
    leader = tmp_path / "leader"
    leader.mkdir()
    elsync.save(elsync.run_leader("paper/nominal", t_end=5.0), leader / "result.nc")  # a leader's run alone
    res = runner.invoke(app, ["animate", str(leader)])
    assert res.exit_code == 2 and "no follower to draw" in res.output, res.output


def test_an_arm_s_animation_draws_its_links_from_its_joints_and_replays_alike():
    from elsync.plants import make_plant
    from elsync.report.animate import scene
    from elsync.scenario import load_scenario

    ds = elsync.run("robot/planar-nominal", scheme="dynamic")
    fig, index, draw = scene(ds, frames=4)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    arm = make_plant(load_scenario("robot/planar-nominal").follower.plant)
    traces = []
    for _ in range(2):  # drawn twice (a second save, a looped playback): the same frames
        for k in index:
            draw(int(k))
        traces.append(fig.axes[0].get_lines()[4].get_xydata().copy())  # the follower's tool trace
    np.testing.assert_array_equal(*traces)
    draw(int(index[2]))
    p = arm.joint_positions(ds.follower_joints.isel(time=int(index[2])).values)
    np.testing.assert_allclose(lines["dynamic"].get_xdata(), p[0])  # the x–z plane of the leader's circle
    np.testing.assert_allclose(lines["dynamic"].get_ydata(), p[2])


def test_forces_default_to_the_run_s_own_limits_and_refuse_bad_ones(ships):
    from elsync.scenario.schema import SHIP_LIMITS

    ds = elsync.run("paper/nominal", scheme="dynamic", t_end=20.0, **{"saturation.enabled": True})
    axes = elsync.plot.forces(ds).axes  # limits not given in the scenario: the ship's, Section 4.5's
    spans = [ax.patches[0] for ax in axes]  # (axhspan: a rectangle from -limit to +limit)
    assert [r.get_y() + r.get_height() for r in spans] == pytest.approx(list(SHIP_LIMITS))
    assert [r.get_y() for r in spans] == pytest.approx([-v for v in SHIP_LIMITS])
    with pytest.raises(InputError, match="limits must be 3 positive numbers"):
        elsync.plot.forces(ds, limits=[1.0, 2.0])
    with pytest.raises(InputError, match="limits must be 3 positive numbers"):
        elsync.plot.forces(ds, limits=[1.0, 0.0, 1.0])
    with pytest.raises(InputError, match="every must be a positive"):
        elsync.plot.trajectory(ds, every=0)


def test_several_followers_each_drawn_and_their_metrics_as_metrics_json_has_them(tmp_path):
    from typer.testing import CliRunner

    from elsync.cli import app

    two = elsync.run("paper/unrep-two-sided", t_end=10.0)
    labels = [line.get_label() for line in elsync.plot.trajectory(two).axes[0].get_lines()]
    assert {"port (kinematic)", "starboard (dynamic)"} <= set(labels)
    # each station a pale band under its follower's path (a thin dotted line vanished under it)
    station = {line.get_label(): line for line in elsync.plot.trajectory(two).axes[0].get_lines()}[
        "port (kinematic): its station"]
    assert station.get_linewidth() >= 3 and station.get_alpha() < 0.5
    both = elsync.plot.trajectory({"a": two, "b": two}).axes[0].get_lines()
    assert {"a: port (kinematic)", "b: starboard (dynamic)"} <= {line.get_label() for line in both}
    forces = [line.get_label() for line in elsync.plot.forces(two).axes[0].get_lines()]
    assert any(label.startswith("port (kinematic): peak ") for label in forces), forces  # (not "(…) (peak …)")
    with pytest.raises(InputError, match=r"2 followers \(port, starboard\); draw one"):
        elsync.plot.errors(two)
    res = CliRunner().invoke(app, ["run", "paper/unrep-two-sided", "--set", "t_end=10", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    import json

    assert elsync.metrics(two)["followers"]["port"]["coordination_error_region"] == json.loads(
        (tmp_path / "metrics.json").read_text())["followers"]["port"]["coordination_error_region"]  # fmt: skip
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000 and (tmp_path / "forces.png").exists()


def test_the_paper_s_figure_panels_each_on_their_own_scale_with_units(ships):
    """Figures 3–8: each of the 8 panels spans its own data (no fixed ±2 flattening the velocity
    rows), is labelled with its unit and its scheme, and draws the run's errors."""
    from elsync.report.paper import paper_panels

    fig = paper_panels(ships, 10.0, "Figure 3")
    assert len(fig.axes) == 8
    for ax in fig.axes:
        top = max(float(np.abs(line.get_ydata()).max()) for line in ax.get_lines())
        assert ax.get_ylim()[1] == pytest.approx(1.15 * top)
        assert "[m" in ax.get_ylabel() and "scheme" in ax.get_title()
    k = ships["kinematic"]
    x = fig.axes[4].get_lines()[0]  # kinematic position, transient: x
    e = per_dof(k, "follower_position") - per_dof(k, "coordination_target")
    np.testing.assert_array_equal(x.get_ydata(), e.sel(dof="x", time=slice(0.0, 10.0)).values)


def test_the_paper_s_steady_panels_shade_the_metrics_window_and_only_it(ships):
    """The right-hand panels (the paper's "after the transient") shade the window the metrics are
    taken over, its bounds exactly, and say it in their titles; the transient panels and a
    figure without a window shade nothing."""
    from elsync.report.paper import paper_panels

    end = float(ships["kinematic"].time[-1])
    fig = paper_panels(ships, 10.0, "Figure 3", steady=(15.0, end))
    assert f"grey: the window the metrics are taken over, 15–{end:g} s" in fig.get_suptitle()
    for i, ax in enumerate(fig.axes):
        spans = [p for p in ax.patches if p.get_facecolor()[:3] == pytest.approx((0.94, 0.94, 0.94))]
        assert len(spans) == (i % 2), i
        assert ("scaled to the grey window" in ax.get_title()) is bool(i % 2)
        if spans:
            xs = spans[0].get_path().transformed(spans[0].get_patch_transform()).vertices[:, 0]
            assert (xs.min(), xs.max()) == pytest.approx((15.0, end))
    plain = paper_panels(ships, 10.0, "Figure 3")
    assert not any(ax.patches for ax in plain.axes) and "grey" not in plain.get_suptitle()


def test_the_paper_s_steady_panels_are_scaled_to_the_metrics_window(ships):
    """A right-hand panel spans 1.15 × the largest error inside the metrics' window, not the
    transient's tail before it (which then leaves the axes: the dynamic follower's 10–15 s here),
    and the left-hand ones their whole span; the DOFs' legend is the figure's, on no panel."""
    from elsync.report.paper import paper_panels

    fig = paper_panels(ships, 10.0, "Figure 3", steady=(15.0, 20.0))
    for i, ax in enumerate(fig.axes):
        t, ys = ax.get_lines()[0].get_xdata(), np.array([line.get_ydata() for line in ax.get_lines()])
        inside = (t >= 15.0 - 1e-9) if i % 2 else np.ones_like(t, dtype=bool)
        assert ax.get_ylim()[1] == pytest.approx(1.15 * np.abs(ys[:, inside]).max()), i
        assert ax.get_legend() is None
    dynamic_position = np.array([line.get_ydata() for line in fig.axes[1].get_lines()])
    assert np.abs(dynamic_position).max() > fig.axes[1].get_ylim()[1]  # (its tail before the window: off the scale)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["x", "y", "ψ"]


def test_the_paper_s_panels_shade_the_5_to_95_percent_band_over_seeds(ships):
    """Two 'seeds' one unit apart: the band is the linear interpolation between them, from
    +0.05 to +0.95 over seed 0's error, at every instant and DOF."""
    from matplotlib.collections import PolyCollection

    from elsync.report.paper import coordination_errors, paper_panels, seed_bands

    runs = {s: ships[s] for s in ("kinematic", "dynamic")}
    errs = {s: coordination_errors(ds) for s, ds in runs.items()}
    bands = {s: seed_bands([e, {k: v + 1.0 for k, v in e.items()}]) for s, e in errs.items()} | {"seeds": 2}
    lo, hi = bands["dynamic"]["position"]
    np.testing.assert_allclose(lo, errs["dynamic"]["position"].values + 0.05, rtol=0, atol=1e-12)
    np.testing.assert_allclose(hi, errs["dynamic"]["position"].values + 0.95, rtol=0, atol=1e-12)
    fig = paper_panels(runs, 10.0, "Figure 3", bands)
    top_left = fig.axes[0]  # dynamic position, transient
    fills = [c for c in top_left.collections if isinstance(c, PolyCollection)]
    assert len(fills) == 3  # one per DOF
    y = fills[1].get_paths()[0].vertices[:, 1]  # y: seed 0's error + [0.05, 0.95]
    e = errs["dynamic"]["position"].sel(dof="y", time=slice(0.0, 10.0)).values
    assert y.min() == pytest.approx(min(e.min() + 0.05, e.min() + 0.95), abs=1e-9)
    assert y.max() == pytest.approx(e.max() + 0.95, abs=1e-9)
    assert "5–95 % of 2 seeds" in fig.get_suptitle()
    assert not [c for c in paper_panels(runs, 10.0, "Figure 3").axes[0].collections if isinstance(c, PolyCollection)]


def test_the_baselines_figure_keeps_its_legend_off_the_lines(ships):
    from elsync.report.paper import baseline_panels
    from elsync.study.paper import BASELINES, SCHEMES

    first = {("paper/noise", s): ships["dynamic" if i % 2 else "kinematic"] for i, s in enumerate(SCHEMES + BASELINES)}
    fig = baseline_panels(first)
    assert [a.get_legend() for a in fig.axes] == [None, None, None] and len(fig.legends) == 1
    force = fig.axes[2].get_lines()[0]  # the third panel: what each estimate costs in force (|τ| of x, y)
    tau = per_dof(first[("paper/noise", SCHEMES[0])], "tau").sel(dof=["x", "y"], time=slice(20, None))
    np.testing.assert_allclose(force.get_ydata(), np.sqrt((tau**2).sum("dof"))[::4])
    fig.draw_without_rendering()  # (constrained layout places the legend)
    box = fig.legends[0].get_window_extent()
    assert all(box.x0 >= a.get_window_extent().x1 for a in fig.axes)  # beside the panels, not on them
    assert [t.get_text() for t in fig.legends[0].get_texts()][:-1] == list(SCHEMES + BASELINES)
    limit = fig.axes[2].get_lines()[-1]  # the force panel's line where both actuators are at their limits
    assert limit.get_ydata()[0] == pytest.approx(np.hypot(2.0, 1.5)) and "limits" in limit.get_label()


def test_a_saved_figure_is_the_same_bytes_each_time(ships, tmp_path):
    """A run's figure written twice: the same PNG and the same SVG, byte for byte (matplotlib
    dates an SVG and salts its ids with a random uuid unless told otherwise)."""
    from elsync.report.figures import run_figure

    for name in ("a", "b"):
        run_figure(ships["kinematic"], tmp_path / f"{name}.png", title="t")
    for ext in ("png", "svg"):
        assert (tmp_path / f"a.{ext}").read_bytes() == (tmp_path / f"b.{ext}").read_bytes()
    assert b"<dc:date>" not in (tmp_path / "a.svg").read_bytes()


def test_a_figure_laid_out_once_is_the_bytes_savefig_s_own_layout_gives(ships, tmp_path):
    """``save_figure`` runs constrained layout once, at the PNG's dpi, and takes the engine off
    (savefig otherwise draws the whole figure once more, rendering off, before each file): its
    PNG and SVG are byte for byte those of savefig with the engine on, for the paper's panels, a
    run's errors, forces and paths, a 6-DOF arm's errors; a figure saved as SVG alone is left
    to savefig."""
    from matplotlib import rc_context

    from elsync.report import figures, paper

    puma = elsync.run("robot/puma-nominal", scheme="kinematic", t_end=0.5, steady_window=[0.25, 0.5])
    makers = {"panels": lambda: paper.paper_panels(ships, 10.0, "t"),
              "errors": lambda: figures.errors_figure(ships["dynamic"], "t"),
              "forces": lambda: figures.forces_figure(ships["dynamic"], title="t"),
              "paths": lambda: figures.trajectory_figure(ships["kinematic"], title="t"),
              "arm": lambda: figures.errors_figure(puma, "arm")}  # fmt: skip
    for name, make in makers.items():
        laid = make()
        figures.save_figure(laid, tmp_path / f"{name}.png")
        assert laid.get_layout_engine() is None  # (off: no second draw for the SVG)
        fig = make()
        assert fig.get_layout_engine() is not None
        fig.savefig(tmp_path / f"{name}-own.png", dpi=110)  # (the engine on: savefig lays it out)
        fig.set_layout_engine("none")
        with rc_context({"svg.hashsalt": "elsync"}):
            fig.savefig(tmp_path / f"{name}-own.svg", format="svg", metadata={"Date": None})
        for ext in ("png", "svg"):
            assert (tmp_path / f"{name}.{ext}").read_bytes() == (tmp_path / f"{name}-own.{ext}").read_bytes(), name
    fig = makers["errors"]()
    figures.save_figure(fig, tmp_path / "alone.svg")
    assert fig.get_layout_engine() is not None and (tmp_path / "alone.svg").stat().st_size > 10_000
