"""The paper's Section 4 findings as written rules: one rule per scenario, on the metric the
paper's sentence is about, with its thresholds named. ``elsync paper`` judges its headline
verdicts by them and ``elsync findings`` judges every gain pair of the gain space by them.

Values are a study summary's (:func:`elsync.study.paper.summarize`): medians over seeds, of the
worst position DOF (x or y) for per-DOF metrics, as ratios to the same scheme's nominal value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from elsync.analysis.metrics import CONVERGED, SCALAR

SIMILAR = 1.5  # a ratio to nominal below this is "similar to nominal", "robust"
SLIGHT = 3.0  # "slightly worse than nominal": a ratio above WORSE and at most this
SEVERE = 1.5  # "severely increases the transient": a settling-time ratio above this
WORSE = 1.05  # "worse", "more affected": at least 5 % more (a 0.4 % rise is no change)
THRESHOLDS = {"SIMILAR": SIMILAR, "SLIGHT": SLIGHT, "SEVERE": SEVERE, "WORSE": WORSE}
REGION = "coordination_error_region"
VELOCITY_ESTIMATE = "estimation_velocity_bound"
VELOCITY_ERROR = "coordination_velocity_error_bound"
SETTLING = "settling_time_common_band"  # (each run timed in its nominal run's band: study.paper)
SUMMARY_SCALARS = (*SCALAR, SETTLING)


def which_is_affected(kinematic: float, dynamic: float) -> str:
    """Which scheme a disturbance affects more, from each one's ratio to its nominal value, in
    the rules' terms: a ratio under :data:`WORSE` is no worse than nominal (a scheme that got
    better was "affected less" than one that did not move), and "more" needs the one ratio
    :data:`WORSE` × the other."""
    if not (math.isfinite(kinematic) and math.isfinite(dynamic)) or min(kinematic, dynamic) <= 0:
        return "which one is affected more cannot be said (a ratio is missing or unbounded)"
    worse = [s for s, r in (("kinematic", kinematic), ("dynamic", dynamic)) if r >= WORSE]
    if not worse:
        return f"neither scheme is worse than nominal (under × {WORSE:g}: no change)"
    factor = max(kinematic, dynamic) / min(kinematic, dynamic)
    more = "kinematic" if kinematic > dynamic else "dynamic"
    if factor < WORSE:
        return f"both are affected alike (within a factor {WORSE:g} of each other)"
    only = " (the other is no worse than nominal)" if len(worse) == 1 else ""
    return f"the {more} scheme is affected more, by a factor {factor:.2f}{only}"


@dataclass(frozen=True)
class Rule:
    scenario: str
    metrics: tuple[str, ...]  # what the rule reads, each scheme's ratio to its nominal value
    text: str  # the rule, as the report and the README state it
    reconstructed: bool = False  # the paper's sentence is cut off in the text: reconstructed


RULES = (
    Rule("paper/nominal", (REGION,),
         "both schemes converge: each one's nominal error region is finite (the protocol matches their sizes)"),
    Rule("paper/model-error", (REGION,),
         f"both robust: each scheme's error region is below SIMILAR = {SIMILAR} × its nominal one"),
    Rule("paper/current", (REGION,),
         f"the kinematic scheme's error region below SIMILAR = {SIMILAR} × its nominal one (similar), the dynamic "
         f"scheme's above WORSE = {WORSE} × and at most SLIGHT = {SLIGHT} × (slightly worse)"),
    Rule("paper/force", (REGION,),
         f"the kinematic scheme's error region above WORSE = {WORSE} × and at most SLIGHT = {SLIGHT} × its nominal "
         f"one (slightly worse), the dynamic scheme's ratio above WORSE × the kinematic one's (more severely "
         "affected)"),
    Rule("paper/noise", (VELOCITY_ESTIMATE, VELOCITY_ERROR),
         f"the kinematic scheme's leader-velocity estimate bound and its coordination velocity error bound each "
         f"grow more over nominal than the dynamic scheme's, by WORSE = {WORSE} × at least (the sentence is about "
         "the increase; the absolute values are reported beside)"),
    Rule("paper/saturation", (SETTLING,),
         f"for gain pairs whose nominal force peaks exceed the actuator limits in both schemes (else not "
         f"applicable): each scheme's settling time, in its nominal run's band, above SEVERE = {SEVERE} × its "
         "nominal one (a run that does not settle in that band counts as above)", reconstructed=True),
)  # fmt: skip
BY_SCENARIO = {r.scenario: r for r in RULES}


def headline(summary: pd.DataFrame | dict, scenario: str, scheme: str, metric: str) -> tuple[float, float]:
    """The median of a metric (the worst position DOF, x or y, for per-DOF metrics) and its
    ratio to the scheme's nominal value (NaN where there is none). ``summary``: a study summary
    or its :func:`index`."""
    rows = _rows(summary, scenario, scheme, metric)
    if not rows:
        return math.nan, math.nan
    finite = [r for r in rows if not math.isnan(r[1])]
    dof, median, ratio = max(finite, key=lambda r: r[1]) if finite else rows[0]
    return float(median), float(ratio)


def index(summary: pd.DataFrame) -> dict[tuple[str, str, str], list[tuple[str, float, float]]]:
    """A summary by (scenario, scheme, metric): its rows as (dof, median, ratio), the headline's
    DOFs only (x, y for per-DOF metrics). Judging many pairs reads these, not the frame."""
    out: dict[tuple[str, str, str], list] = {}
    for sc, scheme, metric, dof, median, ratio in zip(summary.scenario, summary.scheme, summary.metric, summary.dof,
                                                     summary["median"], summary.ratio_to_nominal, strict=True):
        if metric in SUMMARY_SCALARS or dof in ("x", "y"):
            out.setdefault((sc, scheme, metric), []).append((dof, float(median), float(ratio)))
    return out


def _rows(summary: pd.DataFrame | dict, scenario: str, scheme: str, metric: str) -> list[tuple[str, float, float]]:
    return (summary if isinstance(summary, dict) else index(summary)).get((scenario, scheme, metric), [])


def force_over_limits(summary: pd.DataFrame, scheme: str, limits: tuple[float, ...],
                      scenario: str = "paper/nominal") -> float:  # fmt: skip
    """The largest ratio of a DOF's force peak (median over seeds) to its actuator limit."""
    sel = summary[(summary.scenario == scenario) & (summary.scheme == scheme) & (summary.metric == "tau_peak")]
    peaks = sel["median"].to_numpy(dtype=float)
    return float(np.max(peaks / np.asarray(limits, dtype=float)[: peaks.size])) if peaks.size else math.nan


def evaluate(summary: pd.DataFrame, limits: tuple[float, ...],
             thresholds: dict[str, float] | None = None) -> list[dict]:  # fmt: skip
    """Each rule on ``summary``: ``holds`` (True, False, or None where it does not apply or a
    run is missing), the values it read by scheme and a sentence on why. A run that diverged is
    in the summary with infinite errors (``elsync findings`` puts it there): it fails a rule
    that asks for a bounded change. ``thresholds``: other values of :data:`THRESHOLDS`."""
    th = THRESHOLDS | (thresholds or {})
    force = {s: force_over_limits(summary, s, limits) for s in ("kinematic", "dynamic")}
    summary = index(summary)  # (read many times below)
    out = []
    for rule in RULES:
        vals = {s: {m: headline(summary, rule.scenario, s, m) for m in rule.metrics} for s in ("kinematic", "dynamic")}
        missing = [f"{s} {m}" for s in vals for m in rule.metrics if not _rows(summary, rule.scenario, s, m)
                   or not _rows(summary, "paper/nominal", s, m)]  # fmt: skip
        if missing:
            holds, why = None, f"not judged: no runs for {', '.join(missing)}"
        else:
            holds, why = _JUDGES[rule.scenario](vals, summary, force, th)
        out.append({"rule": rule, "scenario": rule.scenario, "holds": holds, "why": why, "values": vals})
    return out


def _ratio(vals: dict, scheme: str, metric: str) -> float:
    return vals[scheme][metric][1]


def _nan(*values: float) -> bool:
    return any(math.isnan(v) for v in values)


def _nominal(vals, summary, limits, th):
    k, d = vals["kinematic"][REGION][0], vals["dynamic"][REGION][0]
    if not (math.isfinite(k) and math.isfinite(d)):
        return False, "a nominal run does not converge to a bounded region"
    return True, f"nominal regions {k:.3g} and {d:.3g} m (dynamic × {d / k:.3g} of kinematic)"


def _regions(vals) -> tuple[float, float, str]:
    k, d = _ratio(vals, "kinematic", REGION), _ratio(vals, "dynamic", REGION)
    return k, d, f"region × {k:.3g} (kinematic), × {d:.3g} (dynamic) of nominal"


def _model_error(vals, summary, limits, th):
    k, d, why = _regions(vals)
    if _nan(k, d):
        return None, why
    return k < th["SIMILAR"] and d < th["SIMILAR"], why


def _current(vals, summary, limits, th):
    k, d, why = _regions(vals)
    if _nan(k, d):
        return None, why
    return k < th["SIMILAR"] and th["WORSE"] < d <= th["SLIGHT"], why


def _force(vals, summary, limits, th):
    k, d, why = _regions(vals)
    if _nan(k, d):
        return None, why
    return th["WORSE"] < k <= th["SLIGHT"] and d > th["WORSE"] * k, why


def _noise(vals, summary, limits, th):
    ke, de = _ratio(vals, "kinematic", VELOCITY_ESTIMATE), _ratio(vals, "dynamic", VELOCITY_ESTIMATE)
    kc, dc = _ratio(vals, "kinematic", VELOCITY_ERROR), _ratio(vals, "dynamic", VELOCITY_ERROR)
    ka, da = vals["kinematic"][VELOCITY_ERROR][0], vals["dynamic"][VELOCITY_ERROR][0]
    why = (f"leader-velocity estimate × {ke:.3g} (kinematic), × {de:.3g} (dynamic); coordination velocity error "
           f"× {kc:.3g}, × {dc:.3g} of nominal (in absolute terms {ka:.3g} and {da:.3g} m/s)")  # fmt: skip
    if _nan(ke, de, kc, dc):
        return None, why
    return ke > th["WORSE"] * de and kc > th["WORSE"] * dc, why


def _saturation(vals, summary, over, th):
    peaks = (f"nominal force peaks × {over['kinematic']:.3g} (kinematic), × {over['dynamic']:.3g} (dynamic) "
             "of the limits")  # fmt: skip
    ratios = {}
    for s in ("kinematic", "dynamic"):
        nominal = headline(summary, "paper/nominal", s, SETTLING)[0]
        t = headline(summary, "paper/saturation", s, SETTLING)[0]
        # (no settling in that band: above any bound; a nominal run settled at its first instant, a
        # window from t = 0: no ratio, the rule not applicable, where t / 0 raised)
        ratios[s] = (math.nan if not math.isfinite(nominal) or nominal <= 0
                     else t / nominal if math.isfinite(t) else math.inf)  # fmt: skip
    if not all(v > 1.0 for v in over.values()):
        # (what the sentence says of the scheme that does meet the limits, beside the verdict that cannot be given)
        beyond = [f"the {s} scheme's, beyond them, " + (f"settles × {ratios[s]:.3g} its nominal time"
                  if math.isfinite(ratios[s]) else "does not settle in its nominal band")
                  for s, v in over.items() if v > 1.0 and not math.isnan(ratios[s])]  # fmt: skip
        return None, f"not applicable: {peaks}" + (f"; {', '.join(beyond)}" if beyond else "")
    for s in ("kinematic", "dynamic"):
        if math.isnan(ratios[s]):
            return None, f"not applicable: the {s} scheme's nominal run does not settle (or is settled from its start)"
    holds = all(r > th["SEVERE"] for r in ratios.values())
    return holds, (f"settling in the nominal band × {ratios['kinematic']:.3g} (kinematic), × {ratios['dynamic']:.3g} "
                   f"(dynamic) of nominal; {peaks}")  # fmt: skip


def convergence(summary: pd.DataFrame) -> dict[str, float]:
    """Each scheme's nominal error region over the steady window's second half over its region
    over the whole window (medians over seeds; NaN where either is unknown or not finite): about 1
    for an error that has converged to its region by the window's start (the leader's path, of
    period 63 s, puts a curvature peak in each half), below
    :data:`~elsync.analysis.metrics.CONVERGED` for one still converging as the window opens,
    whose region is its transient's tail."""
    idx = index(summary)
    out = {}
    for scheme in ("kinematic", "dynamic"):
        whole, late = (headline(idx, "paper/nominal", scheme, m)[0] for m in (REGION, REGION + "_late"))
        out[scheme] = late / whole if math.isfinite(whole) and math.isfinite(late) and whole > 0 else math.nan
    return out


def with_late_region(summary: pd.DataFrame) -> pd.DataFrame:
    """``summary`` with the error region of the steady window's second half in the region's
    place: the rules judged on what an error converges to where the window opens on the tail of
    a transient (the settling band stays the whole window's)."""
    late = REGION + "_late"
    return pd.concat([summary[summary.metric != REGION], summary[summary.metric == late].assign(metric=REGION)],
                     ignore_index=True)  # fmt: skip


_JUDGES = {"paper/nominal": _nominal, "paper/model-error": _model_error, "paper/current": _current,
           "paper/force": _force, "paper/noise": _noise, "paper/saturation": _saturation}  # fmt: skip


HEADLINE_RULE = (
    "the pair a ship could best use: of the matched pairs (not at the dynamic loop's stability edge, every run "
    "finished, every scenario's error finite for both schemes, the dynamic observer's fastest mode resolved by the "
    "step, dt lambda_max(M^-1 Kd) <= 1, as the Theorem-4 gains were tuned, and both nominal errors converged to "
    "their regions by the steady window's start), those whose dynamic follower stays within the actuator limits "
    "in the nominal case (or, if none does, those with the least dynamic force peak over the limits); of those, "
    "the ones at least as precise as paper/theorem4's gains (a nominal region no larger than theirs; if none is, "
    "the most precise), and of those the one whose kinematic follower asks the least force over the limits: the "
    "precision a replenishment needs at the least force the kinematic law needs for it (the most precise alone "
    "picks the stiffest kinematic draw)"
)
STEP_STIFFNESS = 1.0  # dt · λmax(M⁻¹Kd) at most: the dynamic observer's fastest mode resolved by the step


def choose_headline(table: pd.DataFrame, precision: float) -> dict | None:
    """The pair picked by :data:`HEADLINE_RULE` from ``pairs.csv``'s table (None: no candidate);
    ``precision``: paper/theorem4's kinematic nominal region over the same window. Why the
    kinematic follower's force is not asked to be within the limits: no pair's is, its first
    command being about (Kp + Kd lam) e(0) with the virtual system starting on the leader, while
    its region shrinks only as M L1 |dxm/dt| / (Kp + Kd lam) with L1 > 1/2 (Theorem 3)."""
    if "force_x_limits.kinematic" not in table:
        return None
    ok = (table["unmatched"].fillna("") == "") & (table["runs_failed"] == 0) & (table["at_stability_edge"] != True)  # noqa: E712
    ok &= table["dynamic_step_stiffness"] <= STEP_STIFFNESS
    for scheme in ("kinematic", "dynamic"):  # (NaN, not known: not converged)
        ok &= table.get(f"nominal.{scheme}.late_over_region", math.nan) >= CONVERGED
    for scenario in (r.scenario for r in RULES):
        for scheme in ("kinematic", "dynamic"):
            column = f"{scenario.split('/')[1]}.{scheme}.coordination_error_region"
            if column in table:
                ok &= np.isfinite(table[column].astype(float))
    candidates = table[ok]
    if candidates.empty:
        return None
    force = candidates["force_x_limits.dynamic"].astype(float)
    if not force.notna().any():
        return None
    pool = candidates[force <= max(1.0, force.min())]
    region = pool["kinematic_region"].astype(float)
    if (region <= precision).any():
        precise = pool[region <= precision]
        row = precise.loc[precise["force_x_limits.kinematic"].astype(float).fillna(math.inf).idxmin()]
    else:
        row = pool.loc[region.idxmin()]
    return {"pair_id": row["pair_id"], "rule": HEADLINE_RULE, "candidates": len(candidates),
            "dynamic_within_limits": int((force <= 1.0).sum()),
            "force_x_limits": {s: float(row[f"force_x_limits.{s}"]) for s in ("kinematic", "dynamic")},
            "region": float(row["kinematic_region"]), "precision": float(precision),
            "at_least_as_precise": int((region <= precision).sum()),
            "dynamic_step_stiffness": float(row["dynamic_step_stiffness"]),
            "late_over_region": {s: float(row.get(f"nominal.{s}.late_over_region", math.nan))
                                 for s in ("kinematic", "dynamic")},
            "verdicts": {s.split("/")[1]: (None if pd.isna(v := row.get(f"{s.split('/')[1]}.holds")) else bool(v))
                         for s in (r.scenario for r in RULES)}}  # fmt: skip
