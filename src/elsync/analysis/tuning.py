"""Gain tuning with CMA-ES (the ``cmaes`` package).

The search is over the logarithms of the scheme's gains, each a scalar times I. The objective
of a candidate is measured on the scenario *with its actuator limits switched on* (saturation
enabled), relative to the shipped gains:

    J = w_region · region / region₀ + w_estimation · v̂ / v̂₀ + w_effort · τ_rms / τ_rms₀,

``region`` the coordination error region, ``v̂`` the worst x–y leader-velocity estimate bound and
``τ_rms`` the worst x–y RMS force. A candidate that diverges, or that fails a condition of
``elsync check``, gets ``J = 10 + (violation)``. (The protocol goal, equal nominal regions,
is :func:`elsync.study.match_regions` / ``elsync protocol``.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from elsync.errors import SimulationDiverged
from elsync.scenario.schema import MATRIX_GAINS, Scenario, load_scenario


@dataclass(frozen=True)
class Weights:
    region: float = 1.0
    estimation: float = 0.5
    effort: float = 0.5


def _measures(sc: Scenario, scheme: str) -> tuple[float, float, float]:
    from elsync.sim.run import run_metrics

    m = run_metrics(sc, scheme=scheme)
    return (m["coordination_error_region"], max(m["estimation_velocity_bound"][:2]), max(m["tau_rms"][:2]))


def evaluate(sc: Scenario, scheme: str, gains: dict[str, float], ref: tuple[float, float, float],
             w: Weights, check_conditions: bool = True) -> tuple[float, dict]:  # fmt: skip
    """The objective of one gain set (scalars × I), and what it is made of."""
    from elsync.analysis.conditions import check

    overrides = {f"schemes.{scheme}.gains.{k}": float(v) for k, v in gains.items()}
    cand = load_scenario(sc, overrides)
    try:
        region, est, effort = _measures(cand, scheme)
    except SimulationDiverged:
        return 100.0, {"diverged": True}
    j = w.region * region / ref[0] + w.estimation * est / ref[1] + w.effort * effort / ref[2]
    info = {"region": region, "estimation": est, "effort": effort, "objective": j}
    if check_conditions:
        failed = [c for c in check(cand, scheme, samples=40) if not c.holds]
        if failed:
            info["fails"] = [c.name for c in failed]
            return 10.0 + j + sum(-c.margin for c in failed), info
    return j, info


def tune(scenario: str | Scenario, scheme: str, weights: Weights = Weights(), generations: int = 15,
         seed: int = 0, check_conditions: bool = True,
         progress: Callable[[int, float], None] | None = None) -> dict:  # fmt: skip
    """CMA-ES over log gains, starting from the shipped ones. Returns the best gains with the
    objective before and after."""
    from cmaes import CMA

    base = load_scenario(scenario)
    limited = load_scenario(base, {"saturation.enabled": True})
    names = list(MATRIX_GAINS[scheme])
    start = {k: float(np.diag(v).mean()) for k, v in base.gains(scheme).items() if k in names}
    ref = _measures(limited, scheme)
    j0, info0 = evaluate(limited, scheme, start, ref, weights, check_conditions)
    opt = CMA(mean=np.log([start[k] for k in names]), sigma=0.3, seed=seed,
              bounds=np.tile([np.log(1e-3), np.log(1e3)], (len(names), 1)))  # fmt: skip
    best = (j0, start, info0)
    for gen in range(generations):
        sols = []
        for _ in range(opt.population_size):
            z = opt.ask()
            gains = dict(zip(names, np.exp(z), strict=True))
            j, info = evaluate(limited, scheme, gains, ref, weights, check_conditions)
            sols.append((z, j))
            if j < best[0]:
                best = (j, gains, info)
        opt.tell(sols)
        if progress:
            progress(gen + 1, best[0])
    return {"scheme": scheme, "before": {"gains": start, **info0, "objective": j0},
            "after": {"gains": best[1], **best[2], "objective": best[0]}}  # fmt: skip


def gains_toml(scheme: str, gains: dict[str, float]) -> str:
    lines = [f"[schemes.{scheme}.gains]"] + [f"{k} = {float(v)!r}" for k, v in gains.items()]
    return "\n".join(lines) + "\n"


def gains_overrides(path: str) -> dict[str, object]:
    """A gains TOML file (as ``elsync tune`` writes) as scenario overrides."""
    import tomllib
    from pathlib import Path

    from elsync.errors import InputError

    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"gains file {path}: {exc}") from None
    out = {}
    for scheme, table in data.get("schemes", {}).items():
        for key, value in table.get("gains", {}).items():
            out[f"schemes.{scheme}.gains.{key}"] = value
    if not out:
        raise InputError(f"gains file {path} has no [schemes.<scheme>.gains] table")
    return out
