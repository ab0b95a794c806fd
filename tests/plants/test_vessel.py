import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elsync.errors import InputError
from elsync.plants import Cybership2Params, check_properties, cybership2
from elsync.plants.vessel import rotation, skew_r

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
