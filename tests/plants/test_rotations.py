"""Unit quaternions (Remark 3) against independent computations: scipy's ``Rotation`` for the
orientation error, its inverse and the kinematics ``q̇ = ½ ω ⊗ q``; Pinocchio's forward
kinematics for an arm's quaternion pose, its geometric Jacobian and a free run of the arm."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from elsync.errors import InputError
from elsync.plants import rotations
from elsync.plants.arm import model_file, puma560, rot_rpy
from elsync.sim.integrate import rk4
from tests.conftest import shared

pytestmark = pytest.mark.mutation

SX = ca.SX
qa_, qb_, e_, w_ = SX.sym("qa", 4), SX.sym("qb", 4), SX.sym("e", 3), SX.sym("w", 3)
ERROR = ca.Function("error", [qa_, qb_], [rotations.error(qa_, qb_)])
SUBTRACT = ca.Function("subtract", [qa_, e_], [rotations.subtract(qa_, e_)])
RATE = ca.Function("rate", [qa_, w_], [rotations.rate(qa_, w_)])
MATRIX = ca.Function("matrix", [qa_], [rotations.matrix(qa_)])


def _q(r: Rotation) -> np.ndarray:
    """scipy's quaternion (scalar last) scalar first."""
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def _oracle_error(ra: Rotation, rb: Rotation) -> np.ndarray:
    """``2 sin(θ/2) k`` of the rotation ``Ra Rbᵀ`` (base axes) from its rotation vector ``θ k``."""
    v = (ra * rb.inv()).as_rotvec()
    theta = np.linalg.norm(v)
    return 2 * np.sin(theta / 2) * v / theta if theta > 0 else v


def _f(fun: ca.Function, *args) -> np.ndarray:
    return np.asarray(fun(*args), dtype=float).ravel()


def test_error_is_scipy_s_and_the_same_for_both_covers():
    rng = np.random.default_rng(1)
    ra, rb = Rotation.random(200, random_state=rng), Rotation.random(200, random_state=rng)
    for a, b in zip(ra, rb, strict=True):
        want = _oracle_error(a, b)
        for sa in (1, -1):
            for sb in (1, -1):
                np.testing.assert_allclose(_f(ERROR, sa * _q(a), sb * _q(b)), want, atol=1e-12)
        # its size is the rotation angle's: |e| = 2 sin(θ/2), θ from the matrices' trace
        theta = np.arccos(np.clip((np.trace(a.as_matrix().T @ b.as_matrix()) - 1) / 2, -1, 1))
        np.testing.assert_allclose(rotations.error_angle(want), theta, atol=1e-7)
    # normalized first: a quaternion off the unit sphere by a scale is the same rotation
    np.testing.assert_allclose(_f(ERROR, 1.3 * _q(ra[0]), 0.7 * _q(rb[0])), _oracle_error(ra[0], rb[0]), atol=1e-12)


def test_error_is_continuous_through_roll_pitch_yaw_s_wrap_and_singularity():
    """Along a full turn about a random axis and a pitch through 90°, the error from a fixed
    orientation moves by its rate × the step (no jump where roll–pitch–yaw wraps at ±π or is
    singular), except at the half turn θ = π, where the shorter rotation changes side."""
    rng = np.random.default_rng(2)
    ref = Rotation.random(random_state=rng)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    h = 2 * np.pi / 4000
    for path in (lambda t: Rotation.from_rotvec(np.multiply.outer(t, axis)) * ref,
                 lambda t: Rotation.from_rotvec(np.multiply.outer(t, [0.0, 1.0, 0.0])) * ref):
        angles = np.arange(0, 2 * np.pi, h)
        e = np.array([_f(ERROR, _q(path(t)), _q(ref)) for t in angles])
        jumps = np.linalg.norm(np.diff(e, axis=0), axis=1)
        half_turn = np.abs(angles[1:] - np.pi) < 2 * h
        assert jumps[~half_turn].max() < 1.01 * h, jumps[~half_turn].max()  # |de| ≤ |ω| dt (|de/dθ| ≤ 1)
        assert jumps[half_turn].max() > 3.9  # e = 2k on one side, −2k on the other
        rpy = path(angles).as_euler("xyz")  # URDF's roll-pitch-yaw (scipy's extrinsic xyz)
        assert np.abs(np.diff(rpy, axis=0)).max() > np.pi  # (which does jump)


def test_subtract_inverts_the_error():
    rng = np.random.default_rng(3)
    for r in Rotation.random(50, random_state=rng):
        qa = _q(r)
        e = rng.normal(size=3)
        e *= rng.uniform(0, 1.99) / np.linalg.norm(e)
        qb = _f(SUBTRACT, qa, e)
        np.testing.assert_allclose(np.linalg.norm(qb), 1, atol=1e-14)
        np.testing.assert_allclose(_f(ERROR, qa, qb), e, atol=1e-12)


def test_rate_integrates_to_scipy_s_rotation_and_keeps_the_unit_norm():
    """``q̇ = ½ [0; ω] ⊗ q`` with ω constant in base axes is ``q(t) = exp(ω t) ⊗ q0``; with a
    quaternion off the sphere the norm term pulls it back at NORM_RATE."""
    rng = np.random.default_rng(4)
    q, t = SX.sym("q", 4), SX.sym("t")
    w = rng.normal(size=3)
    q0 = Rotation.random(random_state=rng)
    step = ca.Function("step", [t, q], [rk4(RATE(q, w), t, q, 1e-3)])
    x = _q(q0)
    for k in range(3000):
        x = _f(step, k * 1e-3, x)
    want = Rotation.from_rotvec(3.0 * w) * q0
    np.testing.assert_allclose(np.abs(_f(ERROR, x, _q(want))), 0, atol=1e-10)
    assert abs(np.linalg.norm(x) - 1) < 1e-12
    off = 1.05 * _q(q0)  # off the sphere: d|q|²/dt = 2 q·q̇ = 2 κ (1 − |q|²) |q|² (ω ⊗ q ⟂ q)
    rate = _f(RATE, off, w)
    np.testing.assert_allclose(2 * off @ rate, 2 * rotations.NORM_RATE * (1 - 1.05**2) * 1.05**2, rtol=1e-12)
    # the matrix of a quaternion is scipy's
    np.testing.assert_allclose(_f(MATRIX, _q(q0)).reshape(3, 3), q0.as_matrix(), atol=1e-14)


def test_of_rpy_and_of_matrix_are_the_rotations_they_name():
    rng = np.random.default_rng(5)
    r_, p_, y_ = SX.sym("r"), SX.sym("p"), SX.sym("y")
    of_rpy = ca.Function("of_rpy", [r_, p_, y_], [rotations.of_rpy(r_, p_, y_)])
    for _ in range(50):
        rpy = rng.uniform(-np.pi, np.pi, 3)
        want = Rotation.from_matrix(rot_rpy(*rpy))
        np.testing.assert_allclose(_f(ERROR, _f(of_rpy, *rpy), _q(want)), 0, atol=1e-12)
        R = Rotation.random(random_state=rng).as_matrix()
        np.testing.assert_allclose(_f(MATRIX, rotations.of_matrix(R)).reshape(3, 3), R, atol=1e-12)
    for R in (np.diag([1, -1, -1.0]), np.diag([-1, 1, -1.0]), np.diag([-1, -1, 1.0])):  # Shepperd's other branches
        np.testing.assert_allclose(_f(MATRIX, rotations.of_matrix(R)).reshape(3, 3), R, atol=1e-12)
    angles = rng.uniform(-np.pi, np.pi, (20, 3))
    between = [(Rotation.from_matrix(rot_rpy(*a)).inv() * Rotation.from_matrix(rot_rpy(*b))).magnitude()
               for a, b in zip(angles, angles[::-1], strict=True)]  # fmt: skip
    np.testing.assert_allclose(rotations.rpy_error_angle(angles, angles[::-1]), between, atol=1e-7)


# ---- an arm's quaternion pose ----------------------------------------------------------------
pin = pytest.importorskip("pinocchio")


@pytest.fixture(scope=shared)
def arms():
    return puma560(orientation="quaternion"), puma560()


def _pin_tool(model, data, q) -> tuple[np.ndarray, Rotation]:
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    placement = data.oMf[model.getFrameId("tool")]
    return placement.translation.copy(), Rotation.from_matrix(placement.rotation.copy())


@pytest.mark.oracle
def test_quaternion_pose_and_jacobian_are_pinocchio_s(arms):
    """``[p; q]`` of the tool relative to the offset, and ``J q̇ = [ṗ; ω]`` with ω about the
    offset's axes, against Pinocchio's frame placement and frame Jacobian (LOCAL_WORLD_ALIGNED)."""
    arm, _ = arms
    model = pin.buildModelFromUrdf(str(model_file("puma560.urdf")))
    data = model.createData()
    offset = Rotation.from_matrix(arm._R0)
    rng = np.random.default_rng(6)
    for _ in range(25):
        q = rng.uniform(-np.pi, np.pi, 6)
        x = arm.pose(q)
        p, R = _pin_tool(model, data, q)
        np.testing.assert_allclose(x[:3], p, atol=1e-12)
        np.testing.assert_allclose(_f(ERROR, x[3:], _q(offset.inv() * R)), 0, atol=1e-12)
        Jp = pin.computeFrameJacobian(model, data, q, model.getFrameId("tool"), pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(arm.jacobian(q), np.vstack([Jp[:3], arm._R0.T @ Jp[3:]]), atol=1e-12)


@pytest.mark.oracle
def test_pose_rate_integrates_to_pinocchio_s_orientation_on_a_free_run(arms):
    """The Puma falling freely under gravity from a random state, integrated with its pose
    quaternion as a state of its own at ``pose_rate(x, J q̇)``: at every second the quaternion is
    Pinocchio's orientation of the integrated joints (the rates integrate to the true rotation,
    through any angle), to the integrator's accuracy."""
    arm, _ = arms
    op = arm.operational
    model = pin.buildModelFromUrdf(str(model_file("puma560.urdf")))
    data = model.createData()
    offset = Rotation.from_matrix(arm._R0)
    q, v, X, t = SX.sym("q", 6), SX.sym("v", 6), SX.sym("X", 7), SX.sym("t")
    dq, dv = arm.forward(q, v, SX.zeros(6))
    rhs = ca.vertcat(dq, dv, op.pose_rate(X, arm.jacobian(q) @ v))
    state = ca.vertcat(q, v, X)
    step = ca.Function("step", [t, state], [rk4(rhs, t, state, 2e-4)])
    rng = np.random.default_rng(8)
    q0, v0 = rng.uniform(-2, 2, 6), rng.normal(size=6)
    z = np.concatenate([q0, v0, arm.pose(q0)])
    turned = 0.0
    for _ in range(3):
        before = z[:6]
        for k in range(5000):
            z = _f(step, k * 2e-4, z)
        _, R = _pin_tool(model, data, z[:6])
        np.testing.assert_allclose(_f(ERROR, z[15:19], _q(offset.inv() * R)), 0, atol=1e-7)
        np.testing.assert_allclose(z[12:15], arm.pose(z[:6])[:3], atol=1e-9)
        turned += np.abs(z[:6] - before).sum()
    assert turned > 2 * np.pi  # the joints went through more than a turn between them
    assert abs(np.linalg.norm(z[15:19]) - 1) < 1e-10


def test_operational_pose_operations(arms):
    """``difference`` is ``[Δp; error]``, ``subtract`` its inverse, ``pose_rate`` the
    quaternion's; with roll–pitch–yaw all three are those of vectors."""
    quat, rpy = arms
    rng = np.random.default_rng(9)
    a, b = quat.pose(rng.uniform(-3, 3, 6)), quat.pose(rng.uniform(-3, 3, 6))
    op = quat.operational
    d = op.difference(a, b)
    np.testing.assert_allclose(d, np.r_[a[:3] - b[:3], _f(ERROR, a[3:], b[3:])], atol=0)
    np.testing.assert_allclose(op.difference(a, op.subtract(a, d)), d, atol=1e-12)
    w = rng.normal(size=6)
    np.testing.assert_allclose(op.pose_rate(a, w), np.r_[w[:3], _f(RATE, a[3:], w[3:])], atol=0)
    assert (op.pose_size, op.n, rpy.operational.pose_size) == (7, 6, 6)
    x, y = rng.normal(size=6), rng.normal(size=6)
    r = rpy.operational
    assert np.array_equal(r.difference(x, y), x - y) and np.array_equal(r.subtract(x, y), x - y)
    assert np.array_equal(r.pose_rate(x, y), y)
    assert quat.pose_signals.pose_names == ("x", "y", "z", "qw", "qx", "qy", "qz")
    assert quat.pose_signals.dof_names == ("x", "y", "z", "rx", "ry", "rz")
    # inverse kinematics reaches a quaternion pose
    q = quat.inverse_kinematics(a, np.zeros(6) + 0.3)
    np.testing.assert_allclose(op.difference(quat.pose(q), a), 0, atol=1e-9)


def test_quaternion_needs_a_full_pose():
    from elsync.plants.arm import planar2

    with pytest.raises(InputError, match="needs all six outputs"):
        planar2(orientation="quaternion")
    with pytest.raises(InputError, match="orientation must be one of rpy, quaternion"):
        puma560(orientation="matrix")
