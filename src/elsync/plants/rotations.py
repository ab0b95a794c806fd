"""Unit quaternions: orientation without singularities (Remark 3).

A quaternion is ``q = [η; ε]`` (scalar first, Hamilton's product ``⊗``), the rotation by ``θ``
about the unit axis ``k`` being ``[cos θ/2; sin θ/2 k]``; ``q`` and ``−q`` are the same rotation
(the double cover). Angular velocities are in the base's (the world's) axes, so that
``q̇ = ½ [0; ω] ⊗ q``.

The orientation error of ``qa`` from ``qb`` is ``e = 2 sgn(η) ε`` of ``qe = qa ⊗ qb*`` (base
axes): the sign picks the shorter of the two rotations, so ``e`` is the same for ``±qa`` and
``±qb``; ``|e| = 2 sin(θ/2)`` of the rotation angle ``θ ∈ [0, π]`` between them, ``e ≈ θ k`` for a
small one (the rotation vector), and ``e`` is continuous except at ``θ = π`` exactly, where the
shorter rotation changes side.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

SX = ca.SX

# the rate that pulls |q| back to 1 (1/s): |q| = 1 is invariant under q̇ = ½ ω ⊗ q, the term only
# removes the integrator's truncation drift (RK4: O(h⁴) a step)
NORM_RATE = 1.0


def mul(a, b):
    """Hamilton's product ``a ⊗ b``."""
    aw, av, bw, bv = a[0], a[1:4], b[0], b[1:4]
    return ca.vertcat(aw * bw - ca.dot(av, bv), aw * bv + bw * av + ca.cross(av, bv))


def conj(q):
    """``q*``: the inverse rotation of a unit quaternion."""
    return ca.vertcat(q[0], -q[1:4])


def about(axis, angle):
    """The rotation by ``angle`` about the unit ``axis``."""
    return ca.vertcat(ca.cos(angle / 2), ca.sin(angle / 2) * SX(np.asarray(axis, dtype=float)))


def of_rpy(r, p, y):
    """The quaternion of ``Rz(y) Ry(p) Rx(r)`` (URDF's roll–pitch–yaw), smooth in the angles."""
    return mul(about((0, 0, 1), y), mul(about((0, 1, 0), p), about((1, 0, 0), r)))


def of_matrix(R: np.ndarray) -> np.ndarray:
    """A unit quaternion of the rotation matrix ``R`` (numbers; Shepperd's branch on the largest
    of ``1 + tr R`` and ``1 + 2 R_ii − tr R``, for the constant frames of a chain)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        w = 0.5 * np.sqrt(1 + tr)
        q = [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)]
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = 2 * np.sqrt(1 + 2 * R[i, i] - tr)
        q = [0.0] * 4
        q[0] = (R[m, j] - R[j, m]) / s
        q[1 + i] = s / 4
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + m] = (R[m, i] + R[i, m]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def matrix(q):
    """The rotation matrix of a unit quaternion (symbolic)."""
    w, v = q[0], q[1:4]
    K = ca.skew(v)
    return SX.eye(3) + 2 * w * K + 2 * (K @ K)


def error(qa, qb):
    """``e = 2 sgn(η) ε`` of ``qa ⊗ qb*`` (module docstring), each normalized first."""
    qe = mul(qa, conj(qb)) / (ca.norm_2(qa) * ca.norm_2(qb))
    return 2 * ca.if_else(qe[0] < 0, -1, 1) * qe[1:4]


def subtract(qa, e):
    """The ``qb`` with ``error(qa, qb) = e`` (``|e| ≤ 2``; beyond, the half-turn it tends to)."""
    half = e / 2
    s = ca.dot(half, half)
    qe = ca.vertcat(ca.sqrt(ca.fmax(1 - s, 0)), half) / ca.sqrt(ca.fmax(s, 1))
    return mul(conj(qe), qa / ca.norm_2(qa))


def rate(q, w):
    """``q̇ = ½ [0; ω] ⊗ q + κ (1 − |q|²) q`` (``ω`` in base axes; ``κ``: :data:`NORM_RATE`)."""
    return 0.5 * mul(ca.vertcat(0, w), q) + NORM_RATE * (1 - ca.dot(q, q)) * q


def angular_velocity(q, q_dot):
    """``ω = 2 vec(q̇ ⊗ q*)`` in base axes (the inverse of :func:`rate` on the unit sphere)."""
    return 2 * mul(q_dot, conj(q))[1:4]


def error_array(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """:func:`error` on recorded numbers, evaluated over every row at once: quaternions
    (… × 4) in, errors (… × 3) out."""
    a, b = SX.sym("qa", 4), SX.sym("qb", 4)
    rows = np.reshape(np.asarray(qa, dtype=float), (-1, 4)), np.reshape(np.asarray(qb, dtype=float), (-1, 4))
    f = ca.Function("error", [a, b], [error(a, b)]).map(rows[0].shape[0])
    return np.asarray(f(rows[0].T, rows[1].T), dtype=float).T.reshape(np.shape(qa)[:-1] + (3,))


def error_angle(e: np.ndarray) -> np.ndarray:
    """The rotation angle ``θ = 2 asin(|e|/2)`` [rad] of orientation errors ``e`` (… × 3)."""
    return 2 * np.arcsin(np.clip(np.linalg.norm(e, axis=-1) / 2, 0, 1))


def rpy_matrices(rpy: np.ndarray) -> np.ndarray:
    """``Rz(y) Ry(p) Rx(r)`` of roll–pitch–yaw triples (… × 3) as (… × 3 × 3), numbers."""
    r, p, y = (np.asarray(rpy, dtype=float)[..., i] for i in range(3))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rows = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]]  # fmt: skip
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


def rpy_error_angle(rpy_a: np.ndarray, rpy_b: np.ndarray) -> np.ndarray:
    """The rotation angle [rad] between orientations given in roll–pitch–yaw (… × 3 each)."""
    Ra, Rb = rpy_matrices(rpy_a), rpy_matrices(rpy_b)
    cos = (np.einsum("...ij,...ij->...", Ra, Rb) - 1) / 2  # tr(Raᵀ Rb) = 1 + 2 cos θ
    return np.arccos(np.clip(cos, -1, 1))
