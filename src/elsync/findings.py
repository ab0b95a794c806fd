"""``elsync findings``: the paper's Section 4 findings tested across the gain space.

The paper compares the schemes with one hand-tuned gain pair. This draws many pairs that meet
its protocol and judges each of the six findings on each pair by the written rules of
:mod:`elsync.study.findings`:

1. **Kinematic gains**, log-uniform: each of ``L1, L2, lam, Kp, Kd`` is paper/theorem4's value
   (the gains that pass Theorems 1, 3 and 4) times a factor in :data:`BOX`; a draw that fails a
   condition of Theorems 1 and 3 over paper/theorem4's nominal envelope is drawn again.
2. **Dynamic gains**, a documented family matched on one scale: each of ``L1, L2, lam, Kp, Kd``
   is paper/theorem4's value times a factor log-uniform in :data:`BOX` (the family's shape) and
   times one common scale ``c``, found by Brent's method (on ``log10 c`` in :data:`MATCH_RANGE`)
   so that the dynamic scheme's nominal run matches the kinematic one's in what the protocol
   (:data:`PROTOCOLS`) compares: ``paper``, the error region, the paper's "tuned to converge to
   a bounded region of about the same size"; ``settling``, the settling time into twice the
   kinematic region, for the transient the paper leaves free. The common scale, not ``Kp``
   alone: with the Theorem-4 gains ``Kp`` from × 0.01 to × 100 moves the region by 30 %, while
   all five together move it from 3.0 m (× 0.01) to 0.023 m (× 3), monotonically, before the
   loop diverges (× 10). Pairs without such a ``c`` are recorded as unmatched, with the reason.
3. **Runs**: the six Section 4 scenarios for both schemes, the random ones (force, noise) over
   ``seeds`` seeds, on the sweep engine (Dask; in ``elsync paper``, the study's own forked
   processes; each run's record ``DIR/runs/<run-id>/metrics.json``,
   replayable with ``elsync replay``); a rerun skips what is on disk (the matches too, in
   ``DIR/pairs/<pair-id>/match.json``).
4. **The answer**: ``DIR/pairs.csv`` (per pair: its gains, regions, force peaks against the
   limits, the dynamic observer's step stiffness, each finding's verdict and the numbers behind
   it), ``DIR/findings.json`` (per finding: the share of pairs where it holds with a 95 % Wilson
   interval, and the sensitivity of the verdict to each gain; the measured explanations; the
   headline pair by :data:`~elsync.study.findings.HEADLINE_RULE`, whose gains paper/nominal
   ships) and ``DIR/findings.png``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from elsync._caches import register
from elsync._files import atomic, read_record, write_json
from elsync.analysis.metrics import CONVERGED, run_metrics
from elsync.errors import InputError
from elsync.study.findings import REGION, choose_headline, convergence, with_late_region
from elsync.sweeps import Task, client_for, pending, run_tasks, submit_task

NOMINAL = "paper/nominal"
CENTRE = "paper/theorem4"  # the gains the pairs are drawn around (those that pass Theorems 1, 3 and 4)
SCENARIOS = ("paper/nominal", "paper/model-error", "paper/current", "paper/force", "paper/noise", "paper/saturation")
RANDOM = ("paper/force", "paper/noise")  # their runs over seeds
KINEMATIC = ("L1", "L2", "lam", "Kp", "Kd")
DYNAMIC = ("L1", "L2", "lam", "Kp", "Kd")  # the dynamic family's shape: each drawn, then all scaled by c
BOX = (1 / 3, 3.0)  # each drawn gain: paper/theorem4's value times a factor log-uniform in this range
MATCH_RANGE = (-2.0, 2.0)  # log10 of the dynamic gains' common scale searched by the match
MATCH_STEP = 0.5  # the scan's step in log10 c before Brent's method
EDGE_BISECTIONS = 6  # steps towards the stability edge where the scan jumps from too large to diverging
MATCH_TOLERANCE = 0.02  # a match's value at most this far from the target, relative (a jump is no match)
PROTOCOLS = {  # what the dynamic gains' common scale matches to the kinematic nominal run
    "paper": "equal nominal error regions",
    "settling": "equal nominal settling times (into twice the kinematic nominal error region)",
}
Z95 = 1.959963984540054  # the normal quantile of a two-sided 95 % interval


@dataclass(frozen=True)
class Pair:
    """One drawn gain pair: the factors on paper/theorem4's gains (the dynamic ones before the
    common scale the match finds)."""

    index: int
    kinematic: dict[str, float]
    dynamic: dict[str, float]
    window: tuple[float, float] | None = None  # every run's steady window (None: each scenario's own)

    @property
    def pair_id(self) -> str:
        key = json.dumps([self.kinematic, self.dynamic], sort_keys=True)
        return f"p{self.index:04d}-{hashlib.sha1(key.encode()).hexdigest()[:10]}"

    def overrides(self, scheme: str, scale: float = 1.0) -> dict[str, Any]:
        """The scenario overrides that give this pair's gains to ``scheme`` (the dynamic ones
        times the common ``scale``)."""
        base = _centre_diagonals(scheme)
        factors = self.kinematic if scheme == "kinematic" else {g: f * scale for g, f in self.dynamic.items()}
        return {f"schemes.{scheme}.gains.{g}": (base[g] * f).tolist() for g, f in factors.items()}

    def run_overrides(self, scheme: str, scale: float = 1.0) -> dict[str, Any]:
        """:meth:`overrides` and the steady window the pair's runs are measured over."""
        return {**self.overrides(scheme, scale), **window_overrides(self.window)}


def window_overrides(window: tuple[float, float] | None) -> dict[str, Any]:
    return {} if window is None else {"steady_window": list(window)}


@functools.cache
def _centre_diagonals(scheme: str) -> dict[str, np.ndarray]:
    """The diagonals of paper/theorem4's gains of ``scheme`` (read-only; loaded once a process:
    the pairs' overrides are asked for thousands of times)."""
    from elsync.scenario import load_scenario

    out = {g: np.diag(v) for g, v in load_scenario(CENTRE).gains(scheme).items() if np.ndim(v) == 2}
    for v in out.values():
        v.flags.writeable = False
    return out


register(_centre_diagonals.cache_clear)


def _log_uniform(rng: np.random.Generator, names: tuple[str, ...]) -> dict[str, float]:
    lo, hi = np.log(BOX)
    return {g: float(np.exp(rng.uniform(lo, hi))) for g in names}


@functools.cache
def centre_envelope() -> tuple[tuple[str, np.ndarray, np.ndarray], ...]:
    """The control model's M and D over the states of paper/theorem4's kinematic nominal run:
    where Theorems 1 and 3 are checked for every draw, and the step's stiffness measured (once
    a process, shared: read-only)."""
    from elsync.analysis.conditions import envelope_from_dataset
    from elsync.scenario import load_scenario
    from elsync.sim.run import run

    sc = load_scenario(CENTRE)
    points = envelope_from_dataset(sc, run(sc, scheme="kinematic"), samples=100)
    for _, M, D in points:  # noqa: N806
        M.flags.writeable = D.flags.writeable = False
    return tuple(points)


def draw_pairs(samples: int, seed: int = 0) -> tuple[list[Pair], int]:
    """``samples`` pairs whose kinematic gains meet Theorems 1 and 3 over paper/theorem4's
    nominal envelope, and how many draws were refused on the way."""
    from elsync.analysis.conditions import check_envelope
    from elsync.scenario import load_scenario

    envelope = centre_envelope()
    rng = np.random.default_rng(seed)
    pairs, refused = [], 0
    while len(pairs) < samples:
        kin, dyn = _log_uniform(rng, KINEMATIC), _log_uniform(rng, DYNAMIC)
        pair = Pair(len(pairs), kin, dyn)
        conditions = check_envelope(load_scenario(NOMINAL, pair.overrides("kinematic")), "kinematic", envelope)
        if all(c.holds for c in conditions):
            pairs.append(pair)
        else:
            refused += 1
            if refused > 100 * samples:  # pragma: no cover - the box is chosen so that most pass
                raise InputError(f"findings: {refused} draws refused by Theorems 1 and 3 for {len(pairs)} accepted")
    return pairs, refused


def _nominal(scheme: str, overrides: dict) -> dict | None:
    """The nominal run's metrics with these gains (None where the run diverges)."""
    return _nominals(scheme, [overrides])[0]


def _nominals(scheme: str, overrides: list[dict]) -> list[dict | None]:
    """:func:`_nominal` of each set of gains, several stepped together in SIMD lanes (the same
    numbers as one at a time, bit for bit: :mod:`elsync.sim.lanes`)."""
    from elsync.analysis.metrics import run_metrics_many
    from elsync.errors import SimulationDiverged
    from elsync.scenario import keyword_overrides, load_scenario

    runs = [(load_scenario(NOMINAL, keyword_overrides(o)), scheme, 0) for o in overrides]
    out = []
    for result in run_metrics_many(runs, lanes=None if len(runs) > 1 else 1):
        if isinstance(result, Exception) and not isinstance(result, SimulationDiverged):
            raise result
        out.append(None if isinstance(result, Exception) else result)
    return out


def _theorems_own_run(pair: Pair) -> bool | None:
    """Whether the pair's kinematic gains meet Theorems 1 and 3 over the envelope of their own
    nominal run too (the draw checks paper/theorem4's; None where the run diverges)."""
    from elsync.analysis.conditions import check
    from elsync.errors import SimulationDiverged
    from elsync.scenario import load_scenario

    try:
        return all(c.holds for c in check(load_scenario(NOMINAL, pair.run_overrides("kinematic")), "kinematic",
                                          100))  # fmt: skip
    except SimulationDiverged:
        return None


def _finite(value: float) -> float:
    return value if math.isfinite(value) else math.inf


def _measure(protocol: str, metrics: dict | None, band: float) -> float:
    """What the protocol matches, from one nominal run (inf where it diverges or never gets
    there): ``paper``, its error region; ``settling``, its settling time into ``band``."""
    from elsync.analysis.metrics import settling_at

    if metrics is None:
        return math.inf
    if protocol == "settling":
        return _finite(settling_at(metrics["settling_curve"], band))
    return _finite(metrics["coordination_error_region"])


def match_pair(pair: Pair, out: str, protocol: str = "paper") -> dict:
    """:func:`_match` on a worker; a match that fails is recorded as unmatched with its reason
    (the pair left out), not the end of the answer."""
    from elsync.sweeps import tune_malloc

    tune_malloc()
    try:
        return _match(pair, out, protocol)
    except Exception as exc:  # noqa: BLE001 - every failure of one pair's match is that pair's
        return {"pair_id": pair.pair_id, "unmatched": f"the match failed: {type(exc).__name__}: {exc}"}


def _match(pair: Pair, out: str, protocol: str = "paper") -> dict:
    """The protocol's match for one pair (on a worker): the dynamic gains' common scale that
    gives the kinematic nominal run's value of what the protocol matches (:func:`_measure`), by a
    scan of :data:`MATCH_RANGE` for the first place the dynamic value falls through it (a run
    that diverges, or never gets into the band, counts as too large) and Brent's method there;
    a crossing that lands on a jump (a settling time steps where an overshoot crosses the band)
    farther than :data:`MATCH_TOLERANCE` from the target is no match. Written to
    ``DIR/pairs/<pair-id>/match.json`` (read back if there, and made by the same protocol)."""
    from scipy.optimize import brentq

    path = Path(out) / "pairs" / pair.pair_id / "match.json"
    content = match_content(pair, protocol)
    if (done := read_record(path)) is not None and done.get("content") == content:
        return done
    kinematic = _nominal("kinematic", pair.run_overrides("kinematic"))
    region = _measure("paper", kinematic, math.nan)
    band = 2.0 * region  # the settling band: twice the kinematic nominal region, its own settling level
    target = _measure(protocol, kinematic, band)
    what = "settling time" if protocol == "settling" else "region"
    record: dict[str, Any] = {"pair_id": pair.pair_id, "protocol": protocol, "kinematic_region": region,
                              "theorems_own_run": _theorems_own_run(pair), "content": content}  # fmt: skip
    if protocol == "settling":
        record["kinematic_settling"] = target
    if not math.isfinite(target):
        record["unmatched"] = ("the kinematic nominal run diverges" if not math.isfinite(region) else
                               "the kinematic nominal run does not settle")  # fmt: skip
        write_json(path, record)
        return record
    regions: dict[float, float] = {}
    diverged: dict[float, bool] = {}
    calls = [0]

    def measured(log_c: float, metrics: dict | None) -> float:
        calls[0] += 1
        regions[log_c] = _measure("paper", metrics, band)
        diverged[log_c] = not math.isfinite(regions[log_c])
        return _measure(protocol, metrics, band) - target

    def gap(log_c: float) -> float:
        return measured(log_c, _nominal("dynamic", pair.run_overrides("dynamic", 10.0**log_c)))

    grid = list(np.arange(MATCH_RANGE[0], MATCH_RANGE[1] + 1e-9, MATCH_STEP))
    # the scan's runs side by side in lanes (those after it depend each on the one before)
    scan = _nominals("dynamic", [pair.run_overrides("dynamic", 10.0**v) for v in grid])
    gaps = [measured(v, m) for v, m in zip(grid, scan, strict=True)]
    # where the value is still too large and the next step diverges, the loop may get down to the
    # target just before its stability edge: bisect towards that edge (a few runs more)
    edge = next((i for i in range(len(grid) - 1) if gaps[i] > 0 and not diverged[grid[i]] and diverged[grid[i + 1]]),
                None)  # fmt: skip
    if edge is not None:
        lo, hi = grid[edge], grid[edge + 1]
        edge_lo = lo
        for _ in range(EDGE_BISECTIONS):
            mid = 0.5 * (lo + hi)
            g = gap(mid)
            if diverged[mid]:
                hi = mid
                continue
            grid.append(mid)
            gaps.append(g)
            if g <= 0:
                break
            lo = mid
        grid, gaps = (list(v) for v in zip(*sorted(zip(grid, gaps, strict=True)), strict=True))
    cross = [i for i in range(len(grid) - 1) if gaps[i] > 0 >= gaps[i + 1]]  # the value falls as c grows
    if cross:
        i = cross[0]
        log_c = brentq(gap, grid[i], grid[i + 1], xtol=1e-4)
        last = gap(log_c) + target
        record["runs"] = 1 + calls[0]
        if abs(last - target) <= MATCH_TOLERANCE * target:
            record.update({"scale": 10.0**log_c, "dynamic_region": regions[log_c],
                           **({"dynamic_settling": last} if protocol == "settling" else {}),
                           "at_stability_edge": bool(edge is not None and grid[i] >= edge_lo)})  # fmt: skip
            write_json(path, record)
            return record
        record["unmatched"] = (f"the dynamic {what} jumps across the kinematic {what} {target:.4g} at the scale "
                               f"10^{log_c:.4g} ({last:.4g} there)")  # fmt: skip
        write_json(path, record)
        return record
    record["runs"] = 1 + calls[0]
    values = ["diverges" if diverged[v] else round(g + target, 4) for v, g in zip(grid, gaps, strict=True)]
    edge_note = f"; the loop diverges from 10^{hi:.3g}" if edge is not None else ""
    record["unmatched"] = (f"no scale in 10^{MATCH_RANGE[0]:g}..10^{MATCH_RANGE[1]:g} gives the kinematic "
                           f"{what} {target:.4g} (dynamic {what}s {values}{edge_note})")  # fmt: skip
    write_json(path, record)
    return record


def match_content(pair: Pair, protocol: str = "paper") -> str:
    """What a match is made of beyond the pair's factors: the protocol, the paper/theorem4 gains
    they multiply, the search's settings and elsync's source (a match.json from other content is
    redone)."""
    from elsync.scenario import load_scenario
    from elsync.sim.compile import package_digest

    base = {s: {g: np.diag(v).tolist() for g, v in load_scenario(CENTRE).gains(s).items()}
            for s in ("kinematic", "dynamic")}  # fmt: skip
    extra = [] if pair.window is None else [list(pair.window)]  # (without one: the content it had before)
    key = json.dumps([protocol, base, MATCH_RANGE, MATCH_STEP, EDGE_BISECTIONS, MATCH_TOLERANCE, package_digest(),
                      *extra], sort_keys=True)  # fmt: skip
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def scenarios_digest() -> str:
    """The resolved text of the packaged scenarios a findings run reads (its six cases and the
    gains it draws around), hashed: a run's id names its scenario, not what the file holds, and
    elsync's source digest is of its Python files only."""
    from elsync.scenario import load_scenario

    text = "".join(load_scenario(name).to_toml() for name in (*SCENARIOS, CENTRE))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _hashable(overrides: dict) -> tuple:
    """Overrides as a Task holds them: sorted pairs, vectors as tuples."""
    return tuple(sorted((k, tuple(v) if isinstance(v, list | tuple) else v) for k, v in overrides.items()))


def tasks_of(pair: Pair, scale: float, seeds: int) -> list[Task]:
    """The pair's runs: every scenario for both schemes, the random ones over ``seeds``."""
    out = []
    for scheme in ("kinematic", "dynamic"):
        overrides = _hashable(pair.run_overrides(scheme, scale))
        for scenario in SCENARIOS:
            out += [Task(scenario, scheme, seed, overrides) for seed in range(seeds if scenario in RANDOM else 1)]
    return out


def wilson(holds: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a share ``holds / n``."""
    if n == 0:
        return math.nan, math.nan
    p = holds / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / (1 + Z95**2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


# The current of paper/current (eq. 62) taken apart: which of its parts makes the dynamic scheme
# worse than nominal. Bias [0, −0.2, 0] m/s, amplitude [−0.1, −0.1, −0.1] m/s at 0.1 rad/s.
CURRENT_PARTS = {
    "the whole current": {},
    "without its yaw component": {"disturbances.current.amplitude": (-0.1, -0.1, 0.0)},
    "its constant part alone (no rate term)": {"disturbances.current.amplitude": (0.0, 0.0, 0.0)},
    "its varying part alone": {"disturbances.current.bias": (0.0, 0.0, 0.0)},
}
# paper/model-error's two errors of the control model (M and C +50 %, damping linear only), each alone
MODEL_ERROR_PARTS = {
    "the whole model error": {},
    "M and C +50 % alone (full damping)": {"control_model.damping": "full"},
    "the damping linear only alone (exact M and C)": {"control_model.inertia_scale": 1.0},
}
# paper/force's force (eq. 63: bias [0, 0.1, 0] N, sine amplitude 0.05 at 0.1 rad/s, white noise
# 0.05 N) taken apart, and ten times as strong: does the kinematic scheme feel it at all
FORCE_PARTS = {
    "the whole force": {},
    "its bias alone": {"disturbances.force.amplitude": (0.0, 0.0, 0.0), "disturbances.force.std": 0.0},
    "its slow sine alone": {"disturbances.force.bias": (0.0, 0.0, 0.0), "disturbances.force.std": 0.0},
    "its white noise alone": {"disturbances.force.bias": (0.0, 0.0, 0.0),
                              "disturbances.force.amplitude": (0.0, 0.0, 0.0)},
    "the whole force ten times": {"disturbances.force.bias": (0.0, 1.0, 0.0),
                                  "disturbances.force.amplitude": (0.5, 0.5, 0.5), "disturbances.force.std": 0.5},
}  # fmt: skip
EXPLAINED_CASES = {"paper/current": CURRENT_PARTS, "paper/model-error": MODEL_ERROR_PARTS, "paper/force": FORCE_PARTS}
EXPLAINED = 12  # matched pairs (the first ones) the explanation runs on, beside the shipped gains


def explanation_tasks(pairs: list[tuple[Pair, dict]], window: tuple[float, float] | None = None,
                      ) -> dict[tuple[str, str, str], list[Task]]:  # fmt: skip
    """Each explained case's parts, for both schemes, with the shipped gains and the first
    matched pairs': the part's run and the same gains' nominal run, alternately (each over the
    steady ``window``, None: the scenarios' own)."""
    out = {}
    window = window_overrides(window)
    gains = [("shipped", window, window)] + [(p.pair_id, p.run_overrides("kinematic"),
                                              p.run_overrides("dynamic", m["scale"])) for p, m in pairs[:EXPLAINED]]
    for scenario, parts in EXPLAINED_CASES.items():
        for part, extra in parts.items():
            for scheme in ("kinematic", "dynamic"):
                tasks = []
                for _, kin, dyn in gains:
                    own = kin if scheme == "kinematic" else dyn
                    tasks += [Task(scenario, scheme, 0, _hashable({**own, **extra})),
                              Task(NOMINAL, scheme, 0, _hashable(own))]  # fmt: skip
                out[(scenario, part, scheme)] = tasks
    return out


def explain(tasks: dict[tuple[str, str, str], list[Task]], out: Path) -> list[dict]:
    """Per case, part and scheme: the error region as a multiple of nominal, with the shipped
    gains and as the median (and range) over the pairs."""
    rows = []
    for (scenario, part, scheme), ts in tasks.items():
        ratios = []
        for current, nominal in zip(ts[::2], ts[1::2], strict=True):
            a, b = (read_record(out / "runs" / t.run_id / "metrics.json") for t in (current, nominal))
            ratios.append(a["coordination_error_region"] / b["coordination_error_region"] if a and b else math.nan)
        pairs = np.asarray(ratios[1:], dtype=float)
        ok = pairs[np.isfinite(pairs)]
        rows.append({"scenario": scenario, "part": part, "scheme": scheme, "shipped": ratios[0],
                     "pairs_median": float(np.median(ok)) if ok.size else math.nan,
                     "pairs_min": float(ok.min()) if ok.size else math.nan,
                     "pairs_max": float(ok.max()) if ok.size else math.nan, "pairs": int(ok.size)})  # fmt: skip
    return rows


def explain_saturation(table: pd.DataFrame) -> dict:
    """Saturation against the nominal force peak: over the pairs, the rank correlation of each
    scheme's settling ratio with its nominal force over the limits, and the settling ratio of
    the pairs within the limits against those beyond them."""
    out = {}
    for scheme in ("kinematic", "dynamic"):
        force = table.get(f"force_x_limits.{scheme}")
        ratio = table.get(f"saturation.{scheme}.settling_time_common_band_x_nominal")
        if force is None or ratio is None:
            continue
        ok = force.notna() & ratio.notna() & np.isfinite(ratio.astype(float))
        f, r = force[ok].astype(float), ratio[ok].astype(float)
        out[scheme] = {"spearman": spearman(f, r) if len(f) > 2 else math.nan,
                       "pairs": int(ok.sum()), "within_limits": int((f <= 1).sum()),
                       "median_ratio_beyond": float(r[f > 1].median()) if (f > 1).any() else math.nan,
                       "median_ratio_within": float(r[f <= 1].median()) if (f <= 1).any() else math.nan}  # fmt: skip
    return out


def pair_summary(tasks: list[Task], out: Path) -> pd.DataFrame | None:
    """The summary of one pair's runs: a (scenario, scheme) whose runs are not all there is left
    out (its rules are then not judged), one that diverged enters with infinite errors (it fails
    the rules that ask for a bounded change)."""
    by_case: dict[tuple[str, str], list] = {}
    for t in tasks:
        rec = read_record(out / "runs" / t.run_id / "metrics.json")
        if rec is None and (f := read_record(out / "runs" / t.run_id / "failed.json")) is not None \
                and f.get("reason", "").startswith("SimulationDiverged"):  # fmt: skip
            rec = _diverged(t)
        by_case.setdefault((t.scenario, t.scheme), []).append(rec)
    records = [r for recs in by_case.values() if all(r is not None for r in recs) for r in recs]
    return rule_summary(records) if records else None


RULE_METRICS = ("coordination_error_region", "coordination_error_region_late", "estimation_velocity_bound",
                "coordination_velocity_error_bound", "tau_peak")  # fmt: skip


def rule_summary(records: list[dict]) -> pd.DataFrame:
    """:func:`elsync.study.paper.summarize`'s medians and ratios to nominal, of the metrics the
    rules read only (a tenth of its time: judging 200 pairs took a minute with it)."""
    from elsync.study import robot
    from elsync.study.paper import common_band, ratio_to_nominal

    values: dict[tuple, list[float]] = {}
    for r in records:
        for metric in RULE_METRICS:
            value = r.get(metric, math.nan)
            names = r.get("force_dof", r["dof"]) if metric == "tau_peak" else r["dof"]
            for dof, v in (zip(names, value, strict=True) if isinstance(value, list) else [("norm", value)]):
                values.setdefault((r["scenario"], r["scheme"], metric, dof), []).append(v)
        for sc, scheme, metric, dof, _, t in common_band(r, records):
            values.setdefault((sc, scheme, metric, dof), []).append(t)
    with np.errstate(invalid="ignore", divide="ignore"):
        medians = {k: np.nanmedian(v) if not np.all(np.isnan(v)) else np.float64(math.nan) for k, v in values.items()}
    out = pd.DataFrame(list(medians), columns=["scenario", "scheme", "metric", "dof"])
    out["median"] = np.array(list(medians.values()), dtype=float)
    ref = [medians.get((robot.nominal_of(k[0]), *k[1:]), math.nan) for k in medians]
    out["ratio_to_nominal"] = ratio_to_nominal(out["median"], ref)
    return out


def _diverged(task: Task) -> dict:
    """A diverged run as a record: unbounded errors, no settling."""
    from elsync.analysis.metrics import PER_DOF, SCALAR, SETTLING_LEVELS

    dof = ["x", "y", "psi"]
    return {"scenario": task.scenario, "scheme": task.scheme, "seed": task.seed, "dof": dof,
            **{m: [math.inf] * 3 for m in PER_DOF}, **{m: math.inf for m in SCALAR},
            "settling_time": math.nan, "settling_curve": [math.nan] * len(SETTLING_LEVELS)}  # fmt: skip


def judge_pair(summary: pd.DataFrame, limits: tuple[float, ...], thresholds: dict | None = None) -> list[dict]:
    """Each finding's verdict on one pair's summary."""
    from elsync.study.findings import evaluate

    return evaluate(summary, limits, thresholds)


def findings(samples: int, seeds: int, out: str | Path, scheduler: str | None = None, workers: int = 2,
             protocol: str = "paper", seed: int = 0, retry_failed: bool = False,
             progress: Callable[[str, int, int], None] | None = None,
             start: Callable[[], None] | None = None, pool: Executor | None = None,
             window: tuple[float, float] | None = None) -> dict:  # fmt: skip
    """Draw ``samples`` pairs, match them, run them, judge them; write pairs.csv, findings.json and
    findings.png under ``out`` and return findings.json's content. ``window``: the steady window
    every run is measured over, the match's included (None: each scenario's own). ``start()`` is called once the
    cluster answers, before anything is written (the command probes its output folder there).
    ``pool``: a ``concurrent.futures`` executor of ``workers`` processes to run on instead of a
    Dask cluster (the study's, forked with its closed loops loaded: no cluster to start, no loop
    to load again; the same numbers)."""
    from elsync.scenario import load_scenario

    if protocol not in PROTOCOLS:
        raise InputError(f"--protocol: no protocol {protocol!r}; protocols: {', '.join(PROTOCOLS)}")
    if pool is not None and scheduler:
        raise InputError(f"findings: a scheduler ({scheduler}) or a pool of processes, not both")
    if samples < 1 or seeds < 1:
        raise InputError(f"--samples and --seeds must be at least 1 (got {samples} and {seeds})")
    if window is not None:  # (said here, in the option's name, not by each run on a worker)
        try:
            window = tuple(float(v) for v in window)
            load_scenario(NOMINAL, window_overrides(window))
        except (TypeError, ValueError, InputError) as exc:
            why = str(exc).split(": ", 1)[-1] if isinstance(exc, InputError) else "two numbers"
            raise InputError(f"--window: {window!r} is not a steady window of the paper's runs ({why})") from None
        if window == tuple(load_scenario(NOMINAL).window):  # (the scenarios' own: the same runs as without it)
            window = None
    from elsync.sim.compile import package_digest

    out = Path(out)
    earlier = read_record(out / "findings.json")
    if earlier is not None and earlier.get("protocol") not in (None, protocol):
        raise InputError(f"--out: {out} holds the findings of --protocol {earlier['protocol']}; give another folder "
                         f"for --protocol {protocol} (each would overwrite the other's matches)")  # fmt: skip
    if earlier is not None and earlier.get("window") != (None if window is None else list(window)):
        held = "the scenarios' own" if earlier.get("window") is None else "{:g}–{:g} s".format(*earlier["window"])
        raise InputError(f"--out: {out} holds the findings of another steady window ({held}); give another "
                         "folder (each would overwrite the other's matches)")  # fmt: skip
    if earlier is not None and earlier.get("package") not in (None, package_digest()):
        raise InputError(f"--out: {out} holds the runs of another elsync (its source has changed since): their "
                         "records would be read as this one's; give a new folder")  # fmt: skip
    if earlier is not None and earlier.get("scenarios") not in (None, scenarios_digest()):
        raise InputError(f"--out: {out} holds the runs of other paper/* scenarios (a packaged scenario file has "
                         "changed since: its gains or its window): their records would be read as these "
                         "scenarios'; give a new folder")  # fmt: skip
    t0 = time.perf_counter()
    # the pairs drawn while the cluster starts (each some seconds, the one waiting on processes)
    with ThreadPoolExecutor(1) as drawing:
        drawn = drawing.submit(draw_pairs, samples, seed)
        # (an unreachable scheduler: refused before writing)
        client, cluster = (pool, None) if pool is not None else client_for(scheduler, workers)
    futures = []
    if pool is not None:  # (processes forked from this one at their first task: they inherit it, each imported it)
        import scipy.optimize  # noqa: F401  (a match's brentq)
    try:
        if start:
            start()
        pairs, refused = drawn.result()
        pairs = [dataclasses.replace(p, window=window) for p in pairs]
        futures = [submit_task(client, match_pair, pair, out=str(out.resolve()), protocol=protocol) for pair in pairs]
        matches = []
        for i, fut in enumerate(futures):
            matches.append(fut.result())
            if progress:
                progress("matching", i + 1, len(pairs))
        matched = [(p, m) for p, m in zip(pairs, matches, strict=True) if "scale" in m]
        explaining = explanation_tasks(matched, window)
        own = {p.pair_id: tasks_of(p, m["scale"], seeds) for p, m in matched}
        tasks = [t for ts in own.values() for t in ts]
        have = {t.run_id for t in tasks}
        tasks += list({t.run_id: t for ts in explaining.values() for t in ts if t.run_id not in have}.values())
        todo, skipped, _ = pending(tasks, out, retry_failed)
        ran = len(todo)
        if todo:
            run_tasks(client, todo, out, lambda i: progress("runs", skipped + i, len(tasks)) if progress else None,
                      workers=workers)  # fmt: skip
    finally:
        if pool is not None:  # (the caller's: the matches not begun cancelled, the processes left to it)
            for future in futures:
                future.cancel()
        else:
            client.close()
            if cluster is not None:
                cluster.close()
    t1 = time.perf_counter()
    limits = load_scenario("paper/saturation").saturation_limits
    rows, verdicts, summaries = [], {s: [] for s in SCENARIOS}, []
    from elsync.analysis.tuning import stiffness

    for pair, match in zip(pairs, matches, strict=True):
        scale = match.get("scale")
        step = (stiffness(load_scenario(NOMINAL, pair.overrides("dynamic", scale)), "dynamic", centre_envelope())
                if scale is not None else math.nan)  # fmt: skip
        row = {"pair_id": pair.pair_id, **{f"kinematic.{g}": f for g, f in pair.kinematic.items()},
               **{f"dynamic_shape.{g}": f for g, f in pair.dynamic.items()},
               "dynamic.scale": match.get("scale", math.nan),
               **{f"dynamic.{g}": f * match.get("scale", math.nan) for g, f in pair.dynamic.items()},
               "kinematic_region": match.get("kinematic_region"), "dynamic_region": match.get("dynamic_region"),
               "at_stability_edge": match.get("at_stability_edge"), "dynamic_step_stiffness": step,
               "kinematic_theorems_own_run": match.get("theorems_own_run"),
               "unmatched": match.get("unmatched", "")}  # fmt: skip
        if "scale" in match:
            pair_tasks = own[pair.pair_id]
            row["runs_failed"] = sum(not (out / "runs" / t.run_id / "metrics.json").exists() for t in pair_tasks)
            if (summary := pair_summary(pair_tasks, out)) is not None:
                summaries.append((len(rows), summary))
                _judged(row, judge_pair(summary, limits), verdicts, limits, summary)
                for scheme, ratio in convergence(summary).items():
                    row[f"nominal.{scheme}.late_over_region"] = ratio
        rows.append(row)
    table = pd.DataFrame(rows)
    with atomic(out / "pairs.csv") as tmp:
        table.to_csv(tmp, index=False)
    answer = _answer(table, verdicts, samples, seeds, seed, protocol, refused, limits)
    answer["window"] = None if window is None else list(window)
    answer["run_s"], answer["judge_s"] = t1 - t0, time.perf_counter() - t1
    answer["runs"], answer["ran"] = len(tasks), ran
    answer["match_runs"] = int(sum(m.get("runs", 0) for m in matches))
    answer["package"], answer["scenarios"] = package_digest(), scenarios_digest()
    answer["threshold_sensitivity"] = _threshold_sensitivity(summaries, limits)
    answer["window_sensitivity"] = _window_sensitivity(summaries, limits)
    answer["converged"] = _converged(summaries, limits)
    precision = run_metrics(load_scenario(CENTRE, window_overrides(window)), "kinematic")[REGION]
    if (chosen := choose_headline(table, precision)) is not None:
        pair = next(p for p in pairs if p.pair_id == chosen["pair_id"])
        scale = float(table.loc[table.pair_id == pair.pair_id, "dynamic.scale"].iloc[0])
        chosen["gains"] = {scheme: {k.rsplit(".", 1)[1]: v for k, v in pair.overrides(scheme, scale).items()}
                           for scheme in ("kinematic", "dynamic")}  # fmt: skip
        shipped = load_scenario(NOMINAL)  # are paper/nominal's gains this pair's?
        chosen["shipped"] = all(np.diag(shipped.gains(s)[g]).tolist() == v for s, gs in chosen["gains"].items()
                                for g, v in gs.items())  # fmt: skip
    answer["headline"] = chosen
    explained = explain(explaining, out)
    answer["explanations"] = {name: [r for r in explained if r["scenario"] == f"paper/{name}"]
                              for name in ("current", "model-error", "force")}  # fmt: skip
    answer["explanations"]["saturation"] = explain_saturation(table)
    write_json(out / "findings.json", answer)
    from elsync.report.findings import findings_figure

    answer["figure"] = str(findings_figure(table, answer, out / "findings.png"))
    return answer


def _judged(row: dict, judged: list[dict], verdicts: dict, limits: tuple[float, ...], summary: pd.DataFrame) -> None:
    """The pair's verdicts and the numbers behind them into its row."""
    from elsync.study.findings import force_over_limits

    for v in judged:
        name = v["scenario"].split("/")[1]
        row[f"{name}.holds"] = v["holds"]
        row[f"{name}.why"] = v["why"]
        for scheme, metrics in v["values"].items():
            for metric, (value, ratio) in metrics.items():
                row[f"{name}.{scheme}.{metric}"] = value
                row[f"{name}.{scheme}.{metric}_x_nominal"] = ratio
        verdicts[v["scenario"]].append(v["holds"])
    for scheme in ("kinematic", "dynamic"):
        row[f"force_x_limits.{scheme}"] = force_over_limits(summary, scheme, limits)


def _answer(table: pd.DataFrame, verdicts: dict, samples: int, seeds: int, seed: int, protocol: str, refused: int,
            limits: tuple[float, ...]) -> dict:  # fmt: skip
    from elsync.study.findings import BY_SCENARIO
    from elsync.study.paper import CASES

    statements = {c.scenario: c.statement for c in CASES}
    gains = [c for c in table.columns if c.startswith(("kinematic.", "dynamic.")) and c.count(".") == 1]
    out = {"protocol": protocol, "protocol_text": PROTOCOLS[protocol], "samples": samples, "seeds": seeds,
           "seed": seed, "box": list(BOX), "match_range_log10": list(MATCH_RANGE), "refused_draws": refused,
           "matched": int((table["unmatched"] == "").sum()), "limits": list(limits), "findings": {},
           "unmatched_at_stability_edge": int(table["unmatched"].str.contains("diverges from").sum()),
           "theorems_fail_on_own_run": int((table["kinematic_theorems_own_run"] == False).sum())}  # noqa: E712  # fmt: skip
    for scenario, vs in verdicts.items():
        rule, share = BY_SCENARIO[scenario], _share(vs)
        n = share["pairs"]
        column = f"{scenario.split('/')[1]}.holds"
        out["findings"][scenario] = {
            "statement": statements[scenario], "reconstructed": rule.reconstructed, "rule": rule.text,
            "pairs": n, "not_applicable": len(vs) - n, "holds": share["holds"],
            "fraction": share["fraction"], "interval95": share["interval95"],
            "sensitivity": _sensitivity(table, column, gains),
            "rho_noise95": Z95 / math.sqrt(n - 1) if n > 1 else math.nan,  # |ρ| of unrelated numbers, 95 %
        }  # fmt: skip
    return out


def _share(verdicts: list[bool | None]) -> dict:
    """The pairs a finding applies to (a verdict not None), those where it holds, the share and
    its 95 % Wilson interval."""
    n, holds = sum(v is not None for v in verdicts), sum(bool(v) for v in verdicts if v is not None)
    return {"pairs": n, "holds": holds, "fraction": holds / n if n else math.nan, "interval95": list(wilson(holds, n))}


THRESHOLD_VARIANTS = {"SIMILAR": (1.25, 2.0), "SLIGHT": (2.0, 5.0), "SEVERE": (1.25, 2.0), "WORSE": (1.0, 1.2)}


def _threshold_sensitivity(summaries: list[tuple[int, pd.DataFrame]], limits: tuple[float, ...]) -> dict:
    """Each finding's share of the pairs under other values of one threshold at a time: how much
    a verdict owes to where a threshold is put."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, values in THRESHOLD_VARIANTS.items():
        for value in values:
            out.setdefault(name, {})[f"{value:g}"] = _shares(judge_pair(summary, limits, {name: value})
                                                             for _, summary in summaries)  # fmt: skip
    return out


def _by_scenario(judged) -> dict[str, list[bool | None]]:
    """Each pair's verdicts (:func:`judge_pair`'s, one list a pair) gathered by finding."""
    verdicts: dict[str, list] = {}
    for pair in judged:
        for v in pair:
            verdicts.setdefault(v["scenario"], []).append(v["holds"])
    return verdicts


def _shares(judged) -> dict[str, float | None]:
    """Each finding's share of the pairs it applies to, over each pair's verdicts (None: none)."""
    shares = {k: _share(vs) for k, vs in _by_scenario(judged).items()}
    return {k: share["fraction"] if share["pairs"] else None for k, share in shares.items()}


def _window_sensitivity(summaries: list[tuple[int, pd.DataFrame]], limits: tuple[float, ...]) -> dict:
    """Each finding's share with the regions of the steady window's second half
    (:func:`~elsync.study.findings.with_late_region`), and how far the pairs matched over the
    whole window are from matched there: the dynamic over the kinematic nominal region of that
    half (median, 5 and 95 % over the pairs). Where the window opens on the tail of a transient,
    the whole window's region is that tail's; this says whether a verdict owes anything to it."""
    late = [with_late_region(summary) for _, summary in summaries]
    ratios = []
    for summary in late:
        nominal = summary[(summary.scenario == NOMINAL) & (summary.metric == REGION)].set_index("scheme")["median"]
        ratios.append(float(nominal.get("dynamic", math.nan) / nominal.get("kinematic", math.nan)))
    finite = np.array([r for r in ratios if math.isfinite(r)])
    spread = ({"median": float(np.median(finite)), "p05": float(np.percentile(finite, 5)),
               "p95": float(np.percentile(finite, 95)), "pairs": len(finite)} if finite.size else None)  # fmt: skip
    return {"shares": _shares(judge_pair(summary, limits) for summary in late),
            "nominal_late_dynamic_over_kinematic": spread}


def _converged(summaries: list[tuple[int, pd.DataFrame]], limits: tuple[float, ...]) -> dict:
    """Each finding on the matched pairs whose nominal errors have both converged by the steady
    window's start (:func:`~elsync.study.findings.convergence` at least
    :data:`~elsync.analysis.metrics.CONVERGED`): the protocol's "converging to a region of about the
    same size" taken at its word, where the others' region is a transient's tail. Per finding: the
    pairs it applies to, those where it holds, the share and its 95 % Wilson interval."""
    kept = [summary for _, summary in summaries if all(r >= CONVERGED for r in convergence(summary).values())]
    findings = {k: _share(vs) for k, vs in _by_scenario(judge_pair(summary, limits) for summary in kept).items()}
    return {"threshold": CONVERGED, "pairs": len(kept), "of": len(summaries), "findings": findings}


def _sensitivity(table: pd.DataFrame, column: str, gains: list[str]) -> dict[str, float]:
    """|Spearman rank correlation| of the verdict with each gain factor, over the pairs where
    the finding applies (NaN where the verdict does not vary): the gains the verdict turns on."""
    if column not in table:
        return {}
    sub = table[table[column].notna()]
    verdict = sub[column].astype(float)
    if sub.empty or verdict.nunique() < 2:
        return {g: math.nan for g in gains}
    return {g: abs(spearman(np.log(sub[g].astype(float)), verdict)) for g in gains}


def spearman(a: pd.Series, b: pd.Series) -> float:
    """Spearman's rank correlation over the pairs where both are known, computed as
    ``a.corr(b, method="spearman")`` does through scipy.stats.spearmanr (numpy's correlation of
    the average ranks; NaN for fewer than two pairs or a constant side), to the last bit, without
    importing scipy.stats (1.7 s of a findings run)."""
    a, b = a.align(b, join="inner")  # (by label, as Series.corr pairs them)
    ok = (a.notna() & b.notna()).to_numpy()
    x, y = a[ok].rank().to_numpy(float), b[ok].rank().to_numpy(float)
    if len(x) < 2 or (x == x[0]).all() or (y == y[0]).all():
        return math.nan
    return float(np.corrcoef(np.stack([x, y]))[1, 0])
