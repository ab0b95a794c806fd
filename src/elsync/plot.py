"""Figures of a run, as matplotlib figures (the ones ``elsync run`` writes and the report shows).

    import elsync
    k = elsync.run("paper/nominal", scheme="kinematic")
    d = elsync.run("paper/nominal", scheme="dynamic")
    elsync.plot.trajectory({"kinematic": k, "dynamic": d}, t_end=30).savefig("paths.png")
    elsync.plot.forces(k, limits=[2, 1.5, 1.5])       # Section 4.5's limits shaded
    elsync.plot.errors(k, degrees=True)              # headings in degrees
    elsync.plot.animation(k).save("nominal.gif", writer="pillow")   # the ships moving (a FuncAnimation)

Each takes a dataset of :func:`elsync.run` (or, for ``trajectory`` and ``forces``, several runs
of the same leader as ``{label: dataset}``; there a dataset of several followers draws each) and
returns a :class:`matplotlib.figure.Figure` of its own, made without pyplot: no display needed,
the user's backend and pyplot's figures left alone; save it, or show it as a notebook cell's
value. Bad input (not a run, a run of one sample, limits of the wrong length) is refused with
an :class:`~elsync.errors.InputError` naming what was expected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import xarray as xr
from matplotlib.figure import Figure

from elsync._arrays import is_finite_real, is_whole
from elsync.errors import InputError
from elsync.report.animate import animation as _animation
from elsync.report.figures import errors_figure, forces_figure, steady_window, trajectory_figure

Runs = xr.Dataset | Mapping[str, xr.Dataset]


def errors(ds: xr.Dataset, title: str = "", degrees: bool = False) -> Figure:
    """The coordination errors (position, velocity: follower minus its target) and the force
    over time, per DOF, of one follower (``ds.sel(follower=NAME)`` of a run of several): the
    lengths on the left axis, the angles dashed on a right axis of their own, in degrees with
    ``degrees=True``; below the position errors, the same over the run's steady window on a
    scale of their own (where the window is a part of the run)."""
    return errors_figure(ds, title, degrees, steady_window(ds) if isinstance(ds, xr.Dataset) else None)


def trajectory(runs: Runs, every: float = 10.0, t_end: float | None = None, title: str = "") -> Figure:
    """The paths: the leader and the follower(s) on equal axes, a ship's hull at scale every
    ``every`` seconds (a chart turned a quarter: north to the right, east down), a dot at each
    start, a follower's station beside the leader a pale band where it keeps a separation; an arm's in
    the plane of its first two coordinates; up to ``t_end`` seconds."""
    _positive("trajectory", t_end=t_end, every=every)
    return trajectory_figure(runs, every, t_end, title)


def forces(runs: Runs, limits: Sequence[float] | None = None, t_end: float | None = None, title: str = "") -> Figure:
    """The follower's force per DOF (a ship's, body frame) or joint (an arm's): what the
    actuators gave, and the command before saturation; ``±limits`` shaded (default: the run's
    own actuator limits, if its scenario has them), the scale logarithmic beyond them where a
    command exceeds them five times over."""
    _positive("forces", t_end=t_end)
    return forces_figure(runs, limits, t_end, title)


def animation(ds: xr.Dataset, frames: int = 120, fps: float = 12.0):
    """The run as a :class:`matplotlib.animation.FuncAnimation` of ``frames`` instants at
    ``fps``: a ship's hull at scale moving on the chart with its last 15 s of path, or the arms
    (leader and follower, each in its own base frame) moving over the leader's tool path
    (``elsync animate`` writes it as a GIF)."""
    if not is_whole(frames) or frames < 2:
        raise InputError(f"animation: frames must be a whole number of instants, 2 or more (got {frames!r})")
    _positive("animation", fps=fps)
    return _animation(ds, int(frames), float(fps))


def _positive(what: str, **values) -> None:
    """Each of ``values`` (None: not given) a positive number, else a sentence naming it."""
    for name, value in values.items():
        if value is not None and (not is_finite_real(value) or value <= 0):  # (numpy's numbers too)
            raise InputError(f"{what}: {name} must be a positive number (got {value!r})")


__all__ = ["animation", "errors", "forces", "trajectory"]
