"""The leader: a plant under its own tracking controller, following its own reference.

None of this is visible to the follower: its observers and controllers receive only the
measured leader position (see :mod:`elsync.sim.assemble`).
"""

from __future__ import annotations

import casadi as ca

from elsync.plants.base import ELPlant, Expr


def sine_reference(t: ca.SX, U, varpi, amplitude) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The paper's Section 4 path ``N = U t``, ``E = a sin(ϖ t)``, heading along the tangent
    ``ψ = atan2(Ė, Ṅ)``; returns ``(x_d, ẋ_d, ẍ_d)`` with derivatives by exact AD in ``t``."""
    north = U * t
    east = amplitude * ca.sin(varpi * t)
    psi = ca.atan2(ca.jacobian(east, t), ca.jacobian(north, t))
    xd = ca.vertcat(north, east, psi)
    xd_dot = ca.jacobian(xd, t)
    xd_ddot = ca.jacobian(xd_dot, t)
    return xd, xd_dot, xd_ddot


def path_reference(t: ca.SX, kind: str, center: Expr, radius, omega) -> tuple[ca.SX, ca.SX, ca.SX]:
    """An arm's workspace path about the pose ``center``, in the plane of its first two
    coordinates: ``circle`` ``c + r (cos ωt, sin ωt)``, ``eight`` ``c + r (sin ωt, ½ sin 2ωt)``;
    returns ``(x_d, ẋ_d, ẍ_d)`` by exact AD in ``t``."""
    if kind == "circle":
        u, v = radius * ca.cos(omega * t), radius * ca.sin(omega * t)
    else:
        u, v = radius * ca.sin(omega * t), 0.5 * radius * ca.sin(2 * omega * t)
    n = center.numel()
    xd = center + ca.vertcat(u, v, ca.SX.zeros(n - 2))
    xd_dot = ca.jacobian(xd, t)
    return xd, xd_dot, ca.jacobian(xd_dot, t)


def turning_reference(t: ca.SX, path: tuple[ca.SX, ca.SX, ca.SX], quaternion: bool, spin=0.0, tilt=0.0,
                      tilt_omega=1.0) -> tuple[ca.SX, ca.SX, ca.SX]:  # fmt: skip
    """A 6-DOF path (:func:`path_reference`, ``[p; roll, pitch, yaw]``) whose tool turns:
    orientation ``R(t) = R_c Rz(spin t) Ry(tilt sin(tilt_omega t))`` about the tool's own axes
    (``R_c`` the path's roll–pitch–yaw). ``quaternion``: ``(x_d, ẋ_d, ẍ_d)`` as the pose
    ``[p; q]`` and the velocity ``[ṗ; ω]`` (``ω = 2 vec(q̇ ⊗ q*)``, base axes) with its rate;
    else the roll–pitch–yaw of ``R(t)`` (continuous only where the scenario's check allows it)."""
    from elsync.plants import rotations
    from elsync.plants.arm import rpy_of

    xd, xd_dot, xd_ddot = path
    c = xd[3:6]
    q = rotations.mul(rotations.of_rpy(c[0], c[1], c[2]),
                      rotations.mul(rotations.about((0, 0, 1), spin * t),
                                    rotations.about((0, 1, 0), tilt * ca.sin(tilt_omega * t))))  # fmt: skip
    if quaternion:
        w = rotations.angular_velocity(q, ca.jacobian(q, t))
        return ca.vertcat(xd[:3], q), ca.vertcat(xd_dot[:3], w), ca.vertcat(xd_ddot[:3], ca.jacobian(w, t))
    rpy = rpy_of(rotations.matrix(q))
    rpy_dot = ca.jacobian(rpy, t)
    return (ca.vertcat(xd[:3], rpy), ca.vertcat(xd_dot[:3], rpy_dot),
            ca.vertcat(xd_ddot[:3], ca.jacobian(rpy_dot, t)))  # fmt: skip


def computed_torque(
    plant: ELPlant, x: Expr, xdot: Expr, xd: Expr, xd_dot: Expr, xd_ddot: Expr, Kp: Expr, Kd: Expr,
    at: Expr | None = None,
) -> Expr:  # fmt: skip
    """Computed-torque tracking on the leader's own model (generalized force):
    ``τ = M (ẍ_d − K_d (ẋ − ẋ_d) − K_p (x ⊖ x_d)) + C ẋ + D ẋ + g``, so that the tracking error
    obeys ``ë + K_d ė + K_p e = 0`` when the model is exact (``x ⊖ x_d``: ``plant.difference``,
    ``x − x_d`` for a vector pose; for a quaternion the orientation error, the classical
    quaternion feedback: with the exact model, ``dω̃/dt + Kd ω̃ + Kp e = 0``, whose error tends to
    zero from every orientation off the half turn, where ``e`` switches side).
    ``at``: the model's configuration
    (default ``x``; an arm's joint angles in operational space)."""
    at = x if at is None else at
    a = xd_ddot - Kd @ (xdot - xd_dot) - Kp @ plant.difference(x, xd)
    return (plant.inertia_times(at, a) + plant.coriolis_times(at, xdot, xdot)
            + plant.damping_times(at, xdot, xdot) + plant.g(at))
