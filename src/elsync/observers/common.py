"""What every scheme shares: the :class:`Scheme` contract, the gains, the output record, and the
coordination law."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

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


# a state's kind (Scheme.state_kinds) → what its units add to the plant's position units (UDUNITS)
STATE_KINDS = {"position": "", "velocity": " s-1", "acceleration": " s-2", "position*time": " s"}


class Scheme:
    """The contract of an observer scheme with its coordination controller: what a scheme must
    declare and implement to run everywhere a packaged one does (scenario gains tables, runs,
    batches, sweeps, the deployable follower, generated C). Subclass it and register an
    instance with :func:`elsync.schemes.register` (or an ``elsync.schemes`` entry point).

    Declarations (class attributes):

    ``name``
        The scheme's name: the key of its gains table ``[schemes.NAME.gains]`` and of
        ``--scheme NAME``; lower case letters, digits and ``_``.
    ``state_names``
        The scheme's internal states, one vector of the coordination's dimension ``n`` each
        (a virtual system's position, an error estimate, a filter's output, ...).
    ``state_kinds``
        What each state measures, by name: ``"position"``, ``"velocity"``, ``"acceleration"``
        or ``"position*time"`` (an integral of a position error). Its units in a run's dataset
        follow from the plant's (metres and radians for a ship's position, ``m s`` for the
        integral); a state not named is recorded without units.
    ``matrix_gains``
        Gains that are symmetric positive definite ``n×n`` matrices (a scenario gives each as a
        number, a diagonal or a full matrix); the scheme receives them as CasADi matrices.
    ``scalar_gains``, ``scalar_defaults``
        Positive scalar gains, and the defaults of those a scenario may leave out.
    ``pose_aware``, ``pose_states``
        False (default): the scheme treats poses as vectors (``x − xv``) and runs only on plants
        whose pose is one. True: it takes differences of poses with ``model.difference``,
        recovers a pose with ``model.subtract`` and integrates the states named in
        ``pose_states`` (poses themselves, of ``model.pose_size`` components, the others having
        n) at ``model.pose_rate``: it then also runs on an arm with quaternion orientation, and
        its ``initial_state`` receives ``model=`` as a keyword.
    ``discrete``
        False (default): a continuous-time scheme, ``state_dot`` integrated with the loop (or by
        RK4 over each sample of a sampled controller). True: a discrete-time estimator updated by
        ``state_next`` once a sample; it runs with ``follower.sampled = true`` only and its
        ``evaluate`` receives the sample time as keyword ``h``.

    Methods:

    ``initial_state(y_leader0, x0, xdot0) -> dict``
        Each state's value at t = 0 from the first measurements (CasADi expressions).
    ``evaluate(model, g, y_leader, x, xdot, states, at=None, **kw) -> SchemeOutput``
        The scheme at one instant, as CasADi expressions of its inputs: ``model`` the follower's
        control model (an :class:`~elsync.plants.ELPlant`: ``inertia_times``, ``coriolis_times``,
        ``damping_times``, ``g``, ``inertia_solve``, evaluated at ``at``), ``g`` the gains as
        attributes, ``y_leader`` the measured leader position (shifted by the separation,
        filtered where a wave filter is on: the scheme's only information about the leader),
        ``x``, ``xdot`` the follower's own measured position and velocity in the coordination
        coordinates, ``states`` the internal states by name. Must return ``tau`` (the generalized
        force in the coordination coordinates), ``state_dot`` for every state (``state_next``
        as well, for a discrete scheme) and the leader estimates.
    ``conditions(gains, envelope, **kw) -> list[Condition] | None``
        The scheme's sufficient conditions for its gains (``gains`` by name as numpy arrays)
        over an ``envelope`` of ``(where, M, D)`` samples of the control model; None (the
        default) where the scheme declares none: ``elsync check`` then says so.
    """

    name: ClassVar[str] = ""
    state_names: ClassVar[tuple[str, ...]] = ()
    state_kinds: ClassVar[Mapping[str, str]] = {}
    matrix_gains: ClassVar[tuple[str, ...]] = ()
    scalar_gains: ClassVar[tuple[str, ...]] = ()
    scalar_defaults: ClassVar[Mapping[str, float]] = {}
    discrete: ClassVar[bool] = False
    pose_aware: ClassVar[bool] = False
    pose_states: ClassVar[tuple[str, ...]] = ()

    def initial_state(self, y_leader0: Expr, x0: Expr, xdot0: Expr, **kw: Any) -> dict[str, Expr]:
        raise NotImplementedError(f"scheme {self.name!r} does not implement initial_state")

    def evaluate(self, model: ELPlant, g: Any, y_leader: Expr, x: Expr, xdot: Expr, states: dict,
                 at: Expr | None = None, **kw: Any) -> SchemeOutput:  # fmt: skip
        raise NotImplementedError(f"scheme {self.name!r} does not implement evaluate")

    def conditions(self, gains: dict, envelope: list, **kw: Any) -> list | None:
        return None

    def __repr__(self) -> str:  # pragma: no mutate
        return f"<scheme {self.name}>"


def coordination_law(
    model: ELPlant, at: Expr, xdot: Expr, yr_dot: Expr, yr_ddot: Expr, s: Expr, e: Expr, g: Gains
) -> Expr:
    """The Paden–Panja coordination law shared by both schemes, eqs. (20) and (32):
    ``τ = M(x) ÿ_r + C(x, ẋ) ẏ_r + D(x, ẋ) ẏ_r + g(x) − K_d s − K_p e``, with the scheme's
    reference velocity ``ẏ_r``, acceleration ``ÿ_r`` and measure of tracking ``s``. ``at`` is the
    configuration the model is evaluated at: the position ``x`` itself for a ship; for an arm in
    operational space its joint angles and their measured velocity ``[q; q̇]`` (its ``Mx``
    depends on ``q``, which ``x`` does not fix, and its ``Cx`` is taken along ``q̇``)."""
    return (
        model.inertia_times(at, yr_ddot)
        + model.coriolis_times(at, xdot, yr_dot)
        + model.damping_times(at, xdot, yr_dot)
        + model.g(at)
        - g.Kd @ s
        - g.Kp @ e
    )
