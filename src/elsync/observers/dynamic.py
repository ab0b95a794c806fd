"""The dynamic (model-based) observer scheme (paper Section 2.3): an error observer built on
the follower's own model and control law, the leader's states recovered algebraically.

States: ``e_hat`` (``ê``, estimate of ``e = x − xm``) and ``s_hat`` (``ŝ``, estimate of
``s = ė + Λ e``).
"""

from __future__ import annotations

from elsync.observers import theorems
from elsync.observers.common import Gains, Scheme, SchemeOutput, coordination_law
from elsync.plants.base import ELPlant, Expr


class DynamicObserver(Scheme):
    """Error observer (33) + coordination law (32), leader estimates (38)."""

    name = "dynamic"
    state_names = ("e_hat", "s_hat")
    state_kinds = {"e_hat": "position", "s_hat": "velocity"}
    matrix_gains = ("L1", "L2", "lam", "Kp", "Kd")
    scalar_gains = ()
    pose_aware = True

    @staticmethod
    def initial_state(y_leader0, x0, xdot0, model=None) -> dict:
        """``ê`` starts on the measured error, ``ŝ`` at zero."""
        e0 = x0 - y_leader0 if model is None else model.difference(x0, y_leader0)
        return {"e_hat": e0, "s_hat": 0 * xdot0}

    @staticmethod
    def evaluate(
        model: ELPlant, g: Gains, y_leader: Expr, x: Expr, xdot: Expr, states: dict, at: Expr | None = None
    ) -> SchemeOutput:
        """The scheme at one instant; ``at``: the model's configuration (default ``x``, see
        :func:`~elsync.observers.common.coordination_law`)."""
        at = x if at is None else at
        e_hat, s_hat = states["e_hat"], states["s_hat"]
        e = model.difference(x, y_leader)  # (17)
        e_tilde = e - e_hat
        e_hat_dot = s_hat - g.lam @ e_hat + g.L1 @ e_tilde  # (33)
        s_hat_dot = -model.inertia_solve(
            at,
            model.coriolis_times(at, xdot, s_hat) + model.damping_times(at, xdot, s_hat)
            + g.Kd @ s_hat + g.Kp @ e_hat,
        ) + g.L2 @ e_tilde  # (33)
        y_dot = xdot - s_hat  # (38)
        y_ddot = -g.lam @ e_hat_dot  # (38)
        tau = coordination_law(model, at, xdot, y_dot, y_ddot, s_hat, e, g)  # (32)
        return SchemeOutput(
            tau=tau,
            state_dot={"e_hat": e_hat_dot, "s_hat": s_hat_dot},
            leader_position_estimate=model.subtract(x, e_hat),
            leader_velocity_estimate=y_dot + g.lam @ e_hat,
        )

    @staticmethod
    def conditions(gains: dict, envelope: list, epsilons=theorems.EPSILONS, **kw) -> list[theorems.Condition]:
        """Theorem 4: (41), and ``Q1β``, ``Q2``, ``Q3``, ``Q4`` positive definite for some ε > 1."""
        return theorems.check_dynamic(gains, envelope, epsilons)
