import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elsync.errors import InputError
from elsync.plants import ELPlant, check_properties

pytestmark = pytest.mark.mutation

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
    with pytest.raises(InputError, match="C must be a 2x2 matrix"):
        ELPlant.from_expressions("b", 2, M=lambda q: ca.SX.eye(2), C=lambda q, qd: ca.SX.zeros(3, 3))
    # another plant's methods (numbers in, numbers out) where the constructor takes casadi.Functions
    p = ELPlant.from_expressions("b", 2, M=lambda q: ca.SX.eye(2), C=lambda q, qd: ca.SX.zeros(2, 2))
    with pytest.raises(InputError, match=r"^M must be a casadi.Function, got a method; ELPlant.from_expressions"):
        ELPlant("copy", M=p.M, C=p.C, D=p.D, g=p.g, J=p.J, christoffel=True, signals=p.signals, envelope=p.envelope)


def _num(e) -> np.ndarray:
    return np.asarray(ca.evalf(e), dtype=float).squeeze()


def test_power_balance_of_the_forward_dynamics():
    """Along ``M ẍ + C ẋ + D ẋ + g = τ + w`` the energy ``E = ½ ẋᵀ M ẋ + V`` changes at the
    rate ``Ė = ẋᵀ (τ + w) − ẋᵀ d(ẋ)``, exactly (P2 makes ``ẋᵀ (½ Ṁ − C) ẋ`` vanish), with
    ``d = ∂F/∂ẋ`` of the dissipation function itself: checked on the symbolic rates of a plant
    with configuration-dependent damping and gravity."""
    c = lambda q: 0.4 + 0.3 * ca.cos(q[0])  # noqa: E731
    F = lambda q, qd: 0.5 * c(q) * ca.dot(qd, qd) + 0.1 * qd[1] ** 4  # noqa: E731
    p = ELPlant.from_lagrangian("arm2d", 2, inertia=arm_inertia, potential=arm_potential, dissipation=F)
    q, qd, tau, w = (ca.SX.sym(s, 2) for s in ("q", "qd", "tau", "w"))
    dq, dqd = p.forward(q, qd, tau, force=w)
    E = 0.5 * ca.dot(qd, p.M(q) @ qd) + arm_potential(q)
    E_dot = ca.jtimes(E, ca.vertcat(q, qd), ca.vertcat(dq, dqd))
    expected = ca.dot(qd, tau + w) - ca.dot(qd, ca.gradient(F(q, qd), qd))  # d = ∂F/∂q̇, d(0) = 0
    f = ca.Function("f", [q, qd, tau, w], [E_dot, expected])
    rng = np.random.default_rng(2)
    for _ in range(10):
        got, want = (float(v) for v in f(*rng.normal(size=(4, 2))))
        assert got == pytest.approx(want, rel=1e-10, abs=1e-12)


def test_from_expressions_takes_each_matrix_as_given_and_defaults_the_rest():
    M = lambda x: ca.diag(ca.vertcat(2 + ca.sin(x[0]), 3.0))  # noqa: E731
    C = lambda x, xd: ca.SX([[0, 0.1], [-0.1, 0]]) * xd[0]  # noqa: E731
    D = lambda x, xd: ca.diag(ca.vertcat(1 + x[1] ** 2, 0.5 + xd[1] ** 2))  # noqa: E731
    g = lambda x: ca.vertcat(ca.sin(x[0]), x[1] * x[0])  # noqa: E731
    J = lambda x: ca.SX([[1, 0], [0, 1]]) * (1 + 0.1 * x[0])  # noqa: E731
    p = ELPlant.from_expressions("given", 2, M=M, C=C, D=D, g=g, J=J, source="by hand")
    x, xd = np.array([0.3, -0.7]), np.array([1.1, 0.4])
    X, XD = ca.DM(x), ca.DM(xd)
    np.testing.assert_allclose(p.M(x), _num(M(X)), atol=1e-15)
    np.testing.assert_allclose(p.C(x, xd), _num(C(X, XD)), atol=1e-15)
    np.testing.assert_allclose(p.D(x, xd), _num(D(X, XD)), atol=1e-15)
    np.testing.assert_allclose(p.g(x), _num(g(X)), atol=1e-15)
    np.testing.assert_allclose(p.J(x), _num(J(X)), atol=1e-15)
    assert p.name == "given" and p.source == "by hand" and p.christoffel is False
    bare = ELPlant.from_expressions("bare", 2, M=M, C=C)
    np.testing.assert_array_equal(bare.D(x, xd), np.zeros((2, 2)))
    np.testing.assert_array_equal(bare.g(x), np.zeros(2))
    np.testing.assert_array_equal(bare.J(x), np.eye(2))
    assert bare.source == "" and bare.signals.dof_names == ("q1", "q2")
    assert bare.envelope.x_low == (-np.pi, -np.pi) and bare.envelope.x_high == (np.pi, np.pi)
    assert bare.envelope.xdot_max == (2.0, 2.0)


def test_from_lagrangian_defaults_and_configuration_dependent_dissipation():
    """No potential: g = 0; no dissipation: D = 0; a dissipation ``F = ½ c(x) ẋ²`` gives
    ``D = c(x)``; the secant ``D`` reproduces ``d(ẋ) − d(0)`` for a damping that is not odd."""
    bare = ELPlant.from_lagrangian("free", 2, inertia=arm_inertia)
    x, xd = np.array([0.3, -0.7]), np.array([1.1, 0.4])
    np.testing.assert_array_equal(bare.g(x), np.zeros(2))
    np.testing.assert_array_equal(bare.D(x, xd), np.zeros((2, 2)))
    np.testing.assert_array_equal(bare.J(x), np.eye(2))
    assert bare.name == "free" and bare.source == "" and bare.christoffel is True
    p = ELPlant.from_lagrangian("c(x)", 1, inertia=lambda q: ca.SX.eye(1),
                                dissipation=lambda q, qd: 0.5 * (1 + q[0] ** 2) * qd[0] ** 2
                                + 0.2 * qd[0] ** 3)  # d = c(x) ẋ + 0.6 ẋ², not odd  # fmt: skip
    for q, v in ((0.5, 1.3), (-1.0, -0.8)):
        d = p.D([q], [v]) @ [v]
        assert float(np.ravel(d)[0]) == pytest.approx((1 + q**2) * v + 0.6 * v**2, rel=1e-12)
    J = ELPlant.from_lagrangian("J", 2, inertia=arm_inertia, J=lambda q: ca.diag(ca.vertcat(1, 1 + q[0])),
                                source="textbook")  # fmt: skip
    assert J.source == "textbook"
    np.testing.assert_allclose(J.J(x), np.diag([1, 1.3]), atol=1e-15)


def test_gravity_as_a_row_and_the_labels_of_bad_matrices():
    """A potential force given as a row is a column vector all the same; each matrix of the
    wrong shape is named in the refusal."""
    p = ELPlant.from_expressions("row", 2, M=arm_inertia, C=lambda q, qd: ca.SX.zeros(2, 2),
                                 g=lambda q: ca.horzcat(q[0], 2 * q[1]))  # fmt: skip
    np.testing.assert_array_equal(p.g(np.array([1.0, 3.0])), [1.0, 6.0])
    ok = {"M": arm_inertia, "C": lambda q, qd: ca.SX.zeros(2, 2)}
    for label, bad in (("M", {"M": lambda q: ca.SX.eye(3)}), ("D", {"D": lambda q, qd: ca.SX.eye(3)}),
                       ("J", {"J": lambda q: ca.SX.eye(3)})):  # fmt: skip
        with pytest.raises(InputError, match=f"^{label} must be a 2x2 matrix"):
            ELPlant.from_expressions("bad", 2, **(ok | bad))
    with pytest.raises(InputError, match="^g must be a vector of length 2"):
        ELPlant.from_expressions("bad", 2, **ok, g=lambda q: ca.SX.zeros(3, 1))
    direct = ELPlant("direct", **{k: getattr(p, "_" + k) for k in ("M", "C", "D", "g", "J")}, christoffel=False,
                     signals=p.signals, envelope=p.envelope)  # fmt: skip
    assert direct.source == ""
    with pytest.raises(InputError, match="^x must be a 1-D array of length 2"):
        direct.D(np.zeros(3), np.zeros(2))
    with pytest.raises(InputError, match="^xdot must be a 1-D array of length 2"):
        direct.C(np.zeros(2), np.zeros(3))


def test_envelope_samples_fill_their_box():
    from elsync.plants.base import Envelope

    env = Envelope(x_low=(-1.0, 2.0), x_high=(3.0, 2.5), xdot_max=(0.5, 4.0))
    x, xd = env.sample(np.random.default_rng(0), 4000)
    assert x.shape == (4000, 2) and xd.shape == (4000, 2)
    np.testing.assert_allclose(x.min(0), [-1.0, 2.0], atol=0.01)
    np.testing.assert_allclose(x.max(0), [3.0, 2.5], atol=0.01)
    np.testing.assert_allclose(xd.min(0), [-0.5, -4.0], atol=0.02)
    np.testing.assert_allclose(xd.max(0), [0.5, 4.0], atol=0.02)
