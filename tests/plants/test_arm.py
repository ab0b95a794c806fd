"""Arms against independent computations: Pinocchio (crba, computeCoriolisMatrix,
computeGeneralizedGravity, forward kinematics) for the URDF route, the textbook closed form of the
planar arm, P1–P3 in joint space, P2 and ``Jᵀ Mx J = Mq`` in operational space, friction."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from elsync.errors import InputError
from elsync.plants import check_properties
from elsync.plants.arm import (
    PUMA560_DH,
    Planar2Params,
    SingularityDamping,
    dh_urdf,
    from_urdf,
    model_file,
    planar2,
    planar2_expressions,
    planar2_urdf,
    puma560,
)
from elsync.sim.loop import rk4

pin = pytest.importorskip("pinocchio")


def _random_urdf(rng: np.random.Generator, n: int) -> str:
    """A serial arm with random joint origins, axes and inertias, a fixed joint inside the chain
    and a body hanging off it by a fixed joint (what real URDFs have: flanges, sensors)."""
    def inertial() -> str:
        A = rng.normal(size=(3, 3))
        I = A @ A.T * 0.01 + 0.001 * np.eye(3)  # noqa: E741
        xyz, rpy = rng.uniform(-0.2, 0.2, 3), rng.uniform(-np.pi, np.pi, 3)
        return (f'<inertial><origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'
                f'<mass value="{rng.uniform(0.2, 3)}"/><inertia ixx="{I[0, 0]}" ixy="{I[0, 1]}" ixz="{I[0, 2]}" '
                f'iyy="{I[1, 1]}" iyz="{I[1, 2]}" izz="{I[2, 2]}"/></inertial>')  # fmt: skip

    def origin() -> str:
        xyz, rpy = rng.uniform(-0.4, 0.4, 3), rng.uniform(-np.pi, np.pi, 3)
        return f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'

    parts = ['<robot name="random">', f'<link name="base">{inertial()}</link>']
    parent = "base"
    for i in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>{origin()}'
                     f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/><limit lower="-3" upper="3" effort="1" velocity="1"/>'
                     f'</joint><link name="l{i}">{inertial()}</link>')  # fmt: skip
        parent = f"l{i}"
        if i == 1:  # a flange inside the chain
            parts.append(f'<joint name="flange" type="fixed"><parent link="{parent}"/><child link="flange"/>'
                         f'{origin()}</joint><link name="flange">{inertial()}</link>')  # fmt: skip
            parent = "flange"
    parts.append(f'<joint name="sensor_j" type="fixed"><parent link="l0"/><child link="sensor"/>{origin()}</joint>'
                 f'<link name="sensor">{inertial()}</link>')  # fmt: skip
    parts.append(f'<joint name="tip_j" type="fixed"><parent link="{parent}"/><child link="tip"/>{origin()}</joint>'
                 '<link name="tip"/></robot>')  # fmt: skip
    return "".join(parts)


def _pin_matrices(model, data, q, v):
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    return M, pin.computeCoriolisMatrix(model, data, q, v), pin.computeGeneralizedGravity(model, data, q)


@pytest.fixture(scope="module")
def random_arm(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "random.urdf"
    path.write_text(_random_urdf(np.random.default_rng(7), 5))
    return path, from_urdf(path, "base", "tip", outputs=("x", "y", "z", "roll", "yaw"))


@pytest.fixture(scope="module")
def puma():
    return puma560()


@pytest.mark.parametrize("which", ["puma560", "planar2", "random"])
def test_joint_space_equals_pinocchio(which, puma, random_arm):
    if which == "random":
        path, arm = random_arm
    else:
        path, arm = model_file(f"{which}.urdf"), (puma if which == "puma560" else planar2())
    model = pin.buildModelFromUrdf(str(path))
    model.armature = arm.armature  # the motors' reflected inertia (the Puma's), not part of a URDF
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(25):
        q, v, y = rng.uniform(-np.pi, np.pi, arm.n), rng.normal(size=arm.n), rng.normal(size=arm.n)
        M, C, g = _pin_matrices(model, data, q, v)
        np.testing.assert_allclose(arm.M(q), M, rtol=0, atol=1e-9)
        np.testing.assert_allclose(arm.C(q, v), C, rtol=0, atol=1e-9)
        np.testing.assert_allclose(arm.g(q), g, rtol=0, atol=1e-9)
        # the products the laws use, C(q, q̇) y and M a by Newton–Euler, are the same matrices
        Cy = np.asarray(ca.DM(arm.coriolis_times(ca.DM(q), ca.DM(v), ca.DM(y)))).ravel()
        np.testing.assert_allclose(Cy, C @ y, rtol=0, atol=1e-9)
        My = np.asarray(ca.DM(arm.inertia_times(ca.DM(q), ca.DM(y)))).ravel()  # by Newton–Euler
        np.testing.assert_allclose(My, M @ y, rtol=0, atol=1e-9)
    # forward kinematics of the tip
    tip = "tip" if which == "random" else "tool"
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    position = data.oMf[model.getFrameId(tip)].translation
    full = arm.joint_positions(q)[:, -1]
    np.testing.assert_allclose(full, position, atol=1e-12)


def test_puma_urdf_is_generated_from_the_published_table():
    assert model_file("puma560.urdf").read_text() == dh_urdf("puma560", PUMA560_DH)
    assert model_file("planar2.urdf").read_text() == planar2_urdf()


def test_planar_closed_form_equals_urdf_route():
    arm, p = planar2(), Planar2Params()
    q = ca.SX.sym("q", 2)
    M, V = planar2_expressions(p, q)
    f = ca.Function("f", [q], [M, ca.gradient(V, q)])
    for qq in np.random.default_rng(0).uniform(-np.pi, np.pi, (20, 2)):
        Mc, gc = (np.asarray(o, dtype=float) for o in f(qq))
        np.testing.assert_allclose(arm.M(qq), Mc, atol=1e-12)
        np.testing.assert_allclose(arm.g(qq), gc.ravel(), atol=1e-12)
    # tip position: l1 (cos q1, sin q1) + l2 (cos q12, sin q12) in (x, z)
    qq = np.array([0.4, 0.9])
    expected = [0.5 * np.cos(0.4) + 0.5 * np.cos(1.3), 0.5 * np.sin(0.4) + 0.5 * np.sin(1.3)]
    np.testing.assert_allclose(arm.pose(qq), expected)


def test_payload_equals_a_heavier_closed_form():
    arm = planar2(payload=0.7)
    q = ca.SX.sym("q", 2)
    M, V = planar2_expressions(Planar2Params(), q, payload=0.7)
    f = ca.Function("f", [q], [M, ca.gradient(V, q)])
    qq = np.array([0.2, -0.8])
    np.testing.assert_allclose(arm.M(qq), np.asarray(f(qq)[0]), atol=1e-12)
    np.testing.assert_allclose(arm.g(qq), np.asarray(f(qq)[1]).ravel(), atol=1e-12)


@pytest.mark.parametrize("which", ["puma560", "planar2"])
def test_properties_in_joint_space(which, puma):
    arm = puma if which == "puma560" else planar2()
    report = check_properties(arm, samples=40, seed=1)
    assert report.ok, report.table()
    assert report["P3 symmetry"].applies and report["P2 skew"].holds


def _operational_identities(arm, q, xd):
    """Relative residuals of P2 in operational space (Ṁx by the chain rule with q̇ = J⁻¹ ẋ) and
    of ``Jᵀ Mx J = Mq``, at one state (rounding grows like cond(J)⁴: the test stays at cond ≤ 100)."""
    op = arm.operational
    qs, xs = ca.SX.sym("q", arm.n), ca.SX.sym("xd", arm.n)
    Mx = op.M(qs)
    Mx_dot = ca.jtimes(Mx, qs, ca.solve(arm.jacobian(qs), xs))
    f = ca.Function("f", [qs, xs], [Mx_dot, 2 * op.C(qs, xs), arm.jacobian(qs).T @ Mx @ arm.jacobian(qs)])
    Md, C2, JMJ = (np.asarray(o, dtype=float) for o in f(q, xd))
    skew = Md - C2
    scale = np.abs(Md).max() + np.abs(C2).max()
    return np.abs(skew + skew.T).max() / scale, np.abs(JMJ - arm.M(q)).max() / np.abs(arm.M(q)).max()


@pytest.mark.parametrize("which", ["puma560", "planar2"])
def test_operational_space_identities(which, puma):
    arm = puma if which == "puma560" else planar2()
    rng = np.random.default_rng(5)
    checked = 0
    while checked < 15:
        q, xd = rng.uniform(-np.pi, np.pi, arm.n), rng.normal(size=arm.n)
        Jq = arm.jacobian(q)
        if np.linalg.cond(Jq) > 100 or abs(np.cos(arm.pose(q)[-2] if arm.n == 6 else 0)) < 0.2:
            continue  # away from singularities (kinematic ones, and the rpy one at pitch ±π/2)
        p2, jmj = _operational_identities(arm, q, xd)
        assert p2 < 1e-9 and jmj < 1e-9, (q, p2, jmj)
        # products equal the matrices, and Mx⁻¹ is the inverse of Mx
        op, y = arm.operational, rng.normal(size=arm.n)
        def num(e):
            return np.asarray(ca.DM(e), dtype=float).ravel()
        np.testing.assert_allclose(num(op.inertia_times(ca.DM(q), ca.DM(y))), op.M(q) @ y, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(num(op.coriolis_times(ca.DM(q), ca.DM(xd), ca.DM(y))), op.C(q, xd) @ y,
                                   rtol=1e-8, atol=1e-8)  # fmt: skip
        b = num(op.inertia_solve(ca.DM(q), ca.DM(y)))  # Mx⁻¹ y; Mx is ill-conditioned: backward error
        assert np.abs(op.M(q) @ b - y).max() <= 1e-12 * np.abs(op.M(q)).max() * np.abs(b).max()
        np.testing.assert_allclose(num(op.native_force(ca.DM(q), ca.DM(y))), Jq.T @ y, atol=1e-12)
        back = num(op.generalized_force(ca.DM(q), op.native_force(ca.DM(q), ca.DM(y))))  # J⁻ᵀ Jᵀ y = y
        np.testing.assert_allclose(back, y, rtol=1e-9, atol=1e-9)
        checked += 1


def test_damped_inverse_is_bounded_at_a_singularity():
    plain, damped = planar2(), planar2(damping=SingularityDamping(lam_max=0.05, threshold=0.02))
    q = np.array([0.3, 1e-9])  # stretched: det J = l1 l2 sin q2 ≈ 0
    assert float(damped.operational.damping_level(q)) == pytest.approx(0.05**2, rel=1e-6)
    assert float(damped.operational.damping_level(np.array([0.3, 1.2]))) == 0.0
    assert np.abs(damped.operational.M(q)).max() < 1e4
    Mx_plain = plain.operational.M(q)
    assert not np.all(np.isfinite(Mx_plain)) or np.abs(Mx_plain).max() > 1e8


def test_friction_is_dissipative_along_a_run():
    """The free arm (τ = 0) with viscous and exact static friction: its energy T + V never rises
    (beyond RK4's error) and falls by the friction's work ∫ q̇ᵀ dq dt."""
    arm = planar2(friction=([0.3, 0.2], [0.4, 0.3]))
    q, v, t = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("t")
    dq, dv = arm.forward(q, v, ca.SX.zeros(2))
    X = ca.vertcat(q, v)
    h = 1e-3
    step = ca.Function("step", [X], [rk4(ca.vertcat(dq, dv), t, X, h)])
    energy = ca.Function("E", [X], [0.5 * ca.dot(v, arm.M(q) @ v) + arm.chain.energies(q)[1]])
    power = ca.Function("P", [X], [ca.dot(v, arm.friction(v))])
    traj = np.asarray(step.mapaccum(3000)(np.array([1.0, -0.5, 2.0, -1.0])), dtype=float)
    traj = np.hstack([np.array([[1.0], [-0.5], [2.0], [-1.0]]), traj])
    E = np.asarray(energy.map(traj.shape[1])(traj), dtype=float).ravel()
    P = np.asarray(power.map(traj.shape[1])(traj), dtype=float).ravel()
    assert np.all(P >= 0)
    assert np.all(np.diff(E) <= 1e-9), np.diff(E).max()
    work = h * (0.5 * P[0] + P[1:-1].sum() + 0.5 * P[-1])
    assert E[0] - E[-1] == pytest.approx(work, rel=2e-2)
    assert E[0] - E[-1] > 0.5 * (E[0] - E.min())


def test_smooth_friction_and_bad_input():
    arm = planar2(friction=([0.0, 0.0], [1.0, 1.0]), friction_smoothing=0.01)
    v = ca.DM([0.005, -1.0])
    np.testing.assert_allclose(np.asarray(ca.evalf(arm.static_friction(v))).ravel(), [np.tanh(0.5), np.tanh(-100)])
    with pytest.raises(InputError, match="outputs"):
        planar2(outputs=("x", "y", "z"))
    with pytest.raises(InputError, match="tip"):
        from_urdf(model_file("puma560.urdf"), "base_link", "no_such_link")
    with pytest.raises(InputError, match="no file"):
        from_urdf("/nonexistent.urdf")
