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
    OUTPUTS,
    PUMA560_ARMATURE,
    PUMA560_DH,
    PUMA560_FRICTION,
    PUMA560_SOURCE,
    Planar2Params,
    SingularityDamping,
    dh_urdf,
    from_urdf,
    model_file,
    planar2,
    planar2_expressions,
    planar2_urdf,
    puma560,
    puma560_urdf,
    rot_rpy,
    rpy_of,
)
from elsync.sim.integrate import rk4
from tests.conftest import shared

pytestmark = pytest.mark.mutation

pin = pytest.importorskip("pinocchio")


def _random_urdf(rng: np.random.Generator, n: int, massless: tuple[int, ...] = ()) -> str:
    """A serial arm with random joint origins, axes and inertias, a fixed joint inside the chain
    and a body hanging off it by a fixed joint (what real URDFs have: flanges, sensors); the
    links in ``massless`` with an inertial of zero mass and inertia."""
    zero = '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>'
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
                     f'</joint><link name="l{i}">{zero if i in massless else inertial()}</link>')  # fmt: skip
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


@pytest.fixture(scope=shared)
def random_arm(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "random.urdf"
    path.write_text(_random_urdf(np.random.default_rng(7), 5))
    return path, from_urdf(path, "base", "tip", outputs=("x", "y", "z", "roll", "yaw"))


@pytest.fixture(scope=shared)
def puma():
    return puma560()


@pytest.mark.oracle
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
    assert model_file("puma560.urdf").read_text() == puma560_urdf()
    assert puma560_urdf() == dh_urdf("puma560", PUMA560_DH, source=PUMA560_SOURCE)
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


@pytest.mark.parametrize("which", ["puma560", "planar2", "quaternion"])
def test_operational_space_identities(which, puma):
    """P2, ``Jᵀ Mx J = Mq`` and the products, in roll–pitch–yaw and, for the Puma with quaternion
    orientation, in the velocities ``[ṗ; ω]`` of the geometric Jacobian (Remark 3)."""
    arm = {"puma560": puma, "planar2": planar2(), "quaternion": puma560(orientation="quaternion")}[which]
    rng = np.random.default_rng(5)
    checked = 0
    while checked < 15:
        q, xd = rng.uniform(-np.pi, np.pi, arm.n), rng.normal(size=arm.n)
        Jq = arm.jacobian(q)
        pitch = arm.pose(q)[-2] if arm.n == 6 and arm.orientation == "rpy" else 0.0
        if np.linalg.cond(Jq) > 100 or abs(np.cos(pitch)) < 0.2:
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


@pytest.mark.parametrize("which", ["puma560", "planar2", "random", "massless link"])
def test_newton_euler_equals_the_lagrangian_route(which, puma, random_arm, tmp_path):
    """Two derivations of one model: the loops' ``Mq a`` and ``Cq y`` by recursive Newton–Euler
    (with ``C y = ¼ [b(q̇ + y) − b(q̇ − y)]``) against ``Mq`` from the bodies' kinetic energy and
    ``Cq`` from its Christoffel symbols; Newton–Euler at rest with gravity against ``∂V/∂q``;
    ``J`` and ``J̇`` against differences of the pose."""
    if which == "massless link":  # a link without mass inside the chain, others after it
        path = tmp_path / "massless.urdf"
        path.write_text(_random_urdf(np.random.default_rng(9), 4, massless=(1,)))
        arm = from_urdf(path, "base", "tip", outputs=("x", "y", "z", "yaw"))
    else:
        arm = {"puma560": puma, "planar2": planar2(payload=0.3), "random": random_arm[1]}[which]
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, v, y = rng.uniform(-np.pi, np.pi, arm.n), rng.normal(size=arm.n), rng.normal(size=arm.n)
        Q, V, Y = (ca.DM(a) for a in (q, v, y))
        My = np.asarray(ca.evalf(arm.inertia_times(Q, Y))).ravel()
        np.testing.assert_allclose(My, arm.M(q) @ y, rtol=1e-10, atol=1e-10)
        Cy = np.asarray(ca.evalf(arm.coriolis_times(Q, V, Y))).ravel()
        np.testing.assert_allclose(Cy, arm.C(q, v) @ y, rtol=1e-10, atol=1e-10)
        z = ca.DM.zeros(arm.n)
        g_ne = np.asarray(ca.evalf(arm.chain.rnea(Q, z, z, gravity=True))).ravel()
        np.testing.assert_allclose(g_ne, arm.g(q), rtol=1e-10, atol=1e-10)
        full = np.asarray(ca.evalf(arm.chain.rnea(Q, V, Y, gravity=True))).ravel()
        np.testing.assert_allclose(full, arm.M(q) @ y - arm.armature * y + arm.C(q, v) @ v + arm.g(q),
                                   rtol=1e-10, atol=1e-10)  # fmt: skip
        h = 1e-6
        J_fd = np.column_stack([(arm.pose(q + h * e) - arm.pose(q - h * e)) / (2 * h) for e in np.eye(arm.n)])
        np.testing.assert_allclose(arm.jacobian(q), J_fd, atol=1e-7)
        Jd_fd = (arm.jacobian(q + h * v) - arm.jacobian(q - h * v)) / (2 * h)
        np.testing.assert_allclose(arm.jacobian_dot(q, v), Jd_fd, atol=1e-6)


def test_damping_level_is_nakamura_hanafusa():
    """``λ² = λmax² (1 − w/w0)²`` below ``w0``, 0 above; off (0) with ``w0 = 0``."""
    d = SingularityDamping(lam_max=0.05, threshold=0.02)
    for w, expected in ((0.0, 0.05**2), (0.005, 0.05**2 * 0.75**2), (0.015, 0.05**2 * 0.25**2), (0.02, 0.0),
                        (0.03, 0.0)):  # fmt: skip
        assert float(ca.evalf(d.lam2(ca.DM(w)))) == pytest.approx(expected, rel=1e-14, abs=1e-18)
    assert float(ca.evalf(SingularityDamping(0.05, 0.0).lam2(ca.DM(0.0)))) == 0.0


def _axis_rotation_expm(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.linalg import expm

    k = axis / np.linalg.norm(axis)
    return expm(angle * np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]]))


def test_rotations_are_what_their_names_say():
    """Rodrigues' formula is ``exp(θ [k]×)``; URDF's roll–pitch–yaw is ``Rz(y) Ry(p) Rx(r)``; and
    ``rpy_of`` inverts it (pitch in (−π/2, π/2))."""
    from elsync.plants.arm import axis_rotation

    rng = np.random.default_rng(4)
    for _ in range(10):
        k, th = rng.normal(size=3), rng.uniform(-np.pi, np.pi)
        k /= np.linalg.norm(k)
        np.testing.assert_allclose(np.asarray(ca.evalf(axis_rotation(k, th))), _axis_rotation_expm(k, th), atol=1e-14)
        r, p, y = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        ex, ey, ez = np.eye(3)
        R = _axis_rotation_expm(ez, y) @ _axis_rotation_expm(ey, p) @ _axis_rotation_expm(ex, r)
        np.testing.assert_allclose(rot_rpy(r, p, y), R, atol=1e-14)
        np.testing.assert_allclose(np.asarray(ca.evalf(rpy_of(ca.DM(R)))).ravel(), [r, p, y], atol=1e-12)


def test_mass_scale_payload_and_defaults():
    """Scaling every mass and inertia scales Mq and gq alike (the model-error control models);
    no friction unless given, and then the exact ``sgn``."""
    base, heavy = planar2(), planar2(mass_scale=1.3)
    q = np.array([0.4, -0.9])
    np.testing.assert_allclose(heavy.M(q), 1.3 * base.M(q), rtol=1e-12)
    np.testing.assert_allclose(heavy.g(q), 1.3 * base.g(q), rtol=1e-12)
    assert base.Fv.tolist() == [0, 0] and base.Fs.tolist() == [0, 0] and base.friction_smoothing == 0.0
    np.testing.assert_array_equal(base.D(q, np.ones(2)), np.zeros((2, 2)))
    dry = planar2(friction=([0.0, 0.0], [0.5, 0.7]))
    v = ca.DM([1e-6, -3.0])
    np.testing.assert_array_equal(np.asarray(ca.evalf(dry.static_friction(v))).ravel(), [0.5, -0.7])
    np.testing.assert_array_equal(np.asarray(ca.evalf(dry.friction(v))).ravel(), [0.5, -0.7])


@pytest.mark.parametrize("payload", [0.0, 0.8])
def test_an_arm_whose_masses_scale_is_a_symbol_is_the_arm_of_that_scale(payload):
    """``mass_symbols``: at a scale of 1 every matrix and product a loop uses is the arm's own to
    the last bit (what lets the Puma's nominal and model-error cases share one compiled loop);
    at 1.3 it is the arm built with ``mass_scale=1.3`` (the links scaled, not the payload nor the
    armature) up to rounding: Mq's, which ``ca.simplify`` folds otherwise with symbols, and the
    inertias' (scaled after their rotation, ``s R I Rᵀ``)."""
    symbolic = puma560(mass_symbols=True, payload=payload)
    s = symbolic.mass_slot
    assert set(symbolic.slots) == {"inertia_scale"}
    n = 6
    q, qd, y = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("y", n)
    at = np.random.default_rng(4).uniform(-1.2, 1.2, (3, n))

    def values(arm, scale=None) -> list[np.ndarray]:
        op = arm.operational
        exprs = [arm.M(q), arm.C(q, qd), arm.g(q), arm.inertia_times(q, y), arm.coriolis_times(q, qd, y),
                 arm.inertia_solve(q, y), op.M(q), op.g(q), op.inertia_solve(q, y),
                 op.coriolis_times(ca.vertcat(q, qd), y, y)]  # fmt: skip
        args = [q, qd, y] + ([s] if scale is not None else [])
        f = ca.Function("f", args, exprs)
        return [np.asarray(v) for v in f(*at, *([scale] if scale is not None else []))]

    for scale, rtol in ((1.0, 0.0), (1.3, 1e-12)):
        numbers = values(puma560(mass_scale=scale, payload=payload))
        for got, want in zip(values(symbolic, scale), numbers, strict=True):
            if rtol == 0.0:
                np.testing.assert_array_equal(got, want)
            else:
                np.testing.assert_allclose(got, want, rtol=rtol, atol=1e-12 * np.abs(want).max())
    with pytest.raises(RuntimeError):  # (numbers in: the symbol has no value)
        symbolic.M(np.zeros(n))


def test_shipped_arms_names_offsets_and_published_friction(puma):
    """The Puma: its name, its motors' armature, the published friction with ``friction=True``;
    roll–pitch–yaw relative to the tool pointing down, so that the working pose of
    robot/puma-nominal has small angles (away from the ±π wrap); the planar arm's x, z outputs."""
    assert puma.name == "puma560" and puma.outputs == OUTPUTS and puma.armature.tolist() == list(PUMA560_ARMATURE)
    rough = puma560(friction=True)
    assert rough.Fv.tolist() == list(PUMA560_FRICTION[0]) and rough.Fs.tolist() == list(PUMA560_FRICTION[1])
    q = np.array([0.1, -1.0, 0.3, 0.1, -2.3, -3.0])  # robot/puma-nominal's x0
    assert np.abs(puma.pose(q)[3:]).max() < 0.5
    arm = planar2()
    assert arm.name == "planar2" and arm.outputs == ("x", "z") and arm.source == "URDF planar2.urdf"
    assert from_urdf(model_file("planar2.urdf"), outputs=("x", "z")).name == "planar2"


def test_arm_labels_and_units(puma):
    assert puma.signals.position_units == ("rad",) * 6 and puma.signals.velocity_units == ("rad/s",) * 6
    assert puma.signals.force_units == ("N m",) * 6 and puma.christoffel is True
    op = puma.operational
    assert op.signals.dof_names == OUTPUTS and op.christoffel is False and op.name == "puma560-operational"
    assert op.signals.position_units == ("m", "m", "m", "rad", "rad", "rad")
    assert op.signals.velocity_units == ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
    assert op.signals.force_units == ("N", "N", "N", "N m", "N m", "N m")
    assert op.source == puma.source and op.envelope == puma.envelope
    assert puma.envelope.x_low == (-np.pi,) * 6 and puma.envelope.xdot_max == (1.5,) * 6
    with pytest.raises(InputError, match="^q must be a 1-D array"):
        puma.pose(np.zeros(5))
    with pytest.raises(InputError, match="^q must be a 1-D array"):
        puma.jacobian(np.zeros(5))
    with pytest.raises(InputError, match="^qdot must be a 1-D array"):
        puma.jacobian_dot(np.zeros(6), np.zeros(5))
    with pytest.raises(InputError, match="^q must be a 1-D array"):
        puma.jacobian_dot(np.zeros(5), np.zeros(6))


def test_a_force_at_the_tool_does_the_work_of_its_joint_torques():
    """``forward`` applies a force ``w`` at the tool as ``Jgᵀ w``: by virtual work its power on
    every joint motion is that of ``w`` on the tool's, ``q̇ᵀ Mq Δq̈ = (J q̇)ᵀ w`` for all ``q̇``,
    that is ``Mq Δq̈ = Jᵀ w``. The operational
    model hands simulation to the arm, and maps velocities both ways."""
    arm = planar2(friction=([0.2, 0.1], [0.3, 0.2]))
    q, qd, tau, w = np.array([0.4, 1.1]), np.array([0.3, -0.5]), np.array([0.2, -0.1]), np.array([1.5, -0.7])
    Q, QD, T = ca.DM(q), ca.DM(qd), ca.DM(tau)
    _, a0 = arm.forward(Q, QD, T)
    _, a1 = arm.forward(Q, QD, T, force=ca.DM(w))
    dqdd = np.asarray(ca.evalf(a1 - a0)).ravel()
    np.testing.assert_allclose(arm.M(q) @ dqdd, arm.geometric_jacobian(q).T @ w, rtol=1e-12, atol=1e-12)  # all q̇
    np.testing.assert_allclose(arm.geometric_jacobian(q), arm.jacobian(q), atol=1e-15)  # (positions only)
    _, a_op = arm.operational.forward(Q, QD, T, force=ca.DM(w))
    np.testing.assert_array_equal(np.asarray(ca.evalf(a_op)), np.asarray(ca.evalf(a1)))
    xd = arm.jacobian(q) @ qd
    np.testing.assert_allclose(np.asarray(ca.evalf(arm.operational.native_velocity(Q, ca.DM(xd)))).ravel(), qd,
                               rtol=1e-12)  # fmt: skip
    # viscous friction dissipates the same power in either space: ẋᵀ Dx ẋ = q̇ᵀ Fv q̇
    Dx_xd = np.asarray(ca.evalf(arm.operational.damping_times(Q, ca.DM(xd), ca.DM(xd)))).ravel()
    assert xd @ Dx_xd == pytest.approx(qd @ (arm.Fv * qd), rel=1e-12)
    np.testing.assert_allclose(Dx_xd, arm.operational.D(q, xd) @ xd, rtol=1e-12)
    # the drawing's last point is the tool: the pose's x, z
    np.testing.assert_allclose(arm.joint_positions(q)[[0, 2], -1], arm.pose(q), atol=1e-15)


def test_chain_from_a_given_base_gravity_limits_and_inverse_kinematics(random_arm, puma):
    """A chain from a link inside the tree has the joints below it only; gravity scales ``g``;
    the URDF's effort limits are the arm's; inverse kinematics reaches the pose it is asked for."""
    path, arm = random_arm
    upper = from_urdf(path, "l1", "tip", outputs=("x", "y", "z"))
    assert upper.n == arm.n - 2 and upper.chain.names == arm.chain.names[2:]
    moon = from_urdf(model_file("planar2.urdf"), outputs=("x", "z"), gravity=(0.0, 0.0, -1.62))
    q = np.array([0.3, 0.8])
    np.testing.assert_allclose(moon.g(q), planar2().g(q) * 1.62 / 9.81, rtol=1e-12)
    assert planar2().effort_limits == (30.0, 10.0)
    q_target = np.array([0.1, -1.0, 0.3, 0.1, -2.3, -3.0])
    q_found = puma.inverse_kinematics(puma.pose(q_target), q_target + 0.05)
    np.testing.assert_allclose(puma.pose(q_found), puma.pose(q_target), atol=1e-10)


def test_bad_outputs_and_friction_are_refused_by_name():
    from elsync.plants.arm import Arm

    with pytest.raises(InputError, match="outputs must be 2 distinct names"):
        planar2(outputs=("x", "x"))
    with pytest.raises(InputError, match="outputs must be 2 distinct names"):
        planar2(outputs=("x", "q"))
    with pytest.raises(InputError, match="armature must be a number or 2 numbers"):
        planar2(armature=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match=r"friction must be \(Fv, Fs\)"):
        planar2(friction=([1.0, 2.0, 3.0], [0.0, 0.0]))
    assert Arm("bare", planar2().chain, outputs=("x", "z")).source == ""


def _lam2(d: SingularityDamping, w: float) -> float:
    """Nakamura–Hanafusa's schedule, written out again."""
    return d.lam_max**2 * (1 - w / d.threshold) ** 2 if w < d.threshold else 0.0


@pytest.mark.parametrize("which", ["planar2", "puma560"])
def test_damped_model_is_one_model_inside_the_band(which):
    """Inside the damped band (random states where λ² > 0): Mx is the inverse of the damped
    mobility J Mq⁻¹ Jᵀ + λ² I (numpy's), the observer's Mx⁻¹ is its inverse (to 1e-12, or the
    rounding of cond(Mx) where that is larger), P2 holds to 1e-9 with Ṁx by AD along any joint
    velocity q̇ and Cx taken along the same q̇ (the arm's measured one, as the loops pass it, or
    the model's J# ẋ), J# is the dynamically consistent inverse Mq⁻¹ Jᵀ Mx, Dx = J#ᵀ Fv J#,
    gx = J#ᵀ gq, and the products equal the matrices. (Before: P2's residual 2.0, Mx Mx⁻¹ y − y
    up to 48 ‖y‖.)"""
    damping = SingularityDamping(lam_max=0.05, threshold=0.05 if which == "planar2" else 0.02)
    friction = ([0.3, 0.2], [0.0, 0.0]) if which == "planar2" else (PUMA560_FRICTION[0], (0.0,) * 6)
    arm = (planar2 if which == "planar2" else puma560)(damping=damping, friction=friction)
    op, n = arm.operational, arm.n
    q_s, v_s = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    Mx_dot = ca.Function("Md", [q_s, v_s], [ca.jtimes(op.M(q_s), q_s, v_s)])  # along any joint motion
    rng = np.random.default_rng(21)
    checked = 0
    while checked < 12:
        q = rng.uniform(-np.pi, np.pi, n)
        J, Mq = arm.jacobian(q), arm.M(q)
        lam2 = _lam2(damping, abs(np.linalg.det(J)))
        if lam2 == 0.0:
            continue
        checked += 1
        assert float(op.damping_level(q)) == pytest.approx(lam2, rel=1e-12)
        xd, y = rng.normal(size=n), rng.normal(size=n)
        Mx = op.M(q)
        np.testing.assert_allclose(Mx, np.linalg.inv(J @ np.linalg.solve(Mq, J.T) + lam2 * np.eye(n)), rtol=1e-9)
        assert np.linalg.eigvalsh(Mx).max() <= 1 / lam2 * (1 + 1e-12)  # bounded through the singularity (P1)

        def num(e):
            return np.asarray(ca.evalf(e), dtype=float).ravel()

        Q, XD, Y = ca.DM(q), ca.DM(xd), ca.DM(y)
        Minv = np.column_stack([num(op.inertia_solve(Q, ca.DM(e))) for e in np.eye(n)])
        residual = np.abs(Mx @ Minv - np.eye(n)).max()  # 1e-12 up to cond(Mx) ≈ 1e4; rounding beyond
        assert residual <= max(1e-12, 1e-16 * np.linalg.cond(Mx)), (residual, np.linalg.cond(Mx))
        # P2 along the arm's own motion q̇ (any), with Cx taken along it, and along the model's q̇ = J# ẋ
        Js = np.linalg.solve(Mq, J.T) @ Mx
        qd = rng.normal(size=n)
        for v in (qd, Js @ xd):
            S = np.asarray(Mx_dot(q, v), dtype=float) - 2 * op.coriolis_matrix(q, v)
            assert np.abs(S + S.T).max() <= 1e-9 * np.abs(S).max(), "P2"
        np.testing.assert_allclose(op.coriolis_matrix(q, Js @ xd), op.C(q, xd), rtol=1e-9, atol=1e-12)
        at = ca.DM(np.concatenate([q, qd]))  # the loops' [q; q̇]
        np.testing.assert_allclose(num(op.coriolis_times(at, XD, Y)), op.coriolis_matrix(q, qd) @ y, rtol=1e-8,
                                   atol=1e-10)  # fmt: skip
        np.testing.assert_allclose(num(op.inertia_times(at, Y)), Mx @ y, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(num(op.native_velocity(Q, XD)), Js @ xd, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(op.D(q, xd), Js.T @ np.diag(arm.Fv) @ Js, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(op.g(q), Js.T @ arm.g(q), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(num(op.coriolis_times(Q, XD, Y)), op.C(q, xd) @ y, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(num(op.damping_times(Q, XD, Y)), op.D(q, xd) @ y, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(num(op.generalized_force(Q, Y)), Js.T @ y, rtol=1e-9, atol=1e-12)


def test_damped_model_meets_the_exact_one_at_the_band_s_edge():
    """λ² and its slope vanish at the threshold: a distance d inside the band, Mx differs from
    the exact model's by O(d²) (λ²) and Cx by O(d) (dλ²/dt); just outside they are equal."""
    damping = SingularityDamping(lam_max=0.05, threshold=0.05)
    arm, exact = planar2(damping=damping), planar2()
    q2 = np.arcsin(0.05 / 0.25)  # l1 l2 sin q2 = the threshold (det J of this arm)
    xd = np.array([0.3, -0.2])

    def gaps(d: float) -> tuple[float, float]:
        q = np.array([0.4, q2 + d])
        rel = [np.abs(a - b).max() / np.abs(b).max() for a, b in (
            (arm.operational.M(q), exact.operational.M(q)), (arm.operational.C(q, xd), exact.operational.C(q, xd)))]
        return rel[0], rel[1]  # fmt: skip

    (m5, c5), (m6, c6) = gaps(-1e-5), gaps(-1e-6)
    assert 80 < m5 / m6 < 120 and 8 < c5 / c6 < 12, (m5 / m6, c5 / c6)
    assert m6 < 1e-11 and c6 < 1e-6
    assert gaps(1e-6) == (0.0, 0.0)
    deep = np.array([0.4, 0.01])
    assert np.abs(arm.operational.M(deep) - exact.operational.M(deep)).max() > 1.0  # the band does damp


@pytest.mark.parametrize("which", ["planar2", "puma560"])
def test_undamped_inverse_is_a_direct_solve(which, puma):
    """Outside the band J⁻¹ is a direct solve (refined once), not Jᵀ (J Jᵀ)⁻¹: ‖J⁻¹ J − I‖
    stays near LAPACK's at the worst-conditioned of 300 random states with cond(J) ≤ 1e4
    (the normal equations gave 6e-6 at cond 9e3)."""
    arm = puma if which == "puma560" else planar2()
    op, rng = arm.operational, np.random.default_rng(4)
    worst = ref = 0.0
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, arm.n)
        J = arm.jacobian(q)
        if np.linalg.cond(J) > 1e4:
            continue
        Ji = np.column_stack([np.asarray(ca.evalf(op.native_velocity(ca.DM(q), ca.DM(e)))).ravel()
                              for e in np.eye(arm.n)])  # fmt: skip
        worst = max(worst, np.abs(Ji @ J - np.eye(arm.n)).max())
        ref = max(ref, np.abs(np.linalg.solve(J, np.eye(arm.n)) @ J - np.eye(arm.n)).max())
    assert worst <= max(10 * ref, 1e-12), (worst, ref)


def test_puma_actuators_are_the_published_maximum_torques(puma):
    """The URDF's efforts are the published maximum joint torques (the planar arm's the chosen
    ones), read back from the shipped files."""
    assert puma.effort_limits == (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)
    assert planar2().effort_limits == (30.0, 10.0)


def test_a_wrench_at_the_tool_works_through_the_geometric_jacobian(puma):
    """The operational disturbance is a wrench: force along x, y, z and moment about the base's
    axes. Jg's rows are the tool's velocity and angular velocity, the latter read off the tool's
    rotation by differences (skew(ω) = Ṙ Rᵀ), and forward applies Jgᵀ w."""
    q_s = ca.SX.sym("q", 6)
    R_tool = ca.Function("R", [q_s], [puma.chain.frames(q_s)[-1][0]])
    rng = np.random.default_rng(8)
    for _ in range(5):
        q, qd = rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6)
        h = 1e-6
        Rp, Rm, R = (np.asarray(R_tool(q + d), dtype=float) for d in (h * qd, -h * qd, 0 * qd))
        W = (Rp - Rm) / (2 * h) @ R.T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        twist = puma.geometric_jacobian(q) @ qd
        np.testing.assert_allclose(twist[3:], omega, atol=1e-7)
        np.testing.assert_allclose(twist[:3], (puma.jacobian(q) @ qd)[:3], atol=1e-12)
        assert np.abs(twist[3:] - (puma.jacobian(q) @ qd)[3:]).max() > 1e-3  # rpy rates are not ω
        w = rng.normal(size=6)
        Q, QD, T = ca.DM(q), ca.DM(qd), ca.DM.zeros(6)
        dqdd = np.asarray(ca.evalf(puma.forward(Q, QD, T, force=ca.DM(w))[1] - puma.forward(Q, QD, T)[1])).ravel()
        np.testing.assert_allclose(puma.M(q) @ dqdd, puma.geometric_jacobian(q).T @ w, rtol=1e-9, atol=1e-9)
