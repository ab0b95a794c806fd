"""A run as an animation: ships moving on the chart with their wakes, or the arms moving over the
leader's circle (``elsync animate``, :func:`elsync.plot.animation`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.animation import FuncAnimation, PillowWriter, writers
from matplotlib.patches import Polygon

from elsync.errors import InputError
from elsync.report.figures import _runs, hull, new_figure
from elsync.sim.cf import per_dof

FRAMES = 120  # frames of an animation by default, whatever the run's length
WAKE = 15.0  # seconds of a ship's path drawn behind it


def scene(ds: xr.Dataset, frames: int = FRAMES):
    """The figure of an animation, its frames (time indices, spread evenly over the run) and the
    function that draws the frame of one of them: ``(fig, index, draw)``."""
    if frames < 2:
        raise InputError(f"animation: frames must be at least 2 (got {frames})")
    if "follower_position" not in ds or "leader_position" not in ds:
        raise InputError("animation: the dataset is not a coordination run of elsync.run (no follower_position, "
                         "leader_position): `elsync leader` runs have no follower to draw")  # fmt: skip
    if ds.sizes.get("time", 0) < 2:
        raise InputError(f"animation: the run has {ds.sizes.get('time', 0)} samples; it needs two at least")
    runs = _runs(ds)
    first = next(iter(runs.values()))
    times = first.time.values
    index = np.unique(np.linspace(0, times.size - 1, frames).round().astype(int))
    ship = "psi" in first.dof.values
    if ship:  # a chart of the paths' extent, 12 inches wide
        paths = [per_dof(first, "leader_position").values] + [per_dof(r, "follower_position").values
                                                               for r in runs.values()]  # fmt: skip
        span = np.ptp(np.concatenate(paths)[:, :2], axis=0) + 2.0
        size = (12.0, float(np.clip(12.0 * span[1] / span[0], 2.0, 8.0)) + 1.3)
    else:
        size = (7.0, 7.0)
    fig = new_figure(figsize=size)
    ax = fig.subplots()
    update = _ships(ax, runs, times) if ship else _arms(ax, runs, first, index)
    label = ax.text(0.01, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)

    def draw(k: int):
        label.set_text(f"t = {times[k]:5.1f} s")
        return [*update(k), label]

    return fig, index, draw


def animation(ds: xr.Dataset, frames: int = FRAMES, fps: float = 12.0) -> FuncAnimation:
    """The animation of a run of :func:`elsync.run` (a ship's, or an arm's with its joints
    recorded): ``frames`` instants spread evenly over the run (fewer where the run has fewer
    samples), shown at ``fps``."""
    if fps <= 0:
        raise InputError(f"animation: fps must be positive (got {fps})")
    fig, index, draw = scene(ds, frames)
    return FuncAnimation(fig, draw, frames=index, interval=1000.0 / fps, blit=False)


def _ships(ax, runs: dict[str, xr.Dataset], times: np.ndarray):
    """The chart (north to the right, east down, equal axes) with a hull and a wake per ship."""
    first = next(iter(runs.values()))
    lead = per_dof(first, "leader_position")
    paths = {"leader": lead.values} | {k: per_dof(ds, "follower_position").values for k, ds in runs.items()}
    everything = np.concatenate(list(paths.values()))
    pad = 1.0
    ax.set(xlim=(everything[:, 0].min() - pad, everything[:, 0].max() + pad),
           ylim=(everything[:, 1].max() + pad, everything[:, 1].min() - pad),  # (inverted: east down)
           xlabel="north N [m]", ylabel="east E [m]", aspect="equal")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.plot(lead.sel(dof="x"), lead.sel(dof="y"), color="0.8", lw=0.8, zorder=0)
    wake_steps = max(1, int(round(WAKE / float(times[1] - times[0]))))
    artists = []
    for i, (name, path) in enumerate(paths.items()):
        color = "k" if name == "leader" else f"C{i - 1}"
        (wake,) = ax.plot([], [], color=color, lw=1.2, label=name)
        patch = Polygon(hull(*path[0]), closed=True, fill=True, fc=color, ec=color, alpha=0.35)
        ax.add_patch(patch)
        artists.append((path, wake, patch))
    ax.legend(fontsize=8, loc="upper right", ncol=len(paths))
    ax.set_title(f"paths over 0–{times[-1]:g} s: each ship's hull at scale and its last {WAKE:g} s", fontsize=10)

    def update(k: int):
        out = []
        for path, wake, patch in artists:
            tail = path[max(0, k - wake_steps) : k + 1]
            wake.set_data(tail[:, 0], tail[:, 1])
            patch.set_xy(hull(*path[k]))
            out += [wake, patch]
        return out

    return update


def _arms(ax, runs: dict[str, xr.Dataset], first: xr.Dataset, index: np.ndarray):
    """The leader's and the followers' arms, each in its own base frame, projected on the plane
    of the leader's tool path (the two axes it spans most), over that path."""
    from elsync.analysis.metrics import run_scenario
    from elsync.plants import make_plant

    if "follower_joints" not in first or "leader_joints" not in first:
        raise InputError("animate: the run records no joint angles (leader_joints, follower_joints): an arm's run "
                         "of this elsync draws its arms, a ship's its hulls")  # fmt: skip
    sc = run_scenario(first, "animate")
    leader_arm, follower_arm = make_plant(sc.leader.plant), make_plant(sc.follower.plant)
    shapes = {"leader": (leader_arm, first.leader_joints.values)}
    shapes |= {k: (follower_arm, ds.follower_joints.values) for k, ds in runs.items()}
    points = {k: np.stack([arm.joint_positions(q) for q in joints[:: max(1, len(joints) // 200)]])
              for k, (arm, joints) in shapes.items()}  # fmt: skip
    reach = np.concatenate([p.transpose(0, 2, 1).reshape(-1, 3) for p in points.values()])
    tool = np.stack([leader_arm.joint_positions(q)[:, -1] for q in first.leader_joints.values[:: max(
        1, first.sizes["time"] // 2000)]])  # fmt: skip
    plane = np.sort(np.argsort(np.ptp(tool, axis=0))[-2:])  # the plane of the leader's tool path
    names = np.array(["x", "y", "z"])[plane]
    lo, hi = reach[:, plane].min(axis=0) - 0.1, reach[:, plane].max(axis=0) + 0.1
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), xlabel=f"{names[0]} [m]", ylabel=f"{names[1]} [m]",
           aspect="equal")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.plot(tool[:, plane[0]], tool[:, plane[1]], color="0.6", lw=0.8, ls=":", label="the leader's tool path")
    artists = []
    for i, (name, (arm, joints)) in enumerate(shapes.items()):
        color = "k" if name == "leader" else f"C{i - 1}"
        (links,) = ax.plot([], [], "-o", color=color, lw=2.5, ms=4, label=name)
        (trace,) = ax.plot([], [], color=color, lw=0.8)
        dense = np.union1d(index, np.linspace(0, len(joints) - 1, 400).round().astype(int))
        tips = {int(k): arm.joint_positions(joints[k])[plane, -1] for k in dense}  # the tool, 400 times or more
        artists.append((arm, joints, links, trace, tips))
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"the arms in the {names[0]}–{names[1]} plane (base frames overlaid): links and the tool's trace",
                 fontsize=10)  # fmt: skip

    def update(k: int):
        out = []
        for arm, joints, links, trace, tips in artists:
            p = arm.joint_positions(joints[k])[plane]
            links.set_data(p[0], p[1])
            trace.set_data(*np.array([tip for j, tip in tips.items() if j <= k]).T)  # (the same, replayed)
            out += [links, trace]
        return out

    return update


def write_animation(ds: xr.Dataset, path: str | Path, frames: int = FRAMES, fps: float = 12.0) -> Path:
    """:func:`animation` written to ``path``, frame by frame: a GIF (Pillow) or, where
    matplotlib finds ffmpeg, an MP4; nothing at ``path`` unless it is whole."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InputError(f"--out: {path} must end in .gif or .mp4")
    if suffix == ".mp4" and not writers.is_available("ffmpeg"):
        raise InputError(f"--out: {path}: an MP4 needs ffmpeg, which matplotlib does not find on this machine; "
                         "write a .gif")  # fmt: skip
    if fps <= 0:
        raise InputError(f"--fps must be positive (got {fps})")
    fig, index, draw = scene(ds, frames)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else writers["ffmpeg"](fps=fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{suffix}")
    try:
        with writer.saving(fig, str(tmp), dpi=80):
            for k in index:
                draw(int(k))
                writer.grab_frame()
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
        fig.clear()
    return path
