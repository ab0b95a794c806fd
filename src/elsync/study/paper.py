"""The paper's Section 4 comparison study: six scenarios, both schemes, seeds for the random
ones; per-run files, Figures 3–8, a summary table and a self-contained report."""

from __future__ import annotations

import hashlib
import itertools
import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from elsync._files import read_record, write_json
from elsync._processes import helper_pool
from elsync.analysis.metrics import PER_DOF, SCALAR, run_metrics, settling_at
from elsync.errors import InputError, SimulationDiverged
from elsync.scenario import load_scenario
from elsync.study import robot
from elsync.study.findings import evaluate, headline

SCHEMES = ("dynamic", "kinematic")  # the paper's figure order: dynamic rows on top
BASELINES = ("highgain", "derivative")  # generic estimators with the same law, for comparison
BASELINE_CASES = ("paper/nominal", "paper/noise")
FILTERED = "paper/noise-filtered"  # Section 4.4's wave filter, run beside paper/noise
WILD = "paper/noise-wild"  # wild points in the measurements, for the baselines
SAMPLED = "paper/noise-sampled"  # the controller sampled: where the backward difference can run
DIFFERENCE = ("difference",)
# run over seeds beside the paper's cases, metrics only
EXTRA = {FILTERED: SCHEMES, WILD: SCHEMES + BASELINES, SAMPLED: SCHEMES + DIFFERENCE}


@dataclass(frozen=True)
class PaperCase:
    scenario: str
    figure: str
    random: bool  # random inputs (noise samples): run over seeds
    metric: str  # the metric the paper's statement is about
    more_affected: str | None  # which scheme the paper says suffers more (None: neither)
    statement: str  # what the paper says, nearly verbatim
    transient_end: float = 20.0  # split of the figure's two columns


THEOREM4 = "paper/theorem4"  # the gains that pass Theorems 1, 3 and 4, whose verdicts go beside the headline's


def theorem4_overrides() -> dict:
    """Both schemes' gains of paper/theorem4, as overrides for any paper/* scenario."""
    sc = load_scenario(THEOREM4)
    return {f"schemes.{s}.gains.{g}": np.diag(v).tolist() for s in SCHEMES for g, v in sc.gains(s).items()}


POSITION = "coordination_error_region"
COMMON_BAND = "settling_time_common_band"  # a run's settling time in its nominal run's band
VELOCITY = "coordination_velocity_error_bound"
CASES = (
    PaperCase("paper/nominal", "fig3", False, POSITION, None,
              "Both schemes converge to a bounded region of about the same size (the gains are tuned so)."),
    PaperCase("paper/model-error", "fig4", False, POSITION, None,
              "Performance similar to nominal for both, except a small increase in the kinematic scheme's "
              "transient velocity errors: both are robust to model parameter errors."),
    PaperCase("paper/current", "fig5", False, POSITION, "dynamic",
              "The kinematic scheme is similar to nominal, while the dynamic scheme is slightly worse than nominal."),
    PaperCase("paper/force", "fig6", True, POSITION, "dynamic",
              "The kinematic scheme is slightly worse than nominal, while the dynamic scheme is more severely "
              "affected."),
    PaperCase("paper/noise", "fig7", True, VELOCITY, "kinematic",
              "Both reflect the reduced measurement quality; most notable are the increased velocity errors of "
              "the kinematic scheme (no inherent noise filtering)."),
    PaperCase("paper/saturation", "fig8", False, COMMON_BAND, None,
              "Force saturation severely increases the length of the transient phase.", transient_end=60.0),
)  # fmt: skip


TWO_SIDED = "paper/unrep-two-sided"  # the two-sided replenishment, each receiving ship its own scheme


def study_loops(overrides: dict | None = None, arms: tuple[str, ...] = robot.ARMS,
                others: tuple[str, ...] = ()) -> list[tuple]:  # fmt: skip
    """Every closed loop the study runs (``others``: schemes beside the paper's on every ship
    case), as ``(scenario, scheme, overrides, signals)`` (``signals``: those a metrics-only run
    records, None for a run kept whole), one per loop structure: the first loop of each leader
    before any other of it, so that two processes seldom build one leader's library at once
    (loops of one leader share it), each part the longest to build first: the Puma's (~5 s),
    the planar arm's, then the ships' (under 1 s)."""
    return list(_loops_by_structure(overrides, arms, others).values())


def _loops_by_structure(overrides: dict | None, arms: tuple[str, ...], others: tuple[str, ...]) -> dict[str, tuple]:
    """:func:`study_loops` by their structure keys (what precompile's marker is keyed by)."""
    from elsync.analysis.metrics import ERRORS, NEEDED
    from elsync.sim.resolve import resolve

    metrics_only, o, t4 = NEEDED + ERRORS, overrides or {}, {**(overrides or {}), **theorem4_overrides()}
    by_scheme = sorted(robot.pairs(arms), key=lambda cs: (not cs[0].startswith("robot/puma"),
                                                          robot.SCHEMES.index(cs[1])))  # fmt: skip
    # (the ships' gains file does not apply to arms; their seeds after the first run in seed 0's loop)
    arm_loops = [(c, s, {}, None) for c, s in by_scheme]
    ships = [(c.scenario, s, o, None) for s in SCHEMES + others for c in CASES]
    ships += [(c, b, o, None) for b in BASELINES for c in BASELINE_CASES] + [(TWO_SIDED, None, o, None)]
    ships += [(name, s, o, metrics_only) for name, schemes in EXTRA.items() for s in schemes]
    ships += [(c.scenario, s, t4, metrics_only) for s in SCHEMES for c in CASES]  # the Theorem-4 gains' runs
    first, later, leaders = {}, {}, set()  # the first of each structure (the Puma's wrist-turn and pitch cases: one)
    for c, s, ov, signals in arm_loops + ships:
        r = resolve(load_scenario(c, ov), s, signals)
        if r.key not in first and r.key not in later:
            (later if r.lead_key in leaders else first)[r.key] = (c, s, ov, signals)
            leaders.add(r.lead_key)
    return first | later


def _compile_one(job: tuple) -> list[str]:
    from elsync.sim.run import coordination_loop

    scenario, scheme, overrides, signals = job
    return [str(p) for p in coordination_loop(load_scenario(scenario, overrides), scheme, signals).libraries()]


def precompile(workers: int = 2, overrides: dict | None = None, arms: tuple[str, ...] = robot.ARMS,
               status: Callable[[str], None] | None = None, others: tuple[str, ...] = ()) -> None:  # fmt: skip
    """Build and compile every closed loop of the study (:func:`study_loops`) in ``workers``
    processes, into the disk cache (the runs then load them); compiling is most of a cold
    study's time."""
    from concurrent.futures import as_completed

    from elsync.sim.compile import FLAGS, cache_dir, jit_enabled, package_digest

    if not jit_enabled():
        return
    by_structure = _loops_by_structure(overrides, arms, others)
    jobs = list(by_structure.values())
    # what an earlier study of the same loop structures and code left in the cache: building
    # every loop's expressions only to find its library there was 5 s of two cores
    key = json.dumps([package_digest(), FLAGS, sorted(by_structure)])
    marker = cache_dir() / f"study-{hashlib.sha256(key.encode()).hexdigest()[:20]}.json"
    done_before = read_record(marker)
    if done_before is not None and all(Path(p).is_file() for p in done_before.get("libraries") or [""]):
        if status:
            status(f"building and compiling the closed loops (or loading them): compiled by an earlier study, "
                   f"{len(jobs)} of {len(jobs)}")  # fmt: skip
        return
    libraries = []
    with helper_pool(workers) as pool:
        futures = [pool.submit(_compile_one, job) for job in jobs]
        try:
            for done, future in enumerate(as_completed(futures), 1):
                libraries.append(future.result())
                if status:
                    status(f"building and compiling the closed loops (or loading them): {done} of {len(jobs)}")
        except BaseException:  # (an interrupt: the compiles begun end, their libraries whole; no other begins)
            for future in futures:
                future.cancel()
            raise
    if all(libraries):  # (a loop left in the virtual machine, no compiler: tried again next time)
        write_json(marker, {"jobs": len(jobs), "libraries": sorted(p for ps in libraries for p in ps)})


def nominal_region(scheme: str, scenario: str, overrides: dict | None = None) -> float:
    """The scheme's nominal ``coordination_error_region`` (seed 0)."""
    return run_metrics(load_scenario(scenario, overrides), scheme, 0)["coordination_error_region"]


def match_regions(
    parameter: str = "schemes.dynamic.gains.Kp", bracket: tuple[float, float] = (100.0, 1000.0), xtol: float = 1e-4,
    scenario: str = "robot/puma-nominal",
) -> dict:  # fmt: skip
    """The one-gain protocol: the kinematic gains fixed, one dynamic gain (a scalar times I)
    chosen by Brent's method so that the dynamic scheme's nominal error region has the size of
    the kinematic one. The Puma's shipped dynamic gains come from it (no gains that pass
    Theorem 4 were found for it; the others come from ``elsync tune --objective protocol``)."""
    from scipy.optimize import brentq

    from elsync import schemes

    dynamic = schemes.get("dynamic")
    gains = (*dynamic.matrix_gains, *dynamic.scalar_gains)
    if parameter not in {f"schemes.dynamic.gains.{g}" for g in gains}:  # (another key changed no dynamic run)
        raise InputError(f"--parameter must be one of the dynamic scheme's gains, schemes.dynamic.gains.NAME with "
                         f"NAME one of {', '.join(gains)}; got {parameter!r}")  # fmt: skip
    target = nominal_region("kinematic", scenario)

    def miss(v: float) -> float:
        try:
            return nominal_region("dynamic", scenario, {parameter: v}) - target
        except SimulationDiverged as exc:  # (which of Brent's runs: the gain it tried)
            exc.args = (f"the dynamic run with {parameter} = {v:.6g}: {exc}",)
            raise

    value = brentq(miss, *bracket, xtol=xtol)
    return {"parameter": parameter, "value": value, "kinematic_region": target,
            "dynamic_region": nominal_region("dynamic", scenario, {parameter: value})}  # fmt: skip


def filter_comparison(summary: pd.DataFrame) -> list[dict]:
    """The wave filter's effect: each scheme's metrics on paper/noise-filtered over paper/noise."""
    out = []
    for scheme in SCHEMES:
        for metric in ("estimation_velocity_bound", "coordination_velocity_error_bound", "coordination_error_region",
                       "tau_rms"):  # fmt: skip
            filtered = headline(summary, FILTERED, scheme, metric)[0]
            plain = headline(summary, "paper/noise", scheme, metric)[0]
            out.append({"scheme": scheme, "metric": metric, "filtered": filtered, "noise": plain,
                        "ratio": filtered / plain})  # fmt: skip
    return out


def baseline_comparison(summary: pd.DataFrame, scenario: str = "paper/noise",
                        baselines: tuple[str, ...] = BASELINES) -> list[dict]:  # fmt: skip
    """Each baseline's leader-velocity estimate bound, error region and RMS force on
    ``scenario``, as multiples of the kinematic and dynamic schemes' (medians over seeds)."""
    out = []
    for metric in ("estimation_velocity_bound", "coordination_error_region", "tau_rms"):
        vals = {s: headline(summary, scenario, s, metric)[0] for s in (*SCHEMES, *baselines)}
        for b in baselines:
            ratios = {"x_kinematic": vals[b] / vals["kinematic"], "x_dynamic": vals[b] / vals["dynamic"]}
            out.append({"baseline": b, "metric": metric, "value": vals[b], "scenario": scenario, **ratios})
    return out


def summarize(records: list[dict]) -> pd.DataFrame:
    """Per scenario, scheme, metric and DOF: median, 5 % and 95 % quantiles over seeds, and the
    median's ratio to the same scheme's nominal median."""
    rows, units = [], {}
    for rec in records:
        for metric in PER_DOF:  # (forces by their own components: an arm's joints)
            names = rec.get("force_dof", rec["dof"]) if metric.startswith("tau") else rec["dof"]
            for i, (dof, value) in enumerate(zip(names, rec.get(metric, [np.nan] * len(names)), strict=True)):
                rows.append((rec["scenario"], rec["scheme"], metric, dof, rec["seed"], value))
                units.setdefault((rec["scenario"], metric, dof), metric_unit(metric, rec, i))
        for metric in SCALAR:
            rows.append((rec["scenario"], rec["scheme"], metric, "norm", rec["seed"], rec.get(metric, np.nan)))
            units.setdefault((rec["scenario"], metric, "norm"), metric_unit(metric, rec))
        rows += common_band(rec, records)
        units.setdefault((rec["scenario"], COMMON_BAND, "norm"), "s")
    df = pd.DataFrame(rows, columns=["scenario", "scheme", "metric", "dof", "seed", "value"])
    g = df.groupby(["scenario", "scheme", "metric", "dof"], sort=False)["value"]
    out = g.agg(median="median", n_seeds="count").reset_index()
    out.insert(4, "unit", [units[k] for k in zip(out.scenario, out.metric, out.dof, strict=True)])
    # the 5 and 95 % points per group as Series.quantile gives them (numpy's linear method, NaN
    # left out; pandas' own grouped quantile differs in the last bit, and a lambda per group
    # was 3 s of a study)
    values, groups = df["value"].to_numpy(float), g.ngroup().to_numpy()
    order = np.argsort(groups, kind="stable")
    bounds = np.searchsorted(groups[order], np.arange(len(out) + 1))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():  # (a diverged run's inf; a group all NaN)
        warnings.simplefilter("ignore", RuntimeWarning)
        q = np.array([np.nanpercentile(values[order[a:b]], (5.0, 95.0)) for a, b in itertools.pairwise(bounds)],
                     dtype=float).reshape(-1, 2)  # (no record: no group)
    out.insert(out.columns.get_loc("n_seeds"), "p05", q[:, 0])
    out.insert(out.columns.get_loc("n_seeds"), "p95", q[:, 1])
    nominal = out.set_index(["scenario", "scheme", "metric", "dof"])["median"]
    key = [(robot.nominal_of(sc), *k) for sc, *k in zip(out.scenario, out.scheme, out.metric, out.dof, strict=True)]
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = np.array([nominal.get(k, np.nan) for k in key], dtype=float)
        ref[out.metric.isin(INSTANTS).to_numpy()] = np.nan  # (an instant's ratio to another's means nothing)
        # no ratio to a nominal value that is nothing but rounding (an exact estimate's 1e-11 m/s
        # gave "× 1.8e10") or none at all (no step saturated: "× inf")
        out.insert(out.columns.get_loc("n_seeds"), "ratio_to_nominal", ratio_to_nominal(out["median"].to_numpy(float),
                                                                                         ref))  # fmt: skip
    return out


def metric_unit(metric: str, rec: dict, i: int | None = None) -> str:
    """The unit of a summary row, from the run's own units (its ``dof_units``, ``force_units``):
    component ``i`` of a per-DOF metric, or a one-number metric ("" for a share of the run)."""
    dof_units = rec.get("dof_units") or [""] * len(rec["dof"])  # (a record from before units were kept)
    if i is not None:
        if metric.startswith("tau"):
            return (rec.get("force_units") or dof_units)[i]
        return f"{dof_units[i]}/s" if "velocity" in metric and dof_units[i] else dof_units[i]
    if metric.startswith("settling") or metric.endswith("_time"):
        return "s"
    if metric == "saturated_fraction":
        return "1"  # (a share of the run; empty, it read back as NaN)
    angles = [u for u in dof_units if u != "m"]
    if metric.startswith("orientation"):
        return angles[0] if angles else "rad"  # (no angle DOF: the metric is NaN, the unit its usual one)
    return "m" if "m" in dof_units else dof_units[0]  # (a region: of the lengths, where there are any)


NEGLIGIBLE = 1e-9  # a nominal metric at most this (SI units) has no ratio to it: rounding, or zero
INSTANTS = ("coordination_error_region_time",)  # metrics that are instants of a run, not sizes: no ratio


def ratio_to_nominal(value, nominal):
    """``value / nominal``, NaN where the nominal value is at most :data:`NEGLIGIBLE` or missing."""
    with np.errstate(divide="ignore", invalid="ignore"):
        value, nominal = np.asarray(value, dtype=float), np.asarray(nominal, dtype=float)
        return np.where(np.abs(nominal) > NEGLIGIBLE, value / nominal, np.nan)


def common_band(rec: dict, records: list[dict]) -> list[tuple]:
    """The run's settling time in its nominal run's band (twice the nominal steady-window
    region, the nominal's own settling level), so that a run is timed against the same band as
    its nominal one: a saturated run's own steady error does not move its bar."""
    if "settling_curve" not in rec:
        return []
    nominal = robot.nominal_of(rec["scenario"])
    ref = next((r for r in records if r["scenario"] == nominal and r["scheme"] == rec["scheme"]
                and r["seed"] == 0), None)  # fmt: skip
    if ref is None:
        return []
    t = settling_at(rec["settling_curve"], 2.0 * ref["coordination_error_region"])
    return [(rec["scenario"], rec["scheme"], COMMON_BAND, "norm", rec["seed"], t)]


HEADERS = {"p05": "5 %", "p95": "95 %", "ratio_to_nominal": "× nominal", "n_seeds": "seeds"}  # a summary's, shown


def cell(v: float, spec: str) -> str:
    """A summary's number as ``spec`` has it; no number (NaN) the report's dash, not "nan"."""
    return "—" if v != v else format(v, spec)


def summary_markdown(summary: pd.DataFrame) -> str:
    names = [HEADERS.get(c, c) for c in ("scenario", "scheme", "metric", "dof", "unit", "median", "p05", "p95",
                                          "ratio_to_nominal", "n_seeds")]  # fmt: skip
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for r in summary.itertuples():
        lines.append(f"| {r.scenario} | {r.scheme} | {r.metric} | {r.dof} | {r.unit} | {cell(r.median, '.4g')} | "
                     f"{cell(r.p05, '.4g')} | {cell(r.p95, '.4g')} | {cell(r.ratio_to_nominal, '.3g')} | "
                     f"{r.n_seeds} |")  # fmt: skip
    return "\n".join(lines) + "\n\n" + SUMMARY_KEY + "\n"


# what summary.md's columns are, under its table (a reader of the bare table had to guess)
SUMMARY_KEY = ("Per case, scheme, metric and DOF (norm: the x–y, or an arm's position, error norm): the median and "
               "the 5 % and 95 % points over the case's seeds (seeds: how many of its runs gave a number), in the "
               "row's unit; × nominal: the median over the same scheme's nominal case's median (paper/nominal, "
               "robot/<arm>-nominal). The region: the largest error norm over the steady window; the settling "
               "time: the first instant after which the norm stays within twice the run's region (in the common "
               "band: twice its nominal run's). —: no number (an error that does not settle, a ratio without a "
               "nominal value or of an instant). report.html has the comparison these numbers make.")

def comparison(summary: pd.DataFrame) -> list[dict]:
    """For each disturbance: each scheme's headline ratio to nominal, which one it affects more
    and by what factor, and whether that agrees with the paper's statement by the written rule
    of :mod:`elsync.study.findings` (``agrees`` None: the rule does not apply)."""
    verdicts = {v["scenario"]: v for v in evaluate(summary, load_scenario("paper/saturation").saturation_limits)}
    out = []
    for case in CASES[1:]:
        vals = {s: headline(summary, case.scenario, s, case.metric) for s in SCHEMES}
        rk, rd = vals["kinematic"][1], vals["dynamic"][1]
        more = "kinematic" if rk > rd else "dynamic"
        factor = max(rk, rd) / min(rk, rd)
        verdict = verdicts[case.scenario]
        out.append({"case": case, "values": vals, "more": more, "factor": factor, "agrees": verdict["holds"],
                    "rule": verdict["rule"].text, "note": verdict["why"],
                    "reconstructed": verdict["rule"].reconstructed})  # fmt: skip
    return out
