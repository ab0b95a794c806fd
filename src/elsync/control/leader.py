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


def computed_torque(
    plant: ELPlant, x: Expr, xdot: Expr, xd: Expr, xd_dot: Expr, xd_ddot: Expr, Kp: Expr, Kd: Expr
) -> Expr:
    """Computed-torque tracking on the leader's own model (generalized force):
    ``τ = M (ẍ_d − K_d (ẋ − ẋ_d) − K_p (x − x_d)) + C ẋ + D ẋ + g``, so that the tracking error
    obeys ``ë + K_d ė + K_p e = 0`` when the model is exact."""
    a = xd_ddot - Kd @ (xdot - xd_dot) - Kp @ (x - xd)
    return (plant.inertia_times(x, a) + plant.coriolis_times(x, xdot, xdot)
            + plant.damping_times(x, xdot, xdot) + plant.g(x))
