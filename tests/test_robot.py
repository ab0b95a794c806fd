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
from elsync.sim.cf import per_dof
from elsync.sim.run import run, run_leader
from tests.conftest import shared

PLANAR = ("robot/planar-nominal", "robot/planar-noise", "robot/planar-model-error", "robot/planar-friction")


def _error_norm(ds, start: float = 0.0) -> np.ndarray:
    e = (per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")).sel(time=slice(start, None))
    units = per_dof(ds, "follower_position").attrs["dof_units"]
    pos = [d for d, u in zip(ds.dof.values, units, strict=True) if u == "m"]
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
    e = (per_dof(ds, "leader_position") - per_dof(ds, "leader_reference")).values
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
    e = per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")
    rot = np.abs(e.sel(dof=["roll", "pitch", "yaw"], time=slice(6, None)))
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


def test_the_protocol_says_which_of_its_runs_diverged(monkeypatch):
    """Brent's method runs the dynamic scheme at gains of its choosing: a divergence said the
    time and the signal, not which gain the run had."""
    from elsync.errors import SimulationDiverged
    from elsync.study import match_regions, paper

    def region(scheme, scenario, overrides=None):
        if scheme == "dynamic":
            raise SimulationDiverged(1.5, "tau")
        return 0.01

    monkeypatch.setattr(paper, "nominal_region", region)
    with pytest.raises(SimulationDiverged, match=r"the dynamic run with schemes.dynamic.gains.Kp = 100: simulation "
                                                 r"diverged at t = 1.5 s"):  # fmt: skip
        match_regions()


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
def test_damped_model_carries_both_arms_through_the_band():
    """On a circle that reaches to 0.35 mm of the workspace's edge, the leader follows its
    (reachable) path to 2 mm and stretches deep into the damped band; both followers enter it
    (for at least 5 % of the run) with bounded torques, λ² within its schedule; with the exact
    model the dynamic follower diverges near the singularity, and says when and which signal
    (the follower's)."""
    arm = make_plant(load_scenario("robot/planar-singular").leader.plant)
    for scheme in ("kinematic", "dynamic"):
        ds = run("robot/planar-singular", scheme=scheme)
        q2 = ds.leader_joints.sel(joint="joint2").values
        assert (0.25 * np.abs(np.sin(q2))).min() < arm.dls.threshold / 2  # deep in the damped band
        miss = np.sqrt(((per_dof(ds, "leader_position") - per_dof(ds, "leader_reference")) ** 2).sum("dof")).values
        assert miss.max() < 2e-3
        assert np.abs(per_dof(ds, "tau").values).max() < 100 and np.abs(per_dof(ds, "leader_tau").values).max() < 100
        active = ds.dls_lambda2.values > 0
        assert 0.05 < active.mean() < 0.5, active.mean()  # the damping came on, and off again
        assert np.all(ds.dls_lambda2.values[active] <= arm.dls.lam_max**2 + 1e-15)
    off = {f"{k}.singular_threshold": 0.0 for k in ("leader.plant", "follower.plant", "control_model")}
    with pytest.raises(SimulationDiverged) as info:
        run("robot/planar-singular", scheme="dynamic", **off)
    assert 0 < info.value.time < 5 and info.value.partial.time.size > 100
    assert "follower" in info.value.signal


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
    ref = per_dof(ds, "leader_reference").values
    c = np.asarray(load_scenario("robot/planar-nominal").leader.reference.center)
    t = ds.time.values
    np.testing.assert_allclose(ref[:, 0], c[0] + 0.15 * np.sin(t), atol=1e-12)
    np.testing.assert_allclose(ref[:, 1], c[1] + 0.075 * np.sin(2 * t), atol=1e-12)
    assert np.abs(per_dof(ds, "leader_position").values - ref).max() < 1e-6  # exact model: stays on its path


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
    y, q = per_dof(ds, "leader_position_measured").values, ds.follower_joints.values
    arm = make_plant(load_scenario("robot/planar-noise").follower.plant)
    rows = []
    for k in range(ds.sizes["time"] - 1):
        qd = np.linalg.solve(arm.jacobian(q[k]), per_dof(ds, "follower_velocity").values[k])  # the recorded rates
        tau = f.step(float(ds.time[k]), y[k], q[k], qd)
        np.testing.assert_allclose(tau, per_dof(ds, "tau").values[k], rtol=1e-8, atol=1e-8)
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
    assert sc.saturation_limits == (30.0, 10.0)  # planar2.urdf's <limit effort>
    tight = run_metrics(sc, "kinematic", **{"saturation.limits": [5.0, 5.0]})
    assert max(tight["tau_peak"]) <= 5.0 + 1e-12


# ---- the schemes' identities inside the damped band ----------------------------------------
@pytest.fixture(scope=shared)
def singular():
    return {s: run("robot/planar-singular", scheme=s) for s in ("kinematic", "dynamic")}


def _d(a: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central differences along time (two samples at each end left zero)."""
    d = np.zeros_like(a)
    d[2:-2] = (-a[4:] + 8 * a[3:-1] - 8 * a[1:-3] + a[:-4]) / (12 * dt)
    return d


def _model_at(op, q, xd, lam2):
    """The follower's damped operational model at one recorded state, its Mx written out from
    the mobility with numpy (J Mq⁻¹ Jᵀ + λ² I, λ² as recorded); Cx along the arm's joint
    velocity J⁻¹ ẋ (what the loop measures), Dx and gx from the plant."""
    J, Mq = op.arm.jacobian(q), op.arm.M(q)
    Mx = np.linalg.inv(J @ np.linalg.solve(Mq, J.T) + lam2 * np.eye(len(q)))
    np.testing.assert_allclose(Mx, op.M(q), rtol=1e-8)
    return J, Mx, op.coriolis_matrix(q, np.linalg.solve(J, xd)), op.D(q, xd), op.g(q)


def _recorded(singular: dict, scheme: str):
    """A robot/planar-singular run, its scheme's gains, the follower's operational model, the
    step, and the follower's recorded pose, velocity and joints."""
    ds = singular[scheme]
    sc = load_scenario("robot/planar-singular")
    signals = (per_dof(ds, "follower_position").values, per_dof(ds, "follower_velocity").values,
               ds.follower_joints.values)  # fmt: skip
    return ds, sc.gains(scheme), make_plant(sc.follower.plant).operational, float(ds.time[1] - ds.time[0]), signals


def _samples(ds, step: int = 7):
    """Sample indices after the first second, inside the band and outside it."""
    lam2 = ds.dls_lambda2.values.ravel()
    k = np.arange(1000, ds.sizes["time"] - 3, step)
    return k[lam2[k] > 0], k[lam2[k] == 0]


@pytest.mark.mutation
def test_identity_21_inside_the_damped_band(singular):
    """The kinematic scheme's closed loop (21), Mx ṡ + (Cx + Dx + Kd) s + Kp e = −Mx L1 ẋm − δ,
    on the recorded signals of robot/planar-singular, with δ = τx − (Mx ẍ + Cx ẋ + Dx ẋ + gx)
    the damped model's error on the arm's motion (τx = J⁻ᵀ τq, ẍ by differences): δ vanishes
    outside the band (the model is exact there) and not inside it, and (21) holds with it."""
    ds, g, op, dt, (x, xd, q) = _recorded(singular, "kinematic")
    xm_dot = per_dof(ds, "leader_velocity").values
    ev = per_dof(ds, "xv").values - per_dof(ds, "leader_position").values
    xv_dot = -(ev @ g["L1"].T) - per_dof(ds, "z").values @ g["L2"].T
    e = x - per_dof(ds, "xv").values
    s = xd - (xv_dot - e @ g["lam"].T)
    s_dot, x_ddot = _d(s, dt), _d(xd, dt)
    inside, outside = _samples(ds)
    assert inside.size > 50 and outside.size > 50
    worst, delta_in, delta_out = 0.0, 0.0, 0.0
    for k in np.concatenate([inside, outside]):
        J, Mx, C, D, gx = _model_at(op, q[k], xd[k], float(ds.dls_lambda2.values.ravel()[k]))
        tau_x = np.linalg.solve(J.T, per_dof(ds, "tau").values[k])
        delta = tau_x - (Mx @ x_ddot[k] + (C + D) @ xd[k] + gx)
        lhs = Mx @ s_dot[k] + (C + D + g["Kd"]) @ s[k] + g["Kp"] @ e[k]
        rhs = -Mx @ g["L1"] @ xm_dot[k] - delta
        scale = 1 + np.abs(tau_x).max()
        worst = max(worst, np.abs(lhs - rhs).max() / scale)
        if k in inside:
            delta_in = max(delta_in, np.abs(delta).max() / scale)
        else:
            delta_out = max(delta_out, np.abs(delta).max() / scale)
    assert worst < 1e-6, worst
    assert delta_out < 1e-6 < 1e-3 < delta_in, (delta_out, delta_in)


@pytest.mark.mutation
def test_observer_error_dynamics_35_inside_the_damped_band(singular):
    """The dynamic scheme's observer errors ẽ = e − ê, s̃ = s − ŝ on robot/planar-singular obey
    dẽ/dt = s̃ − (Λ + L1) ẽ and ds̃/dt = Λ dẽ/dt − (Mx⁻¹ Kp + L2) ẽ − ẍm − Mx⁻¹ δ, with the
    damped model's error δ (as in the (21) test): (33) and (32) on one model, the observer's
    Mx⁻¹ the inverse of the law's Mx, in the band and out of it."""
    ds, g, op, dt, (x, xd, q) = _recorded(singular, "dynamic")
    xm, xm_dot = per_dof(ds, "leader_position").values, per_dof(ds, "leader_velocity").values
    e = x - xm
    s = (xd - xm_dot) + e @ g["lam"].T
    e_t, s_t = e - per_dof(ds, "e_hat").values, s - per_dof(ds, "s_hat").values
    de, dst, xm_ddot, x_ddot = (_d(a, dt) for a in (e_t, s_t, xm_dot, xd))
    L3 = g["lam"] + g["L1"]
    inside, outside = _samples(ds)
    assert inside.size > 50 and outside.size > 50
    worst_e = worst_s = 0.0
    for k in np.concatenate([inside, outside]):
        J, Mx, C, D, gx = _model_at(op, q[k], xd[k], float(ds.dls_lambda2.values.ravel()[k]))
        if np.linalg.cond(J) > 1e3:
            continue  # τx = J⁻ᵀ τq is lost to rounding right at the stretched configuration
        tau_x = np.linalg.solve(J.T, per_dof(ds, "tau").values[k])
        delta = tau_x - (Mx @ x_ddot[k] + (C + D) @ xd[k] + gx)
        rhs_e = s_t[k] - L3 @ e_t[k]
        rhs_s = g["lam"] @ de[k] - np.linalg.solve(Mx, g["Kp"] @ e_t[k] + delta) - g["L2"] @ e_t[k] - xm_ddot[k]
        worst_e = max(worst_e, np.abs(de[k] - rhs_e).max() / (1e-3 + np.abs(rhs_e).max()))
        worst_s = max(worst_s, np.abs(dst[k] - rhs_s).max() / (1e-3 + np.abs(rhs_s).max()))
    assert worst_e < 1e-5 and worst_s < 1e-5, (worst_e, worst_s)


def test_puma_saturation_clips_at_the_published_limits(tmp_path):
    """robot/puma-saturation: every joint's applied torque stays within the Puma's peak torque
    while the kinematic scheme asks for several times more at the start; the section's sentence
    and the torque figure come from those runs."""
    from elsync.report.robot import saturation_figure
    from elsync.study import robot

    limits = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
    short = {"t_end": 1.0, "steady_window": [0.5, 1.0]}
    first, records = {}, []
    for scheme in ("kinematic", "dynamic"):
        ds = run("robot/puma-saturation", scheme=scheme, **short)
        assert np.all(np.abs(per_dof(ds, "tau").values) <= limits + 1e-12)
        first[("robot/puma-saturation", scheme)] = ds
        for name in ("robot/puma-saturation", "robot/puma-nominal"):
            records.append(run_metrics(name, scheme, **short))
    kin = records[0]
    assert max(np.array(kin["tau_command_peak"]) / limits) > 5 and 0 < kin["saturated_fraction"] < 0.1
    assert kin["tau_peak"] == pytest.approx(np.minimum(kin["tau_command_peak"], limits).tolist())
    sentence = robot.comparison(robot.table(records))[-1]
    assert sentence.startswith("<b>robot/puma-saturation</b>")
    assert f"clipped for {100 * kin['saturated_fraction']:.2g} % of the run" in sentence
    assert saturation_figure(first, tmp_path / "sat.png", until=1.0).stat().st_size > 10_000


def test_the_arm_figure_shows_the_nominal_case_under_the_others_and_its_legend_off_them(tmp_path, monkeypatch):
    """Every case of an arm on one panel: the nominal case a grey band drawn under the others
    (drawn first in a colour of its own, the last case hid it where they agree), the legend
    beside the panel (inside, a log scale's dips reach every corner)."""
    from matplotlib.colors import to_rgb

    from elsync.report import robot as robot_report
    from elsync.study.robot import SCHEMES, cases

    short = {s: run("robot/planar-nominal", scheme=s, t_end=1.0, steady_window=[0.5, 1.0]) for s in SCHEMES}
    first = {(c.scenario, s): short[s] for c in cases(("planar",)) for s in SCHEMES}
    captured = {}
    monkeypatch.setattr(robot_report, "save_figure", lambda fig, path: captured.setdefault("fig", fig))
    robot_report.arm_figure(first, "planar", tmp_path / "a.png")
    fig = captured["fig"]
    errors = fig.axes[1]
    lines = errors.get_lines()
    assert len(lines) == 2 * len(cases(("planar",)))
    nominal, others = lines[:2], lines[2:]
    assert all(to_rgb(l.get_color()) == to_rgb("0.25") and l.get_zorder() < min(o.get_zorder() for o in others)
               for l in nominal)  # fmt: skip
    assert len({to_rgb(o.get_color()) for o in others}) == len(cases(("planar",))) - 1  # a colour a case
    # ... none the schemes' colours of the workspace beside it, nor the nominal band's grey
    assert not {to_rgb(o.get_color()) for o in others} & {to_rgb(c) for c in ("C0", "C1", "C7")}
    assert errors.get_legend() is None and len(fig.legends) == 1
    fig.draw_without_rendering()
    assert fig.legends[0].get_window_extent().x0 >= errors.get_window_extent().x1
    # the metrics' window of the arm's scenario file shaded, as the ships' figures shade theirs
    (span,) = [p for p in errors.patches if p.get_facecolor()[:3] == pytest.approx((0.94, 0.94, 0.94))]
    xs = span.get_path().transformed(span.get_patch_transform()).vertices[:, 0]
    assert (xs.min(), xs.max()) == pytest.approx((8.0, 20.0))
    assert "grey: the metrics' window, 8–20 s" in errors.get_title()
