import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elsync.errors import InputError
from elsync.plants import Cybership2Params, check_properties, cybership2
from elsync.plants.vessel import rotation, skew_r

pytestmark = pytest.mark.mutation

# EQUATIONS.md, Skjetne, Smogeli and Fossen (2004)
PUBLISHED = {
    "m": 23.8, "Iz": 1.76, "xg": 0.046, "X_udot": -2.0, "Y_vdot": -10.0, "Y_rdot": 0.0,
    "N_vdot": 0.0, "N_rdot": -1.0, "X_u": -0.72253, "X_absu_u": -1.32742, "X_uuu": -5.86643,
    "Y_v": -0.88965, "Y_absv_v": -36.47287, "Y_absr_v": -0.805, "Y_r": -7.250,
    "Y_absv_r": -0.845, "Y_absr_r": -3.450, "N_v": 0.03130, "N_absv_v": 3.95645,
    "N_absr_v": 0.130, "N_r": -1.900, "N_absv_r": 0.080, "N_absr_r": -0.750,
}  # fmt: skip

finite = st.floats(-3, 3, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


def test_parameters_frozen_to_published_digits():
    p = Cybership2Params()
    values = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name != "source"}
    assert values == PUBLISHED
    assert "Skjetne" in p.source and "2004" in p.source
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m = 1.0


def test_body_inertia_matches_published_matrix():
    p = Cybership2Params()
    M = p.M_RB() + p.M_A()
    expected = np.array([[25.8, 0, 0], [0, 33.8, 23.8 * 0.046], [0, 23.8 * 0.046, 2.76]])
    np.testing.assert_allclose(M, expected, rtol=0, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(x=vec3)
def test_earth_fixed_inertia_symmetric_positive_definite(x):
    M = cybership2().M(x)
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 2.7  # rotation keeps the body eigenvalues


def test_property_checker_on_cybership2():
    report = check_properties(cybership2(), samples=300, seed=1)
    assert report["P1 symmetric"].holds and report["P1 positive"].holds
    assert report["P2 skew"].value < 1e-9
    assert report["Coriolis vector"].holds  # Fossen's C(ν) − M S(r) is the Lagrangian one
    # Cybership II's damping has d23 = -Y_r = 7.25 against d32 = -N_v = -0.031: its symmetric
    # part is indefinite, so Assumption 1 fails for this vessel; the checker must say so.
    assert not report["Assumption 1"].holds and report["Assumption 1"].value < 0


@settings(max_examples=40, deadline=None)
@given(x=vec3, nu=vec3, tau=vec3)
def test_earth_fixed_form_reproduces_body_dynamics(x, nu, tau):
    p = cybership2()
    R = np.asarray(rotation(x[2]), dtype=float)
    nu_s, tau_s = ca.SX.sym("nu", 3), ca.SX.sym("tau", 3)
    body = ca.Function("body", [nu_s, tau_s], [p.body_forward(nu_s, tau_s)])
    nu_dot = np.asarray(body(nu, tau), dtype=float).reshape(-1)
    xdot = R @ nu
    xddot_body = R @ nu_dot + R @ np.asarray(skew_r(nu[2]), dtype=float) @ nu
    rhs = R @ tau - p.C(x, xdot) @ xdot - p.D(x, xdot) @ xdot - p.g(x)
    xddot_earth = np.linalg.solve(p.M(x), rhs)
    np.testing.assert_allclose(xddot_earth, xddot_body, rtol=1e-10, atol=1e-10)


def test_variants_scale_inertia_and_drop_nonlinear_damping():
    base, var = cybership2(), cybership2(inertia_scale=1.5, damping="linear")
    x, xd = np.array([1.0, 2.0, 0.3]), np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(var.M(x), 1.5 * base.M(x), rtol=1e-12)
    np.testing.assert_allclose(var.C(x, xd), 1.5 * base.C(x, xd), rtol=1e-12)
    lin = var.params
    R = np.asarray(rotation(0.3), dtype=float)
    Dl = np.array([[-lin.X_u, 0, 0], [0, -lin.Y_v, -lin.Y_r], [0, -lin.N_v, -lin.N_r]])
    np.testing.assert_allclose(var.D(x, xd), R @ Dl @ R.T, atol=1e-12)
    assert not np.allclose(base.D(x, xd), var.D(x, xd))


def test_numpy_contract_and_shape_errors():
    p = cybership2()
    assert p.M(np.zeros(3)).shape == (3, 3)
    assert p.g(np.zeros(3)).shape == (3,)
    assert p.J([0, 0, 0.5]).shape == (3, 3)
    with pytest.raises(InputError, match="x must be a 1-D array of length 3"):
        p.M(np.zeros(2))
    with pytest.raises(InputError, match="xdot"):
        p.C(np.zeros(3), np.zeros(4))


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_parameters_refused(value):
    with pytest.raises(InputError, match="Cybership2Params.m must be a finite number"):
        Cybership2Params(m=value)


def test_non_symmetric_inertia_refused():
    with pytest.raises(InputError, match="not symmetric"):
        cybership2(Cybership2Params(Y_rdot=-1.0))


def _free_run(ship, x0, nu0, steps: int, h: float = 0.01, tau=None, current=None):
    from elsync.sim.integrate import rk4

    x, v, t = ca.SX.sym("x", 3), ca.SX.sym("v", 3), ca.SX.sym("t")
    extra = {} if current is None else {"current": ca.DM(current), "current_rate": ca.DM.zeros(3)}
    dx, dv = ship.forward(x, v, ca.DM.zeros(3) if tau is None else ca.DM(tau), **extra)
    X = ca.vertcat(x, v)
    traj = ca.Function("s", [X], [rk4(ca.vertcat(dx, dv), t, X, h)]).mapaccum(steps)(np.r_[x0, nu0])
    return np.asarray(traj, dtype=float).T


def test_free_undamped_vessel_keeps_its_momentum():
    """Kirchhoff's equations: without damping or force, the earth-frame linear momentum
    ``R (M ν)_{1,2}`` and the angular momentum about the origin ``(M ν)_3 + N p_E − E p_N`` are
    constant. Checked with a cross-coupled added mass (``Y_ṙ = N_v̇ ≠ 0``, which Cybership II
    does not have) so that every entry of ``C_RB`` and ``C_A`` counts."""
    zero = {f: 0.0 for f in ("X_u", "X_absu_u", "X_uuu", "Y_v", "Y_absv_v", "Y_absr_v", "Y_r", "Y_absv_r",
                             "Y_absr_r", "N_v", "N_absv_v", "N_absr_v", "N_r", "N_absv_r", "N_absr_r")}  # fmt: skip
    ship = cybership2(Cybership2Params(Y_rdot=-0.7, N_vdot=-0.7, **zero))
    traj = _free_run(ship, np.array([1.0, -2.0, 0.4]), np.array([0.4, -0.3, 0.5]), 1500)
    M = ship.params.M_RB() + ship.params.M_A()
    P = traj[:, 3:] @ M.T
    psi = traj[:, 2]
    pN, pE = np.cos(psi) * P[:, 0] - np.sin(psi) * P[:, 1], np.sin(psi) * P[:, 0] + np.cos(psi) * P[:, 1]
    h = P[:, 2] + traj[:, 0] * pE - traj[:, 1] * pN
    for q in (pN, pE, h):
        assert np.ptp(q) < 1e-9 * (1 + np.abs(q).max()), np.ptp(q)
    assert np.ptp(traj[:, 5]) > 0.05  # it does turn


def test_a_uniform_current_carries_the_vessel_along():
    """Galilean invariance of the relative-velocity model (Fossen's Property 8.1): in a constant,
    irrotational current ``V_c`` the motion relative to the water is the motion without current,
    so ``x(t) = x₀(t) + V_c t`` and ``ν(t) − Rᵀ V_c = ν₀(t)``, whatever the force."""
    ship, Vc, tau = cybership2(), np.array([0.15, -0.1, 0.0]), np.array([0.5, 0.2, 0.05])
    x0, nu0 = np.array([0.0, 0.0, 0.3]), np.array([0.3, 0.1, 0.2])
    still = _free_run(ship, x0, nu0, 2000, tau=tau)
    carried = _free_run(ship, x0, nu0 + np.asarray(rotation(0.3), float).T @ Vc, 2000, tau=tau, current=Vc)
    t = 0.01 * np.arange(1, 2001)
    np.testing.assert_allclose(carried[:, :3], still[:, :3] + np.outer(t, Vc), atol=1e-9)
    psi = carried[:, 2]
    nu_c = np.c_[np.cos(psi) * Vc[0] + np.sin(psi) * Vc[1], -np.sin(psi) * Vc[0] + np.cos(psi) * Vc[1], 0 * psi]
    np.testing.assert_allclose(carried[:, 3:] - nu_c, still[:, 3:], atol=1e-9)
    assert np.ptp(psi) > 0.5  # it turns, so the rotating current terms count


def test_damping_force_is_the_sum_of_the_hydrodynamic_derivatives():
    """``−d(ν)`` written by the derivatives' names (Fossen's notation: ``Y_|r|v`` multiplies
    ``|r| v``): X = X_u u + X_|u|u |u|u + X_uuu u³, Y = Y_v v + Y_|v|v |v|v + Y_|r|v |r|v + Y_r r +
    Y_|v|r |v|r + Y_|r|r |r|r, N likewise; the damping matrix times ν must give it."""
    p = Cybership2Params()
    for nu in (np.array([0.5, -0.2, 0.3]), np.array([-0.3, 0.4, -0.6]), np.array([1.2, 0.05, -0.1])):
        u, v, r = nu
        X = p.X_u * u + p.X_absu_u * abs(u) * u + p.X_uuu * u**3
        Y = (p.Y_v * v + p.Y_absv_v * abs(v) * v + p.Y_absr_v * abs(r) * v + p.Y_r * r + p.Y_absv_r * abs(v) * r
             + p.Y_absr_r * abs(r) * r)  # fmt: skip
        N = (p.N_v * v + p.N_absv_v * abs(v) * v + p.N_absr_v * abs(r) * v + p.N_r * r + p.N_absv_r * abs(v) * r
             + p.N_absr_r * abs(r) * r)  # fmt: skip
        d = np.asarray(ca.evalf(p.D(ca.DM(nu)) @ ca.DM(nu))).ravel()
        np.testing.assert_allclose(d, -np.array([X, Y, N]), rtol=1e-13)


def test_force_enters_through_the_body_frame():
    """An earth-frame force ``w`` acts as ``Rᵀ w`` on the body: ``(M_RB + M_A) Δν̇ = Rᵀ w``;
    ``generalized_force`` and ``native_force``, ``velocity`` and ``native_velocity`` are the
    rotation and its inverse."""
    ship, x, nu = cybership2(), ca.DM([1.0, 2.0, 0.8]), ca.DM([0.3, -0.1, 0.2])
    w, tau = np.array([0.4, -0.9, 0.1]), np.array([1.0, 0.5, -0.2])
    R = np.asarray(rotation(0.8), float)
    _, a0 = ship.forward(x, nu, ca.DM(tau))
    _, a1 = ship.forward(x, nu, ca.DM(tau), force=ca.DM(w))
    dnu = np.asarray(ca.evalf(a1 - a0)).ravel()
    np.testing.assert_allclose((ship.params.M_RB() + ship.params.M_A()) @ dnu, R.T @ w, atol=1e-14)
    tau_star = np.asarray(ca.evalf(ship.generalized_force(x, ca.DM(tau)))).ravel()
    np.testing.assert_allclose(tau_star, R @ tau, atol=1e-15)
    back = np.asarray(ca.evalf(ship.native_force(x, ca.DM(tau_star)))).ravel()
    np.testing.assert_allclose(back, tau, atol=1e-15)
    xdot = np.asarray(ca.evalf(ship.velocity(x, nu))).ravel()
    np.testing.assert_allclose(np.asarray(ca.evalf(ship.native_velocity(x, ca.DM(xdot)))).ravel(),
                               np.asarray(nu).ravel(), atol=1e-15)  # fmt: skip


def test_model_labels():
    """What results and the property checker read off a plant: name, source, DOF names and units,
    whether C comes from Christoffel symbols (not for a vessel: Fossen's C), the sampled box."""
    p = cybership2()
    assert p.name == "cybership2" and "Skjetne" in p.source and p.christoffel is False
    assert p.signals.dof_names == ("x", "y", "psi")
    assert p.signals.position_units == ("m", "m", "rad") and p.signals.force_units == ("N", "N", "N m")
    assert cybership2(inertia_scale=2.0).M(np.zeros(3)) == pytest.approx(2.0 * p.M(np.zeros(3)))
    with pytest.raises(InputError, match="xdot must be a 1-D array"):
        p.D(np.zeros(3), np.zeros(2))
    with pytest.raises(InputError, match="^x must be a 1-D array"):
        p.J(np.zeros(2))
    with pytest.raises(InputError, match="^x must be a 1-D array"):
        p.g(np.zeros(2))
    with pytest.raises(InputError, match="^x must be a 1-D array"):
        p.C(np.zeros(2), np.zeros(3))
