"""``elsync findings``: the written rules on hand-made summaries, the Wilson interval against its
textbook values, and a small run end to end (matched regions, a pair replayed through
``elsync run`` to the same metrics, resumed without running again, bad input refused)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from elsync.cli import app
from elsync.errors import InputError
from elsync.findings import Pair, findings, wilson
from elsync.study.findings import RULES, evaluate
from tests.conftest import shared

runner = CliRunner()
LIMITS = (2.0, 1.5, 1.5)


BAND = "settling_time_common_band"
SCALARS = ("coordination_error_region", BAND)


def _summary(ratios: dict[tuple[str, str, str], float], force: dict[str, float] | None = None) -> pd.DataFrame:
    """A summary with nominal medians of 1 (forces ``force`` × the limits) and the given ratios;
    a per-DOF metric's y is the worse DOF (x a tenth of it), as the headline must find."""
    rows = []
    for scheme in ("kinematic", "dynamic"):
        f = (force or {}).get(scheme, 0.5)
        for dof, lim in zip(("x", "y", "psi"), LIMITS, strict=True):
            rows.append(("paper/nominal", scheme, "tau_peak", dof, f * lim, 1.0))
        for metric in SCALARS:
            rows.append(("paper/nominal", scheme, metric, "norm", 1.0, 1.0))
        for metric in ("estimation_velocity_bound", "coordination_velocity_error_bound"):
            rows += [("paper/nominal", scheme, metric, d, 1.0, 1.0) for d in ("x", "y")]
    for (scenario, scheme, metric), r in ratios.items():
        if metric in SCALARS:
            rows.append((scenario, scheme, metric, "norm", r, r))
        else:
            rows += [(scenario, scheme, metric, "x", r / 10, r / 10), (scenario, scheme, metric, "y", r, r)]
    return pd.DataFrame(rows, columns=["scenario", "scheme", "metric", "dof", "median", "ratio_to_nominal"])


def _verdicts(summary: pd.DataFrame) -> dict[str, bool | None]:
    return {v["scenario"]: v["holds"] for v in evaluate(summary, LIMITS)}


@pytest.mark.parametrize(("k", "d", "holds"), [(1.2, 2.0, True), (1.2, 3.5, False), (1.6, 2.0, False),
                                               (1.2, 0.9, False), (1.2, 1.02, False),
                                               (1.2, math.inf, False)])  # fmt: skip
def test_current_rule_is_similar_and_slightly_worse(k, d, holds):
    """Current: kinematic < 1.5 × nominal, dynamic in (1.05, 3] × nominal; a diverged run (inf)
    is not slightly worse."""
    r = "coordination_error_region"
    assert _verdicts(_summary({("paper/current", "kinematic", r): k, ("paper/current", "dynamic", r): d}))[
        "paper/current"] is holds  # fmt: skip


def test_force_noise_model_error_and_nominal_rules():
    r, ve, vc = "coordination_error_region", "estimation_velocity_bound", "coordination_velocity_error_bound"
    s = _summary({("paper/force", "kinematic", r): 1.4, ("paper/force", "dynamic", r): 5.0,
                  ("paper/model-error", "kinematic", r): 1.1, ("paper/model-error", "dynamic", r): 1.49,
                  ("paper/noise", "kinematic", ve): 30.0, ("paper/noise", "dynamic", ve): 1.1,
                  ("paper/noise", "kinematic", vc): 3.0, ("paper/noise", "dynamic", vc): 1.0})  # fmt: skip
    v = _verdicts(s)
    assert v["paper/force"] is True and v["paper/model-error"] is True and v["paper/noise"] is True
    assert v["paper/nominal"] is True
    s2 = _summary({("paper/force", "kinematic", r): 1.4, ("paper/force", "dynamic", r): 1.2,  # dynamic less hurt
                   ("paper/model-error", "kinematic", r): 1.1, ("paper/model-error", "dynamic", r): 1.6,
                   ("paper/noise", "kinematic", ve): 30.0, ("paper/noise", "dynamic", ve): 1.1,
                   ("paper/noise", "kinematic", vc): 0.9, ("paper/noise", "dynamic", vc): 1.0})  # fmt: skip
    v2 = _verdicts(s2)
    assert v2["paper/force"] is False and v2["paper/noise"] is False  # both velocity metrics must agree
    assert v2["paper/model-error"] is False
    s3 = _summary({("paper/force", "kinematic", r): 1.004, ("paper/force", "dynamic", r): 1.5})
    assert _verdicts(s3)["paper/force"] is False  # a 0.4 % rise is not "slightly worse"
    assert _verdicts(s3)["paper/model-error"] is None  # (no model-error runs: not judged)
    s3.loc[(s3.scenario == "paper/nominal") & (s3.scheme == "dynamic") & (s3.metric == r), "median"] = math.inf
    assert _verdicts(s3)["paper/nominal"] is False  # a nominal run that diverged does not converge


def test_the_window_s_second_half_judges_the_regions_errors_converge_to():
    """A region over the whole window that is a transient's tail (× 1.6 of nominal, "not
    robust") and × 1.2 over its second half: judged again on the second half's, the rule holds;
    the pairs' nominal regions over that half, dynamic over kinematic, are measured beside."""
    from elsync.findings import _window_sensitivity
    from elsync.study.findings import with_late_region

    r, late = "coordination_error_region", "coordination_error_region_late"
    s = _summary({("paper/model-error", "kinematic", r): 1.6, ("paper/model-error", "dynamic", r): 1.2})
    halves = [("paper/nominal", "kinematic", 0.5, 1.0), ("paper/nominal", "dynamic", 1.0, 1.0),
              ("paper/model-error", "kinematic", 0.6, 1.2), ("paper/model-error", "dynamic", 1.3, 1.3)]
    s = pd.concat([s, pd.DataFrame([(sc, scheme, late, "norm", m, q) for sc, scheme, m, q in halves],
                                   columns=s.columns)], ignore_index=True)  # fmt: skip
    assert _verdicts(s)["paper/model-error"] is False and _verdicts(with_late_region(s))["paper/model-error"] is True
    swapped = with_late_region(s)
    assert swapped[(swapped.metric == r) & (swapped.scenario == "paper/nominal")]["median"].tolist() == [0.5, 1.0]
    window = _window_sensitivity([(0, s)], LIMITS)
    assert window["shares"]["paper/model-error"] == 1.0 and window["shares"]["paper/saturation"] is None
    assert window["nominal_late_dynamic_over_kinematic"] == {"median": 2.0, "p05": 2.0, "p95": 2.0, "pairs": 1}


def test_saturation_rule_applies_only_where_both_nominal_forces_exceed_the_limits():
    t = BAND
    ratios = {("paper/saturation", "kinematic", t): 3.0, ("paper/saturation", "dynamic", t): 2.0}
    assert _verdicts(_summary(ratios, {"kinematic": 5.0, "dynamic": 0.8}))["paper/saturation"] is None
    # not applicable, and what the sentence says of the scheme beyond its limits said beside it
    why = next(v["why"] for v in evaluate(_summary(ratios, {"kinematic": 5.0, "dynamic": 0.8}), LIMITS)
               if v["scenario"] == "paper/saturation")
    assert why.endswith("; the kinematic scheme's, beyond them, settles × 3 its nominal time"), why
    never = _summary({**ratios, ("paper/saturation", "kinematic", t): math.nan}, {"kinematic": 5.0, "dynamic": 0.8})
    why = next(v["why"] for v in evaluate(never, LIMITS) if v["scenario"] == "paper/saturation")
    assert why.endswith("beyond them, does not settle in its nominal band"), why  # (not "× inf")
    assert _verdicts(_summary(ratios, {"kinematic": 5.0, "dynamic": 1.2}))["paper/saturation"] is True
    ratios[("paper/saturation", "dynamic", t)] = 1.2
    assert _verdicts(_summary(ratios, {"kinematic": 5.0, "dynamic": 1.2}))["paper/saturation"] is False
    ratios[("paper/saturation", "dynamic", t)] = math.nan  # does not settle in the band: a longer transient
    assert _verdicts(_summary(ratios, {"kinematic": 5.0, "dynamic": 1.2}))["paper/saturation"] is True
    del ratios[("paper/saturation", "dynamic", t)]  # a run missing: not judged, never "holds"
    assert _verdicts(_summary(ratios, {"kinematic": 5.0, "dynamic": 1.2}))["paper/saturation"] is None
    assert next(r for r in RULES if r.scenario == "paper/saturation").reconstructed
    # a nominal run settled at its first instant (a window from t = 0): no ratio (t / 0 raised)
    zero = _summary({("paper/saturation", "kinematic", t): 3.0, ("paper/saturation", "dynamic", t): 2.0},
                    {"kinematic": 5.0, "dynamic": 1.2})  # fmt: skip
    zero.loc[(zero.scenario == "paper/nominal") & (zero.metric == t), "median"] = 0.0
    assert _verdicts(zero)["paper/saturation"] is None


def test_wilson_interval_against_textbook_values():
    """Wilson's score interval (Newcombe 1998, Table I): 0/10 → [0, 0.2775]; 5/10 → [0.2366, 0.7634]."""
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert all(math.isnan(v) for v in wilson(0, 0))


@pytest.fixture(scope=shared)
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("findings")
    return out, findings(4, 1, out, workers=2, seed=4)  # (seed 4: two pairs converged, a headline pick)


def test_only_pairs_whose_nominal_errors_have_converged_count_as_converged():
    """An error whose region over the window's second half is its whole window's (× 1) has
    converged as the window opens; one whose second half is a third of it (a transient's tail,
    its region at the window's start) has not, and its pair is left out of the converged shares;
    a region that is not finite converges to nothing. At the threshold, a pair counts."""
    from elsync.analysis.metrics import CONVERGED
    from elsync.findings import _converged
    from elsync.study.findings import convergence

    r, late = "coordination_error_region", "coordination_error_region_late"

    def pair(kinematic: float, dynamic: float, model_error: float) -> pd.DataFrame:
        s = _summary({("paper/model-error", "kinematic", r): 1.2, ("paper/model-error", "dynamic", r): model_error})
        rows = [("paper/nominal", "kinematic", late, "norm", kinematic, kinematic),
                ("paper/nominal", "dynamic", late, "norm", dynamic, dynamic)]
        return pd.concat([s, pd.DataFrame(rows, columns=s.columns)], ignore_index=True)

    assert convergence(pair(1.0, 1 / 3, 1.2)) == {"kinematic": 1.0, "dynamic": 1 / 3}
    infinite = pair(1.0, 1.0, 1.2)
    infinite.loc[(infinite.scenario == "paper/nominal") & (infinite.metric == r) & (infinite.scheme == "dynamic"),
                 "median"] = math.inf  # fmt: skip
    assert math.isnan(convergence(infinite)["dynamic"])
    summaries = [(0, pair(1.0, 1.0, 1.2)), (1, pair(1.0, 1 / 3, 4.0)), (2, pair(1.0, CONVERGED, 4.0)),
                 (3, pair(0.5, 1.0, 1.2)), (4, infinite)]  # fmt: skip
    got = _converged(summaries, LIMITS)
    assert (got["pairs"], got["of"], got["threshold"]) == (2, 5, CONVERGED)
    model_error = got["findings"]["paper/model-error"]  # (pair 0 robust, pair 2 not)
    assert (model_error["pairs"], model_error["holds"], model_error["fraction"]) == (2, 1, 0.5)
    assert model_error["interval95"] == list(wilson(1, 2))


def test_findings_match_the_regions_and_judge_every_matched_pair(small):
    out, answer = small
    table = pd.read_csv(out / "pairs.csv")
    matched = table[table.unmatched.isna()]
    assert answer["matched"] == len(matched) >= 1
    np.testing.assert_allclose(matched.dynamic_region, matched.kinematic_region, rtol=1e-3)
    saved = json.loads((out / "findings.json").read_text())
    for scenario, f in saved["findings"].items():
        column = table[f"{scenario.split('/')[1]}.holds"].dropna()
        assert f["pairs"] == len(column) and f["holds"] == int(column.astype(bool).sum())
        if f["pairs"]:
            assert f["interval95"] == pytest.approx(list(wilson(f["holds"], f["pairs"])))
    assert (out / "findings.png").stat().st_size > 10_000
    assert answer["ran"] == answer["runs"] == len(list(out.glob("runs/*/metrics.json")))
    matches = [json.loads(p.read_text()) for p in out.glob("pairs/*/match.json")]
    assert answer["match_runs"] == sum(m["runs"] for m in matches) > 0
    assert set(saved["threshold_sensitivity"]) == {"SIMILAR", "SLIGHT", "SEVERE", "WORSE"}
    late = saved["window_sensitivity"]  # (over the same pairs as the shares, judged on the second half)
    assert set(late["shares"]) == set(saved["findings"]) and late["nominal_late_dynamic_over_kinematic"]["pairs"] == (
        answer["matched"])  # fmt: skip
    conv = saved["converged"]  # (the judged pairs whose nominal errors have both converged, from pairs.csv's ratios)
    ratios = table[["nominal.kinematic.late_over_region", "nominal.dynamic.late_over_region"]].dropna()
    assert conv["of"] == len(ratios) and conv["pairs"] == int((ratios >= conv["threshold"]).all(axis=1).sum())
    assert (ratios > 0).all().all()  # (a region of the second half that is a region, not nothing)
    assert {r["scenario"] for r in saved["explanations"]["model-error"]} == {"paper/model-error"}
    assert len(saved["explanations"]["current"]) == 4 * 2 and len(saved["explanations"]["model-error"]) == 3 * 2
    assert len(saved["explanations"]["force"]) == 5 * 2
    h = saved["headline"]  # the rule's pick is one of the table's candidates, with its gains
    row = table[table.pair_id == h["pair_id"]].iloc[0]
    assert row.dynamic_step_stiffness <= 1 and row.runs_failed == 0 and h["shipped"] is False
    assert h["gains"]["kinematic"]["Kp"] == pytest.approx([row["kinematic.Kp"] * 20.0] * 3)


def test_a_pair_replays_through_elsync_run_to_the_same_metrics(small, tmp_path):
    """A pair picked from pairs.csv: its gains rebuilt from the recorded factors and given to
    ``elsync run --set`` give the metrics its run recorded."""
    out, _ = small
    row = pd.read_csv(out / "pairs.csv").dropna(subset=["dynamic.scale"]).iloc[0]
    gains = ("L1", "L2", "lam", "Kp", "Kd")
    pair = Pair(0, {g: row[f"kinematic.{g}"] for g in gains}, {g: row[f"dynamic_shape.{g}"] for g in gains})
    overrides = pair.overrides("dynamic", row["dynamic.scale"])
    recorded = [json.loads(p.read_text()) for p in out.glob("runs/dynamic-*/metrics.json")]
    rec = next(r for r in recorded if r["scenario"] == "paper/current" and set(r["overrides"]) == set(overrides)
               and all(np.allclose(r["overrides"][k], v) for k, v in overrides.items()))  # fmt: skip
    sets = [a for k, v in rec["overrides"].items() for a in ("--set", f"{k}={json.dumps(v)}")]
    res = runner.invoke(app, ["run", "paper/current", "--scheme", "dynamic", *sets, "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    again = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("coordination_error_region", "tau_rms", "estimation_velocity_bound"):
        assert again[key] == rec[key]


def test_findings_resume_without_running_again(small):
    """A rerun reads the matches and the runs back: no run again, no match.json rewritten."""
    out, answer = small
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("pairs/*/match.json")}
    again = findings(4, 1, out, workers=1, seed=4)
    assert {p: p.stat().st_mtime_ns for p in out.glob("pairs/*/match.json")} == stamps
    assert again["ran"] == 0
    assert {k: (f["pairs"], f["holds"]) for k, f in again["findings"].items()} == {
        k: (f["pairs"], f["holds"]) for k, f in answer["findings"].items()}  # fmt: skip


def test_findings_on_the_study_s_forked_processes_are_the_cluster_s_to_the_last_bit(small, tmp_path, monkeypatch):
    """``findings(pool=...)``, the study's way (two forked processes, no Dask cluster): every
    match, every run's record, pairs.csv and findings.json as the cluster's (but the worker's
    pid and the timings); a scheduler beside a pool is refused."""
    import elsync.findings
    from elsync._processes import helper_pool
    from elsync.errors import InputError

    def no_cluster(*args):
        raise AssertionError("a Dask cluster was started")

    monkeypatch.setattr(elsync.findings, "client_for", no_cluster)
    out, answer = small
    with helper_pool(1) as pool, pytest.raises(InputError, match="a scheduler .* or a pool of processes, not both"):
        findings(4, 1, tmp_path / "refused", scheduler="tcp://127.0.0.1:9", pool=pool)
    with helper_pool(2) as pool:
        again = findings(4, 1, tmp_path, workers=2, seed=4, pool=pool)
    assert (tmp_path / "pairs.csv").read_bytes() == (out / "pairs.csv").read_bytes()
    timing = ("run_s", "judge_s", "figure")
    assert {k: v for k, v in again.items() if k not in timing} == {k: v for k, v in answer.items() if k not in timing}
    records = sorted(p.relative_to(out) for p in (*out.glob("runs/*/metrics.json"), *out.glob("pairs/*/match.json")))
    assert records == sorted(p.relative_to(tmp_path) for p in (*tmp_path.glob("runs/*/metrics.json"),
                                                               *tmp_path.glob("pairs/*/match.json")))  # fmt: skip
    for rel in records:
        a, b = (json.loads((d / rel).read_text()) for d in (out, tmp_path))
        a.pop("worker_pid", None), b.pop("worker_pid", None)
        assert a == b, rel


def test_a_match_s_scan_in_lanes_is_the_match_one_run_at_a_time(tmp_path, monkeypatch):
    """The match's scan of the common scale, its runs side by side in SIMD lanes, gives the match
    one run at a time gives, to the last bit (every value of match.json): for two drawn pairs."""
    import elsync.findings as engine

    pairs, _ = engine.draw_pairs(2, 5)
    records = {}
    for lanes in ("1", "4"):
        monkeypatch.setenv("ELSYNC_LANES", lanes)
        records[lanes] = [engine._match(pair, str(tmp_path / lanes)) for pair in pairs]
    assert records["1"] == records["4"] and all("kinematic_region" in r for r in records["1"])


@pytest.mark.parametrize(("args", "message"), [
    (["--samples", "0"], "--samples"),
    (["--seeds", "-1"], "--seeds"),
    (["--protocol", "nope"], "no protocol 'nope'"),
    (["--scheduler", "tcp://127.0.0.1:9"], "no Dask scheduler answered"),
    (["--window", "60"], "--window expects LO,HI, two numbers in seconds, got '60'"),
    (["--window", "60,200"], "--window: (60.0, 200.0) is not a steady window of the paper's runs (must satisfy"),
])  # fmt: skip
def test_bad_findings_input_is_one_sentence_and_writes_nothing(args, message, tmp_path):
    out = tmp_path / "f"
    res = runner.invoke(app, ["findings", "--out", str(out), *args])
    assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output, res.output
    assert not out.exists()


def test_a_window_of_its_own_measures_every_run_and_the_match_over_it(tmp_path):
    """--window 20,100 (the scenarios' own is 60–100 s): the match (the dynamic nominal region
    equal to the kinematic one over 20–100 s) and every judged run measured over that window,
    said in findings.json; a folder of another window refused (the matches would overwrite each
    other)."""
    out = tmp_path / "w"
    answer = findings(2, 1, out, workers=1, seed=6, window=(20.0, 100.0))
    assert answer["window"] == [20.0, 100.0] and answer["matched"] >= 1
    records = [json.loads(p.read_text()) for p in out.glob("runs/*/metrics.json")]
    assert records and all(r["steady_window"] == [20.0, 100.0] for r in records)
    table = pd.read_csv(out / "pairs.csv")
    matched = table[table.unmatched.isna()]
    np.testing.assert_allclose(matched.dynamic_region, matched.kinematic_region, rtol=1e-3)
    for scheme in ("kinematic", "dynamic"):  # (each its judged nominal run's, over the window: the dynamic one's
        # over 20-100 s is the tail of its transient, several times its region over 60-100 s)
        regions = [r["coordination_error_region"] for r in records if r["scenario"] == "paper/nominal"
                   and r["scheme"] == scheme]  # fmt: skip
        assert min(abs(r / matched[f"{scheme}_region"].iloc[0] - 1) for r in regions) < 1e-9, scheme
    res = runner.invoke(app, ["findings", "--out", str(out), "--samples", "2", "--seeds", "1"])
    assert res.exit_code == 2 and "holds the findings of another steady window (20–100 s)" in res.output


def test_the_scenarios_own_window_is_no_window_and_the_study_refuses_another(tmp_path):
    """--window 60,100 is the scenarios' own: a folder made without --window is not refused (it
    goes on to the scheduler, which does not answer); elsync paper --findings refuses a folder
    measured over another window, whose shares would stand beside verdicts of its own window."""
    from elsync.job import _earlier_findings

    (tmp_path / "findings.json").write_text(json.dumps({"protocol": "paper", "findings": {}}))
    res = runner.invoke(app, ["findings", "--out", str(tmp_path), "--window", "60,100", "--samples", "1",
                              "--scheduler", "tcp://127.0.0.1:9"])  # fmt: skip
    assert res.exit_code == 2 and "no Dask scheduler answered" in res.output, res.output
    (tmp_path / "findings.json").write_text(json.dumps({"protocol": "paper", "findings": {}, "window": [20, 100]}))
    with pytest.raises(InputError, match="measured its runs over the steady window \\[20, 100\\]"):
        _earlier_findings(tmp_path)
    from elsync.findings import scenarios_digest  # ... and one of other scenario files (or none recorded)

    for other in ({"scenarios": "0" * 16}, {}):
        (tmp_path / "findings.json").write_text(json.dumps({"protocol": "paper", "findings": {}, **other}))
        with pytest.raises(InputError, match="was run on other paper/\\* scenario files"):
            _earlier_findings(tmp_path)
    (tmp_path / "findings.json").write_text(json.dumps({"protocol": "paper", "findings": {},
                                                        "scenarios": scenarios_digest()}))
    assert _earlier_findings(tmp_path)["scenarios"] == scenarios_digest()


def test_a_folder_of_another_protocol_is_refused_before_any_work(tmp_path):
    (tmp_path / "findings.json").write_text(json.dumps({"protocol": "settling", "findings": {}}))
    res = runner.invoke(app, ["findings", "--out", str(tmp_path), "--protocol", "paper", "--samples", "1"])
    assert res.exit_code == 2 and "holds the findings of --protocol settling" in res.output, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["findings.json"]


def test_a_folder_of_other_scenario_files_is_refused_and_its_own_goes_on(tmp_path, monkeypatch):
    """A folder whose runs were made from other paper/* scenario files (an edited window or gains:
    the run ids name the scenarios, not their content) is refused before any work; the digest
    moves with the resolved scenarios' text, and a folder of the same ones goes on (here to a
    scheduler that does not answer)."""
    import elsync.findings as engine
    from elsync.sim.compile import package_digest

    own = engine.scenarios_digest()
    (tmp_path / "findings.json").write_text(json.dumps({"protocol": "paper", "findings": {},
                                                        "package": package_digest(), "scenarios": "0" * 16}))
    res = runner.invoke(app, ["findings", "--out", str(tmp_path), "--samples", "1"])
    assert res.exit_code == 2 and "holds the runs of other paper/* scenarios" in res.output, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["findings.json"]
    (tmp_path / "findings.json").write_text(json.dumps({"protocol": "paper", "findings": {}, "scenarios": own}))
    res = runner.invoke(app, ["findings", "--out", str(tmp_path), "--samples", "1", "--scheduler", "tcp://127.0.0.1:9"])
    assert res.exit_code == 2 and "no Dask scheduler answered" in res.output, res.output
    monkeypatch.setattr(engine, "CENTRE", "paper/nominal")  # (other content: another digest)
    assert engine.scenarios_digest() != own


def test_the_rules_summary_equals_the_study_s(small):
    """The lighter summary judging uses gives the study summary's medians and ratios, and the
    same verdicts, on the same records (here all the run's)."""
    from elsync.findings import rule_summary
    from elsync.study.paper import summarize

    out, _ = small
    pair = [json.loads(p.read_text()) for p in out.glob("runs/*/metrics.json")]
    light, full = rule_summary(pair).set_index(["scenario", "scheme", "metric", "dof"]), summarize(pair).set_index(
        ["scenario", "scheme", "metric", "dof"])  # fmt: skip
    joined = light.merge(full, left_index=True, right_index=True, suffixes=("", "_full"))
    assert len(joined) == len(light) > 20
    np.testing.assert_allclose(joined["median"], joined["median_full"], rtol=1e-12)
    np.testing.assert_allclose(joined.ratio_to_nominal, joined.ratio_to_nominal_full, rtol=1e-12)
    assert [v["holds"] for v in evaluate(rule_summary(pair), LIMITS)] == [
        v["holds"] for v in evaluate(summarize(pair), LIMITS)]  # fmt: skip
    # a nominal value that is rounding alone (an exact estimate's 1e-11 m/s): no ratio in either
    for r in pair:
        if r["scenario"] == "paper/nominal":
            r["estimation_velocity_bound"] = [1e-11] * len(r["estimation_velocity_bound"])
    light, full = (f(pair).set_index(["scenario", "scheme", "metric", "dof"]) for f in (rule_summary, summarize))
    joined = light.merge(full, left_index=True, right_index=True, suffixes=("", "_full"))
    tiny = joined.xs("estimation_velocity_bound", level="metric").ratio_to_nominal
    assert tiny.isna().all() and len(tiny) > 0
    np.testing.assert_allclose(joined.ratio_to_nominal, joined.ratio_to_nominal_full, rtol=1e-12)


@pytest.mark.parametrize(("edge", "matched"), [(0.3, True), (0.1, False)])
def test_the_match_bisects_towards_the_stability_edge(edge, matched, tmp_path, monkeypatch):
    """A dynamic region that falls with the common scale c (0.5 m at c = 1, 0.2 m at c = 10^0.25)
    and diverges from c = 10^edge, against a kinematic region of 0.2 m: the scan steps from 10^0
    (too large) to 10^0.5 (diverged); bisecting towards the edge finds the crossing where it lies
    before the edge, and says the loop diverges where it does not."""
    import elsync.findings as engine

    def nominal(scheme, overrides):
        if scheme == "kinematic":
            return {"coordination_error_region": 0.2}
        c = overrides["schemes.dynamic.gains.L1"][0] / base_l1
        return None if np.log10(c) >= edge else {"coordination_error_region": 0.5 * 10 ** (-1.6 * np.log10(c))}

    from elsync.scenario import load_scenario

    base_l1 = np.diag(load_scenario("paper/theorem4").gains("dynamic")["L1"])[0]
    monkeypatch.setattr(engine, "_nominals", lambda scheme, sets: [nominal(scheme, o) for o in sets])
    ones = dict.fromkeys(("L1", "L2", "lam", "Kp", "Kd"), 1.0)
    pair = Pair(0, ones, ones)
    m = engine._match(pair, str(tmp_path))
    if matched:
        assert m["scale"] == pytest.approx(10 ** (np.log10(2.5) / 1.6), rel=1e-3) and m["at_stability_edge"]
    else:
        assert "unmatched" in m and "diverges from" in m["unmatched"]
    assert json.loads((tmp_path / "pairs" / pair.pair_id / "match.json").read_text()) == m


def _table(**columns) -> pd.DataFrame:
    n = len(next(iter(columns.values())))
    base = {"pair_id": [f"p{i}" for i in range(n)], "unmatched": [""] * n, "runs_failed": [0] * n,
            "at_stability_edge": [False] * n, "dynamic_step_stiffness": [0.5] * n,
            "nominal.kinematic.coordination_error_region": [0.1] * n,
            "nominal.kinematic.late_over_region": [1.0] * n, "nominal.dynamic.late_over_region": [1.0] * n}  # fmt: skip
    return pd.DataFrame(base | columns)


def test_the_headline_rule_prefers_a_dynamic_follower_within_the_limits_then_precision():
    """Of the valid pairs: those whose dynamic force stays within the limits, the most precise of
    them (no pair as precise as the Theorem-4 gains here, ``precision`` 0.001); none within: the
    least dynamic force; a pair that is too stiff for the step, failed a run, diverged somewhere or
    whose nominal error is still converging as the window opens is never picked."""
    from elsync.study.findings import choose_headline as rule

    def choose_headline(t):
        return rule(t, 0.001)

    t = _table(**{"force_x_limits.kinematic": [30.0, 40.0, 50.0, 20.0, 9.0, 9.0, 9.0],
                  "force_x_limits.dynamic": [0.9, 0.5, 3.0, 0.8, 0.1, 0.1, 0.1],
                  "kinematic_region": [0.2, 0.3, 0.05, 0.1, 0.01, 0.01, 0.01]})  # fmt: skip
    # the most precise within the limits, each left out for one reason: too stiff for the step (NaN
    # too), unmatched, at the stability edge
    t.loc[3, "dynamic_step_stiffness"] = 1.5
    t.loc[4, "dynamic_step_stiffness"] = math.nan
    t.loc[5, "unmatched"] = "no scale gives the kinematic region"
    t.loc[6, "at_stability_edge"] = True
    h = choose_headline(t)
    assert h["pair_id"] == "p0" and h["dynamic_within_limits"] == 2 and h["candidates"] == 3
    t.loc[0, "nominal.kinematic.coordination_error_region"] = math.inf  # a case diverged
    assert choose_headline(t)["pair_id"] == "p1"
    t.loc[0, "nominal.kinematic.coordination_error_region"] = 0.1
    t["force_x_limits.dynamic"] = [2.0, 4.0, 2.0, 1.0, 0.1, 0.1, 0.1]  # none within: the least force, then precision
    assert choose_headline(t)["pair_id"] == "p2"
    t.loc[2, "nominal.dynamic.late_over_region"] = 0.5  # the pick still converging at the window's start
    assert choose_headline(t)["pair_id"] == "p0" and choose_headline(t)["candidates"] == 2
    t["force_x_limits.dynamic"] = math.nan
    assert choose_headline(t) is None
    t["runs_failed"] = 1
    assert choose_headline(t) is None


def test_of_the_pairs_as_precise_as_the_theorem4_gains_the_least_kinematic_force():
    """Within the limits and converged, the pairs whose region is at most paper/theorem4's
    (``precision``), and of those the one whose kinematic follower asks the least force; none as
    precise: the most precise; a pair still converging is not one of them, however good."""
    from elsync.study.findings import choose_headline

    t = _table(**{"force_x_limits.kinematic": [200.0, 60.0, 40.0, 10.0, 5.0],
                  "force_x_limits.dynamic": [0.9, 0.5, 0.6, 0.8, 0.5],
                  "kinematic_region": [0.04, 0.08, 0.09, 0.3, 0.05]})  # fmt: skip
    t.loc[4, "nominal.kinematic.late_over_region"] = 0.8
    h = choose_headline(t, 0.0864)
    assert (h["pair_id"], h["at_least_as_precise"], h["precision"]) == ("p1", 2, 0.0864)
    assert choose_headline(t, 0.095)["pair_id"] == "p2"
    assert choose_headline(t, 0.01)["pair_id"] == "p0"  # (none as precise: the most precise)


def test_paper_nominal_ships_the_headline_pair_of_the_200_pair_run():
    """The headline gains are pair p0178 of ``elsync findings --samples 200 --seeds 5`` (seed 0):
    drawn again and matched again, bit for bit (the rest of what the rule asked is
    tests/test_study.py's test_the_headline_gains_meet_their_written_reason)."""
    import tempfile

    from elsync.findings import _match, draw_pairs
    from elsync.scenario import load_scenario

    pair = draw_pairs(179, seed=0)[0][178]
    assert pair.pair_id == "p0178-e6595e5ab6"
    with tempfile.TemporaryDirectory() as out:
        scale = _match(pair, out, "paper")["scale"]
    shipped = load_scenario("paper/nominal")
    for scheme in ("kinematic", "dynamic"):
        for key, value in pair.overrides(scheme, scale).items():
            assert np.diag(shipped.gains(scheme)[key.rsplit(".", 1)[1]]).tolist() == value, key


def test_the_settling_protocol_matches_the_settling_time_into_the_kinematic_band(tmp_path, monkeypatch):
    """``--protocol settling``: the common scale at which the dynamic scheme's settling time into
    twice the kinematic nominal region (0.2 m here) equals the kinematic one's, 3 s. Made-up
    settling curves: the dynamic run settles in 12 / c s into any band at or above its region
    0.4 / c m and never into a tighter one (below c = 2 it never gets into 0.2 m: too slow, not
    diverged). A family that diverges before it is fast enough is unmatched, saying where it
    diverges; a settling time that jumps across the target is no match either."""
    import elsync.findings as engine
    from elsync.analysis.metrics import SETTLING_LEVELS
    from elsync.scenario import load_scenario

    base_l1 = np.diag(load_scenario("paper/theorem4").gains("dynamic")["L1"])[0]

    def curve(region, time):
        return [time if level >= region else math.nan for level in SETTLING_LEVELS]

    def nominal(scheme, overrides):
        if scheme == "kinematic":
            return {"coordination_error_region": 0.1, "settling_curve": curve(0.1, 3.0)}
        c = overrides["schemes.dynamic.gains.L1"][0] / base_l1
        if c > limit:
            return None
        return {"coordination_error_region": 0.4 / c, "settling_curve": curve(0.4 / c, settle(c))}

    monkeypatch.setattr(engine, "_nominals", lambda scheme, sets: [nominal(scheme, o) for o in sets])
    ones = dict.fromkeys(("L1", "L2", "lam", "Kp", "Kd"), 1.0)
    limit, settle = 100.0, lambda c: 12.0 / c
    m = engine._match(Pair(0, ones, ones), str(tmp_path / "a"), "settling")
    assert m["protocol"] == "settling" and m["scale"] == pytest.approx(4.0, rel=1e-3)
    assert m["dynamic_settling"] == pytest.approx(3.0, rel=1e-3)
    assert m["dynamic_region"] == pytest.approx(0.1, rel=1e-3) and not m["at_stability_edge"]
    limit = 3.0  # diverges (from c = 3) before it settles in 3 s; below c = 2 it never settles
    m = engine._match(Pair(0, ones, ones), str(tmp_path / "b"), "settling")
    assert "unmatched" in m and "settling time 3" in m["unmatched"] and "diverges from 10^0.48" in m["unmatched"]
    assert "inf" in m["unmatched"] and "'diverges'" in m["unmatched"]  # too slow and diverged, told apart
    limit, settle = 100.0, lambda c: 6.0 if c < 4.0 else 2.0
    m = engine._match(Pair(0, ones, ones), str(tmp_path / "c"), "settling")
    assert "jumps across the kinematic settling time 3" in m["unmatched"]
    paper = engine._match(Pair(0, ones, ones), str(tmp_path / "b"), "paper")  # another protocol: matched again
    assert paper["protocol"] == "paper" and paper["content"] != m["content"]


def test_spearman_is_pandas_and_scipy_s_to_the_last_bit():
    """The findings' rank correlation (without importing scipy.stats) against pandas'
    ``corr(method="spearman")`` (scipy's spearmanr underneath), bit for bit: draws with ties,
    NaNs on either side, a constant side, fewer than two pairs."""
    rng = np.random.default_rng(3)
    from elsync.findings import spearman

    cases = []
    for _ in range(40):
        a = pd.Series(rng.integers(0, 6, 30).astype(float))  # ties
        b = pd.Series(np.log(1 + a.values) + rng.normal(size=30))
        a[rng.integers(0, 30, 3)] = np.nan
        b[rng.integers(0, 30, 2)] = np.nan
        cases.append((a, b))
    cases += [(pd.Series([1.0, 1, 1, 1]), pd.Series([1.0, 2, 3, 4])), (pd.Series([1.0, np.nan]), pd.Series([2.0, 3])),
              (pd.Series([3.0, 1, 2]), pd.Series([1.0, 2, 3]))]  # fmt: skip
    import warnings

    for a, b in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (scipy warns of a constant input)
            want = a.corr(b, method="spearman")
        got = spearman(a, b)
        assert got == want or (math.isnan(got) and math.isnan(want)), (got, want)


def test_which_scheme_is_affected_more_is_said_in_the_rules_terms():
    from elsync.study.findings import which_is_affected

    # a scheme that improved is not "affected less" than one that did not move (robot/planar-friction)
    assert which_is_affected(0.94, 1.00).startswith("neither scheme is worse than nominal")
    assert which_is_affected(0.72, 1.30) == ("the dynamic scheme is affected more, by a factor 1.81 (the other is no "
                                             "worse than nominal)")
    assert which_is_affected(2.0, 2.05).startswith("both are affected alike")
    assert which_is_affected(12.0, 1.5) == "the kinematic scheme is affected more, by a factor 8.00"
    assert "cannot be said" in which_is_affected(float("inf"), 1.0)


def test_the_findings_figure_stars_the_shipped_gains_at_their_factors_of_the_theorem4_gains(small, monkeypatch):
    """In each panel over two gains' factors, the star is paper/nominal's gain over
    paper/theorem4's on each axis (read from the axis labels and the two scenario files, one
    factor on every diagonal entry); on an axis of the common scale, no star; with the shipped
    pair picked (ringed as shipped), none at all."""
    from elsync.report import findings as figure_module
    from elsync.scenario import load_scenario

    out, _ = small
    table, answer = pd.read_csv(out / "pairs.csv"), json.loads((out / "findings.json").read_text())
    drawn = []
    monkeypatch.setattr(figure_module, "save_figure", lambda fig, path: drawn.append(fig) or path)
    figure_module.findings_figure(table, answer, out / "unused.png")
    nominal, theorem4 = load_scenario("paper/nominal"), load_scenario("paper/theorem4")

    def factor(label: str) -> float | None:
        if "common scale" in label:
            return None
        scheme, name = label.split(" (")[0].split()
        ratio = np.diag(nominal.gains(scheme)[name]) / np.diag(theorem4.gains(scheme)[name])
        assert np.ptp(ratio) <= 1e-12 * ratio[0]
        return float(ratio[0])

    panels = [ax for ax in drawn[0].axes if ax.get_visible()]
    assert len(panels) == len(answer["findings"])
    for ax in panels:
        stars = [c for c in ax.collections if list(c.get_sizes()) == [70]]
        expected = (factor(ax.get_xlabel()), factor(ax.get_ylabel()))
        if None in expected:
            assert not stars
        else:
            np.testing.assert_allclose(stars[0].get_offsets()[0], expected, rtol=1e-12)
    drawn.clear()
    figure_module.findings_figure(table, {**answer, "headline": {**answer["headline"], "shipped": True}}, out / "u.png")
    assert not [c for ax in drawn[0].axes for c in ax.collections if list(c.get_sizes()) == [70]]
