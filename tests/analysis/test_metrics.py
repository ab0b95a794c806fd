"""The metrics against hand-made signals whose extremum sits on each edge of the steady window,
just outside it, and on the DOF that is not a length."""

from __future__ import annotations

import numpy as np
import pytest

from elsync.analysis.metrics import metrics_from_arrays, settling, settling_time
from elsync.scenario import load_scenario

pytestmark = pytest.mark.mutation

T = np.arange(0.0, 10.0 + 1e-9, 0.5)  # 21 samples; window [4, 8] holds 9 of them


def _metrics(**signals: np.ndarray) -> dict:
    sc = load_scenario("paper/nominal", {"t_end": 10.0, "steady_window": [4.0, 8.0]})
    zero = np.zeros((T.size, 3))
    v = {k: signals.get(k, zero) for k in ("follower_position", "coordination_target", "follower_velocity",
                                            "coordination_target_velocity", "leader_position_estimate",
                                            "leader_velocity_estimate", "tau")}  # fmt: skip
    v["tau_command"] = signals.get("tau_command", v["tau"])
    return metrics_from_arrays(v, T, ["x", "y", "psi"], ("m", "m", "rad"), sc, "kinematic", 3)


def _spikes(values: dict[float, tuple[float, float, float]]) -> np.ndarray:
    a = np.zeros((T.size, 3))
    for t, row in values.items():
        a[np.isclose(T, t)] = row
    return a


@pytest.mark.parametrize("edge", [4.0, 8.0])
def test_bounds_include_both_edges_of_the_window_and_nothing_beyond(edge):
    """The error peaks on one edge of the window; larger values lie one sample outside it on
    either side (they must not count)."""
    e = _spikes({3.5: (100, 100, 100), edge: (0.3, -0.2, 0.1), 8.5: (-50, 50, 50)})
    target = np.full((T.size, 3), 7.0)  # errors are taken against the target, whatever it is
    target_dot = np.full((T.size, 3), -0.4)
    m = _metrics(follower_position=target + e, coordination_target=target, coordination_target_velocity=target_dot,
                 follower_velocity=target_dot - 2 * e, leader_position_estimate=target + 3 * e,
                 leader_velocity_estimate=target_dot + 4 * e, tau=5 * e)  # fmt: skip
    assert m["coordination_error_bound"] == pytest.approx([0.3, 0.2, 0.1])
    assert m["coordination_velocity_error_bound"] == pytest.approx([0.6, 0.4, 0.2])
    assert m["estimation_position_bound"] == pytest.approx([0.9, 0.6, 0.3])
    assert m["estimation_velocity_bound"] == pytest.approx([1.2, 0.8, 0.4])
    # rms over the 9 window samples, one of them non-zero
    assert m["coordination_error_rms"] == pytest.approx(np.array([0.3, 0.2, 0.1]) / 3)
    # the force over the whole run, outside the window included
    assert m["tau_peak"] == pytest.approx([500, 500, 500])
    assert m["tau_rms"] == pytest.approx(np.sqrt((np.array([500, 500, 500]) ** 2 + np.array([250, 250, 250]) ** 2
                                                  + np.array([1.5, 1.0, 0.5]) ** 2) / T.size))  # fmt: skip
    # the region: Euclidean norm of the lengths (x, y) only, not the heading
    assert m["coordination_error_region"] == pytest.approx(np.hypot(0.3, 0.2))
    assert m["steady_window"] == [4.0, 8.0] and m["seed"] == 3 and m["dof"] == ["x", "y", "psi"]
    assert m["scenario"] == "paper/nominal" and m["scheme"] == "kinematic"
    assert m["gains"]["L1"] == load_scenario("paper/nominal").gains("kinematic")["L1"].tolist()


def test_region_ignores_angles_and_takes_the_worst_instant():
    e = _spikes({5.0: (0.3, 0.0, 9.0), 6.0: (0.0, 0.4, 0.0), 7.0: (0.25, 0.25, 0.0)})
    m = _metrics(follower_position=e)
    assert m["coordination_error_region"] == pytest.approx(0.4)
    assert m["coordination_error_bound"] == pytest.approx([0.3, 0.4, 9.0])


def test_the_region_s_instant_and_the_window_s_second_half():
    """An error falling into the window: its region is reached at the window's first instant
    (4 s), and the second half's (6–8 s, both edges in) is what it falls to."""
    e = _spikes({3.5: (5.0, 0, 0), 4.0: (1.0, 0.0, 0.0), 5.5: (0.0, 0.5, 0.0), 6.0: (0.0, 0.3, 2.0),
                 8.0: (0.2, 0.0, 0.0)})  # fmt: skip
    m = _metrics(follower_position=e)
    assert m["coordination_error_region"] == 1.0 and m["coordination_error_region_time"] == 4.0
    assert m["coordination_error_region_late"] == pytest.approx(0.3)  # (5.5 s is before the half, ψ no length)
    m = _metrics(follower_position=_spikes({7.0: (0.3, 0.4, 0.0), 8.0: (0.0, 0.2, 0.0)}))
    assert m["coordination_error_region_time"] == 7.0 and m["coordination_error_region_late"] == pytest.approx(0.5)


def test_settling_time_is_when_the_error_stays_within_twice_its_steady_maximum():
    """‖e‖ decays from 1 and reaches its steady level 0.1 by t = 4: twice that, 0.2, is last
    exceeded at t = 3, so it settles at 3.5 (the next sample)."""
    norm = np.where(T < 4, 1.0 - 0.25 * T, 0.1)  # 1, 0.875, …, 0.25 at t = 3, 0.125 at 3.5
    m = _metrics(follower_position=np.c_[-0.8 * norm, 0.6 * norm, 0 * T])  # a norm, whatever the signs
    assert m["settling_time"] == pytest.approx(3.5)


def test_settling_time_edges():
    t = np.arange(5.0)
    assert settling_time(t, np.array([3.0, 2.0, 1.0, 0.5, 0.5]), 1.0) == 2.0  # at the level counts as in
    assert settling_time(t, np.array([3.0, 2.0, 1.5, 0.5, 0.5]), 1.0) == 3.0
    assert np.isnan(settling_time(t, np.full(5, 0.5), 1.0))  # never above: no transient to time
    assert settling(t, np.full(5, 0.5), 1.0)[1] == "no transient"
    assert settling(t, np.array([0.5, 0.5, 0.5, 0.5, 2.0]), 1.0)[1] == "above at the end"
    assert settling(t, np.array([2.0, 0.5, 0.5, 0.5, 0.5]), 1.0) == (1.0, "settled")
    assert np.isnan(settling_time(t, np.array([0.5, 0.5, 0.5, 0.5, 2.0]), 1.0))  # above at the end: never
    assert settling_time(t, np.array([2.0, 0.5, 0.5, 0.5, 0.5]), 1.0) == 1.0


def test_metrics_of_a_run_name_its_dofs():
    import elsync
    from elsync.analysis.metrics import coordination_metrics

    sc = load_scenario("paper/nominal", {"t_end": 2.0})
    m = coordination_metrics(elsync.run(sc, scheme="dynamic"), sc, "dynamic", 0)
    assert m["dof"] == ["x", "y", "psi"] and len(m["tau_peak"]) == 3


def test_lengths_and_angles_settle_apart():
    """The position error (x, y) settles at 2 s, the heading's (2 rad until 3 s) at 3.5 s:
    settling_time is the position's alone (a norm mixing metres and radians would settle at
    3.5 s), orientation_settling_time and orientation_error_region the heading's."""
    norm = np.where(T < 2, 1.0, 0.1)
    psi = np.where(T < 3.5, 2.0, 0.05)
    m = _metrics(follower_position=np.c_[-0.8 * norm, 0.6 * norm, psi])
    assert m["settling_time"] == pytest.approx(2.0)
    assert m["orientation_settling_time"] == pytest.approx(3.5)
    assert m["orientation_error_region"] == pytest.approx(0.05)
    assert m["coordination_error_region"] == pytest.approx(0.1)
    assert m["dof_units"] == ["m", "m", "rad"] and m["force_dof"] == ["x", "y", "psi"]


def test_saturation_is_what_was_clipped():
    """tau_command_peak is the command's, tau_peak the applied force's; saturated_fraction the
    share of samples with some component clipped."""
    cmd = _spikes({1.0: (5.0, 0.0, 0.0), 1.5: (0.0, -4.0, 0.0), 2.0: (0.5, 0.0, 0.0)})
    tau = np.clip(cmd, -1.0, 1.0)
    m = _metrics(tau=tau, tau_command=cmd)
    assert m["tau_command_peak"] == pytest.approx([5.0, 4.0, 0.0]) and m["tau_peak"] == pytest.approx([1, 1, 0])
    assert m["saturated_fraction"] == pytest.approx(2 / T.size)


def test_a_planar_arm_has_no_orientation_metrics_and_names_its_joints():
    from elsync.analysis.metrics import run_metrics

    m = run_metrics("robot/planar-nominal", "kinematic", t_end=1.0, steady_window=[0.5, 1.0])
    assert np.isnan(m["orientation_settling_time"]) and np.isnan(m["orientation_error_region"])
    assert m["force_dof"] == ["joint1", "joint2"] and m["force_units"] == ["N m", "N m"]
    assert m["dof_units"] == ["m", "m"]


def test_an_error_that_never_leaves_its_steady_band_is_not_settled():
    """An error whose steady-window maximum is more than half its largest (paper/current's
    dynamic follower: 1.03 m at 20 s against 1.80 m at the start) has no transient to time: NaN,
    status "no transient", never 0."""
    norm = np.where(T < 4, 1.0, 0.6)  # steady max 0.6: twice that, 1.2, is never exceeded
    m = _metrics(follower_position=np.c_[norm, 0 * T, 0 * T])
    assert np.isnan(m["settling_time"]) and m["settling_status"] == "no transient"
    assert m["orientation_settling_status"] == "no transient"  # (the heading's error is 0 throughout)


@pytest.mark.parametrize(("scenario", "overrides"), [
    ("paper/noise", {"t_end": 30.0}),
    ("robot/planar-noise", {"t_end": 2.0, "steady_window": [1.0, 2.0]}),
])  # fmt: skip
def test_metrics_of_a_whole_run_s_loop_are_the_metrics_only_loop_s_bit_for_bit(scenario, overrides):
    """run_metrics_many in the loop that records every signal (``whole``, the study's later seeds
    of an arm) gives what the loop recording only the metrics' signals gives, and what the
    dataset of the run gives (elsync.run, then coordination_metrics), to the last bit; so does
    run_with_metrics (the study's runs kept whole), with the dataset elsync.run gives."""
    import json

    import elsync
    from elsync.analysis.metrics import coordination_metrics, run_metrics_many, run_with_metrics
    from elsync.scenario import load_scenario

    sc = load_scenario(scenario, overrides)
    runs = [(sc, scheme, seed) for scheme in ("kinematic", "dynamic") for seed in (1, 2)]
    alone = run_metrics_many(runs, lanes=1)
    assert json.dumps(run_metrics_many(runs, lanes=1, whole=True)) == json.dumps(alone)  # (NaN == NaN)
    ds = elsync.run(sc, scheme="dynamic", seed=2)
    assert json.dumps(coordination_metrics(ds, sc, "dynamic", 2)) == json.dumps(alone[3])
    kept, metrics = run_with_metrics(sc, "dynamic", 2)
    assert json.dumps(metrics) == json.dumps(alone[3]) and kept.identical(ds)
