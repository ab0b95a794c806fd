"""Both schemes against what the theory says, on short horizons (compiled loops are shared
through the on-disk cache and the in-process structure cache)."""

import casadi as ca
import numpy as np
import pytest

import elsync
from elsync.analysis.metrics import CONVERGED, coordination_metrics
from elsync.scenario import load_scenario
from elsync.sim.assemble import coordination_spec
from elsync.sim.cf import per_dof
from tests.conftest import shared

pytestmark = pytest.mark.mutation

SCHEMES = ("kinematic", "dynamic")


@pytest.fixture(scope=shared)
def nominal():
    return {s: elsync.run("paper/nominal", scheme=s) for s in SCHEMES}


@pytest.mark.parametrize("scheme", SCHEMES)
def test_nominal_converges_to_a_few_centimetres(nominal, scheme):
    sc = load_scenario("paper/nominal")
    m = coordination_metrics(nominal[scheme], sc, scheme, 0)
    assert max(m["coordination_error_bound"][:2]) < 0.10  # metres
    assert m["coordination_error_bound"][2] < 0.05  # rad (about 3°)
    lo, hi = sc.window  # converged to its region by the steady window's start (the protocol's)
    assert m["settling_time"] < lo and m["coordination_error_region_late"] >= CONVERGED * m["coordination_error_region"]
    steady_tau = np.abs(per_dof(nominal[scheme], "tau").sel(time=slice(lo, hi))).max("time").values
    assert np.all(steady_tau < 2.0)  # within Cybership II's actuators once settled


@pytest.mark.parametrize("scheme", SCHEMES)
def test_stationary_leader_errors_go_to_zero(scheme):
    # 400 s: the shipped dynamic gains (heavily damped and soft, as Theorem 4's) decay at ~0.03 /s
    ds = elsync.run(
        "paper/nominal", scheme=scheme, t_end=400.0,
        **{"leader.reference.kind": "hold", "leader.reference.position": [1.0, 2.0, 0.3],
           "follower.v0": [0.0, 0.0, 0.0]},
    )  # fmt: skip
    e = np.abs(per_dof(ds, "follower_position") - per_dof(ds, "coordination_target"))
    assert float(e.isel(time=0).max()) > 0.5
    assert float(e.sel(time=slice(390, 400)).max()) < 1e-4
    est = np.abs(per_dof(ds, "leader_velocity_estimate")).sel(time=slice(390, 400)).max()
    assert float(est) < 1e-4


def test_virtual_system_error_shrinks_with_L1_L2():
    """Theorem 1: the region ev converges to shrinks as L1 and L2 grow."""
    bounds = []
    for L1, L2 in ((0.6, 0.5), (1.2, 1.0), (2.4, 2.0)):
        ds = elsync.run("paper/nominal", scheme="kinematic", t_end=60.0,
                        **{"schemes.kinematic.gains.L1": L1, "schemes.kinematic.gains.L2": L2})  # fmt: skip
        ev = per_dof(ds, "xv") - per_dof(ds, "leader_position")
        bounds.append(float(np.abs(ev.sel(time=slice(20, 60))).max()))
    assert bounds[0] > 1.5 * bounds[1] > 2.25 * bounds[2], bounds


def test_closed_loop_identity_21_along_nominal_run(nominal):
    """M ṡ + C s + D s + Kd s + Kp e = −M L1 ẋm, evaluated on the recorded signals with ṡ by
    fourth-order central differences (exact model, no disturbance, noise or saturation)."""
    ds = nominal["kinematic"]
    sc = load_scenario("paper/nominal")
    g = sc.gains("kinematic")
    p = elsync.plants.cybership2()
    x, xd = per_dof(ds, "follower_position").values, per_dof(ds, "follower_velocity").values
    xm_dot = per_dof(ds, "leader_velocity").values
    ev = per_dof(ds, "xv").values - per_dof(ds, "leader_position").values
    xv_dot = -(ev @ g["L1"].T) - per_dof(ds, "z").values @ g["L2"].T
    e = x - per_dof(ds, "xv").values
    s = xd - (xv_dot - e @ g["lam"].T)
    dt = float(ds.time[1] - ds.time[0])
    s_dot = np.zeros_like(s)  # fourth-order central differences
    s_dot[2:-2] = (-s[4:] + 8 * s[3:-1] - 8 * s[1:-3] + s[:-4]) / (12 * dt)
    worst = 0.0
    for k in range(100, len(ds.time) - 2, 37):
        M, C, D = p.M(x[k]), p.C(x[k], xd[k]), p.D(x[k], xd[k])
        lhs = M @ s_dot[k] + (C + D + g["Kd"]) @ s[k] + g["Kp"] @ e[k]
        rhs = -M @ g["L1"] @ xm_dot[k]
        worst = max(worst, np.abs(lhs - rhs).max() / (1 + np.abs(rhs).max()))
    assert worst < 1e-6  # O(dt⁴) differences; a wrong sign or term gives O(1)


def _central_difference(a: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central differences along time (the two samples at each end left zero)."""
    d = np.zeros_like(a)
    d[2:-2] = (-a[4:] + 8 * a[3:-1] - 8 * a[1:-3] + a[:-4]) / (12 * dt)
    return d


def test_observer_error_dynamics_35_along_nominal_run(nominal):
    """The dynamic scheme's observer errors ẽ = e − ê, s̃ = s − ŝ (s = ė + Λ e from the true
    leader velocity) obey, with the exact model, dẽ/dt = s̃ − (Λ + L1) ẽ and
    ds̃/dt = Λ dẽ/dt − (M⁻¹Kp + L2) ẽ − ẍm: derived from (3), (32) and (33), checked on the
    recorded signals with derivatives by central differences (every term of (33) and (32)
    enters; C, D and g cancel only if the law and the observer use them alike)."""
    ds = nominal["dynamic"]
    g = load_scenario("paper/nominal").gains("dynamic")
    p = elsync.plants.cybership2()
    dt = float(ds.time[1] - ds.time[0])
    x, xd = per_dof(ds, "follower_position").values, per_dof(ds, "follower_velocity").values
    xm, xm_dot = per_dof(ds, "leader_position").values, per_dof(ds, "leader_velocity").values
    e = x - xm
    s = (xd - xm_dot) + e @ g["lam"].T
    e_t, s_t = e - per_dof(ds, "e_hat").values, s - per_dof(ds, "s_hat").values
    de, dst, xm_ddot = (_central_difference(a, dt) for a in (e_t, s_t, xm_dot))
    L3 = g["lam"] + g["L1"]
    worst_e = worst_s = 0.0
    for k in range(100, len(ds.time) - 2, 37):
        lhs_e, rhs_e = de[k], s_t[k] - L3 @ e_t[k]
        rhs_s = g["lam"] @ de[k] - (np.linalg.solve(p.M(x[k]), g["Kp"]) + g["L2"]) @ e_t[k] - xm_ddot[k]
        worst_e = max(worst_e, np.abs(lhs_e - rhs_e).max() / (1e-3 + np.abs(rhs_e).max()))
        worst_s = max(worst_s, np.abs(dst[k] - rhs_s).max() / (1e-3 + np.abs(rhs_s).max()))
    assert worst_e < 1e-5 and worst_s < 1e-5, (worst_e, worst_s)
    assert np.abs(e_t[100:]).max() > 1e-3  # the observer errors are not trivially zero


def test_dynamic_observer_estimates_converge_for_unaccelerated_leader():
    """Theorem 4 with ẍm = 0 (straight line at constant speed): the ultimate bound is zero."""
    ds = elsync.run("paper/nominal", scheme="dynamic", t_end=400.0, **{"leader.reference.amplitude": 0.0})
    last = slice(390, 400)
    est_p = np.abs(per_dof(ds, "leader_position_estimate") - per_dof(ds, "leader_position")).sel(time=last).max()
    est_v = np.abs(per_dof(ds, "leader_velocity_estimate") - per_dof(ds, "leader_velocity")).sel(time=last).max()
    assert float(est_p) < 1e-5 and float(est_v) < 1e-5


@pytest.mark.parametrize("scheme", SCHEMES)
def test_follower_sees_only_the_measured_leader_position(scheme):
    """The follower's force must not depend on the leader's velocity, controller gains or
    reference; the leader's position reaches it only through the measurement."""
    sc = load_scenario("paper/nominal")
    spec = coordination_spec(sc, scheme)
    tau = dict((sig.name, expr) for sig, expr in spec.signals)["tau"]
    X = spec.X
    vm = X[spec.state_index("vm")]
    assert not any(ca.depends_on(tau, vm[i]) for i in range(3))
    P = spec.params.symbol()
    for name, (off, size, _) in spec.params._slots.items():  # white-box: the information structure
        if name.startswith(("leader.", "reference.")):
            assert not any(ca.depends_on(tau, P[i]) for i in range(off, off + size)), name
    xm = X[spec.state_index("xm")]
    assert any(ca.depends_on(tau, xm[i]) for i in range(3))  # through y_m, as it should


def test_same_seed_bit_identical_result_file(tmp_path):
    paths = []
    for i in range(2):
        ds = elsync.run("paper/nominal", scheme="dynamic", seed=7, t_end=5.0,
                        **{"noise.enabled": True, "disturbances.force.enabled": True})  # fmt: skip
        paths.append(elsync.save(ds, tmp_path / f"r{i}.nc"))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    other = elsync.run("paper/nominal", scheme="dynamic", seed=8, t_end=5.0,
                       **{"noise.enabled": True, "disturbances.force.enabled": True})  # fmt: skip
    assert not np.array_equal(per_dof(other, "tau").values, per_dof(ds, "tau").values)


def test_backward_difference_is_the_difference_of_the_samples():
    """v̂_k = (y_k − y_{k−1}) / h on the recorded measurements, exactly; and the scheme refuses a
    continuous-time loop, naming what to set."""
    import elsync
    from elsync.errors import InputError

    ds = elsync.run("paper/noise-sampled", scheme="difference", seed=1, t_end=2.0)
    y, v = per_dof(ds, "leader_position_measured").values, per_dof(ds, "leader_velocity_estimate").values
    h = float(ds.attrs["dt"])
    np.testing.assert_allclose(v[1:], (y[1:] - y[:-1]) / h, rtol=1e-12, atol=1e-9)
    with pytest.raises(InputError, match="follower.sampled = true"):
        elsync.run("paper/noise", scheme="difference", t_end=2.0)
