"""The leader's references against their closed forms and their derivatives against differences;
computed torque against the linear error dynamics it is designed to impose."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from elsync.control import computed_torque, path_reference, sine_reference
from elsync.plants import cybership2
from elsync.plants.arm import planar2

pytestmark = pytest.mark.mutation


def _fun(refs):
    t = ca.SX.sym("t")
    return ca.Function("ref", [t], list(refs(t)))


def _check_derivatives(f, times, h=1e-5):
    for tk in times:
        x, xd, xdd = (np.asarray(o).ravel() for o in f(tk))
        xp, xdp, _ = (np.asarray(o).ravel() for o in f(tk + h))
        xm, xdm, _ = (np.asarray(o).ravel() for o in f(tk - h))
        np.testing.assert_allclose(xd, (xp - xm) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(xdd, (xdp - xdm) / (2 * h), atol=1e-7)


def test_sine_reference_is_the_papers_path():
    """Section 4: ``N = U t``, ``E = a sin(ϖ t)``, heading along the path's tangent."""
    U, varpi, a = 0.2, 0.1, 3.0
    f = _fun(lambda t: sine_reference(t, U, varpi, a))
    for tk in (0.0, 7.3, 31.0):
        x = np.asarray(f(tk)[0]).ravel()
        np.testing.assert_allclose(x, [U * tk, a * np.sin(varpi * tk), np.arctan2(a * varpi * np.cos(varpi * tk), U)],
                                   atol=1e-15)  # fmt: skip
    _check_derivatives(f, (0.0, 7.3, 31.0))


@pytest.mark.parametrize("kind", ["circle", "eight"])
def test_workspace_paths(kind):
    """About the centre ``c``, in the plane of the first two coordinates: a circle
    ``r (cos ωt, sin ωt)``, a figure eight ``r (sin ωt, ½ sin 2ωt)``; the other coordinates stay."""
    c, r, w = ca.DM([0.5, 0.2, -0.3]), 0.1, 0.8
    f = _fun(lambda t: path_reference(t, kind, c, r, w))
    for tk in (0.0, 1.1, 4.0):
        u, v = ((np.cos(w * tk), np.sin(w * tk)) if kind == "circle"
                else (np.sin(w * tk), 0.5 * np.sin(2 * w * tk)))  # fmt: skip
        np.testing.assert_allclose(np.asarray(f(tk)[0]).ravel(), [0.5 + r * u, 0.2 + r * v, -0.3], atol=1e-15)
    _check_derivatives(f, (0.0, 1.1, 4.0))


@pytest.mark.parametrize("which", ["ship", "arm"])
def test_computed_torque_imposes_the_linear_error_dynamics(which):
    """With the plant's own model, ``ẍ = ẍ_d − K_d (ẋ − ẋ_d) − K_p (x − x_d)`` at any state:
    the tracking error obeys ``ë + K_d ė + K_p e = 0`` (for the arm in operational space,
    evaluated at its joints)."""
    rng = np.random.default_rng(6)
    Kp, Kd = np.diag([2.0, 3.0, 1.5]), np.diag([1.0, 2.5, 0.7])
    if which == "ship":
        plant = cybership2()
        x, nu = rng.normal(size=3), rng.normal(size=3) * 0.3
        xd, xd_dot, xd_ddot = rng.normal(size=(3, 3))
        xdot = np.asarray(ca.evalf(plant.velocity(ca.DM(x), ca.DM(nu)))).ravel()
        tau = computed_torque(plant, ca.DM(x), ca.DM(xdot), *(ca.DM(v) for v in (xd, xd_dot, xd_ddot)), Kp, Kd)
        _, nu_dot = plant.forward(ca.DM(x), ca.DM(nu), plant.native_force(ca.DM(x), tau))
        R = np.asarray(ca.evalf(plant.J(ca.DM(x))))
        r = nu[2]
        xddot = R @ np.asarray(ca.evalf(nu_dot)).ravel() + R @ np.array([[0, -r, 0], [r, 0, 0], [0, 0, 0]]) @ nu
    else:
        arm = planar2()
        Kp, Kd = Kp[:2, :2], Kd[:2, :2]
        q, qd = np.array([0.4, 1.1]), np.array([0.3, -0.5])
        x, xdot = arm.pose(q), arm.jacobian(q) @ qd
        xd, xd_dot, xd_ddot = rng.normal(size=(3, 2))
        tau = computed_torque(arm.operational, ca.DM(x), ca.DM(xdot), *(ca.DM(v) for v in (xd, xd_dot, xd_ddot)),
                              Kp, Kd, at=ca.DM(q))  # fmt: skip
        _, qdd = arm.forward(ca.DM(q), ca.DM(qd), arm.operational.native_force(ca.DM(q), tau))
        xddot = arm.jacobian(q) @ np.asarray(ca.evalf(qdd)).ravel() + arm.jacobian_dot(q, qd) @ qd
    expected = xd_ddot - Kd @ (xdot - xd_dot) - Kp @ (x - xd)
    np.testing.assert_allclose(xddot, expected, rtol=1e-9, atol=1e-9)
