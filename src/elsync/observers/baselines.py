"""Baseline estimators, the paper's motivation made measurable: the same coordination law
(32), fed with the leader velocity and acceleration from a generic estimator instead of the
paper's observers (certainty equivalence).

- :class:`HighGainObserver`: a third-order high-gain observer of the measured leader position,
  ``ξ̇1 = ξ2 + (3/ε) ỹ``, ``ξ̇2 = ξ3 + (3/ε²) ỹ``, ``ξ̇3 = (1/ε³) ỹ`` with ``ỹ = y − ξ1`` (a triple
  pole at ``−1/ε``); ``ξ2, ξ3`` estimate ``ẋm, ẍm``.
- :class:`FilteredDerivative`: numerical differentiation through a second-order low-pass,
  ``ÿf = ω² (y − yf) − 2 ζ ω ẏf``; ``ẏf, ÿf`` estimate ``ẋm, ẍm``.
- :class:`BackwardDifference`: the raw backward differences of the samples,
  ``v̂ = (y_k − y_{k−1}) / h``, ``â = (y_k − 2 y_{k−1} + y_{k−2}) / h²``: a discrete-time estimator
  (its states are the two previous samples), so it runs with ``follower.sampled = true`` only.
"""

from __future__ import annotations

from elsync.observers.common import Scheme, SchemeOutput, coordination_law
from elsync.plants.base import ELPlant, Expr


def certainty_equivalence(
    model: ELPlant, g, y: Expr, x: Expr, xdot: Expr, v_hat: Expr, a_hat: Expr, at: Expr | None = None
) -> Expr:
    """Law (32) with ``ẏ = v̂ − Λ e``, ``ÿ = â − Λ (ẋ − v̂)``, ``s = ẋ − ẏ``, ``e = x − y``."""
    e = x - y
    yr_dot = v_hat - g.lam @ e
    yr_ddot = a_hat - g.lam @ (xdot - v_hat)
    return coordination_law(model, x if at is None else at, xdot, yr_dot, yr_ddot, xdot - yr_dot, e, g)


class HighGainObserver(Scheme):
    """The high-gain observer baseline: coordination gains, and ε (triple pole at −1/ε)."""

    name = "highgain"
    state_names = ("xi1", "xi2", "xi3")
    state_kinds = {"xi1": "position", "xi2": "velocity", "xi3": "acceleration"}
    matrix_gains = ("lam", "Kp", "Kd")
    scalar_gains = ("eps",)
    scalar_defaults = {"eps": 0.1}

    @staticmethod
    def initial_state(y_leader0, x0, xdot0) -> dict:
        return {"xi1": y_leader0, "xi2": 0 * y_leader0, "xi3": 0 * y_leader0}

    @staticmethod
    def evaluate(
        model: ELPlant, g, y_leader: Expr, x: Expr, xdot: Expr, states: dict, at: Expr | None = None
    ) -> SchemeOutput:
        xi1, xi2, xi3 = states["xi1"], states["xi2"], states["xi3"]
        err = y_leader - xi1
        return SchemeOutput(
            tau=certainty_equivalence(model, g, y_leader, x, xdot, xi2, xi3, at),
            state_dot={"xi1": xi2 + 3 / g.eps * err, "xi2": xi3 + 3 / g.eps**2 * err, "xi3": err / g.eps**3},
            leader_position_estimate=xi1,
            leader_velocity_estimate=xi2,
        )


class FilteredDerivative(Scheme):
    """The filtered-derivative baseline: coordination gains, and the low-pass ω, ζ."""

    name = "derivative"
    state_names = ("yf", "vf")
    state_kinds = {"yf": "position", "vf": "velocity"}
    matrix_gains = ("lam", "Kp", "Kd")
    scalar_gains = ("omega", "zeta")
    scalar_defaults = {"omega": 5.0, "zeta": 0.7}

    @staticmethod
    def initial_state(y_leader0, x0, xdot0) -> dict:
        return {"yf": y_leader0, "vf": 0 * y_leader0}

    @staticmethod
    def evaluate(
        model: ELPlant, g, y_leader: Expr, x: Expr, xdot: Expr, states: dict, at: Expr | None = None
    ) -> SchemeOutput:
        yf, vf = states["yf"], states["vf"]
        af = g.omega**2 * (y_leader - yf) - 2 * g.zeta * g.omega * vf
        return SchemeOutput(
            tau=certainty_equivalence(model, g, y_leader, x, xdot, vf, af, at),
            state_dot={"yf": vf, "vf": af},
            leader_position_estimate=yf,
            leader_velocity_estimate=vf,
        )


class BackwardDifference(Scheme):
    """The backward-difference baseline (a discrete-time estimator: ``follower.sampled = true``):
    the coordination gains only."""

    name = "difference"
    state_names = ("y1", "y2")  # the samples y_{k−1}, y_{k−2}
    state_kinds = {"y1": "position", "y2": "position"}
    matrix_gains = ("lam", "Kp", "Kd")
    scalar_gains = ()
    discrete = True

    @staticmethod
    def initial_state(y_leader0, x0, xdot0) -> dict:
        return {"y1": y_leader0, "y2": y_leader0}  # as if the leader had been at rest

    @staticmethod
    def evaluate(
        model: ELPlant, g, y_leader: Expr, x: Expr, xdot: Expr, states: dict, at: Expr | None = None, *, h: float
    ) -> SchemeOutput:
        y1, y2 = states["y1"], states["y2"]
        v_hat = (y_leader - y1) / h
        a_hat = (y_leader - 2 * y1 + y2) / h**2
        return SchemeOutput(
            tau=certainty_equivalence(model, g, y_leader, x, xdot, v_hat, a_hat, at),
            state_dot={"y1": 0 * y1, "y2": 0 * y2},
            leader_position_estimate=y_leader,
            leader_velocity_estimate=v_hat,
            state_next={"y1": y_leader, "y2": y1},
        )
