"""Arms in closed loop: the leader's operational-space computed torque against its error ODE,
both schemes synchronizing on each robot scenario, the information structure, and the damped
inverse through a singular configuration."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from elsync.analysis.metrics import run_metrics
from elsync.errors import SimulationDiverged
from elsync.plants import make_plant
from elsync.scenario import load_scenario
from elsync.sim.assemble import coordination_spec
from elsync.sim.run import run, run_leader

PLANAR = ("robot/planar-nominal", "robot/planar-noise", "robot/planar-model-error", "robot/planar-friction")


def _error_norm(ds, start: float = 0.0) -> np.ndarray:
    e = (ds.follower_position - ds.coordination_target).sel(time=slice(start, None))
    pos = [d for d, u in zip(ds.dof.values, ds.follower_position.attrs["units"].split(), strict=True) if u == "[m]"]
    return np.sqrt((e.sel(dof=pos) ** 2).sum("dof")).values


@pytest.mark.mutation
@pytest.mark.parametrize("name", ["robot/planar-nominal", "robot/puma-nominal"])
def test_leader_error_obeys_its_linear_ode(name):
    """With its own exact model, the leader's operational-space computed torque makes the
    tracking error obey ë + Kd ė + Kp e = 0 exactly: started off its path, the error must follow
    the matrix exponential of that ODE (this holds only if Mx, Cx, gx and J̇ are all right)."""
    sc = load_scenario(name, {"t_end": 2.0, "steady_window": [1.0, 2.0]})
    arm = make_plant(sc.leader.plant)
    x_start = np.asarray(sc.leader.reference.center) + np.r_[sc.leader.reference.radius, np.zeros(sc.n - 1)]
    q_on = arm.inverse_kinematics(x_start, sc.leader.q_guess or sc.follower.x0)
    q0 = q_on + 0.02  # off the path, at rest
    ds = run_leader(sc, **{"leader.x0": q0.tolist(), "leader.v0": [0.0] * sc.n})
    e = (ds.leader_position - ds.leader_reference).values
    r = sc.leader.reference
    e_dot0 = -np.r_[0.0, r.radius * r.omega, np.zeros(sc.n - 2)]  # at rest: ė(0) = −ẋ_d(0) of the circle
    Kp, Kd = sc.leader.controller.Kp, sc.leader.controller.Kd
    A = np.block([[np.zeros((sc.n, sc.n)), np.eye(sc.n)], [-Kp * np.eye(sc.n), -Kd * np.eye(sc.n)]])
    z0 = np.r_[e[0], e_dot0]
    for k in (100, 500, 1000, 2000):
        t = float(ds.time[k])
        predicted = (expm(A * t) @ z0)[: sc.n]
        assert np.abs(e[k] - predicted).max() < 1e-7, (t, e[k], predicted)
    assert np.abs(e[0]).max() > 1e-2  # the test starts with a real error


@pytest.mark.parametrize("name", PLANAR)
@pytest.mark.parametrize("scheme", ["kinematic", "dynamic"])
def test_both_schemes_synchronize_the_planar_arms(name, scheme):
    ds = run(name, scheme=scheme)
    err = _error_norm(ds)
    steady = _error_norm(ds, 8.0)
    assert err[0] > 0.15  # the follower starts 0.2 m away
    # a bounded region that does not grow (the last third of the window against the first)
    third = steady.size // 3
    assert steady[-third:].max() <= 1.05 * steady[:third].max() + 1e-3
    # the region: about 1 cm, except the dynamic scheme under a 20 % heavier model, whose gravity
    # error acts as a force disturbance against its softer Kp (a static deflection of ~13 cm)
    bound = 0.2 if (name.endswith("model-error") and scheme == "dynamic") else 0.05
    assert steady.max() < bound, (name, scheme, steady.max())
    m = run_metrics(name, scheme)
    assert m["coordination_error_region"] == pytest.approx(steady.max(), rel=1e-9)


@pytest.mark.parametrize("scheme", ["kinematic", "dynamic"])
def test_both_schemes_synchronize_the_pumas(scheme):
    ds = run("robot/puma-nominal", scheme=scheme, t_end=10.0, steady_window=[6.0, 10.0])
    err, steady = _error_norm(ds), _error_norm(ds, 6.0)
    assert err[0] > 0.05 and steady.max() < 0.03, steady.max()
    # orientation held too (rad)
    rot = np.abs((ds.follower_position - ds.coordination_target).sel(dof=["roll", "pitch", "yaw"], time=slice(6, None)))
    assert float(rot.max()) < 0.01


def test_protocol_gives_equal_nominal_regions():
    """The shipped robot gains come from `elsync protocol`: the two schemes' nominal regions
    agree to the rounding of the printed dynamic Kp."""
    for name in ("robot/planar-nominal",):
        k = run_metrics(name, "kinematic")["coordination_error_region"]
        d = run_metrics(name, "dynamic")["coordination_error_region"]
        assert d == pytest.approx(k, rel=0.01)


def test_puma_dynamic_kp_is_what_the_one_gain_protocol_finds():
    """The Puma keeps the one-gain protocol (`elsync protocol`, whose defaults are this case):
    Brent's method on the dynamic Kp gives the shipped 270 and equal nominal regions."""
    from elsync.study import match_regions

    found = match_regions(xtol=0.5)
    shipped = load_scenario("robot/puma-nominal").gains("dynamic")["Kp"][0, 0]
    assert found["value"] == pytest.approx(shipped, abs=1.0)
    assert found["dynamic_region"] == pytest.approx(found["kinematic_region"], rel=1e-3)


@pytest.mark.mutation
def test_arm_controller_sees_only_the_leader_pose_and_its_own_joints():
    spec = coordination_spec(load_scenario("robot/planar-noise"), "dynamic")
    step = spec.parts.followers[0].controller.step_function(spec.params.symbol())
    assert step.name_in()[:3] == ["y_leader", "q", "qdot"]
    # nothing of the leader's state enters τ but through its measured pose
    y = ca.SX.sym("y", 2)
    tau = step(y, ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("s", 4), ca.SX.sym("p", step.nnz_in(4)))[0]
    assert ca.depends_on(tau, y)
    assert "xm" not in str(ca.symvar(tau))


@pytest.mark.mutation
def test_damped_inverse_carries_the_arms_through_the_stretched_singularity():
    """On a circle that leaves the workspace both arms stretch out (det J → 0): with damped
    least squares the loop runs through with bounded torques and records when the damping was
    on; with the plain inverse it diverges, and says when and which signal."""
    for scheme in ("kinematic", "dynamic"):
        ds = run("robot/planar-singular", scheme=scheme)
        q2 = ds.leader_joints.sel(joint="joint2").values
        arm = make_plant(load_scenario("robot/planar-singular").leader.plant)
        assert (0.25 * np.abs(np.sin(q2))).min() < arm.dls.threshold / 2  # deep in the damped zone
        assert np.abs(ds.tau.values).max() < 200 and np.abs(ds.leader_tau.values).max() < 200
        assert np.isfinite(ds.tau.values).all()
        if scheme == "dynamic":
            active = ds.dls_lambda2.values > 0
            assert 0 < active.mean() < 1  # the damping came on, and off again
            assert np.all(ds.dls_lambda2.values[active] <= arm.dls.lam_max**2 + 1e-15)
    off = {f"{k}.singular_threshold": 0.0 for k in ("leader.plant", "follower.plant", "control_model")}
    with pytest.raises(SimulationDiverged) as info:
        run("robot/planar-singular", scheme="dynamic", **off)
    assert 0 < info.value.time < 5 and info.value.partial.time.size > 100


def test_urdf_scenario_equals_the_packaged_model_and_eight_path():
    """A scenario naming the planar arm's URDF file (model = "urdf") runs the same loop as the
    packaged planar2; and the figure-eight path is tracked like the circle."""
    from elsync.plants.arm import model_file

    urdf = {f"{k}.model": "urdf" for k in ("leader.plant", "follower.plant", "control_model")}
    for k in ("leader.plant", "follower.plant", "control_model"):
        urdf |= {f"{k}.urdf": str(model_file("planar2.urdf")), f"{k}.outputs": ["x", "z"]}
    short = {"t_end": 3.0, "steady_window": [2.0, 3.0]}
    a = run_metrics("robot/planar-nominal", "dynamic", **short)
    b = run_metrics("robot/planar-nominal", "dynamic", **short, **urdf)
    assert a["coordination_error_region"] == b["coordination_error_region"]
    ds = run_leader("robot/planar-nominal", **short, **{"leader.reference.kind": "eight"})
    ref = ds.leader_reference.values
    c = np.asarray(load_scenario("robot/planar-nominal").leader.reference.center)
    t = ds.time.values
    np.testing.assert_allclose(ref[:, 0], c[0] + 0.15 * np.sin(t), atol=1e-12)
    np.testing.assert_allclose(ref[:, 1], c[1] + 0.075 * np.sin(2 * t), atol=1e-12)
    assert np.abs(ds.leader_position.values - ref).max() < 1e-6  # exact model: stays on its path


def test_gain_conditions_on_an_arm_use_its_operational_space_model():
    """`elsync check` on an arm samples Mx(q) at the joints the follower visits (not the joint-space
    M at the pose), and the kinematic bound holds there too."""
    from elsync.analysis.conditions import check_with_bound, envelope_from_dataset

    sc = load_scenario("robot/planar-nominal", {"t_end": 4.0, "steady_window": [2.0, 4.0]})
    ds = run(sc, scheme="kinematic")
    env = envelope_from_dataset(sc, ds, 10)
    arm = make_plant(sc.control)
    q = ds.follower_joints.values[-1]
    np.testing.assert_allclose(env[-1][1], arm.operational.M(q), rtol=1e-12)
    conditions, bound = check_with_bound(sc, "kinematic", 10)
    assert all(c.holds for c in conditions) and bound.simulated < bound.bound


def test_deployed_follower_on_an_arm_reproduces_the_sampled_simulation(tmp_path):
    """`Follower.step(t, y_leader, q, qdot)` on a sampled planar run gives the recorded τ, and the
    generated C (`elsync codegen`, built with -Wall -Werror) gives Python's τ to 1e-12."""
    import shutil
    import subprocess

    from elsync.deploy import Follower, codegen

    short = {"t_end": 0.5, "steady_window": [0.25, 0.5], "follower.sampled": True}
    ds = run("robot/planar-noise", scheme="dynamic", seed=2, **short)
    f = Follower(load_scenario("robot/planar-noise", short), "dynamic")
    y, q = ds.leader_position_measured.values, ds.follower_joints.values
    arm = make_plant(load_scenario("robot/planar-noise").follower.plant)
    rows = []
    for k in range(ds.sizes["time"] - 1):
        qd = np.linalg.solve(arm.jacobian(q[k]), ds.follower_velocity.values[k])  # the recorded rates
        tau = f.step(float(ds.time[k]), y[k], q[k], qd)
        np.testing.assert_allclose(tau, ds.tau.values[k], rtol=1e-8, atol=1e-8)
        rows.append((float(ds.time[k]), y[k], q[k], qd, tau))
    if shutil.which("cc") is None:
        return
    codegen(f, tmp_path)
    assert "q[2]" in (tmp_path / "elsync_follower_api.h").read_text()
    subprocess.run(["make", "-C", str(tmp_path), "CFLAGS=-O2 -Wall -Werror"], check=True, capture_output=True)
    lines = "\n".join(" ".join(f"{v:.17g}" for v in (t, *a, *b, *c)) for t, a, b, c, _ in rows)
    out = subprocess.run([str(tmp_path / "follower")], input=lines, capture_output=True, text=True, check=True)
    c_tau = np.array([[float(v) for v in line.split()[1:]] for line in out.stdout.splitlines()])
    np.testing.assert_allclose(c_tau, np.array([r[4] for r in rows]), rtol=0, atol=1e-12)


def test_an_edited_urdf_is_a_new_structure(tmp_path):
    """The compile cache keys a URDF arm by the file's content, not its path."""
    from elsync.plants.arm import model_file
    from elsync.sim.resolve import resolve

    path = tmp_path / "arm.urdf"
    path.write_text(model_file("planar2.urdf").read_text())
    sets = {f"{k}.{f}": v for k in ("leader.plant", "follower.plant", "control_model")
            for f, v in (("model", "urdf"), ("urdf", str(path)), ("outputs", ["x", "z"]))}  # fmt: skip
    before = resolve(load_scenario("robot/planar-nominal", sets), "dynamic").key
    path.write_text(path.read_text().replace('<mass value="1.0"/>', '<mass value="1.5"/>'))
    after = resolve(load_scenario("robot/planar-nominal", sets), "dynamic").key
    assert before != after
    assert make_plant(load_scenario("robot/planar-nominal", sets).follower.plant).M([0.1, 0.2])[1, 1] > 0


def test_sampled_loop_with_called_plant_stages_equals_the_inlined_one(monkeypatch):
    """A sampled loop whose plants are large (an arm's) steps them by RK4 calls under the held τ;
    forced on the planar arm, it gives the inlined step's numbers."""
    from elsync.bench import fresh_compile
    from elsync.sim import loop as loop_module
    from elsync.sim.run import prepare

    sc = load_scenario("robot/planar-noise", {"t_end": 1.0, "steady_window": [0.5, 1.0], "follower.sampled": True})
    spec = coordination_spec(sc, "dynamic")
    inlined, _ = fresh_compile(sc, "dynamic")
    size_inlined = loop_module.step_function(spec, sc.dt).n_instructions()
    monkeypatch.setattr(loop_module, "INLINE_LIMIT", 0)
    called, _ = fresh_compile(sc, "dynamic")
    size_called = loop_module.step_function(spec, sc.dt).n_instructions()
    assert size_called < 100 < size_inlined  # a few calls, against the whole inlined step
    _, X0, p, w = prepare(sc, "dynamic", 3)
    np.testing.assert_allclose(called.simulate(X0, p, w), inlined.simulate(X0, p, w), rtol=1e-10, atol=1e-12)


def test_default_actuator_limits_are_the_ship_s_or_the_urdf_efforts():
    assert load_scenario("paper/saturation").saturation_limits == (2.0, 1.5, 1.5)
    sc = load_scenario("robot/planar-nominal", {"saturation.enabled": True, "t_end": 1.0, "steady_window": [0.5, 1.0]})
    assert sc.saturation_limits == (100.0, 100.0)  # planar2.urdf's <limit effort>
    tight = run_metrics(sc, "kinematic", **{"saturation.limits": [5.0, 5.0]})
    assert max(tight["tau_peak"]) <= 5.0 + 1e-12
