"""Each scheme in closed loop with a linear plant and a leader whose motion is a polynomial in
time, against the steady states its error dynamics predict (derived below from the paper's
equations, not from the code). Non-diagonal, non-commuting gains and a plant with damping make
every term of every equation count: a dropped term or a flipped sign moves a steady state or
makes the loop diverge.

Plant: ``M ẍ + D ẋ + g(x) = τ`` (constant ``M``, ``D``, ``C = 0``; ``g`` a spring and a constant
load, which the laws compensate exactly, so the steady states do not depend on it). Leader:
``y(t) = y0 + V t + ½ a t²``, measured exactly.
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from elsync import schemes
from elsync.observers import Gains
from elsync.plants.base import ELPlant
from elsync.sim.integrate import rk4

pytestmark = pytest.mark.mutation

M = np.array([[2.0, 0.3], [0.3, 3.0]])
D = np.array([[0.5, 0.1], [0.1, 1.0]])
GAINS = Gains(
    L1=np.array([[2.0, 0.3], [0.3, 1.5]]),
    L2=np.array([[1.5, 0.2], [0.2, 1.0]]),
    lam=np.array([[1.0, 0.1], [0.1, 0.8]]),
    Kp=np.array([[4.0, 0.5], [0.5, 3.0]]),
    Kd=np.array([[3.0, 0.2], [0.2, 2.0]]),
)
Y0 = np.array([0.5, -0.3])
X0 = np.array([-0.4, 0.6])


K_SPRING, LOAD = np.array([[0.6, 0.1], [0.1, 0.4]]), np.array([0.5, -0.8])


def _plant() -> ELPlant:
    return ELPlant.from_expressions(
        "linear", 2, M=lambda x: ca.SX(M), C=lambda x, xd: ca.SX.zeros(2, 2), D=lambda x, xd: ca.SX(D),
        g=lambda x: ca.SX(K_SPRING) @ x + ca.SX(LOAD),
    )


def _simulate(scheme: str, V, a, t_end: float = 40.0, h: float = 0.01, gains=GAINS) -> dict:
    """The closed loop stepped by RK4; returns the final values of time, states and outputs."""
    plant, obs = _plant(), schemes.get(scheme)
    t, x, v = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("v", 2)
    S = {s: ca.SX.sym(s, 2) for s in obs.state_names}
    y = Y0 + np.asarray(V) * t + 0.5 * np.asarray(a) * t**2
    out = obs.evaluate(plant, gains, y, x, v, S)
    _, acc = plant.forward(x, v, out.tau)
    Z = ca.vertcat(x, v, *S.values())
    rhs = ca.vertcat(v, acc, *(out.state_dot[s] for s in S))
    step = ca.Function("step", [t, Z], [rk4(rhs, t, Z, h)])
    y0 = ca.Function("y0", [t], [y])(0)
    init = obs.initial_state(np.asarray(y0).ravel(), X0, np.zeros(2))
    z = np.concatenate([X0, np.zeros(2), *(np.asarray(init[s], float).ravel() for s in S)])
    steps = int(round(t_end / h))
    for k in range(steps):
        z = np.asarray(step(k * h, z)).ravel()
    probe = ca.Function("probe", [t, Z], [y, out.tau, out.leader_position_estimate, out.leader_velocity_estimate])
    T = steps * h
    y_T, tau, est_p, est_v = (np.asarray(o).ravel() for o in probe(T, z))
    states = {s: z[4 + 2 * i : 6 + 2 * i] for i, s in enumerate(S)}
    return {"t": T, "x": z[:2], "xdot": z[2:4], "y": y_T, "ydot": np.asarray(V) + np.asarray(a) * T,
            "tau": tau, "est_p": est_p, "est_v": est_v, **states}  # fmt: skip


def test_kinematic_scheme_with_a_constant_velocity_leader():
    """Virtual system (11): ėv = −L1 ev − L2 z − ẋm, ż = ev, so with ẋm = V constant the steady
    state is ev = 0, z = −L2⁻¹ V, and ẋv = V: the estimates become exact. Closed loop (21),
    M ṡ + D s + Kd s + Kp e = −M L1 V: at rest, s = ė + Λ e = Λ e, so
    e = −[(D + Kd) Λ + Kp]⁻¹ M L1 V — a standing coordination error that the integral action
    of the virtual system does not remove."""
    V = np.array([0.3, -0.2])
    r = _simulate("kinematic", V, [0.0, 0.0])
    g = GAINS
    np.testing.assert_allclose(r["xv"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["z"], -np.linalg.solve(g.L2, V), atol=1e-8)
    np.testing.assert_allclose(r["est_p"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["est_v"], V, atol=1e-8)
    e = r["x"] - r["xv"]
    expected = -np.linalg.solve((D + g.Kd) @ g.lam + g.Kp, M @ g.L1 @ V)
    np.testing.assert_allclose(e, expected, atol=1e-8)
    assert np.abs(expected).min() > 0.01  # the error is real, not a rounding
    # and the follower moves with the leader: ẋ = V, τ = D V (no acceleration, only damping)
    np.testing.assert_allclose(r["xdot"], V, atol=1e-8)
    np.testing.assert_allclose(r["tau"], D @ V + K_SPRING @ r["x"] + LOAD, atol=1e-8)


def test_kinematic_virtual_system_with_a_constant_acceleration_leader():
    """Virtual system (11)–(12) with ẍm = a: ëv + L1 ėv + L2 ev = −a, so ev → −L2⁻¹ a and
    ėv → 0: the virtual velocity ẋv tracks the leader's exactly."""
    a = np.array([0.04, -0.03])
    r = _simulate("kinematic", [0.1, 0.0], a)
    np.testing.assert_allclose(r["xv"] - r["y"], -np.linalg.solve(GAINS.L2, a), atol=1e-8)
    np.testing.assert_allclose(r["est_v"], r["ydot"], atol=1e-8)


def test_dynamic_scheme_with_a_constant_velocity_leader():
    """Theorem 4 with ẍm = 0: the ultimate bound is zero. Every error goes to zero: e, ê, ŝ, and
    the estimates x̂m = x − ê, ẋ̂m = ẋ − ŝ + Λ ê (38) become exact; τ = D V."""
    V = np.array([0.3, -0.2])
    r = _simulate("dynamic", V, [0.0, 0.0], t_end=60.0)
    np.testing.assert_allclose(r["x"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["e_hat"], 0, atol=1e-8)
    np.testing.assert_allclose(r["s_hat"], 0, atol=1e-8)
    np.testing.assert_allclose(r["est_p"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["est_v"], V, atol=1e-8)
    np.testing.assert_allclose(r["tau"], D @ V + K_SPRING @ r["x"] + LOAD, atol=1e-8)


def test_dynamic_scheme_with_a_constant_acceleration_leader():
    """Error dynamics of (33) with (32) and the exact model (ẽ = e − ê, s̃ = s − ŝ):
    dẽ/dt = s̃ − (Λ + L1) ẽ and ds̃/dt = Λ dẽ/dt − (M⁻¹Kp + L2) ẽ − ẍm. With ẍm = a the steady
    state is ẽ = −(M⁻¹Kp + L2)⁻¹ a, s̃ = (Λ + L1) ẽ; and from M ṡ = −M a − (D + Kd) ŝ − Kp e
    with s = Λ e at rest, ŝ = Λ e − s̃:  e = [Kp + (D + Kd) Λ]⁻¹ [(D + Kd) s̃ − M a]."""
    a = np.array([0.04, -0.03])
    r = _simulate("dynamic", [0.1, 0.0], a, t_end=60.0)
    g = GAINS
    e = r["x"] - r["y"]
    e_tilde = e - r["e_hat"]
    e_tilde_ss = -np.linalg.solve(np.linalg.solve(M, g.Kp) + g.L2, a)
    np.testing.assert_allclose(e_tilde, e_tilde_ss, atol=1e-8)
    s_tilde = (g.lam + g.L1) @ e_tilde_ss
    np.testing.assert_allclose(r["s_hat"], g.lam @ e - s_tilde, atol=1e-8)
    expected_e = np.linalg.solve(g.Kp + (D + g.Kd) @ g.lam, (D + g.Kd) @ s_tilde - M @ a)
    np.testing.assert_allclose(e, expected_e, atol=1e-8)
    assert np.abs(expected_e).min() > 1e-3
    # the leader's estimates (38) carry the observer error: x̂m − xm = e − ê = ẽ, and
    # ẋ̂m − ẋm = (ẋ − ŝ + Λ ê) − ẋm = s̃ − Λ ẽ = L1 ẽ
    np.testing.assert_allclose(r["est_p"] - r["y"], e_tilde_ss, atol=1e-8)
    np.testing.assert_allclose(r["est_v"] - r["ydot"], g.L1 @ e_tilde_ss, atol=1e-8)


@pytest.mark.parametrize("accelerating", [False, True])
def test_high_gain_observer_is_exact_for_a_quadratic_leader(accelerating):
    """A third-order observer with a triple pole at −1/ε tracks an input whose third derivative
    is zero without error (its error ỹ = y − ξ1 obeys a homogeneous, stable ODE: ỹ → 0, ξ2 → ẏ,
    ξ3 → ÿ); certainty equivalence then makes the coordination law (32) exact: e, s → 0 and
    τ = M ÿ + D ẏ + g."""
    V, a = np.array([0.3, -0.2]), np.array([0.04, -0.03]) if accelerating else np.zeros(2)
    gains = SimpleNamespace(**vars(GAINS), eps=0.2)
    r = _simulate("highgain", V, a, gains=gains)
    np.testing.assert_allclose(r["xi1"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["xi2"], r["ydot"], atol=1e-8)
    np.testing.assert_allclose(r["xi3"], a, atol=1e-8)
    np.testing.assert_allclose(r["x"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["tau"], M @ a + D @ r["ydot"] + K_SPRING @ r["x"] + LOAD, atol=1e-7)


def test_filtered_derivative_lags_by_two_zeta_over_omega():
    """``ÿf = ω² (y − yf) − 2ζω ẏf`` driven by a ramp ``y = y0 + V t``: ẏf → V exactly and
    yf → y − (2ζ/ω) V (the filter's velocity lag), ÿf → 0; the law is then exact: e → 0."""
    V = np.array([0.3, -0.2])
    gains = SimpleNamespace(**vars(GAINS), omega=1.5, zeta=0.7)
    r = _simulate("derivative", V, [0.0, 0.0], gains=gains)
    np.testing.assert_allclose(r["vf"], V, atol=1e-8)
    np.testing.assert_allclose(r["yf"], r["y"] - 2 * 0.7 / 1.5 * V, atol=1e-8)
    np.testing.assert_allclose(r["x"], r["y"], atol=1e-8)
    np.testing.assert_allclose(r["est_v"], V, atol=1e-8)


def test_backward_differences_of_a_quadratic():
    """For samples of ``y = ½ a t²``: ``(y_k − y_{k−1})/h = a (t_k − h/2)`` and
    ``(y_k − 2 y_{k−1} + y_{k−2})/h² = a``, exactly; the samples shift by one each step."""
    obs, plant, h = schemes.get("difference"), _plant(), 0.05
    a = np.array([0.4, -0.3])
    y = [0.5 * a * (k * h) ** 2 for k in range(4)]
    states = {"y1": ca.DM(y[1]), "y2": ca.DM(y[0])}
    out = obs.evaluate(plant, GAINS, ca.DM(y[2]), ca.DM(X0), ca.DM.zeros(2), states, h=h)
    np.testing.assert_allclose(np.asarray(out.leader_velocity_estimate).ravel(), a * (2 * h - h / 2), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(out.state_next["y1"]).ravel(), y[2], rtol=0)
    np.testing.assert_allclose(np.asarray(out.state_next["y2"]).ravel(), y[1], rtol=0)
    np.testing.assert_allclose(np.asarray(out.leader_position_estimate).ravel(), y[2], rtol=0)
    # â = a: the force is the high-gain observer's with the same estimates (both are (32) by
    # certainty equivalence), ξ2 = v̂ and ξ3 = a
    hgo = schemes.get("highgain").evaluate(plant, SimpleNamespace(**vars(GAINS), eps=0.2), ca.DM(y[2]), ca.DM(X0),
                                       ca.DM.zeros(2), {"xi1": ca.DM(y[2]), "xi2": ca.DM(a * (2 * h - h / 2)),
                                                        "xi3": ca.DM(a)})  # fmt: skip
    np.testing.assert_allclose(np.asarray(ca.evalf(out.tau)).ravel(), np.asarray(ca.evalf(hgo.tau)).ravel(), rtol=1e-12)
    init = obs.initial_state(ca.DM(y[0]), X0, np.zeros(2))
    assert np.array_equal(np.asarray(init["y1"]).ravel(), y[0]) and np.array_equal(np.asarray(init["y2"]).ravel(), y[0])


def _state_matrix(scheme: str, gains) -> tuple[np.ndarray, list[str]]:
    """``∂(state rates)/∂(states)`` of a one-DOF estimator (its dynamics with the measurement fixed)."""
    obs = schemes.get(scheme)
    y, x, v = ca.SX.sym("y"), ca.SX.sym("x"), ca.SX.sym("v")
    S = {s: ca.SX.sym(s) for s in obs.state_names}
    plant = ELPlant.from_expressions("unit", 1, M=lambda q: ca.SX(1), C=lambda q, qd: ca.SX(0))
    out = obs.evaluate(plant, gains, y, x, v, S)
    f = ca.vertcat(*(out.state_dot[s] for s in S))
    return np.asarray(ca.evalf(ca.jacobian(f, ca.vertcat(*S.values())))), list(S)


def test_estimators_have_the_poles_they_are_designed_with():
    """High-gain observer: a triple pole at −1/ε, ``(s + 1/ε)³``; filtered derivative:
    ``s² + 2ζω s + ω²``; virtual system (11): ``s² + L1 s + L2`` (one DOF)."""
    one = {k: np.array([[v]]) for k, v in (("L1", 1.7), ("L2", 0.9), ("lam", 1.0), ("Kp", 1.0), ("Kd", 1.0))}
    eps, omega, zeta = 0.3, 1.5, 0.6
    A, _ = _state_matrix("highgain", SimpleNamespace(**one, eps=eps))
    np.testing.assert_allclose(np.poly(A), [1, 3 / eps, 3 / eps**2, 1 / eps**3], rtol=1e-12)
    A, _ = _state_matrix("derivative", SimpleNamespace(**one, omega=omega, zeta=zeta))
    np.testing.assert_allclose(np.poly(A), [1, 2 * zeta * omega, omega**2], rtol=1e-12)
    A, _ = _state_matrix("kinematic", SimpleNamespace(**one))
    np.testing.assert_allclose(np.poly(A), [1, 1.7, 0.9], rtol=1e-12)


@pytest.mark.parametrize("scheme", ["kinematic", "dynamic", "highgain", "derivative"])
def test_every_scheme_starts_at_rest_on_the_first_measurement(scheme):
    """At t = 0 the estimate of the leader's position is its first measurement and every
    internal rate state is zero (the virtual system's integral, ŝ, the observers' velocity and
    acceleration states)."""
    obs = schemes.get(scheme)
    y0, xdot0 = np.array([0.0, -1.1]), np.array([0.2, 0.3])  # a zero coordinate, as a ship's start has
    init = {k: np.asarray(v, float).ravel() for k, v in obs.initial_state(y0, X0, xdot0).items()}
    gains = SimpleNamespace(**vars(GAINS), eps=0.2, omega=1.5, zeta=0.7)
    out = obs.evaluate(_plant(), gains, ca.DM(y0), ca.DM(X0), ca.DM(xdot0), {k: ca.DM(v) for k, v in init.items()})
    np.testing.assert_allclose(np.asarray(ca.evalf(out.leader_position_estimate)).ravel(), y0, atol=1e-15)
    rates = {"kinematic": ["z"], "dynamic": ["s_hat"], "highgain": ["xi2", "xi3"], "derivative": ["vf"]}[scheme]
    for name in rates:
        np.testing.assert_array_equal(init[name], 0.0)
    if scheme == "dynamic":  # ê(0) = e(0): no observer error at the start
        np.testing.assert_allclose(init["e_hat"], X0 - y0, atol=0)


@pytest.mark.parametrize("scheme", ["kinematic", "dynamic", "highgain", "derivative", "difference"])
def test_the_law_is_evaluated_at_the_configuration_it_is_given(scheme):
    """An arm's model depends on its joints ``q``, not on the pose ``x`` alone: every scheme
    evaluates its model at ``at``. The force equals the one computed with a model frozen at
    ``q`` (whatever configuration that one is asked for)."""
    from elsync.plants.arm import planar2

    op = planar2().operational
    q0 = np.array([0.4, 1.1])
    frozen = ELPlant.from_expressions(
        "frozen", 2, M=lambda x: ca.SX(op.M(q0)), C=lambda x, xd: op.C(ca.DM(q0), xd),
        D=lambda x, xd: op.D(ca.DM(q0), xd), g=lambda x: ca.SX(op.g(q0)),
    )  # fmt: skip
    obs = schemes.get(scheme)
    x, xdot, y = ca.DM(op.arm.pose(q0)), ca.DM([0.1, -0.2]), ca.DM([0.75, 0.55])
    states = {k: ca.DM(np.full(2, 0.05 * (i + 1))) for i, k in enumerate(obs.state_names)}
    gains = SimpleNamespace(**vars(GAINS), eps=0.2, omega=1.5, zeta=0.7)
    h = {"h": 0.01} if scheme == "difference" else {}
    out = obs.evaluate(op, gains, y, x, xdot, states, at=ca.DM(q0), **h)
    out_frozen = obs.evaluate(frozen, gains, y, x, xdot, states, **h)

    def num(e) -> np.ndarray:
        return np.asarray(ca.evalf(e)).ravel()

    np.testing.assert_allclose(num(out.tau), num(out_frozen.tau), rtol=1e-12, atol=1e-12)
    for k in out.state_dot:
        np.testing.assert_allclose(num(out.state_dot[k]), num(out_frozen.state_dot[k]), rtol=1e-12, atol=1e-12)
