import numpy as np
import pytest

import elsync
from elsync.baselines.numpy_loop import simulate_coordination as numpy_simulate
from elsync.scenario import load_scenario
from elsync.sim.cf import per_dof

pytestmark = pytest.mark.mutation


@pytest.mark.oracle
@pytest.mark.parametrize("scheme", ["kinematic", "dynamic"])
def test_compiled_loop_matches_hand_written_numpy_loop(scheme):
    """The whole closed loop against an independent numpy transcription of the equations."""
    sc = load_scenario("paper/nominal", {"t_end": 10.0})
    ref = numpy_simulate(sc, scheme)
    ds = elsync.run(sc, scheme=scheme)
    for name in ("leader_position", "follower_position", "tau"):
        np.testing.assert_allclose(per_dof(ds, name).values, ref[name], rtol=0, atol=1e-9, err_msg=name)
