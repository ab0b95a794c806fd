"""A run's dataset in CF conventions (https://cfconventions.org): one UDUNITS unit per variable.

A plant's degrees of freedom need not share a unit: a ship's (x, y, ψ) are metres and a radian, a
6-DOF arm's (x, y, z, roll, pitch, yaw) metres and radians, and their forces newtons and newton
metres. A signal over such DOFs is recorded as one variable per unit, each with its own
dimension: the lengths (and their rates and forces) keep the signal's name over ``axis``, the
angles go over ``angle`` under a name that says what they are::

    follower_position (time, axis)      m        follower_orientation (time, angle)         rad
    follower_velocity (time, axis)      m s-1    follower_angular_velocity (time, angle)    rad s-1
    tau               (time, axis)      N        tau_moment               (time, angle)    N m

A signal whose DOFs share a unit (a planar arm's x, z; joint angles) keeps one variable over
``dof``. The ``dof`` coordinate always lists every DOF in the plant's order, and each part names
the signal it belongs to in its ``dof_signal`` attribute, so that :func:`per_dof` puts a signal
back together over ``dof``: the form the metrics and the figures compute with.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

from elsync.errors import InputError

if TYPE_CHECKING:
    import xarray as xr

# the plants' unit spellings in UDUNITS (CF's unit syntax: a space multiplies, an exponent follows)
UDUNITS = {"m/s": "m s-1", "rad/s": "rad s-1", "m/s^2": "m s-2", "rad/s^2": "rad s-2", "N m": "N m",
           "m s": "m s", "rad s": "rad s", "": "1"}  # fmt: skip
ANGULAR = {"rad": "orientation", "rad s-1": "angular_velocity", "rad s-2": "angular_acceleration",
           "N m": "moment", "rad s": "angular"}  # fmt: skip
LINEAR = {"m", "m s-1", "m s-2", "N", "m s"}

COORDINATES = {
    # elapsed simulated time: CF's standard_name time would ask for "s since <a date>", which
    # xarray decodes into datetimes; a run has no date
    "time": {"long_name": "time", "units": "s", "comment": "simulated time from the start of the run (no date)"},
    "dof": {"long_name": "degree of freedom (every one, in the plant's order)"},
    "axis": {"long_name": "translational degree of freedom"},
    "angle": {"long_name": "rotational degree of freedom"},
    "joint": {"long_name": "joint"},
    "pose": {"long_name": "pose component (every one, in order: the position, then the unit quaternion)"},
    "quaternion": {"long_name": "unit quaternion component, scalar first (w, x, y, z)"},
    "follower": {"long_name": "follower"},
}


# CF standard names where one exists: a ship's heading (the angle part of its true or measured
# position) is the platform's yaw; the other signals (errors, estimates, forces) have none
PLATFORM_POSITIONS = {"leader_position", "follower_position", "leader_position_measured", "follower_position_measured"}


def standard_name(signal: str, dofs: list[str]) -> str | None:
    """The CF standard name of the part of ``signal`` over ``dofs``, if it has one."""
    return "platform_yaw" if signal in PLATFORM_POSITIONS and dofs == ["psi"] else None


def udunits(unit: str) -> str:
    """A plant's unit (``"m/s"``) in UDUNITS form (``"m s-1"``)."""
    return UDUNITS.get(unit, unit)


def state_units(kind: str | None, position_units: tuple[str, ...]) -> tuple[str, ...] | str:
    """The units of a scheme state of ``kind`` (:attr:`Scheme.state_kinds`) for a plant whose
    positions are in ``position_units``; ``""`` (none) for a state of no declared kind."""
    from elsync.observers.common import STATE_KINDS

    if kind is None:
        return ""
    return tuple(udunits(u) + STATE_KINDS[kind] for u in position_units)


@dataclass(frozen=True)
class Part:
    """One variable of a signal: ``name`` over dimension ``dim``, holding the signal's DOFs at
    ``index`` (positions in the plant's DOF order), all in ``units``."""

    name: str
    dim: str
    index: tuple[int, ...]
    units: str


def parts(name: str, units: tuple[str, ...], pose: bool = False) -> list[Part]:
    """How the signal ``name`` over DOFs with ``units`` is recorded: one :class:`Part` per unit.
    ``pose``: ``name`` is a pose of position and quaternion (its components, not DOFs): the
    quaternion goes over ``quaternion`` under the orientation's name (``follower_orientation``)."""
    units = tuple(udunits(u) for u in units)
    groups: dict[str, list[int]] = {}
    for i, u in enumerate(units):
        groups.setdefault(u, []).append(i)
    if len(groups) == 1:
        return [Part(name, "pose" if pose else "dof", tuple(range(len(units))), units[0])]
    out, taken = [], set()
    for u, index in groups.items():
        part_name, dim = _part_name(name, u), _part_dim(u)
        if pose and u == "1":
            part_name, dim = _part_name(name, "rad"), "quaternion"
        if part_name in taken or dim in {p.dim for p in out}:  # two units of one kind (m and m s-1): by unit
            part_name, dim = f"{name}_{_word(u)}", f"dof_{_word(u)}"
        taken.add(part_name)
        out.append(Part(part_name, dim, tuple(index), u))
    return out


def _word(unit: str) -> str:
    return re.sub(r"[^0-9a-zA-Z]+", "_", unit).strip("_")


def _part_dim(unit: str) -> str:
    if unit in LINEAR:
        return "axis"
    if unit in ANGULAR:
        return "angle"
    return "dof_" + _word(unit)


def _part_name(name: str, unit: str) -> str:
    if unit in LINEAR:
        return name
    kind = ANGULAR.get(unit)
    if kind is None:
        return f"{name}_{_word(unit)}"
    word = {"orientation": "position", "angular_velocity": "velocity"}.get(kind)
    if word and word in name.split("_"):  # follower_position → follower_orientation
        return re.sub(rf"(?<![a-z]){word}(?![a-z])", kind, name, count=1)
    return f"{name}_{kind}"


def per_dof(ds: xr.Dataset, name: str) -> xr.DataArray:
    """The signal ``name`` of a run over its DOFs (dimension ``dof``, in the plant's order), its
    parts of different units put back together; ``attrs["dof_units"]`` the unit of each DOF.
    A signal recorded whole (one unit, or over joints) is returned as it is. For example::

        ds = elsync.run("paper/nominal", t_end=20.0)
        e = elsync.per_dof(ds, "follower_position") - elsync.per_dof(ds, "coordination_target")
    """
    run = hasattr(ds, "data_vars") and hasattr(ds, "variables")  # (a dataset; xarray not imported for it)
    if not run or not isinstance(name, str):  # (AttributeError, TypeError from inside)
        got = f"a {type(ds).__name__}" if not run else f"the name {name!r}"
        raise InputError(f"per_dof takes a run (a dataset of elsync.run) and a signal's name, got {got}")
    variables = ds.variables  # (their attributes: a dataset's data_vars build a DataArray each)
    pieces = [ds[k] for k in ds.data_vars if variables[k].attrs.get("dof_signal") == name]
    if not pieces and name in ds.data_vars:
        da = ds[name]
        if not any(_is_part_dim(d) for d in da.dims):  # recorded whole
            if "dof" not in da.dims:
                return da
            units = da.attrs.get("units", "")
            per = re.findall(r"\[([^\]]*)\]", units)  # (a result.nc of elsync before 0.2: "[m] [m] [rad]")
            return da.assign_attrs(dof_units=tuple(udunits(u) for u in per) if len(per) == da.sizes["dof"]
                                   else (units,) * da.sizes["dof"])  # fmt: skip
        # a part whose attributes were dropped (ds.drop_attrs(), keep_attrs=False): its siblings by the naming rule
        names = {name, *(_part_name(name, u) for u in ANGULAR)}
        pieces = [ds[n] for n in sorted(names) if n in ds.data_vars and any(_is_part_dim(d) for d in ds[n].dims)]
    if not pieces:
        known = sorted(signal_names(ds))
        raise KeyError(f"no signal {name!r} in this run; it has {', '.join(known)}")
    # a pose of position and quaternion goes back together over its components (dimension pose)
    dim = "pose" if any(_dof_dim(p) == "quaternion" for p in pieces) else "dof"
    joined = _joined(pieces, dim, ds[dim])
    units = {str(d): p.attrs.get("units", "") for p in pieces for d in p[_dof_dim(p)].values}
    long_name = pieces[0].attrs.get("long_name", name).rsplit(", ", 1)[0]  # (less the part's DOFs)
    dof_units = tuple(units[str(d)] for d in joined[dim].values)
    return joined.rename(name).assign_attrs(long_name=long_name, dof_units=dof_units)


def signal_names(ds: xr.Dataset) -> set[str]:
    """The signals a run records (a part by the signal it belongs to)."""
    variables = ds.variables
    return {variables[k].attrs.get("dof_signal", k) for k in ds.data_vars}


def _joined(pieces: list[xr.DataArray], dim: str, order: xr.DataArray) -> xr.DataArray:
    """The parts of a signal as one array over ``dim``, in the order of ``order`` (the dataset's
    ``dof`` or ``pose``): what ``xr.concat`` of the renamed parts and a ``sel`` give, put together
    in numpy where the parts are numpy arrays of one layout (xarray's concat took 3 ms a signal,
    and the study asks for a thousand)."""
    import numpy as np
    import xarray as xr

    part = [_dof_dim(p) for p in pieces]
    layout = [tuple(dim if d == pd else d for d in p.dims) for p, pd in zip(pieces, part, strict=True)]
    if any(p.chunks is not None for p in pieces) or len(set(layout)) > 1:
        joined = xr.concat([p.rename({pd: dim}) for p, pd in zip(pieces, part, strict=True)], dim=dim,
                           coords="minimal", compat="override", combine_attrs="drop")  # fmt: skip
        return joined.sel({dim: [d for d in order.values if d in joined[dim].values]})
    labels = [str(d) for p, pd in zip(pieces, part, strict=True) for d in p[pd].values]
    kept = [i for i, d in enumerate(order.values) if str(d) in labels]  # (the DOFs of the parts, in order)
    axis = layout[0].index(dim)
    joined = np.concatenate([p.values for p in pieces], axis=axis)
    # fancy indexing along the axis, as xarray's sel does: the same memory layout (a reduction
    # over time gives its last bits by it), not np.take's
    at = [labels.index(str(order.values[i])) for i in kept]
    data = joined[tuple(at if i == axis else slice(None) for i in range(joined.ndim))]
    coords = {dim: xr.Variable(dim, order.values[kept])}  # (concat's: without attributes)
    coords |= {k: c.variable for k, c in pieces[0].coords.items() if part[0] not in c.dims}
    return xr.DataArray(data, coords=coords, dims=layout[0])


def _is_part_dim(dim: str) -> bool:
    return dim in ("axis", "angle", "quaternion") or dim.startswith("dof_")


def _dof_dim(da: xr.DataArray) -> str:
    """The dimension of a part's DOFs (the others: time, and a batch's runs or several followers)."""
    return next(d for d in da.dims if _is_part_dim(d))


def component(da: xr.DataArray, name: str) -> xr.DataArray:
    """One component of a per-DOF signal or of a pose (:func:`per_dof`'s ``dof`` or ``pose``)."""
    return da.sel({"pose" if "pose" in da.dims else "dof": name})


def error(ds: xr.Dataset, kind: str = "coordination") -> xr.DataArray:
    """The follower's ``coordination`` error (its pose from the coordination target) or the
    scheme's ``estimation`` error (its leader estimate from that target), over ``dof``: the
    recorded ``coordination_error``/``estimation_error`` where there is one (a pose that holds a
    quaternion), else :func:`pose_error` of the two poses."""
    recorded = f"{kind}_error"
    if recorded in signal_names(ds):
        return per_dof(ds, recorded)
    return pose_error(ds, ERROR_OF[kind], "coordination_target").rename(recorded)


# what each kind of error is of (from the coordination target)
ERROR_OF = {"coordination": "follower_position", "estimation": "leader_position_estimate"}


def pose_error(ds: xr.Dataset, of: str, to: str) -> xr.DataArray:
    """The error of the recorded pose ``of`` from the pose ``to`` over ``dof``
    (``leader_position`` from ``leader_reference``, ...): their difference, or for poses of
    position and quaternion ``[Δp; 2 sgn(η) ε of q_of ⊗ q_to*]`` (:mod:`elsync.plants.rotations`)."""
    a, b = per_dof(ds, of), per_dof(ds, to)
    if "pose" not in a.dims:
        return (a - b).assign_attrs(dof_units=a.attrs.get("dof_units", ()))
    import numpy as np
    import xarray as xr

    from elsync.plants.rotations import error_array

    position = (a - b).sel(pose=["x", "y", "z"]).values
    quaternion = ["qw", "qx", "qy", "qz"]
    values = np.concatenate([position, error_array(a.sel(pose=quaternion).values, b.sel(pose=quaternion).values)],
                            axis=-1)  # fmt: skip
    dims = tuple("dof" if d == "pose" else d for d in a.dims)
    coords = {d: a[d].values for d in a.dims if d != "pose"} | {"dof": ds.dof.values}
    return xr.DataArray(values, coords=coords, dims=dims, attrs={"dof_units": ("m",) * 3 + ("rad",) * 3})


ANGLES = ("roll", "pitch", "yaw")


def orientation_error_angle(ds: xr.Dataset, kind: str = "coordination", degrees: bool = True) -> xr.DataArray | None:
    """The rotation angle between the follower's orientation and its target's (``kind`` as in
    :func:`error`) over time, in degrees (radians with ``degrees=False``), whichever the
    representation: from the quaternion error ``2 sin(θ/2) k``, or from the two roll–pitch–yaw
    triples' rotation matrices; None for a plant with no full orientation (a ship, a planar arm)."""
    import numpy as np

    from elsync.plants import rotations

    dofs = [str(d) for d in ds.dof.values]
    if dofs[3:] == ["rx", "ry", "rz"]:
        theta = rotations.error_angle(error(ds, kind).sel(dof=["rx", "ry", "rz"]).values)
    elif all(a in dofs for a in ANGLES):
        a, b = (per_dof(ds, n).sel(dof=list(ANGLES)).values for n in (ERROR_OF[kind], "coordination_target"))
        theta = rotations.rpy_error_angle(a, b)
    else:
        return None
    import xarray as xr

    unit = "degree" if degrees else "rad"
    return xr.DataArray(np.degrees(theta) if degrees else theta, coords={"time": ds.time}, dims=("time",),
                        name=f"{kind}_orientation_error_angle",
                        attrs={"long_name": f"{kind} orientation error, rotation angle", "units": unit})
