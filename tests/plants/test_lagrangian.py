import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elsync.errors import InputError
from elsync.plants import ELPlant, check_properties

m1, m2, l1, lc1, lc2, I1, I2, G = 1.0, 0.8, 1.0, 0.5, 0.4, 0.1, 0.05, 9.81


def arm_inertia(q):
    a = I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2)
    b = m2 * l1 * lc2
    d = I2 + m2 * lc2**2
    c2 = ca.cos(q[1])
    return ca.vertcat(ca.horzcat(a + 2 * b * c2, d + b * c2), ca.horzcat(d + b * c2, d))


def arm_potential(q):
    return G * ((m1 * lc1 + m2 * l1) * ca.sin(q[0]) + m2 * lc2 * ca.sin(q[0] + q[1]))


def arm() -> ELPlant:
    return ELPlant.from_lagrangian("arm2", 2, inertia=arm_inertia, potential=arm_potential)


angles = st.floats(-np.pi, np.pi)
rates = st.floats(-3, 3)


@settings(max_examples=40, deadline=None)
@given(q1=angles, q2=angles, w1=rates, w2=rates)
def test_two_link_arm_gets_textbook_C_and_g(q1, q2, w1, w2):
    """Spong & Vidyasagar's closed form: C = b sin q2 [[-q̇2, -(q̇1+q̇2)], [q̇1, 0]]."""
    p = arm()
    b = m2 * l1 * lc2
    s2 = np.sin(q2)
    C_ref = b * s2 * np.array([[-w2, -(w1 + w2)], [w1, 0.0]])
    g_ref = G * np.array([(m1 * lc1 + m2 * l1) * np.cos(q1) + m2 * lc2 * np.cos(q1 + q2),
                          m2 * lc2 * np.cos(q1 + q2)])  # fmt: skip
    np.testing.assert_allclose(p.C([q1, q2], [w1, w2]), C_ref, atol=1e-12)
    np.testing.assert_allclose(p.g([q1, q2]), g_ref, atol=1e-12)


def test_pendulum_with_polynomial_damping():
    m, l, b, c = 2.0, 0.5, 0.3, 0.7
    p = ELPlant.from_lagrangian(
        "pendulum", 1, inertia=lambda q: m * l**2 * ca.SX.eye(1),
        potential=lambda q: -m * G * l * ca.cos(q[0]),
        dissipation=lambda q, qd: 0.5 * b * qd[0] ** 2 + c / 3 * ca.fabs(qd[0]) ** 3,
    )  # fmt: skip
    for qd in (-2.0, -0.3, 0.0, 1.7):
        d = p.D([0.2], [qd]) @ [qd]
        np.testing.assert_allclose(d, [b * qd + c * abs(qd) * qd], atol=1e-12)
    np.testing.assert_allclose(p.g([0.4]), [m * G * l * np.sin(0.4)], atol=1e-12)
    report = check_properties(p, samples=50)
    assert report.ok and report["Assumption 1"].value >= b - 1e-12


def test_checker_passes_lagrangian_arm():
    report = check_properties(arm(), samples=200, seed=3)
    assert report.ok, report.table()
    assert report["P3 symmetry"].applies and report["P3 symmetry"].value < 1e-12


def _explicit(C_fun) -> ELPlant:
    x, xd = ca.SX.sym("x", 2), ca.SX.sym("xd", 2)
    C_true = ca.Function("c", [x, xd], [arm().C(x, xd)])
    return ELPlant.from_expressions("broken", 2, M=arm_inertia, C=lambda q, qd: C_fun(C_true(q, qd)))


def test_checker_flags_transposed_coriolis():
    # Cᵀ keeps Ṁ − 2C skew (Ṁ = C + Cᵀ), but gives the wrong Coriolis vector
    report = check_properties(_explicit(lambda C: C.T), samples=100)
    assert report["P2 skew"].holds
    assert not report["Coriolis vector"].holds and not report.ok


def test_checker_flags_scaled_coriolis():
    report = check_properties(_explicit(lambda C: 2 * C), samples=100)
    assert not report["P2 skew"].holds and report["P2 skew"].value > 1e-3


def test_bad_plants_refused():
    with pytest.raises(InputError, match="not symmetric"):
        ELPlant.from_expressions("b", 2, M=lambda q: ca.SX([[1, 0.5], [0, 1]]), C=lambda q, qd: ca.SX.zeros(2, 2))
    with pytest.raises(InputError, match="not positive definite"):
        ELPlant.from_expressions("b", 2, M=lambda q: ca.SX([[1, 0], [0, -1]]), C=lambda q, qd: ca.SX.zeros(2, 2))
    with pytest.raises(InputError, match="C must be an 2x2 matrix"):
        ELPlant.from_expressions("b", 2, M=lambda q: ca.SX.eye(2), C=lambda q, qd: ca.SX.zeros(3, 3))
