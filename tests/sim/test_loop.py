import casadi as ca
import numpy as np
import pytest

from elsync.errors import InputError, SimulationDiverged
from elsync.sim.loop import CompiledLoop, LoopSpec, Signal, horizon_steps
from elsync.sim.params import Slots

pytestmark = pytest.mark.mutation


def oscillator_spec(name: str = "osc") -> LoopSpec:
    """ẍ = −ω² x with ω a parameter: x(t) = cos(ω t) from x(0) = 1, ẋ(0) = 0."""
    P, W = Slots("p"), Slots("w")
    t, X = ca.SX.sym("t"), ca.SX.sym("X", 2)
    w = P.scalar("omega")
    return LoopSpec(
        name=name, key=name, t=t, X=X, states=[("X", 2)],
        rhs=ca.vertcat(X[1], -(w**2) * X[0]),
        signals=[(Signal("pos", 1, "m", "position", dims=()), X[0])],
        params=P, exo=W, dof_names=("q",),
    )  # fmt: skip


def run_osc(dt: float, t_end: float = 2.0) -> float:
    loop = CompiledLoop(oscillator_spec(), dt, horizon_steps(t_end, dt))
    y = loop.simulate(np.array([1.0, 0.0]), np.array([3.0]), np.zeros((0, loop.steps + 1)))
    return abs(y[0, -1] - np.cos(3.0 * t_end))


def test_rk4_converges_at_fourth_order():
    errors = [run_osc(dt) for dt in (0.02, 0.01, 0.005)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.2), orders


def test_divergence_reports_time_signal_and_keeps_partial_result():
    P, W = Slots("p"), Slots("w")
    t, X = ca.SX.sym("t"), ca.SX.sym("X", 1)
    spec = LoopSpec(
        name="blowup", key="blowup", t=t, X=X, states=[("X", 1)], rhs=X**2,
        signals=[(Signal("x", 1, "", "state", dims=()), X)], params=P, exo=W, dof_names=("q",),
    )  # fmt: skip
    loop = CompiledLoop(spec, 0.01, 200)  # x = 1/(1 − t) blows up at t = 1
    y = loop.simulate(np.array([1.0]), np.zeros(0), np.zeros((0, 201)))
    with pytest.raises(SimulationDiverged, match="signal 'x'") as info:
        loop.dataset(y, {})
    assert 0.9 < info.value.time < 1.1
    partial = info.value.partial
    assert partial.sizes["time"] > 90 and np.all(np.isfinite(partial.x.values))


@pytest.mark.parametrize(
    ("t_end", "dt", "message"),
    [(10.0, 0.0, "dt must be a positive"), (10.0, -0.1, "dt must be a positive"),
     (10.005, 0.01, "not a whole number of steps"), (float("nan"), 0.01, "t_end must be")],
)  # fmt: skip
def test_bad_horizon_refused(t_end, dt, message):
    with pytest.raises(InputError, match=message):
        horizon_steps(t_end, dt)


def test_slots_pack_by_name_and_report_missing():
    P = Slots("parameters")
    P.vector("a", 2)
    P.gain("K", 2, diagonal=False)
    P.gain("L", 2, diagonal=True)
    K = np.array([[1.0, 2.0], [3.0, 4.0]])
    v = P.pack({"a": [5, 6], "K": K, "L": np.diag([7.0, 8.0])})
    np.testing.assert_array_equal(v, [5, 6, 1, 3, 2, 4, 7, 8])
    with pytest.raises(InputError, match="no value for L"):
        P.pack({"a": [5, 6], "K": K})


def test_save_writes_what_to_netcdf_writes_without_importing_dask_distributed(tmp_path):
    """``elsync.sim.run.save`` goes through xarray's netCDF4 store (``to_netcdf`` imports
    dask.distributed to choose a lock): the same dataset read back, in a process where nothing
    imported distributed."""
    import subprocess
    import sys

    code = f"""
import sys, xarray as xr
from elsync.sim.run import run, save
ds = run("paper/nominal", t_end=2.0, steady_window=[1.0, 2.0])
save(ds, {str(tmp_path / "a.nc")!r})
assert "distributed" not in sys.modules, "save imported dask.distributed"
ds.to_netcdf({str(tmp_path / "b.nc")!r}, engine="netcdf4")
a = xr.load_dataset({str(tmp_path / "a.nc")!r}, engine="netcdf4")
b = xr.load_dataset({str(tmp_path / "b.nc")!r}, engine="netcdf4")
assert a.identical(b) and a.identical(ds), "the files differ"
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def test_save_writes_a_dataset_of_dask_arrays_computed(tmp_path):
    import dask.array as da
    import xarray as xr

    from elsync.sim.run import save

    ds = xr.Dataset({"a": ("x", da.arange(6.0, chunks=3))}, attrs={"note": "chunked"})
    back = xr.load_dataset(save(ds, tmp_path / "d.nc"), engine="netcdf4")
    assert back.identical(ds.compute())
