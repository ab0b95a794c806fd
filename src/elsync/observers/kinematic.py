"""The kinematic observer scheme (paper Section 2.2): a virtual system driven to the measured
leader by a kinematic control law with integral action, and the follower coordinated to it.

States: ``xv`` (the virtual system's position, eq. 8) and ``z`` (the integral of ``ev``).
"""

from __future__ import annotations

from elsync.observers import theorems
from elsync.observers.common import Gains, Scheme, SchemeOutput, coordination_law
from elsync.plants.base import ELPlant, Expr


class KinematicObserver(Scheme):
    """Virtual system + coordination controller, eqs. (10)–(20)."""

    name = "kinematic"
    state_names = ("xv", "z")
    state_kinds = {"xv": "position", "z": "position*time"}
    matrix_gains = ("L1", "L2", "lam", "Kp", "Kd")
    scalar_gains = ()
    pose_aware = True
    pose_states = ("xv",)

    @staticmethod
    def initial_state(y_leader0, x0, xdot0, model=None) -> dict:
        """The virtual system starts on the first leader measurement, its integral at zero."""
        return {"xv": y_leader0, "z": 0 * xdot0}

    @staticmethod
    def evaluate(
        model: ELPlant, g: Gains, y_leader: Expr, x: Expr, xdot: Expr, states: dict, at: Expr | None = None
    ) -> SchemeOutput:
        """The scheme at one instant; ``at``: the model's configuration (default ``x``, see
        :func:`~elsync.observers.common.coordination_law`)."""
        xv, z = states["xv"], states["z"]
        ev = model.difference(xv, y_leader)  # (10)
        xv_dot = -g.L1 @ ev - g.L2 @ z  # (11) and (16): J(xv) νv
        e = model.difference(x, xv)  # (17)
        e_dot = xdot - xv_dot
        yv_dot = xv_dot - g.lam @ e  # (17)
        s = xdot - yv_dot  # (18)
        yv0_ddot = (g.L1 @ g.L1 - g.L2) @ ev + g.L1 @ g.L2 @ z - g.lam @ e_dot  # (19)
        tau = coordination_law(model, x if at is None else at, xdot, yv_dot, yv0_ddot, s, e, g)  # (20)
        return SchemeOutput(
            tau=tau,
            state_dot={"xv": model.pose_rate(xv, xv_dot), "z": ev},
            leader_position_estimate=xv,
            leader_velocity_estimate=xv_dot,
        )

    @staticmethod
    def conditions(gains: dict, envelope: list, **kw) -> list[theorems.Condition]:
        """Theorem 1 (``L2_m > 1/4``) and Theorem 3 (``P``, ``Q`` positive definite)."""
        return theorems.check_kinematic(gains, envelope)
