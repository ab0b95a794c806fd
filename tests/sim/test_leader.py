import numpy as np
import pytest

import elsync
from elsync.baselines.numpy_loop import simulate_leader as numpy_simulate
from elsync.sim.cf import per_dof
from tests.conftest import shared

pytestmark = pytest.mark.mutation


@pytest.fixture(scope=shared)
def leader_run():
    return elsync.run_leader("paper/nominal", t_end=20.0)


@pytest.mark.oracle
def test_compiled_leader_matches_independent_numpy_loop(leader_run):
    xs, nus = numpy_simulate(t_end=20.0, dt=0.01)
    np.testing.assert_allclose(per_dof(leader_run, "leader_position").values, xs, rtol=0, atol=1e-10)


def test_leader_tracks_its_reference(leader_run):
    # started on the reference with an exact model: computed torque keeps the error at round-off
    err = np.abs(per_dof(leader_run, "leader_position") - per_dof(leader_run, "leader_reference")).max()
    assert err < 1e-9
    psi = per_dof(leader_run, "leader_position").sel(dof="psi").values
    vel = per_dof(leader_run, "leader_velocity").values
    np.testing.assert_allclose(np.tan(psi), vel[:, 1] / vel[:, 0], rtol=1e-6)  # tangent heading


def test_leader_converges_from_off_reference_start():
    ds = elsync.run_leader("paper/nominal", t_end=20.0, **{"leader.x0": [0.5, -0.5, 0.3]})
    err = np.abs(per_dof(ds, "leader_position") - per_dof(ds, "leader_reference"))
    assert float(err.isel(time=0).max()) == pytest.approx(0.5)
    assert float(err.sel(time=slice(15, 20)).max()) < 1e-3  # ë + 2ė + e = 0: e ~ t e^{-t}
