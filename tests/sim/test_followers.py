"""Several followers in one scenario: each with its own plant, initial state, separation, scheme
and gains, none seeing the other, each as it would run alone."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import elsync
from elsync.errors import InputError
from elsync.sim.assemble import coordination_spec
from elsync.sim.cf import per_dof
from tests.conftest import shared

TWO = "paper/unrep-two-sided"
# the study's horizon and window: the dynamic follower (the headline gains) converges by 60 s
HORIZON = {"t_end": 100.0, "steady_window": [60.0, 100.0]}


@pytest.fixture(scope=shared("two", TWO))
def two():
    return elsync.run(TWO, **HORIZON)


def _in_leader_frame(ds, name):
    """The follower's position relative to the leader, in the leader's frame (surge, sway)."""
    rel = per_dof(ds, "follower_position").sel(follower=name) - per_dof(ds, "leader_position")
    rel = rel.sel(dof=["x", "y"]).values
    psi = per_dof(ds, "leader_position").sel(dof="psi").values
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)


def test_two_followers_hold_station_on_opposite_sides(two):
    assert two.sizes["follower"] == 2 and list(two.follower.values) == ["port", "starboard"]
    assert two.attrs["scheme"] == "kinematic,dynamic"
    steady = two.time.values >= 60.0
    port, starboard = (_in_leader_frame(two, n)[steady] for n in ("port", "starboard"))
    assert np.all(port[:, 1] < -0.45) and np.all(port[:, 1] > -0.75)  # 0.6 m to port
    assert np.all(starboard[:, 1] > 0.45) and np.all(starboard[:, 1] < 0.75)  # 0.6 m to starboard
    assert np.all(np.abs(port[:, 0]) < 0.15) and np.all(np.abs(starboard[:, 0]) < 0.15)  # abeam
    # each scheme's own states are recorded under its follower
    assert {"port_xv", "port_z", "starboard_e_hat", "starboard_s_hat"} <= set(two.data_vars)


@pytest.mark.parametrize("name", ["port", "starboard"])
def test_each_follower_runs_as_it_would_alone(two, name):
    """A follower of the two gives, to the last bit, the run of a scenario where it is the only
    one (same plant, initial state, separation, scheme and gains; the leader is the same)."""
    sc = elsync.load_scenario(TWO, HORIZON)
    view = next(v for v in sc.follower_views() if v.name == name)
    alone = elsync.run("paper/nominal", scheme=view.scheme, **HORIZON,
                       **{"follower.x0": view.table.x0, "follower.separation": view.table.separation})  # fmt: skip
    for var in ("follower_position", "tau", "leader_velocity_estimate", "coordination_target"):
        assert np.array_equal(per_dof(two, var).sel(follower=name).values, per_dof(alone, var).values), var


def test_each_follower_sees_the_leader_only_through_its_measurement_and_never_the_other():
    sc = elsync.load_scenario(TWO, {"noise.enabled": True, "disturbances.force.enabled": True})
    spec = coordination_spec(sc, None)
    view = spec.lead_view  # the loop's signals written in the leader's output (a symbol)
    P, W = spec.params.symbol(), spec.exo.symbol()
    slots = spec.params._slots  # white-box: which parameter is whose
    taus = [(sig.follower, expr) for (sig, _), expr in zip(spec.signals, view.signals, strict=True)
            if sig.name == "tau"]  # fmt: skip
    assert [f for f, _ in taus] == ["port", "starboard"]
    for follower, tau in taus:
        other = "starboard" if follower == "port" else "port"
        for state in ("xm", "vm", f"{other}.x", f"{other}.v", *(s for s, _ in spec.states if s.startswith(other))):
            X = spec.X[spec.state_index(state)]
            assert not any(ca.depends_on(tau, X[i]) for i in range(X.numel())), (follower, state)
        assert any(ca.depends_on(tau, view.u[i]) for i in range(view.u.numel()))  # its measurement of the leader
        for name, (off, size, _) in slots.items():
            if name.startswith(("leader.", "reference.", f"followers.{other}.")):
                assert not any(ca.depends_on(tau, P[i]) for i in range(off, off + size)), (follower, name)
        for name, (off, size, _) in spec.exo._slots.items():
            mine = name.endswith(".1") == (follower == "starboard")  # the second follower's streams
            if not mine:
                assert not any(ca.depends_on(tau, W[i]) for i in range(off, off + size)), (follower, name)


def test_each_follower_has_its_own_noise_streams():
    sc = elsync.load_scenario(TWO, {**HORIZON, "t_end": 2.0, "steady_window": [1.0, 2.0], "noise.enabled": True})
    ds = elsync.run(sc)
    m = per_dof(ds, "leader_position_measured") - per_dof(ds, "leader_position")
    assert not np.allclose(m.sel(follower="port"), m.sel(follower="starboard"))
    # the first follower's streams are a single follower's streams
    alone = elsync.run("paper/nominal", scheme="kinematic", t_end=2.0, steady_window=[1.0, 2.0],
                       **{"noise.enabled": True, "follower.x0": [-1.5, -1.6, 0.04], "follower.separation": -0.6})
    alone_m = per_dof(alone, "leader_position_measured") - per_dof(alone, "leader_position")
    assert np.array_equal(alone_m.values, m.sel(follower="port"))


def test_the_command_line_scheme_sets_every_follower():
    ds = elsync.run(TWO, scheme="dynamic", t_end=2.0, steady_window=[1.0, 2.0])
    assert ds.attrs["scheme"] == "dynamic,dynamic"
    assert per_dof(ds, "e_hat").dims == ("follower", "time", "dof")  # the same scheme's states: stacked


def test_the_deployed_follower_is_one_of_them():
    from elsync.deploy import Follower

    f = Follower(TWO, follower="starboard")
    assert (f.scheme, f.follower) == ("dynamic", "starboard")
    with pytest.raises(InputError, match="follower must be one of port, starboard, got 'bow'"):
        Follower(TWO, follower="bow")


@pytest.mark.parametrize(("sets", "message"), [
    ({"followers": [{"name": "a", "x0": [0, 0, 0]}, {"name": "a", "x0": [0, 1, 0]}]}, "its own name"),
    ({"followers": [{"name": "a", "x0": [0, 0]}]}, "followers.0.x0': must have 3 entries"),
    ({"followers": [{"name": "a", "x0": [0, 0, 0], "scheme": "nope"}]}, "followers.0.scheme': must be one of"),
    ({"followers": [{"name": "a", "x0": [0, 0, 0], "gains": {"Kp": 1}}]}, "name the scheme they are for"),
    ({"followers": [{"name": "a", "x0": [0, 0, 0], "scheme": "kinematic", "gains": {"Kp": 1}}]},
     "followers.0.gains.L1' is required"),
    ({"followers": [{"name": "A b", "x0": [0, 0, 0]}]}, "followers.0.name"),
    ({"followers": [{"name": "a", "x0": [0, 0, 0], "sampled": True}, {"name": "b", "x0": [0, 0, 0]}]},
     "every follower's controller is sampled or none"),
])  # fmt: skip
def test_bad_followers_are_refused_by_field(sets, message):
    with pytest.raises(InputError, match=message):
        elsync.load_scenario("paper/nominal", sets)


def test_a_follower_gains_table_is_its_own(two):
    sc = elsync.load_scenario(TWO, {"followers": [
        {"name": "port", "x0": [-1.5, -1.6, 0.04], "separation": -0.6, "scheme": "kinematic",
         "gains": {"L1": 0.6, "L2": 0.5, "lam": 1.0, "Kp": 40.0, "Kd": 20.0}},
    ]})  # fmt: skip
    (view,) = sc.follower_views()
    assert float(view.gains["Kp"][0, 0]) == 40.0
    assert float(sc.follower_views("dynamic")[0].gains["Kp"][0, 0]) == float(sc.gains("dynamic")["Kp"][0, 0])
    with pytest.raises(InputError, match="has 2 followers; batches, sweeps and tuning take scenarios of one"):
        elsync.run_metrics(TWO)


def test_the_scenario_with_followers_reads_back_from_its_toml(tmp_path):
    sc = elsync.load_scenario(TWO)
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    again = elsync.load_scenario(path)
    assert again.followers == sc.followers and again.follower == sc.follower


def test_reloading_keeps_each_followers_own_fields(tmp_path):
    """A follower without a field takes the [follower] default once, never another follower's."""
    sets = {"follower": {"x0": [0, 0, 0]}, "followers": [
        {"name": "a", "x0": [-1, -1, 0], "v0": [0.3, 0, 0], "separation": -0.6},
        {"name": "b", "x0": [-1, 1, 0], "separation": 0.6}]}  # fmt: skip
    sc = elsync.load_scenario("paper/nominal", sets)
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    for again in (sc, elsync.load_scenario(sc, {"t_end": 50.0}), elsync.load_scenario(path)):
        assert [e.v0 for e in again.followers] == [[0.3, 0.0, 0.0], None]
    with pytest.raises(InputError, match="every follower of \\[\\[followers\\]\\] sets x0; set followers.<i>.x0"):
        elsync.load_scenario(sc, {"follower.x0": [0, 0, 0]})
    moved = elsync.load_scenario(sc, {"followers.1.separation": 0.9})
    assert [e.separation for e in moved.followers] == [-0.6, 0.9]


def test_each_follower_has_its_own_actuator_limits(tmp_path):
    from elsync.plants.arm import model_file
    from elsync.sim.resolve import loop_values

    weak = tmp_path / "weak.urdf"
    weak.write_text(model_file("planar2.urdf").read_text().replace('effort="30.0"', 'effort="5"')
                    .replace('effort="10.0"', 'effort="5"'))
    urdf = {"model": "urdf", "urdf": str(weak), "base": "base_link", "tip": "tool", "outputs": ["x", "z"]}
    sc = elsync.load_scenario("robot/planar-nominal", {"saturation.enabled": True, "followers": [
        {"name": "strong", "x0": [0.4, 0.9]}, {"name": "weak", "x0": [0.4, 0.9], "plant": urdf}]})  # fmt: skip
    vals = loop_values(sc)
    assert vals["followers.strong.saturation.limits"] == (30.0, 10.0)
    assert vals["followers.weak.saturation.limits"] == (5.0, 5.0)
    ds = elsync.run(sc, t_end=1.0, steady_window=[0.5, 1.0])
    tau = per_dof(ds, "tau")
    assert float(abs(tau.sel(follower="weak")).max()) <= 5.0 < float(abs(tau.sel(follower="strong")).max())


def test_a_single_entry_reports_the_gains_it_ran_with():
    sc = elsync.load_scenario("paper/nominal", {"t_end": 5.0, "steady_window": [1.0, 5.0], "followers": [
        {"name": "a", "x0": [-1, -1, 0], "scheme": "kinematic",
         "gains": {"L1": 0.9, "L2": 0.5, "lam": 1.0, "Kp": 20.0, "Kd": 20.0}}]})  # fmt: skip
    m = elsync.run_metrics(sc)
    assert m["gains"]["L1"][0][0] == 0.9 and m["scheme"] == "kinematic"


def test_one_follower_only_where_one_is_meant():
    from elsync.analysis.conditions import check_with_bound
    from elsync.udp import run_plant

    with pytest.raises(InputError, match="has 2 followers; the gain conditions are checked for one"):
        check_with_bound(elsync.load_scenario(TWO), "kinematic")
    with pytest.raises(InputError, match="has 2 followers; the UDP loop runs one"):
        run_plant(TWO, "kinematic", ("127.0.0.1", 9), 0.1, 100.0)
