"""The RK4 step against what the classical tableau must give: the degree-4 Taylor polynomial
of ``exp(hλ)`` on a linear system, Simpson's rule on a time-only right-hand side, and the
weights 1/6, 2/6, 2/6, 1/6 on per-stage inputs."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from elsync.sim.integrate import rk4, rk4_stages

pytestmark = pytest.mark.mutation


def _eval(expr, *pairs) -> np.ndarray:
    for sym, val in pairs:
        expr = ca.substitute(expr, sym, ca.DM(val))
    return np.asarray(ca.evalf(expr)).ravel()


def test_linear_system_step_is_the_taylor_polynomial_of_the_exponential():
    lam = np.array([-3.0, 0.5, -0.2 + 0.0, 2.0])
    t, z = ca.SX.sym("t"), ca.SX.sym("z", 4)
    h = 0.1
    step, stages = rk4_stages(ca.DM(lam) * z, t, z, h)
    z0 = np.array([1.0, -2.0, 0.5, 3.0])
    w = h * lam
    np.testing.assert_allclose(_eval(step, (z, z0), (t, 0.0)), (1 + w + w**2 / 2 + w**3 / 6 + w**4 / 24) * z0,
                               rtol=1e-14)  # fmt: skip
    z2 = z0 + h / 2 * lam * z0
    z3 = z0 + h / 2 * lam * z2
    z4 = z0 + h * lam * z3
    for got, want in zip(stages, (z0, z2, z3, z4), strict=True):
        np.testing.assert_allclose(_eval(got, (z, z0)), want, rtol=1e-14)


def test_time_only_right_hand_side_is_simpsons_rule():
    """``ż = f(t)``: the step is Simpson's rule over [t, t + h], exact for cubics."""
    t, z = ca.SX.sym("t"), ca.SX.sym("z")
    h, t0 = 0.3, 1.7
    f = 4 * t**3 - 3 * t**2 + 2 * t + 5

    def F(s):
        return s**4 - s**3 + s**2 + 5 * s

    got = _eval(rk4(f, t, z, h), (z, 2.0), (t, t0))
    assert got[0] == pytest.approx(2.0 + F(t0 + h) - F(t0), rel=1e-14)


def test_per_stage_inputs_get_the_classical_weights():
    """``ż = u`` with ``u`` given at each stage: ``z + h (u1 + 2 u2 + 2 u3 + u4) / 6``."""
    t, z, u = ca.SX.sym("t"), ca.SX.sym("z"), ca.SX.sym("u")
    us = [ca.SX.sym(f"u{i}") for i in range(4)]
    h = 0.2
    step = rk4(u + 0 * z, t, z, h, given=(u, us))
    vals = [1.0, 10.0, 100.0, 1000.0]
    got = _eval(step, (z, 0.5), (t, 0.0), *zip(us, vals, strict=True))
    assert got[0] == pytest.approx(0.5 + h * (1 + 20 + 200 + 1000) / 6, rel=1e-14)
