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


def computed_torque(
    plant: ELPlant, x: Expr, xdot: Expr, xd: Expr, xd_dot: Expr, xd_ddot: Expr, Kp: Expr, Kd: Expr,
    at: Expr | None = None,
) -> Expr:  # fmt: skip
    """Computed-torque tracking on the leader's own model (generalized force):
    ``τ = M (ẍ_d − K_d (ẋ − ẋ_d) − K_p (x − x_d)) + C ẋ + D ẋ + g``, so that the tracking error
    obeys ``ë + K_d ė + K_p e = 0`` when the model is exact. ``at``: the model's configuration
    (default ``x``; an arm's joint angles in operational space)."""
    at = x if at is None else at
    a = xd_ddot - Kd @ (xdot - xd_dot) - Kp @ (x - xd)
    return (plant.inertia_times(at, a) + plant.coriolis_times(at, xdot, xdot)
            + plant.damping_times(at, xdot, xdot) + plant.g(at))
