"""Figures (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

from elsync._files import atomic

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

COLORS = {"x": "tab:blue", "y": "tab:green", "psi": "tab:red"}
LABELS = {"x": "x", "y": "y", "psi": "ψ"}


def leader_figure(ds: xr.Dataset, path: str | Path) -> Path:
    """The leader's path in the plane and its tracking error over time."""
    fig, (ax_path, ax_err) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    ship = "psi" in ds.dof.values
    # a ship's path as a chart (east right, north up); an arm's in the plane of its first two coordinates
    a, b = ("y", "x") if ship else tuple(ds.dof.values[:2])
    ax_path.plot(ds.leader_reference.sel(dof=a), ds.leader_reference.sel(dof=b), "k--", lw=1, label="reference")
    ax_path.plot(ds.leader_position.sel(dof=a), ds.leader_position.sel(dof=b), lw=1.5, label="leader")
    labels = ("east E [m]", "north N [m]") if ship else (f"{a} [m]", f"{b} [m]")
    ax_path.set(xlabel=labels[0], ylabel=labels[1], title="leader path")
    ax_path.legend()
    err = ds.leader_position - ds.leader_reference
    for dof in ds.dof.values:
        ax_err.plot(ds.time, err.sel(dof=dof), color=COLORS.get(dof), label=LABELS.get(dof, dof))
    ax_err.set(xlabel="time [s]", ylabel="tracking error [m], [rad]", title="leader tracking error")
    ax_err.legend()
    return save_figure(fig, path)


def run_figure(ds: xr.Dataset, path: str | Path, title: str = "") -> Path:
    """Coordination errors (position, velocity) and the commanded force of one run."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    e = ds.follower_position - ds.coordination_target
    ev = ds.follower_velocity - ds.coordination_target_velocity
    force = "τ (body) [N], [N m]" if "psi" in ds.dof.values else "τ (joints) [N m]"
    for ax, da, label in ((axes[0], e, "position error [m], [rad]"),
                          (axes[1], ev, "velocity error [m/s], [rad/s]"),
                          (axes[2], ds.tau, force)):  # fmt: skip
        dim = da.dims[-1]  # dof, or an arm's joints for τ
        for dof in da[dim].values:
            color = COLORS.get(dof) if "psi" in ds.dof.values else None  # an arm's: the default cycle
            ax.plot(ds.time, da.sel({dim: dof}), color=color, lw=1, label=LABELS.get(dof, dof))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=3)
    if "joint" in ds.tau.dims:
        axes[2].legend(ncol=6, fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    return save_figure(fig, path)


HULL = ((0.63, 0.0), (0.4, 0.145), (-0.63, 0.145), (-0.63, -0.145), (0.4, -0.145))  # Cybership II: 1.26 × 0.29 m


def _outline(ax, north: float, east: float, psi: float, color) -> None:
    """A ship's hull at (north, east) with heading psi, on a chart turned a quarter (north to
    the right, east down: a ship heading north has its port side up)."""
    c, s = np.cos(psi), np.sin(psi)
    pts = [(north + c * x - s * y, east + s * x + c * y) for x, y in HULL]
    ax.add_patch(plt.Polygon(pts, closed=True, fill=False, ec=color, lw=0.8))


def formation_figure(ds: xr.Dataset, path: str | Path, title: str = "", every: float = 20.0) -> Path:
    """A run of several ships: their paths on a chart (north to the right, east down, equal axes)
    with the hulls every ``every`` seconds, and each follower's position error norm (x, y)."""
    fig, (ax, ax_e) = plt.subplots(2, 1, figsize=(12, 7.5), constrained_layout=True,
                                   gridspec_kw={"height_ratios": [1.2, 1]})  # fmt: skip
    times = ds.time.values
    marks = [int(i) for i in np.searchsorted(times, np.arange(0.0, times[-1] + 1e-9, every))]
    lead = ds.leader_position
    ax.plot(lead.sel(dof="x"), lead.sel(dof="y"), color="k", lw=1.2, label="leader")
    for k in marks:
        _outline(ax, *lead.isel(time=k).values, "k")
    for i, (name, scheme) in enumerate(zip(ds.follower.values, ds.attrs["scheme"].split(","), strict=True)):
        color = f"C{i}"
        pos = ds.follower_position.sel(follower=name)
        ax.plot(pos.sel(dof="x"), pos.sel(dof="y"), color=color, lw=1, label=f"{name} ({scheme})")
        tgt = ds.coordination_target.sel(follower=name)
        ax.plot(tgt.sel(dof="x"), tgt.sel(dof="y"), color=color, lw=0.6, ls=":")
        for k in marks:
            _outline(ax, *pos.isel(time=k).values, color)
        e = (pos - tgt).sel(dof=["x", "y"])
        ax_e.semilogy(ds.time, np.sqrt((e**2).sum("dof")), color=color, lw=1, label=str(name))
    ax.set(xlabel="north N [m]", ylabel="east E [m]", aspect="equal",
           title=f"paths, hulls every {every:g} s (dotted: each follower's station beside the leader)")  # fmt: skip
    ax.invert_yaxis()
    ax.legend(fontsize=8, ncol=len(ds.follower) + 1, loc="upper left")
    ax_e.set(xlabel="time [s]", ylabel="|coordination error| (x, y) [m]", title="coordination error")
    ax_e.grid(alpha=0.3, which="both")
    ax_e.legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """A figure as PNG (and SVG beside it), each file written atomically."""
    path = Path(path)
    try:
        with atomic(path) as tmp:
            fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
        if path.suffix == ".png":
            with atomic(path.with_suffix(".svg")) as tmp:
                fig.savefig(tmp, format="svg")
    finally:
        plt.close(fig)
    return path
