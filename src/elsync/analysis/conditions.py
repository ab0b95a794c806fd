"""The schemes' sufficient conditions for a scenario's gains, over the operating envelope its own
run visits: ``M(x)`` and ``D(x, ẋ)`` of the control model sampled along the run. The conditions
themselves are the schemes' (:meth:`elsync.schemes.Scheme.conditions`; the paper's two in
:mod:`elsync.observers.theorems`)."""

from __future__ import annotations

import numpy as np

from elsync import schemes
from elsync._arrays import is_whole
from elsync.errors import InputError
from elsync.observers.theorems import (
    EPSILONS,
    Condition,
    UltimateBound,
    check_dynamic,
    check_kinematic,
    dynamic_matrices,
    kinematic_bound,
    kinematic_matrices,
    margin,
)
from elsync.scenario.schema import Scenario
from elsync.sim.cf import error as cf_error
from elsync.sim.cf import per_dof

__all__ = ["EPSILONS", "Condition", "UltimateBound", "check", "check_dynamic", "check_envelope", "check_kinematic",
           "check_with_bound", "dynamic_matrices", "envelope_from_dataset", "kinematic_bound", "kinematic_matrices",
           "margin"]  # fmt: skip


def envelope_from_dataset(sc: Scenario, ds, samples: int = 200) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The control model's M(x) and D(x, ẋ) at ``samples`` states the follower visits in the run
    ``ds`` (from :func:`elsync.run`) of the scenario with these gains."""
    from elsync.plants import make_plant

    model = make_plant(sc.control)
    if sc.is_arm:  # the operational-space model, at the joint configurations the follower visits
        model = model.operational
    idx = np.linspace(0, ds.sizes["time"] - 1, samples).astype(int)
    x = ds.follower_joints.values if sc.is_arm else per_dof(ds, "follower_position").values
    xd, times = per_dof(ds, "follower_velocity").values, ds.time.values  # (read once: not per sample)
    return [(f"t = {times[i]:.2f} s, ẋ = {np.round(xd[i], 3).tolist()}", model.M(x[i]), model.D(x[i], xd[i]))
            for i in idx]  # fmt: skip


def _run_envelope(sc: Scenario, scheme: str, samples: int):
    """The envelope of the scenario's own run and the run (None where the scheme declares no
    conditions); a scenario of several followers, or a scheme it gives no gains, refused."""
    from elsync.sim.run import run

    if sc.followers and len(sc.followers) > 1:
        raise InputError(f"scenario {sc.name} has {len(sc.followers)} followers; the gain conditions are checked "
                         "for one (a scenario of that follower alone)")  # fmt: skip
    sc.gains(scheme)
    if not schemes.declares_conditions(schemes.get(scheme)):
        return None
    ds = run(sc, scheme=scheme)
    return envelope_from_dataset(sc, ds, samples), ds


def _checked(sc: Scenario | str, samples: int) -> tuple[Scenario, int]:
    """The scenario (loaded where named) and the number of samples, refused in a sentence where
    they are not a scenario and a count of 2 or more."""
    if not isinstance(sc, Scenario):
        from elsync.scenario.schema import load_scenario

        sc = load_scenario(sc)
    if not is_whole(samples) or samples < 2:
        raise InputError(f"samples: the envelope's instants, a whole number of 2 or more (got {samples!r})")
    return sc, int(samples)


def check_envelope(sc: Scenario, scheme: str, envelope: list[tuple[str, np.ndarray, np.ndarray]],
                   epsilons: np.ndarray = EPSILONS) -> list[Condition] | None:  # fmt: skip
    """The scheme's conditions for the scenario's gains over a given envelope (the dynamic
    ones searched over ``epsilons``: a subset of :data:`EPSILONS` can only miss a passing ε);
    None where the scheme declares none."""
    return schemes.get(scheme).conditions(sc.gains(scheme), envelope, epsilons=epsilons)


def check(sc: Scenario | str, scheme: str, samples: int = 200) -> list[Condition] | None:
    """Every condition of the scheme's theorems for the scenario's gains and control model
    (``sc``: a scenario, or its name or file); the envelope from ``samples`` instants of a run."""
    sc, samples = _checked(sc, samples)
    got = _run_envelope(sc, scheme, samples)
    return None if got is None else check_envelope(sc, scheme, got[0])


def check_with_bound(sc: Scenario | str, scheme: str, samples: int = 200) -> tuple[list[Condition] | None,
                                                                                  UltimateBound | None]:
    """:func:`check`, and where the theory gives one (the kinematic scheme, Q > 0) its ultimate
    bound beside the simulated error. The dynamic scheme's bound (49) is garbled in the paper's
    text and not derived here."""
    sc, samples = _checked(sc, samples)
    got = _run_envelope(sc, scheme, samples)
    if got is None:
        return None, None
    env, ds = got
    if scheme != "kinematic":
        return check_envelope(sc, scheme, env), None
    lo, hi = sc.window
    steady = dict(time=slice(lo, hi))
    e = cf_error(ds).sel(**steady)
    simulated = float(np.sqrt((e**2).sum("dof")).max())
    V_M = float(np.sqrt((per_dof(ds, "coordination_target_velocity")**2).sum("dof")).max())  # noqa: N806
    return check_envelope(sc, scheme, env), kinematic_bound(sc.gains(scheme), env, V_M, simulated)
