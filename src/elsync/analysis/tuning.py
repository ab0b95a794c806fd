"""Gain tuning with CMA-ES (the ``cmaes`` package).

The search is over the logarithms of the scheme's gains, each a scalar times I or, with
``diagonal``, one value per DOF (``diag(g1, …, gn)``: a ship's surge, sway and yaw inertias differ
tenfold, and the dynamic conditions weigh ``M⁻¹Kp`` and ``M L2`` against each other per axis).
Two goals:

* ``optimum``: the scenario *with its actuator limits switched on*, relative to the shipped gains,
  ``J = w_region · region / region₀ + w_estimation · v̂ / v̂₀ + w_effort · τ_rms / τ_rms₀``
  (``region`` the coordination error region, ``v̂`` the worst x–y leader-velocity estimate bound,
  ``τ_rms`` the worst x–y RMS force);
* ``protocol``: the paper's protocol as an optimum, on the scenario as it is: the nominal region
  equal to the kinematic scheme's, no angle's error bound above the kinematic scheme's (the
  region measures lengths only), the error converged to its region as the steady window opens
  (the region over the window's second half at least ``CONVERGED`` = 0.9 × the whole window's:
  the least force alone buys a slower follower, whose "region" is its transient's tail), at the
  least force,
  ``J = |ln(region / region_kin)| + Σ_angles max(0, ln(bound / bound_kin))
  + max(0, ln(CONVERGED · region / region_late)) + w_effort · ln(τ_rms / τ_rms₀)``.

A candidate that diverges gets ``J = DIVERGED · W`` (1e7 · W, ``W`` the weights' sum, 1 at
least); one that fails a condition of ``elsync check`` over its own run's envelope, or whose
observer is too stiff for the step (below), gets ``J = INFEASIBLE · W + ln(1 + violation)``
(1e6 · W + …), whatever its objective: feasibility first,
every violation ranked between the feasible and the diverging (with 10 and 100, weights summing
over 10 ranked a failing candidate above the passing ones; CMA-ES reads ranks only).
Stiffness: the ``−M⁻¹Kd s`` terms of (21) and of
the error observer (33) are integrated with the loop's fixed step, so ``dt · λmax(M⁻¹Kd) ≤ 1``
over the envelope (RK4 is stable to 2.8; a real controller at that rate discretizes them the
same way).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from elsync import schemes
from elsync._arrays import is_whole
from elsync.errors import InputError, SimulationDiverged
from elsync.scenario.schema import Scenario, load_scenario, read_toml

STIFFNESS = 1.0  # the largest dt · λmax(M⁻¹ Kd) accepted
# the envelope of `elsync check` (same samples), ε on every 5th point of its grid: what passes
# here passes there, at a fifth of the cost
ENVELOPE_SAMPLES = 200
SEARCH_RANGE = (1e-3, 1e4)  # each gain's box, searched on its logarithm (widened to hold the start: search_box)
INFEASIBLE, DIVERGED = 1e6, 1e7  # × the weights' sum: above any feasible objective (a region 1e6 × the shipped one's)


@dataclass(frozen=True)
class Weights:
    region: float = 1.0
    estimation: float = 0.5
    effort: float = 0.5


def _measures(sc: Scenario, scheme: str) -> tuple[float, float, float]:
    from elsync.analysis.metrics import run_metrics

    m = run_metrics(sc, scheme=scheme)
    return _of(m)


def _of(m: dict) -> tuple[float, float, float]:
    return (m["coordination_error_region"], max(m["estimation_velocity_bound"][:2]), max(m["tau_rms"][:2]))


def stiffness(sc: Scenario, scheme: str, envelope: list[tuple[str, np.ndarray, np.ndarray]]) -> float:
    """``dt · λmax(M⁻¹ Kd)`` over the envelope (the eigenvalues of ``M⁻¹Kd`` are real and
    positive: it is similar to ``M^-½ Kd M^-½``)."""
    Kd = sc.gains(scheme)["Kd"]  # noqa: N806
    M = np.stack([m for _, m, _ in envelope])  # noqa: N806
    return sc.dt * float(np.linalg.eigvals(np.linalg.solve(M, np.broadcast_to(Kd, M.shape))).real.max())


def _floor(w: Weights) -> float:
    """What the scores of the infeasible and the diverging are multiplied by: a feasible
    objective grows with the weights (ranks are all CMA-ES reads)."""
    return max(1.0, w.region + w.estimation + w.effort)


def evaluate(sc: Scenario, scheme: str, gains: dict[str, float | list[float]], ref: tuple[float, float, float],
             w: Weights, check_conditions: bool = True, target: dict | None = None) -> tuple[float, dict]:  # fmt: skip
    """The objective of one gain set, and what it is made of: ``goal = optimum`` when
    ``target`` is None, else ``protocol`` with ``target`` the kinematic scheme's nominal
    ``region`` and ``angles`` (``{dof index: error bound}``). One run gives the metrics and the
    envelope the conditions are checked over."""
    from elsync.analysis.conditions import EPSILONS, check_envelope, envelope_from_dataset
    from elsync.analysis.metrics import CONVERGED, coordination_metrics
    from elsync.sim.run import run

    overrides = {f"schemes.{scheme}.gains.{k}": v for k, v in gains.items()}
    cand = load_scenario(sc, overrides)
    try:
        ds = run(cand, scheme=scheme)
    except SimulationDiverged:
        return DIVERGED * _floor(w), {"diverged": True}
    m = coordination_metrics(ds, cand, scheme, 0)
    region, est, effort = _of(m)
    if target is None:
        j = w.region * region / ref[0] + w.estimation * est / ref[1] + w.effort * effort / ref[2]
    else:
        bound = m["coordination_error_bound"]
        worse = sum(max(0.0, np.log(bound[i] / b)) for i, b in target["angles"].items())
        late = m["coordination_error_region_late"]  # (0: an error gone to zero has converged)
        converging = max(0.0, float(np.log(CONVERGED * region / late))) if late > 0 else 0.0
        j = abs(np.log(region / target["region"])) + worse + converging + w.effort * np.log(effort / ref[2])
    info = {"region": region, "estimation": est, "effort": effort, "objective": j}
    if check_conditions:
        env = envelope_from_dataset(cand, ds, ENVELOPE_SAMPLES)
        failed = [c for c in check_envelope(cand, scheme, env, EPSILONS[::5]) or () if not c.holds]
        k = stiffness(cand, scheme, env)
        if failed or k > STIFFNESS:
            stiff = [f"dt·λmax(M⁻¹Kd) = {k:.3g} > {STIFFNESS}"] if k > STIFFNESS else []
            info["fails"] = [c.name for c in failed] + stiff
            # only the violation counts outside the conditions: a good objective there would
            # hold the search in the infeasible region
            violation = float(np.log1p(sum(-c.margin for c in failed) + max(0.0, k - STIFFNESS)))
            return INFEASIBLE * _floor(w) + violation, info
    return j, info


class TuneInterrupted(KeyboardInterrupt):
    """An interrupt (Ctrl-C) of :func:`tune`'s search: ``result`` is what :func:`tune` would have
    returned with the candidates evaluated so far (``generations`` generations of them complete;
    the candidate being evaluated lost)."""

    def __init__(self, result: dict, generations: int) -> None:
        super().__init__()
        self.result, self.generations = result, generations


def search_box(start: dict[str, float | list[float]]) -> tuple[float, float]:
    """:data:`SEARCH_RANGE`, widened to a decade beyond any starting gain outside it (a shipped
    gain of 0.00072 is a start, not an error); a gain that is not positive has no logarithm."""
    values = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in start.values()])
    bad = [k for k, v in start.items() if not np.all(np.isfinite(v) & (np.asarray(v, dtype=float) > 0))]
    if bad:
        raise InputError(f"tune: the starting gains {', '.join(bad)} must be positive and finite to be searched on "
                         f"their logarithm, got {', '.join(f'{k} = {start[k]}' for k in bad)}")  # fmt: skip
    lo, hi = SEARCH_RANGE
    low, high = float(values.min()), float(values.max())
    return (low / 10 if low < lo else lo), (high * 10 if high > hi else hi)


def tune(scenario: str | Scenario, scheme: str, weights: Weights = Weights(), generations: int = 15,
         seed: int = 0, check_conditions: bool = True, progress: Callable[[int, float], None] | None = None,
         goal: str = "optimum", diagonal: bool = False) -> dict:  # fmt: skip
    """CMA-ES over log gains, starting from the shipped ones, in :func:`search_box`. Returns the
    best gains with the objective before and after; interrupted (Ctrl-C) in the search, it raises
    :class:`TuneInterrupted` with the best so far."""
    from cmaes import CMA

    from elsync.analysis.metrics import coordination_metrics
    from elsync.sim.run import run

    if goal not in ("optimum", "protocol"):
        raise InputError(f"goal: expected optimum or protocol, got {goal!r}")
    base = load_scenario(scenario)
    names = list(schemes.get(scheme).matrix_gains)
    if goal == "protocol" and scheme == "kinematic":
        raise InputError("scheme: the protocol tunes another scheme to the kinematic one's region, not kinematic")
    n = base.n if diagonal else 1
    if not is_whole(seed) or not 0 <= seed < 2**32:
        raise InputError(f"tune: the CMA-ES seed must be a whole number in 0..2^32 - 1, got {seed!r}")
    matrices = {k: v for k, v in base.gains(scheme).items() if k in names}
    coupled = [k for k, v in matrices.items() if np.any(v != np.diag(np.diag(v)))]
    if coupled:  # (its diagonal alone was searched, the coupling dropped without a word)
        raise InputError(f"tune: {', '.join(coupled)} of the {scheme} scheme have off-diagonal terms; the search is "
                         "over diagonal gains (one number, or one a DOF with --diagonal)")  # fmt: skip
    shipped = {k: np.diag(v) for k, v in matrices.items()}
    start = {k: (v.tolist() if diagonal else float(v.mean())) for k, v in shipped.items()}
    box = search_box(start)  # (CMA-ES asserted "invalid bounds" of a start outside its box)
    sc, target = base, None
    if goal == "optimum":
        sc = load_scenario(base, {"saturation.enabled": True})
    else:
        ds = run(base, scheme="kinematic")
        kin = coordination_metrics(ds, base, "kinematic", 0)
        angles = [i for i, u in enumerate(kin["dof_units"]) if u == "rad"]
        target = {"region": kin["coordination_error_region"],
                  "angles": {i: kin["coordination_error_bound"][i] for i in angles}}  # fmt: skip
    ref = _measures(sc, scheme)

    def as_gains(z: np.ndarray) -> dict:
        v = np.exp(z).reshape(len(names), n)
        return {k: (v[i].tolist() if diagonal else float(v[i, 0])) for i, k in enumerate(names)}

    def score(gains: dict) -> tuple[float, dict]:
        return evaluate(sc, scheme, gains, ref, weights, check_conditions, target)

    j0, info0 = score(start)
    z0 = np.log(np.concatenate([np.broadcast_to(start[k], n) for k in names]))
    # a start that fails the conditions is searched from further away
    opt = CMA(mean=z0, sigma=1.0 if "fails" in info0 else 0.3, seed=seed,
              bounds=np.tile(np.log(box), (z0.size, 1)))  # fmt: skip
    best = (j0, start, info0)

    def result() -> dict:
        return {"scheme": scheme, "goal": goal, "search_box": box, "before": {"gains": start, **info0, "objective": j0},
                "after": {"gains": best[1], **best[2], "objective": best[0]}}  # fmt: skip

    gen = 0
    try:
        for gen in range(generations):
            sols = []
            for _ in range(opt.population_size):
                z = opt.ask()
                gains = as_gains(z)
                j, info = score(gains)
                sols.append((z, j))
                if j < best[0]:
                    best = (j, gains, info)
            opt.tell(sols)
            if progress:
                progress(gen + 1, best[0])
    except KeyboardInterrupt:
        raise TuneInterrupted(result(), gen) from None  # (the best so far is not lost with the search)
    return result()


def gains_toml(scheme: str, gains: dict[str, float | list[float]]) -> str:
    def value(v: float | list[float]) -> str:
        return f"[{', '.join(repr(float(x)) for x in v)}]" if isinstance(v, list | tuple) else repr(float(v))

    lines = [f"[schemes.{scheme}.gains]"] + [f"{k} = {value(v)}" for k, v in gains.items()]
    return "\n".join(lines) + "\n"


def gains_overrides(path: str) -> dict[str, object]:
    """A gains TOML file (as ``elsync tune`` writes) as scenario overrides."""

    from elsync.errors import InputError

    data = read_toml(path, "gains file")
    out = {}
    unknown = sorted(set(data) - {"schemes"})
    if unknown:
        raise InputError(f"gains file {path}: only [schemes.<scheme>.gains] tables belong here, not {unknown}")
    tables = data.get("schemes", {})
    if not isinstance(tables, dict):
        raise InputError(f"gains file {path}: 'schemes' must be tables [schemes.<scheme>.gains], got {tables!r}")
    for scheme, table in tables.items():
        gains = table.get("gains") if isinstance(table, dict) else None
        if not isinstance(gains, dict):
            raise InputError(f"gains file {path}: schemes.{scheme} must hold a table [schemes.{scheme}.gains]")
        if other := sorted(set(table) - {"gains"}):  # (a gain written beside the table, not in it: not ignored)
            raise InputError(f"gains file {path}: [schemes.{scheme}] holds {other} beside its gains; the gains go "
                             f"in [schemes.{scheme}.gains]")  # fmt: skip
        for key, value in gains.items():
            out[f"schemes.{scheme}.gains.{key}"] = value
    if not out:
        raise InputError(f"gains file {path} has no [schemes.<scheme>.gains] table")
    return out
