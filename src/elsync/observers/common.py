"""What both observer schemes share: gains, the output record, and the coordination law."""

from __future__ import annotations

from dataclasses import dataclass

from elsync.plants.base import ELPlant, Expr


@dataclass(frozen=True)
class Gains:
    """The five gains of a scheme, each a symmetric positive definite n×n matrix (numpy or
    CasADi). ``L1, L2``: the virtual-system gains (kinematic) or the error-observer gains
    (dynamic); ``lam``: the paper's ``Λ`` of the passive filter ``s = ė + Λ e``; ``Kp, Kd``: the
    coordination controller's proportional and damping gains."""

    L1: Expr
    L2: Expr
    lam: Expr
    Kp: Expr
    Kd: Expr


@dataclass
class SchemeOutput:
    """One evaluation of a scheme: the generalized force ``tau``, the derivatives of its
    internal states (``state_next`` instead, for a discrete-time estimator), and its estimates of
    the leader's position and velocity."""

    tau: Expr
    state_dot: dict[str, Expr]
    leader_position_estimate: Expr
    leader_velocity_estimate: Expr
    state_next: dict[str, Expr] | None = None


def coordination_law(
    model: ELPlant, at: Expr, xdot: Expr, yr_dot: Expr, yr_ddot: Expr, s: Expr, e: Expr, g: Gains
) -> Expr:
    """The Paden–Panja coordination law shared by both schemes, eqs. (20) and (32):
    ``τ = M(x) ÿ_r + C(x, ẋ) ẏ_r + D(x, ẋ) ẏ_r + g(x) − K_d s − K_p e``, with the scheme's
    reference velocity ``ẏ_r``, acceleration ``ÿ_r`` and measure of tracking ``s``. ``at`` is the
    configuration the model is evaluated at: the position ``x`` itself for a ship, the joint
    angles for an arm in operational space (its ``Mx`` depends on ``q``, which ``x`` does not fix)."""
    return (
        model.inertia_times(at, yr_ddot)
        + model.coriolis_times(at, xdot, yr_dot)
        + model.damping_times(at, xdot, yr_dot)
        + model.g(at)
        - g.Kd @ s
        - g.Kp @ e
    )
