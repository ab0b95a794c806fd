"""A run's dataset follows CF conventions: one UDUNITS unit per variable (checked by UDUNITS-2
itself, through cf-units), a long_name on each, signals over DOFs of different units split by
unit and put back together exactly by ``per_dof``, and xarray's own plots labelled from them."""

from __future__ import annotations

import cf_units
import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure

import elsync
from elsync.errors import InputError
from elsync.schemes import register
from elsync.sim.cf import Part, parts, per_dof

shared = "module"
SHIP = {"t_end": 20.0}
ARM = {"t_end": 10.0, "steady_window": [6.0, 10.0]}


@pytest.fixture(scope=shared)
def ship(tmp_path_factory):
    ds = elsync.run("paper/force", scheme="kinematic", **SHIP)  # a disturbance signal recorded too
    path = elsync.save(ds, tmp_path_factory.mktemp("cf") / "result.nc")
    return ds, xr.load_dataset(path, engine="netcdf4")


@pytest.fixture(scope=shared)
def arm():
    return elsync.run("robot/puma-nominal", scheme="dynamic", **ARM)


def test_the_split_names_each_part_by_what_it_holds():
    ship = ("m", "m", "rad")
    assert parts("follower_position", ship) == [Part("follower_position", "axis", (0, 1), "m"),
                                                Part("follower_orientation", "angle", (2,), "rad")]  # fmt: skip
    assert [p.name for p in parts("leader_velocity_estimate", ("m/s", "m/s", "rad/s"))] == [
        "leader_velocity_estimate", "leader_angular_velocity_estimate"]  # fmt: skip
    assert parts("tau", ("N", "N", "N m"))[1] == Part("tau_moment", "angle", (2,), "N m")
    assert parts("coordination_target", ship)[1].name == "coordination_target_orientation"
    assert parts("z", ("m s", "m s", "rad s"))[1].name == "z_angular"
    arm = ("m",) * 3 + ("rad",) * 3
    assert parts("xv", arm)[1] == Part("xv_orientation", "angle", (3, 4, 5), "rad")
    assert parts("follower_position", ("m", "m")) == [Part("follower_position", "dof", (0, 1), "m")]
    interleaved = parts("follower_position", ("m", "rad", "m"))  # a plant of its own DOF order
    assert [p.index for p in interleaved] == [(0, 2), (1,)]
    two_lengths = parts("p", ("m", "m s-1", "rad"))  # two units of one kind: the second named by its unit
    assert [(p.name, p.dim) for p in two_lengths] == [("p", "axis"), ("p_m_s_1", "dof_m_s_1"),
                                                       ("p_orientation", "angle")]  # fmt: skip


def test_every_variable_has_a_long_name_and_one_udunits_unit(ship, arm):
    ds, _ = ship
    unitless = {"manipulability", "dls_lambda2"}  # |det J| and λ² of a mixed-unit mobility: no one unit
    for run in (ds, arm):
        for name, var in run.data_vars.items():
            assert var.attrs.get("long_name"), name
            assert ("units" in var.attrs) == (name not in unitless), name
            if name not in unitless:
                unit = cf_units.Unit(var.attrs["units"])  # UDUNITS-2 parses it, or this raises
                assert not unit.is_unknown() and "[" not in var.attrs["units"], name
        assert run.attrs["Conventions"].startswith("CF-")
        assert run.time.attrs["units"] == "s" and "standard_name" not in run.time.attrs  # (no date: not CF's time)
        assert all(run[c].attrs.get("long_name") for c in run.coords), list(run.coords)
    # the units a reader converts with: a ship's velocity is in m/s, its integral state in m s
    assert cf_units.Unit(ds.follower_velocity.attrs["units"]) == cf_units.Unit("m/s")
    assert ds.follower_angular_velocity.attrs["units"] == "rad s-1"
    assert (ds.z.attrs["units"], ds.z_angular.attrs["units"]) == ("m s", "rad s")
    assert (ds.tau.attrs["units"], ds.tau_moment.attrs["units"]) == ("N", "N m")
    assert (ds.force.attrs["units"], ds.force_moment.attrs["units"]) == ("N", "N m")
    assert (arm.s_hat.attrs["units"], arm.s_hat_angular_velocity.attrs["units"]) == ("m s-1", "rad s-1")
    assert arm.tau.dims == ("time", "joint") and arm.tau.attrs["units"] == "N m"
    assert "units" not in arm.manipulability.attrs  # (a ratio of no declared unit: none, as CF allows)
    # a ship's heading is CF's platform_yaw (a standard name of canonical unit degree: rad converts)
    assert ds.follower_orientation.attrs["standard_name"] == "platform_yaw"
    assert cf_units.Unit(ds.follower_orientation.attrs["units"]).is_convertible(cf_units.Unit("degree"))
    assert "standard_name" not in ds.coordination_target_orientation.attrs and "standard_name" not in arm.e_hat.attrs


def test_a_signal_over_mixed_units_is_split_and_put_back_exactly(ship, arm):
    ds, on_disk = ship
    assert ds.follower_position.dims == ("time", "axis") and list(ds.axis.values) == ["x", "y"]
    assert ds.follower_orientation.dims == ("time", "angle") and list(ds.angle.values) == ["psi"]
    assert not [k for k, v in ds.data_vars.items() if "dof" in v.dims]  # every ship signal has a length and an angle
    for run in (ds, on_disk):
        whole = per_dof(run, "follower_position")
        assert whole.dims == ("time", "dof") and list(whole.dof.values) == ["x", "y", "psi"]
        assert whole.attrs["dof_units"] == ("m", "m", "rad")
        np.testing.assert_array_equal(whole.sel(dof=["x", "y"]).values, run.follower_position.values)
        np.testing.assert_array_equal(whole.sel(dof="psi").values, run.follower_orientation.sel(angle="psi").values)
    whole = per_dof(arm, "coordination_target")
    assert list(whole.dof.values) == ["x", "y", "z", "roll", "pitch", "yaw"]
    np.testing.assert_array_equal(whole.values[:, 3:], arm.coordination_target_orientation.values)
    assert per_dof(arm, "tau") is not None and per_dof(arm, "tau").dims == ("time", "joint")
    with pytest.raises(KeyError, match="no signal 'follower_heading'.*follower_position"):
        per_dof(ds, "follower_heading")
    # the parts found by their names where their attributes were dropped (ds.drop_attrs(), keep_attrs=False)
    bare = per_dof(ds.drop_attrs(), "follower_position")
    np.testing.assert_array_equal(bare.values, per_dof(ds, "follower_position").values)
    # a result.nc of an earlier elsync: one variable over dof, its units "[m] [m] [rad]"
    values = per_dof(ds, "follower_position").values
    old = xr.Dataset({"follower_position": (("time", "dof"), values, {"units": "[m] [m] [rad]"})},
                     coords={"dof": ["x", "y", "psi"]})  # fmt: skip
    assert per_dof(old, "follower_position").attrs["dof_units"] == ("m", "m", "rad")


def test_xarray_s_own_plots_are_labelled_with_the_name_and_unit(ship):
    ds, on_disk = ship
    fig = Figure()
    ax = fig.subplots()
    on_disk.follower_position.plot.line(x="time", ax=ax)
    assert " ".join(ax.get_ylabel().split()) == "follower position (true), x y [m]"  # (xarray wraps it)
    ax.clear()
    on_disk.follower_orientation.sel(angle="psi").plot(ax=ax)
    assert " ".join(ax.get_ylabel().split()) == "follower position (true), psi [rad]"
    assert ax.get_xlabel() == "time [s]"
    assert per_dof(on_disk, "follower_position").attrs["long_name"] == "follower position (true)"


def test_the_errors_figure_draws_angles_on_their_own_axis_in_degrees_if_asked(ship):
    ds, _ = ship
    fig = elsync.plot.errors(ds, degrees=True)
    top = fig.axes[0]
    twin = next(a for a in fig.axes[1:] if a.bbox.bounds == top.bbox.bounds)
    assert top.get_ylabel() == "position error, x, y [m]" and twin.get_ylabel() == "ψ (dashed) [°]"
    psi = (per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")).sel(dof="psi").values
    np.testing.assert_allclose(twin.get_lines()[0].get_ydata(), np.degrees(psi), rtol=1e-15)
    radians = elsync.plot.errors(ds)
    assert [a.get_ylabel() for a in radians.axes if "dashed" in a.get_ylabel()][1:3] == ["ψ (dashed) [rad]",
                                                                                          "ψ (dashed) [rad/s]"]


def test_a_scheme_s_state_kinds_are_checked_when_it_is_registered():
    from elsync.observers import KinematicObserver

    class Odd(KinematicObserver):
        name = "odd_kinds"
        state_kinds = {"xv": "position", "z": "jerk"}

    with pytest.raises(InputError, match=r"state_kinds must be one of 'position', .*'jerk'"):
        register(Odd())

    class Stray(KinematicObserver):
        name = "stray_kinds"
        state_kinds = {"q": "position"}

    with pytest.raises(InputError, match=r"state_kinds names states it does not declare: \['q'\]"):
        register(Stray())


def test_a_run_s_dataset_does_not_import_dask_array_and_xarray_still_knows_dask_arrays():
    """``elsync._xarray.defer_dask``: building a run's dataset leaves dask unimported (xarray
    imported dask.array for its type check, and dask to ask whether a numpy array is a dask
    collection: most of a first dataset's time); once dask.array is imported, xarray tells a
    dask array, wraps it lazily and chunks it as before."""
    import subprocess
    import sys

    code = """
import sys
import elsync
ds = elsync.run("paper/nominal", t_end=1.0, steady_window=[0.5, 1.0])
assert "dask" not in sys.modules, "the dataset imported dask"
import dask.array as da
from xarray.namedarray.utils import is_duck_dask_array
assert is_duck_dask_array(da.ones(3)) and not is_duck_dask_array(ds.follower_position.values)
import xarray as xr
from xarray.namedarray.pycompat import array_type, mod_version
lazy = xr.Dataset({"a": ("x", da.ones(6, chunks=3))})
assert isinstance(lazy.a.data, da.Array) and lazy.a.chunks == ((3, 3),), "xarray lost the dask array"
assert array_type("dask") == (da.Array,) and str(mod_version("dask")) == __import__("dask").__version__
chunked = ds.chunk({"time": 50})
assert isinstance(chunked.follower_position.data, da.Array)
assert chunked.follower_position.compute().identical(ds.follower_position)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def _concat(ds: xr.Dataset, name: str) -> xr.DataArray:
    """per_dof's oracle: xarray's own concat of the renamed parts, then the dataset's DOF order."""
    pieces = [ds[k] for k, v in ds.data_vars.items() if v.attrs.get("dof_signal") == name]
    dim = "pose" if any("quaternion" in p.dims for p in pieces) else "dof"
    part = [next(d for d in p.dims if d in ("axis", "angle", "quaternion") or d.startswith("dof_")) for p in pieces]
    joined = xr.concat([p.rename({d: dim}) for p, d in zip(pieces, part, strict=True)], dim=dim, coords="minimal",
                       compat="override", combine_attrs="drop")  # fmt: skip
    return joined.sel({dim: [d for d in ds[dim].values if d in joined[dim].values]})


def test_per_dof_puts_every_split_signal_together_as_xarray_s_concat_does(ship, arm):
    """``per_dof``'s numpy path against ``xr.concat`` (dims, coordinates, order, values): a
    ship's signals, a 6-DOF arm's, a pose with a quaternion, a follower of several (a scalar
    coordinate kept), a run's DOFs in an order of their own, and a chunked (dask) dataset."""
    ds, on_disk = ship
    turn = elsync.run("robot/puma-wrist-turn", scheme="kinematic", t_end=0.2, steady_window=[0.1, 0.2])
    two = elsync.run("paper/unrep-two-sided", t_end=2.0, steady_window=[1.0, 2.0])
    shuffled = ds.assign_coords(dof=["psi", "x", "y"])  # (the parts' own labels say which is which)
    runs = {"ship": ds, "on disk": on_disk, "arm": arm, "quaternion": turn, "one of two": two.isel(follower=1),
            "two": two, "shuffled": shuffled, "chunked": ds.chunk({"time": 500})}  # fmt: skip
    checked = 0
    for label, run in runs.items():
        split = {v.attrs["dof_signal"] for v in run.data_vars.values() if "dof_signal" in v.attrs}
        assert split, label
        for name in sorted(split):
            got, want = per_dof(run, name), _concat(run, name)
            # (the signal's own attributes are per_dof's; its coordinates' are compared)
            xr.testing.assert_identical(got.drop_attrs(deep=False), want.rename(name).drop_attrs(deep=False))
            assert got.dims == want.dims and list(got.coords) == list(want.coords), (label, name)
            if got.chunks is None:  # the memory layout too: a reduction over time gives its last bits by it
                assert got.values.strides == want.values.strides, (label, name)
            np.testing.assert_array_equal(got.mean("time").values, want.mean("time").values)
            checked += 1
    assert list(per_dof(shuffled, "follower_position").dof.values) == ["psi", "x", "y"]
    np.testing.assert_array_equal(per_dof(shuffled, "follower_position").values[:, 0], ds.follower_orientation[:, 0])
    assert "pose" in per_dof(turn, "follower_position").dims
    assert "follower" in per_dof(two.isel(follower=1), "tau").coords
    assert checked > 60
