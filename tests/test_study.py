"""The paper's study: scenario definitions against the equations, and the study's outputs
against the per-run files they are computed from."""

import importlib
import json
import math
import os

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import elsync
from elsync._caches import set_aside
from elsync.job import run_study
from elsync.scenario import load_scenario
from elsync.sim.cf import per_dof
from elsync.sim.resolve import resolve as sim_resolve
from elsync.study import CASES, comparison
from elsync.study.findings import headline
from elsync.study.paper import NEGLIGIBLE

NOMINAL = load_scenario("paper/nominal")


def _without(sc, *fields):
    data = sc.model_dump()
    for f in ("name", "description", *fields):
        data.pop(f)
    return data


@pytest.mark.parametrize(("name", "changed"), [
    ("paper/model-error", "control_model"), ("paper/current", "disturbances"),
    ("paper/force", "disturbances"), ("paper/noise", "noise"), ("paper/saturation", "saturation"),
])  # fmt: skip
def test_each_scenario_changes_only_its_own_part(name, changed):
    sc = load_scenario(name)
    assert _without(sc, changed) == _without(NOMINAL, changed)
    assert getattr(sc, changed) != getattr(NOMINAL, changed)


def test_scenarios_match_the_paper_equations():
    me = load_scenario("paper/model-error")
    assert me.control.inertia_scale == 1.5 and me.control.damping == "linear"
    assert me.follower.plant == NOMINAL.follower.plant and me.leader == NOMINAL.leader
    cur = load_scenario("paper/current").disturbances.current  # eq. (62)
    assert cur.enabled and cur.bias == [0, -0.2, 0] and cur.amplitude == [-0.1, -0.1, -0.1]
    assert cur.frequency == 0.1
    f = load_scenario("paper/force").disturbances.force  # eq. (63)
    assert f.enabled and f.bias == [0, 0.1, 0] and f.amplitude == [0.05] * 3
    assert f.frequency == 0.1 and f.std == 0.05
    n = load_scenario("paper/noise").noise  # eq. (64)
    assert n.enabled and n.amplitude == [0.01] * 3 and n.frequency == 1.0 and n.std == 0.02
    assert n.leader and n.follower
    s = load_scenario("paper/saturation").saturation
    assert s.enabled and s.limits == [2.0, 1.5, 1.5]


@pytest.mark.mutation
def test_disturbance_signals_follow_their_equations():
    ds = elsync.run("paper/current", scheme="kinematic", t_end=20.0)
    t = ds.time.values
    expected = np.array([0, -0.2, 0]) - np.outer(np.sin(0.1 * t), [0.1, 0.1, 0.1])
    np.testing.assert_allclose(per_dof(ds, "current").values, expected, atol=1e-14)
    ds = elsync.run("paper/force", scheme="kinematic", t_end=100.0, seed=4)
    white = per_dof(ds, "force").values - (np.array([0, 0.1, 0]) + np.outer(np.sin(0.1 * ds.time.values), [0.05] * 3))
    assert abs(white.mean()) < 0.005 and white.std() == pytest.approx(0.05, rel=0.03)
    ds = elsync.run("paper/noise", scheme="dynamic", t_end=100.0, seed=4)
    v = (per_dof(ds, "leader_position_measured") - per_dof(ds, "leader_position")).values
    v = v - np.outer(np.sin(ds.time.values), [0.01] * 3)
    assert abs(v.mean()) < 0.002 and v.std() == pytest.approx(0.02, rel=0.03)


@pytest.mark.mutation
@pytest.mark.parametrize("scheme", ["kinematic", "dynamic"])
def test_saturation_limits_never_exceeded(scheme):
    # tighter than Section 4.5's (2, 1.5, 1.5), within which the dynamic scheme's nominal peaks stay
    limits = np.array([0.5, 0.5, 0.1])
    ds = elsync.run("paper/saturation", scheme=scheme, t_end=30.0, **{"saturation.limits": limits.tolist()})
    assert np.all(np.abs(per_dof(ds, "tau").values) <= limits)
    over = np.abs(per_dof(ds, "tau_command").values) > limits
    assert over.any()  # the limits are active
    clipped = np.sign(per_dof(ds, "tau_command").values) * limits
    np.testing.assert_array_equal(per_dof(ds, "tau").values[over], np.broadcast_to(clipped, over.shape)[over])
    np.testing.assert_array_equal(per_dof(ds, "tau").values[~over], per_dof(ds, "tau_command").values[~over])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    # the Puma's loops are tested in test_robot; a baseline as another scheme on every case
    statuses: list[str] = []
    structures = set()  # every loop structure the study's own process runs
    compiled = []  # what the study's own process compiled (precompile's are other processes)
    loop_module, main = importlib.import_module("elsync.sim.loop"), os.getpid()
    compile_many = loop_module.compile_many

    def resolve(*args):
        cfg = sim_resolve(*args)
        structures.add(cfg.key)
        return cfg

    def compiling(jobs):
        if os.getpid() == main:
            compiled.extend(funs[0].name() for funs, _, _ in jobs)
        return compile_many(jobs)

    # cold: every loop compiled, into a cache of its own, with this process's loops set aside (and
    # put back: their libraries are in the other cache)
    with pytest.MonkeyPatch.context() as mp, set_aside():
        mp.setattr(importlib.import_module("elsync.sim.run"), "resolve", resolve)  # (elsync.sim.run: also a function)
        mp.setattr(loop_module, "compile_many", compiling)
        mp.setenv("ELSYNC_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        result = run_study(out, seeds=2, arms=("planar",), schemes=("kinematic", "dynamic", "derivative"),
                           findings_samples=3, status=statuses.append)  # fmt: skip
    return out, result | {"statuses": statuses, "structures": structures, "compiled": compiled}


def test_the_study_s_loops_were_all_compiled_before_its_runs(study):
    """What precompile builds (in two processes, before the runs) is every loop the study then
    runs: a loop it missed was compiled in the main process, one at a time, in the middle of
    the runs (the metrics-only loops were 45 s of a cold study so). The study runs from an
    empty cache: nothing compiled in its own process."""
    from elsync.study.paper import study_loops

    listed = {sim_resolve(load_scenario(c, o), s, signals).key
              for c, s, o, signals in study_loops(arms=("planar",), others=("derivative",))}  # fmt: skip
    assert study[1]["structures"] and study[1]["structures"] <= listed
    assert study[1]["compiled"] == []  # (from a cold cache: all in precompile's processes)


def test_study_writes_every_output(study):
    out, result = study
    # ships: 4 cases × 2 schemes, 2 random cases × 2 seeds, baselines, filter, wild points; planar arms: 4 cases,
    # noise over 2 seeds, both schemes; the derivative baseline on the four other cases (force: 2 seeds); the
    # two-sided replenishment; the six cases again with the Theorem-4 gains, metrics only
    theorem4 = 2 * (4 + 2 * 2)
    assert result["runs"] == 4 * 2 + 2 * 2 * 2 + 2 * 1 + 2 * 2 + 2 * 2 + 4 * 2 + 3 * 2 + (4 + 2) * 2 + 5 + 1 + theorem4
    assert (out / "figures" / "baselines.png").exists()
    for case in CASES:
        assert (out / "figures" / f"{case.figure}.png").stat().st_size > 50_000
        assert (out / "figures" / f"{case.figure}.svg").exists()
    assert len(list((out / "runs").glob("*/*/seed-*/metrics.json"))) == result["runs"] - theorem4
    assert len(list((out / "theorem4" / "runs").glob("*/*/seed-*/metrics.json"))) == theorem4
    assert set(json.loads((out / "runs/unrep-two-sided/own/seed-0/metrics.json").read_text())["followers"]) == {
        "port", "starboard"}
    # metrics only: noise-filtered, noise-wild, noise-sampled, and the arms' noise seeds after the first
    extras = (2 + 4 + 3) * 2 + 2 * (2 - 1)
    assert len(list((out / "runs").glob("*/*/seed-*/result.nc"))) == result["runs"] - extras - theorem4
    html = (out / "report.html").read_text()
    # the ships' 7, each case's paths and forces, and: planar, singular, two-sided, findings
    assert html.count("data:image/png;base64,") == 7 + 6 + 4 and "src=\"http" not in html
    for case in CASES:
        assert (out / "figures" / f"paths_{case.figure}.png").stat().st_size > 50_000
        assert f"{case.scenario}: paths and forces</h3>" in html
    assert ">Other schemes</h2>" in html and ">Two-sided replenishment</h2>" in html
    assert "Robot manipulators" in html and "robot/planar-model-error</b>" in html
    assert (out / "runs" / "planar-singular" / "dynamic" / "seed-0" / "result.nc").exists()


def test_summary_recomputed_from_run_files_agrees(study):
    out, _ = study
    summary = pd.read_csv(out / "summary.csv")
    for case in CASES:
        folder = case.scenario.split("/")[1]
        for scheme in ("kinematic", "dynamic"):
            files = sorted((out / "runs" / folder / scheme).glob("seed-*/metrics.json"))
            runs = [json.loads(p.read_text()) for p in files]
            nominal = json.loads((out / "runs/nominal" / scheme / "seed-0/metrics.json").read_text())
            for metric in ("coordination_error_bound", "tau_peak", "estimation_velocity_bound"):
                for i, dof in enumerate(("x", "y", "psi")):
                    values = np.array([r[metric][i] for r in runs])
                    row = summary[(summary.scenario == case.scenario) & (summary.scheme == scheme)
                                  & (summary.metric == metric) & (summary.dof == dof)].iloc[0]  # fmt: skip
                    assert row["median"] == pytest.approx(np.median(values), rel=1e-12)
                    assert row["p05"] == pytest.approx(np.quantile(values, 0.05), rel=1e-12)
                    assert row["p95"] == pytest.approx(np.quantile(values, 0.95), rel=1e-12)
                    if abs(nominal[metric][i]) > NEGLIGIBLE:
                        assert row["ratio_to_nominal"] == pytest.approx(np.median(values) / nominal[metric][i],
                                                                        rel=1e-12)  # fmt: skip
                    else:  # (the kinematic x-velocity estimate is exact once converged: 3e-13 m/s over 60-100 s)
                        assert math.isnan(row["ratio_to_nominal"])
    # the instant the region is reached is no size: no ratio to the nominal run's instant
    instant = summary[summary.metric == "coordination_error_region_time"]
    assert len(instant) and instant.ratio_to_nominal.isna().all()
    cases = summary.scenario.isin([c.scenario for c in CASES])
    region = summary[(summary.metric == "coordination_error_region") & cases]
    assert len(region) and region.ratio_to_nominal.notna().all()


def test_every_summary_row_carries_its_unit_from_its_runs(study):
    """The summary's unit column: a ship's x, y in metres (newtons for forces, m/s for a velocity
    bound), its yaw in radians (newton metres), an arm's joint torques in newton metres, a region
    in metres, a settling time in seconds; summary.md's columns in summary.csv's order."""
    out, _ = study
    summary = pd.read_csv(out / "summary.csv")  # (as a user reads it: no unit read as NaN)
    unit = summary.set_index(["scenario", "scheme", "metric", "dof"]).unit
    for (metric, dof), expected in {("estimation_velocity_bound", "x"): "m/s", ("estimation_velocity_bound", "psi"):
                                    "rad/s", ("tau_peak", "y"): "N", ("tau_peak", "psi"): "N m",
                                    ("coordination_error_bound", "psi"): "rad", ("coordination_error_region", "norm"):
                                    "m", ("settling_time", "norm"): "s", ("saturated_fraction", "norm"): "1"}.items():
        assert unit[("paper/current", "dynamic", metric, dof)] == expected, (metric, dof)  # fmt: skip
    assert summary.unit.notna().all()
    assert unit[("robot/planar-nominal", "kinematic", "tau_rms", "joint1")] == "N m"
    assert unit[("robot/planar-nominal", "kinematic", "coordination_error_bound", "z")] == "m"
    text = (out / "summary.md").read_text()
    header = text.splitlines()[0]
    assert text.rstrip().endswith("report.html has the comparison these numbers make.")  # (the columns' key)
    assert len([line for line in text.splitlines() if line.startswith("| ")]) == len(summary) + 1
    assert [c.strip() for c in header.strip("|").split("|")] == [
        "scenario", "scheme", "metric", "dof", "unit", "median", "5 %", "95 %", "× nominal", "seeds"]
    assert list(summary.columns) == ["scenario", "scheme", "metric", "dof", "unit", "median", "p05", "p95",
                                     "ratio_to_nominal", "n_seeds"]  # fmt: skip


def test_written_comparison_is_generated_from_the_numbers(study):
    out, _ = study
    summary = pd.read_csv(out / "summary.csv")
    html = (out / "report.html").read_text()
    for c in comparison(summary):
        k, d = c["values"]["kinematic"], c["values"]["dynamic"]
        assert f"× {k[1]:.2f} of nominal" in html and f"× {d[1]:.2f} of nominal" in html
        assert c["more"] == ("kinematic" if k[1] > d[1] else "dynamic")
    assert "agrees with the paper" in html or "disagrees with the paper" in html


def test_the_report_opens_with_the_verdicts_and_captions_each_figure_with_its_numbers(study):
    """The paragraph before the contents counts the verdicts as the comparison gives them and
    names each case under its own; under each of Figures 3–8, each scheme's region (× nominal)
    as the summary has it and the case's verdict; the table's headers are summary.md's."""
    import re

    out, _ = study
    summary = pd.read_csv(out / "summary.csv")
    html = (out / "report.html").read_text().replace("&#x27;", "'")
    short = html.split("<b>In short</b>")[1].split("</p>")[0]
    verdicts = [c["agrees"] for c in comparison(summary)]
    agree = verdicts.count(True)
    assert f"{agree} of the paper's {len(verdicts)} statements on the disturbed cases agree" in short
    if verdicts.count(False):
        assert f"; {verdicts.count(False)} disagree" in short
    parts = short.split("; ")  # (what agrees, then what disagrees, then where the rule does not apply)
    for c in comparison(summary):
        if c["agrees"] is not None:
            assert f"<b>{c['case'].scenario}</b>" in parts[0 if c["agrees"] else 1]
    assert html.index("<b>In short</b>") < html.index("<b>Contents</b>")
    by_figure = {c["case"].figure: c for c in comparison(summary)}
    for case in CASES:
        image = html.index(f'alt="{case.figure}"')
        caption = html[image:].split("</h3>")[0]
        for scheme in ("kinematic", "dynamic"):
            value, ratio = headline(summary, case.scenario, scheme, "coordination_error_region")
            said = f"{scheme} {value:.3g} m" + (f" (× {ratio:.2f} of nominal)" if case.figure != "fig3" else "")
            assert said in caption, (case.figure, said)
        if case.figure in by_figure:
            verdict = by_figure[case.figure]["agrees"]
            expected = {True: "agrees with the paper", False: "disagrees with the paper", None: "does not apply"}
            assert expected[verdict] in re.sub(r"<[^>]+>", "", caption.split("→")[1])
    table = html.split("The comparison's metrics, per case, scheme and DOF")[1].split("</table>")[0]
    assert "<th>× nominal</th>" in table and "<th>ratio_to_nominal</th>" not in table


def test_the_steady_window_section_sets_each_region_beside_its_second_half_s(study):
    """From the runs' own errors: the region over the window's second half, and the instant of
    the window's region, flagged where it is the window's first (the error still converging)."""
    out, _ = study
    html = (out / "report.html").read_text()
    section = html[html.index(">The steady window</h2>"): html.index(">Baselines</h2>")]
    ds = xr.load_dataset(out / "runs/nominal/dynamic/seed-0/result.nc", engine="netcdf4")
    m = json.loads((out / "runs/nominal/dynamic/seed-0/metrics.json").read_text())
    e = (per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")).sel(dof=["x", "y"])
    norm = np.sqrt((e**2).sum("dof"))
    lo, hi = m["steady_window"]
    second = norm.sel(time=slice(lo + (hi - lo) / 2 - 1e-9, hi))
    assert m["coordination_error_region_late"] == pytest.approx(float(second.max()))
    window = norm.sel(time=slice(lo - 1e-9, hi))
    assert m["coordination_error_region_time"] == float(window.time[int(np.argmax(window.values))])
    row = section[section.index("<th>paper/nominal</th>"):]
    row = row[: row.index("</tr>")]
    assert f"{m['coordination_error_region_late']:.4g} m" in row  # (one seed: the median is its own)
    starts = [json.loads((out / f"runs/nominal/{s}/seed-0/metrics.json").read_text())["coordination_error_region_time"]
              == lo for s in ("dynamic", "kinematic")]  # fmt: skip
    assert row.count("at the window's start") == sum(starts)


def test_each_verdict_is_set_beside_its_share_of_the_gain_space(study):
    """The report's verdicts come from the written rules, and each is followed by the share of
    the gain pairs (drawn here: 3) on which its rule holds, as findings.json has it; the
    reconstructed Section 4.5 quote is marked."""
    out, _ = study
    answer = json.loads((out / "findings" / "findings.json").read_text())
    html = (out / "report.html").read_text()
    assert ">The findings across the gain space</h2>" in html and "[reconstructed" in html
    for scenario, f in answer["findings"].items():
        if scenario != "paper/nominal" and f["pairs"]:
            assert f"the rule holds on <b>{100 * f['fraction']:.0f} %</b> of {f['pairs']} pairs" in html
    summary = pd.read_csv(out / "summary.csv")
    for c in comparison(summary):
        assert f"Rule: {c['rule']}" in html.replace("&#x27;", "'")
    # each finding's share judged again on the window's second half, in the section's last column
    section = html[html.index(">The findings across the gain space</h2>"):]
    for scenario, share in answer["window_sensitivity"]["shares"].items():
        row = section[section.index(f"<tr><th>{scenario}</th>"):]
        cell = row[: row.index("</tr>")].rsplit("<td>", 1)[1]
        assert cell == ("—</td>" if share is None else f"{100 * share:.0f} %</td>")
    conv = answer["converged"]  # and on the pairs whose nominal errors have both converged
    assert f"judged pairs, {conv['pairs']} have both nominal errors converged by the window's start" in section
    for scenario, f in conv["findings"].items():
        if f["pairs"]:
            assert f"{scenario}: {100 * f['fraction']:.0f} % ({f['holds']} of {f['pairs']};" in section


def test_the_theorem4_verdicts_stand_beside_the_headline_ones(study):
    """The six cases run again with paper/theorem4's gains (their own records), each verdict in
    the report after the headline one, and both in the verdicts `elsync paper` prints."""
    from elsync.study.paper import summarize

    out, result = study
    records = [json.loads(p.read_text()) for p in (out / "theorem4" / "runs").glob("*/*/seed-*/metrics.json")]
    t4 = load_scenario("paper/theorem4")
    for r in records:
        scheme = r["scheme"]
        assert r["gains"] == {g: np.asarray(v).tolist() for g, v in t4.gains(scheme).items()}
    beside = comparison(summarize(records))
    html = (out / "report.html").read_text().replace("&#x27;", "'")
    for c in beside:
        assert f"With the Theorem-4 gains (paper/theorem4): {c['note']} → " in html
    assert [(v["scenario"], v["agrees"], v["theorem4"]) for v in result["verdicts"]] == [
        (h["case"].scenario, h["agrees"], c["agrees"]) for h, c in
        zip(comparison(pd.read_csv(out / "summary.csv")), beside, strict=True)]  # fmt: skip


def test_shipped_gains_follow_the_protocol():
    """Both gain sets by the protocol: equal nominal regions (the headline's matched by Brent's
    method in `elsync findings`; paper/theorem4's by `elsync tune paper/nominal --scheme dynamic
    --objective protocol --diagonal`, with the dynamic heading error no larger than the
    kinematic one; the conditions: tests/test_conditions.py)."""
    from elsync.analysis.metrics import run_metrics

    kin, dyn = run_metrics(NOMINAL, "kinematic"), run_metrics(NOMINAL, "dynamic")
    assert dyn["coordination_error_region"] == pytest.approx(kin["coordination_error_region"], rel=1e-3)
    t4 = load_scenario("paper/theorem4")
    kin, dyn = run_metrics(t4, "kinematic"), run_metrics(t4, "dynamic")
    assert dyn["coordination_error_region"] == pytest.approx(kin["coordination_error_region"], rel=5e-3)
    assert dyn["coordination_error_bound"][2] <= kin["coordination_error_bound"][2] * 1.001


def test_the_headline_gains_meet_their_written_reason():
    """What HEADLINE_RULE asks of the pair paper/nominal ships: the kinematic gains pass
    Theorems 1 and 3, the dynamic observer's fastest mode is resolved by the step, the dynamic
    follower's nominal force stays within the actuator limits, the kinematic one's does not:
    its first command in the x–y plane is about (Kp + Kd lam) e(0) (within 0.7–1.5 ×: the
    feedforward of ẏv = −lam e, coupled through yaw, adds to it), the reason no pair's can."""
    from elsync.analysis.conditions import check_envelope
    from elsync.analysis.metrics import run_metrics
    from elsync.analysis.tuning import stiffness
    from elsync.findings import centre_envelope
    from elsync.study.findings import STEP_STIFFNESS

    assert all(c.holds for c in check_envelope(NOMINAL, "kinematic", centre_envelope()))
    assert stiffness(NOMINAL, "dynamic", centre_envelope()) <= STEP_STIFFNESS
    limits = np.asarray(load_scenario("paper/saturation").saturation_limits)
    assert np.all(np.asarray(run_metrics(NOMINAL, "dynamic")["tau_peak"]) <= limits)
    ds = elsync.run(NOMINAL, scheme="kinematic", t_end=1.0)
    g = NOMINAL.gains("kinematic")
    e0 = NOMINAL.follower.x0 - per_dof(ds, "leader_position_measured").values[0]
    stiff = -(g["Kp"] + g["Kd"] @ g["lam"]) @ e0  # (at t = 0: xv on the leader, so ẋv = 0)
    first = per_dof(ds, "tau_command").values[0][:2]
    assert 0.7 < np.linalg.norm(first) / np.linalg.norm(stiff[:2]) < 1.5 and first @ stiff[:2] > 0
    assert np.abs(first).max() > 10 * limits.max()


def test_baseline_rows_are_generated_from_the_numbers(study):
    from elsync.report.paper import _times
    from elsync.study import baseline_comparison

    assert (_times(5580.86), _times(12.345), _times(0.8712)) == ("5581", "12.3", "0.871")  # (no 5.58e+03)

    out, _ = study
    summary = pd.read_csv(out / "summary.csv")
    html = (out / "report.html").read_text()
    rows = baseline_comparison(summary)
    assert {r["baseline"] for r in rows} == {"highgain", "derivative"}
    for r in rows:
        assert f"× {_times(r['x_kinematic'])} the kinematic scheme's" in html
    hg = next(r for r in rows if r["baseline"] == "highgain" and r["metric"] == "estimation_velocity_bound")
    assert hg["x_dynamic"] > 3  # a high-gain observer amplifies the measurement noise
    wild = baseline_comparison(summary, "paper/noise-wild")
    for r in wild:
        assert f"× {_times(r['x_kinematic'])} the kinematic scheme's" in html
    diff = baseline_comparison(summary, "paper/noise-sampled", ("difference",))
    for r in diff:
        assert f"× {_times(r['x_kinematic'])} the kinematic scheme's" in html
    # raw differences of noisy samples: a velocity estimate far noisier than either observer's
    v = next(r for r in diff if r["metric"] == "estimation_velocity_bound")
    assert v["x_kinematic"] > 20 and v["x_dynamic"] > 20
    # the set-up sentence: the baselines' parameters from the scenario, the regions from the table
    nominal = summary[(summary.scenario == "paper/nominal") & (summary.metric == "coordination_error_region")]
    region = dict(zip(nominal.scheme, nominal["median"], strict=True))
    assert f"highgain {region['highgain']:.4g}, derivative {region['derivative']:.4g}" in html
    better = all(region[b] < min(region["kinematic"], region["dynamic"]) for b in ("highgain", "derivative"))
    assert ("both baselines do better than the paper's schemes" in html) == better
    hg, dv = NOMINAL.gains("highgain"), NOMINAL.gains("derivative")
    assert f"high-gain observer (ε = {float(hg['eps']):g})" in html
    assert f"(ω = {float(dv['omega']):g} rad/s, ζ = {float(dv['zeta']):g})" in html


def test_wave_filter_effect_is_reported_from_the_numbers(study):
    from elsync.study import filter_comparison

    out, _ = study
    summary = pd.read_csv(out / "summary.csv")
    html = (out / "report.html").read_text()
    rows = filter_comparison(summary)
    for r in rows:
        assert f"(× {r['ratio']:.2f})" in html
    kin = next(r for r in rows if r["scheme"] == "kinematic" and r["metric"] == "estimation_velocity_bound")
    assert kin["ratio"] < 0.6  # the filter removes most of the kinematic scheme's velocity noise


def test_wild_points_follow_their_definition():
    sc = load_scenario("paper/noise-wild")
    assert sc.noise.wild_probability == 0.005 and sc.noise.wild_magnitude == 0.5
    ds = elsync.run("paper/noise-wild", scheme="dynamic", seed=2, **{"noise.wild_probability": 0.02})
    dev = (per_dof(ds, "leader_position_measured") - per_dof(ds, "leader_position")).values
    dev = dev - np.outer(np.sin(ds.time.values), [0.01] * 3)
    wild = np.abs(dev) > 0.3
    assert wild.mean() == pytest.approx(0.02, rel=0.15)  # 600 of 30 003 expected
    assert np.allclose(np.abs(dev[wild]), 0.5, atol=0.15)


def test_robot_section_is_generated_from_the_numbers(study):
    from elsync.study import robot

    out, _ = study
    records = [json.loads(p.read_text()) for p in (out / "runs").glob("planar-*/*/seed-*/metrics.json")]
    tab = robot.table(records)
    html = (out / "report.html").read_text()
    sentences = robot.comparison(tab)
    assert len(sentences) == 4 and all(s in html for s in sentences)  # three variants, and the singular case
    row = tab[(tab.scenario == "robot/planar-model-error") & (tab.scheme == "dynamic")].iloc[0]
    nominal = tab[(tab.scenario == "robot/planar-nominal") & (tab.scheme == "dynamic")].iloc[0]
    assert row.region_x_nominal == pytest.approx(row.region_m / nominal.region_m, rel=1e-12)
    assert tab[tab.scenario == "robot/planar-noise"].seeds.tolist() == [2, 2]
    for scheme in ("kinematic", "dynamic"):  # both followers enter the damped band, and leave it
        singular = tab[(tab.scenario == "robot/planar-singular") & (tab.scheme == scheme)].iloc[0]
        assert 0.05 < singular.dls_active < 0.5
        assert f"model damped for {100 * singular.dls_active:.3g} % of the run" in sentences[-1]
    assert "leader stays within" in sentences[-1]
    from elsync.report.robot import COLUMN_TITLES, FIGURE_TITLES

    # the table headed in words with units, the figures by what they show (not by column or file names)
    assert set(tab.columns) - {"scenario", "scheme"} <= set(COLUMN_TITLES)
    section = html[html.index("Robot manipulators"):]
    assert "<th>region_m</th>" not in section and f"<th>{COLUMN_TITLES['region_m']}</th>" in section
    assert "<h3>robot_" not in section and f"<h3>{FIGURE_TITLES['robot_planar']}</h3>" in section


def test_a_study_with_failing_runs_records_them_and_finishes(tmp_path):
    """Gains that make every dynamic ship run diverge: the study goes on without those runs,
    records each as failed.json with its reason, lists them in the report, and a rerun reads
    everything back (the failures not retried unless asked)."""
    out = tmp_path / "paper"
    bad = {"schemes.dynamic.gains.Kp": 1e12}
    result = run_study(out, seeds=1, arms=(), overrides=bad, findings_samples=0)
    failed = dict(result["failed"])
    assert failed and all("dynamic" in d or "unrep-two-sided" in d for d in failed)
    assert all("SimulationDiverged" in reason for reason in failed.values())
    assert all((out / d / "failed.json").is_file() for d in failed if "unrep" not in d)
    html = (out / "report.html").read_text()
    assert ">Failed runs</h2>" in html and (out / "summary.csv").is_file()
    assert (out / "figures" / "fig3.png").exists() is False  # needs both schemes' runs
    again = run_study(out, seeds=1, arms=(), overrides=bad, findings_samples=0)
    assert any("unrep-two-sided" in d for d in failed)  # its starboard follower runs the dynamic scheme
    assert again["resumed"] == result["runs"] and dict(again["failed"]).keys() == failed.keys()


def test_the_report_names_the_paper_has_contents_and_explains_the_kinematic_offset(study):
    """The report cites the paper, dates itself and lists its sections (each linked); the
    kinematic scheme's steady x error is what eq. (21) predicts, e ≈ M L1 U / (Kp + Kd Λ)
    (its leader-velocity drive against the controller's stiffness), to 10 %."""
    import re

    out, _ = study
    html = (out / "report.html").read_text()
    assert "Kyrkjebø" in html and "Modeling, Identification and Control" in html and "UTC" in html
    sections = re.findall(r'<h2 id="([^"]+)">', html)
    assert len(sections) >= 10 and all(f'href="#{s}"' in html for s in sections)
    summary = pd.read_csv(out / "summary.csv")
    x = summary[(summary.scenario == "paper/nominal") & (summary.scheme == "kinematic")
                & (summary.metric == "coordination_error_bound") & (summary.dof == "x")]["median"].iloc[0]  # fmt: skip
    g = NOMINAL.gains("kinematic")
    mass = 23.8 + 2.0  # Cybership II: m − X_u̇
    predicted = mass * g["L1"][0, 0] * NOMINAL.leader.reference.U / (g["Kp"][0, 0] + g["Kd"][0, 0] * g["lam"][0, 0])
    assert x == pytest.approx(predicted, rel=0.1)
    assert f"that is {predicted:.3g} m, against the steady x error bound measured, {x:.3g} m" in html
    assert "<details><summary>Every metric" in html and "<th>unit</th>" in html


def test_the_study_tells_what_it_does_where_no_run_advances(study):
    """Compiling, drawing and writing, and the findings each say how far they are (the bar sat
    at 0 % while compiling and at 100 % while writing)."""
    import re

    statuses = study[1]["statuses"]
    for phase in ("building and compiling the closed loops", "drawing the figures and writing", "findings over 3"):
        told = [s for s in statuses if s.startswith(phase)]
        assert told, phase
        done, total = map(int, re.search(r"(\d+) of (\d+)$", told[-1]).groups())
        assert done == total > 0 or phase.startswith("findings"), told[-1]


def test_the_summary_s_quantiles_are_each_group_s_series_quantile():
    """summarize's medians, 5 and 95 % points and counts per (scenario, scheme, metric, dof),
    against pandas' Series.quantile of each group on its own (the numbers, to the last bit), on
    records with a NaN, an infinite (diverged) value and a metric absent from every record of a
    case; groups in the order they first appear."""
    from elsync.analysis.metrics import PER_DOF, SCALAR
    from elsync.study.paper import summarize

    rng = np.random.default_rng(11)
    records = []
    for scenario in ("paper/nominal", "paper/noise", "paper/force"):
        for scheme in ("kinematic", "dynamic"):
            for seed in range(7):
                r = {"scenario": scenario, "scheme": scheme, "seed": seed, "dof": ["x", "y", "psi"]}
                r |= {m: rng.lognormal(size=3).tolist() for m in PER_DOF}
                r |= {m: float(rng.lognormal()) for m in SCALAR if not (scenario == "paper/force" and m == SCALAR[2])}
                records.append(r)
    records[3]["tau_rms"][1], records[9]["settling_time"] = float("nan"), float("inf")
    got = summarize(records)
    rows = [(r["scenario"], r["scheme"], m, d, v) for r in records for m in PER_DOF
            for d, v in zip(r["dof"], r[m], strict=True)]  # fmt: skip
    rows += [(r["scenario"], r["scheme"], m, "norm", r.get(m, np.nan)) for r in records for m in SCALAR]
    df = pd.DataFrame(rows, columns=["scenario", "scheme", "metric", "dof", "value"])
    assert len(got) == len(df.groupby(["scenario", "scheme", "metric", "dof"]))
    for row in got.itertuples():
        v = df.value[(df.scenario == row.scenario) & (df.scheme == row.scheme) & (df.metric == row.metric)
                     & (df.dof == row.dof)]  # fmt: skip
        with np.errstate(invalid="ignore"):
            want = (v.median(), v.quantile(0.05), v.quantile(0.95), v.count())
        assert all((a == b) or (a != a and b != b) for a, b in zip((row.median, row.p05, row.p95, row.n_seeds), want,
                                                                    strict=True)), row  # fmt: skip
    first = got.iloc[0]
    assert (first.scenario, first.scheme, first.metric, first.dof) == ("paper/nominal", "kinematic", PER_DOF[0], "x")
    assert np.isnan(got.p95[(got.scenario == "paper/force") & (got.metric == SCALAR[2])]).all()
    none = summarize([])  # (a study whose every run failed)
    assert none.empty and list(none.columns) == list(got.columns)


def _fake_compile(job):
    """A loop's compile for the precompile test: its library a file of the test's cache, and a
    count of the builds."""
    import os

    from elsync.sim.compile import cache_dir

    kept = "whole" if job[3] is None else "metrics"
    with open(cache_dir() / "builds.txt", "a") as f:
        f.write(f"{os.getpid()} {job[0]} {job[1]} {kept}\n")
    lib = cache_dir() / f"{job[0].replace('/', '-')}-{job[1]}-{kept}-{len(job[2])}.so"
    lib.touch()
    return [str(lib)]


def test_a_study_s_loops_are_not_built_again_while_their_libraries_are_in_the_cache(tmp_path, monkeypatch):
    """precompile builds every loop once; a second study of the same loop structures and code
    skips them (its marker lists their libraries), other gains too (parameters, not structure),
    and says so; with one library gone, or another structure (a time step), it builds again."""
    from elsync.study import paper

    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(paper, "_compile_one", _fake_compile)
    builds = tmp_path / "jit" / "builds.txt"

    def count():
        return len(builds.read_text().splitlines()) if builds.exists() else 0

    paper.precompile(arms=())
    first = count()
    assert first == len(paper.study_loops(arms=())) > 0
    told = []
    paper.precompile(arms=(), status=told.append)
    paper.precompile(arms=(), overrides={"schemes.kinematic.gains.Kp": [1.0, 1.0, 1.0]})
    assert count() == first  # nothing built again
    assert told == [f"building and compiling the closed loops (or loading them): compiled by an earlier study, "
                    f"{first} of {first}"]  # fmt: skip
    next((tmp_path / "jit").glob("paper-noise-kinematic-whole-0.so")).unlink()
    paper.precompile(arms=())
    assert count() == 2 * first  # a library gone: all again (each loads what it finds)
    paper.precompile(arms=(), overrides={"dt": 0.02})
    assert count() == 3 * first


def test_precompile_builds_each_structure_once(tmp_path, monkeypatch):
    """The study's loops, each structure once (not once in each of the two processes): the
    Puma's roll–pitch–yaw cases are one loop a scheme (noise, clip, friction and the model's
    masses by their numbers: elsync.sim.resolve.always_built, plant_key's slots), its
    wrist-turn and pitch cases another (the same loop, other numbers); the ships' whole for the
    figures' runs, metrics-only for the rows that feed the table alone (the extra cases, the
    Theorem-4 gains' runs; the noisy arms' later seeds run in their first seed's loop), the
    two-sided replenishment, the schemes asked for beside the paper's."""
    from elsync.study import paper

    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(paper, "_compile_one", _fake_compile)
    paper.precompile(arms=("puma",), others=("highgain",))
    built = [tuple(line.split()[1:]) for line in (tmp_path / "jit" / "builds.txt").read_text().splitlines()]
    assert len(built) == len(set(built))
    for scheme in paper.SCHEMES:  # the first of each structure
        for first in ("robot/puma-nominal", "robot/puma-wrist-turn"):
            assert (first, scheme, "whole") in built
        for case in paper.CASES:
            assert {(case.scenario, scheme, "whole"), (case.scenario, scheme, "metrics")} <= set(built)
    assert {(c.scenario, "highgain", "whole") for c in paper.CASES} <= set(built)
    assert ("paper/unrep-two-sided", "None", "whole") in built
    assert {(name, s, "metrics") for name, schemes in paper.EXTRA.items() for s in schemes} <= set(built)
    assert len([b for b in built if b[0].startswith("robot/")]) == 2 * len(paper.SCHEMES)
    assert all(b[2] == "whole" for b in built if b[0].startswith("robot/"))


def _slow_compile(job):
    import time

    time.sleep(1.0)  # (the interrupt meets few of them ended, on a loaded machine too)
    return _fake_compile(job)


def test_an_interrupted_precompile_begins_no_other_compile(tmp_path, monkeypatch):
    """Ctrl-C while the study's loops compile: those begun end (their libraries whole), the
    others are not begun (the interrupt waited for every loop of the study, 17 s from cold)."""
    from elsync.study import paper

    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(paper, "_compile_one", _slow_compile)

    def interrupted(label):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        paper.precompile(arms=("planar",), status=interrupted)
    built = (tmp_path / "jit" / "builds.txt").read_text().splitlines()
    # (those running and those the pool had queued to its processes, which take more as they end)
    assert 1 <= len(built) <= 10 < len(paper.study_loops(arms=("planar",)))


def test_a_findings_folder_that_is_not_one_is_refused_before_anything_runs(tmp_path):
    from elsync.errors import InputError

    (tmp_path / "earlier").mkdir()
    with pytest.raises(InputError, match=r"--findings: .*findings\.json is not the findings\.json"):
        run_study(tmp_path / "out", seeds=1, arms=(), findings_dir=tmp_path / "earlier")
    assert not (tmp_path / "out").exists()


def test_elsync_paper_tunes_malloc_before_the_study(tmp_path, monkeypatch):
    """``elsync paper`` (not ``run_study``, a library function that leaves its caller's malloc
    alone): glibc's thresholds raised before the study forks its helpers, who inherit them (here
    the study stops at once, on a --findings folder whose findings.json is not one)."""
    from typer.testing import CliRunner

    from elsync import job, sweeps
    from elsync.cli import app

    calls, studies = [], []
    monkeypatch.setattr(sweeps, "tune_malloc", lambda: calls.append(len(studies)))
    monkeypatch.setattr(job, "run_study", lambda *a, **k: studies.append(1) or run_study(*a, **k))
    (tmp_path / "earlier").mkdir()
    (tmp_path / "earlier" / "findings.json").write_text("{}")
    res = CliRunner().invoke(app, ["paper", "--out", str(tmp_path / "out"), "--findings", str(tmp_path / "earlier")])
    assert res.exit_code != 0 and "is not the findings.json" in res.output
    assert calls == [0] and studies == [1]  # (once, before the study)


def test_the_study_s_findings_run_on_processes_forked_from_it_and_shut_down_after(tmp_path, monkeypatch):
    """The study's findings go to two processes forked from the study itself (every loop it
    loaded theirs, no Dask cluster to start), which are shut down after, also on an error; where
    one of them dies the findings go on on a Dask cluster, resuming from what is on disk."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from elsync import findings, job

    seen = []

    def fake(samples, seeds, out, workers=2, progress=None, pool=None):
        seen.append(pool)
        if pool is None:  # (the cluster after a helper died)
            return {"findings": {}, "on": "cluster"}
        assert isinstance(pool, ProcessPoolExecutor) and workers == 2
        assert pool.submit(os.getppid).result() == os.getpid()  # (a child of this process)
        if samples == 3:
            raise KeyboardInterrupt
        if samples == 4:
            raise BrokenProcessPool("a helper was killed")
        return {"findings": {}}

    monkeypatch.setattr(findings, "findings", fake)
    assert job._findings(tmp_path, 2, None, 1, None) == {"findings": {}}
    with pytest.raises(KeyboardInterrupt):
        job._findings(tmp_path, 3, None, 1, None)
    told = []
    assert job._findings(tmp_path, 4, None, 1, None, told.append) == {"findings": {}, "on": "cluster"}
    assert seen[-1] is None and "a helper process died" in told[-1]
    for pool in seen[:-1]:
        with pytest.raises(RuntimeError, match="shutdown"):
            pool.submit(os.getpid)


def test_the_study_s_findings_go_on_beside_what_it_does_next_and_can_be_stopped(tmp_path, monkeypatch):
    """``_begin_findings`` returns at once, the findings going on on a thread of this process
    on two processes it forked (the study runs its arms meanwhile, its status not interleaved
    with theirs: theirs shown once ``result()`` waits for their answer); ``cancel()`` ends
    findings that are still running (their processes shut down)."""
    import threading
    import time
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from elsync import findings, job
    from elsync.sweeps import _Completed

    release, began, pools = threading.Event(), [], []

    def fake(samples, seeds, out, workers=2, progress=None, pool=None):
        assert isinstance(pool, ProcessPoolExecutor) and pool.submit(os.getppid).result() == os.getpid()
        assert threading.current_thread() is not threading.main_thread()
        pools.append(pool)
        if progress:
            progress("matching", 1, samples)
        began.append(samples)
        if samples == 2:
            release.wait(60)
            return {"findings": {"n": samples}}
        running = _Completed()  # (as run_tasks waits: more tasks than processes, the first that ends)
        for _ in range(6):
            running.add(pool.submit(time.sleep, 30))
        for future in running:
            future.result()

    monkeypatch.setattr(findings, "findings", fake)
    told, statuses = [], []
    begun = job._begin_findings(tmp_path, 2, None, 1, told.append, statuses.append)
    deadline = time.monotonic() + 60
    while not began:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert not told and not statuses  # (returned while the findings wait; their status kept back)
    release.set()
    assert begun.result() == {"findings": {"n": 2}} and told == ["findings: 2 gain pairs"]
    assert statuses == ["findings over 2 gain pairs: matching 1 of 2"]
    running = job._begin_findings(tmp_path, 3, None, 1, None)
    while len(began) < 2:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    stopping = threading.Thread(target=running.cancel, daemon=True)
    stopping.start()
    stopping.join(60)  # (a shutdown that cancels the queued tasks left that wait waiting for ever)
    assert not stopping.is_alive() and running.future.done()
    with pytest.raises(BrokenProcessPool):  # (its processes ended: the tasks it waited for failed)
        running.future.result()
    for pool in pools:  # (shut down, or broken: no task taken)
        with pytest.raises(RuntimeError, match="shutdown|terminated abruptly"):
            pool.submit(os.getpid)
    assert job._begin_findings(tmp_path, 0, None, 1, None).result() is None


def test_the_arms_figures_are_submitted_as_their_runs_end(monkeypatch, tmp_path):
    """One arm's cases run before the other's, and each figure goes to the helpers once the
    runs it draws are over (the planar arm's while the Puma's run), once; the records come back
    in the section's order; the saturation and orientation figures only with both schemes' runs."""
    from elsync.report import robot as robot_report
    from elsync.study import robot

    ran = []

    def fake_run(out, sc, scheme, seed, pool, writes, extra=None):
        ran.append(sc.name)
        return (None, None) if (sc.name, scheme) == ("robot/puma-saturation", "kinematic") else \
            (f"{sc.name}:{scheme}", {"scenario": sc.name, "scheme": scheme, "seed": seed})

    monkeypatch.setattr(robot, "record_run", fake_run)
    monkeypatch.setattr(robot, "record_metrics", lambda out, sc, scheme, seed, whole=False: {
        "scenario": sc.name, "scheme": scheme, "seed": seed})

    class Pool:
        def __init__(self):
            self.sent = []

        def submit(self, fn, runs, *args):
            self.sent.append((args[-1].stem, sorted(runs)))
            return args[-1].stem

    pool, submitted, when = Pool(), {}, []

    def ready(first, done):
        new = robot_report.write_figures(first, tmp_path, pool, robot.ARMS, done, submitted)
        submitted.update(new)
        when.extend((name, len(done)) for name in new)

    records, first = robot.run_robots(tmp_path, 2, pool, [], None, robot.ARMS, ready)
    submitted |= robot_report.write_figures(first, tmp_path, pool, robot.ARMS, None, submitted)
    planar = [c.scenario for c in robot.cases(("planar",))]
    assert dict.fromkeys(ran) == dict.fromkeys(planar + [c.scenario for c in robot.cases(("puma",))])
    order = [c.scenario for c in robot.cases()]
    assert [r["scenario"] for r in records] == sorted((r["scenario"] for r in records), key=order.index)
    assert dict(when) == {"robot_planar": len(planar), "robot_singular": len(planar),
                          "robot_puma": len(order), "robot_orientation": len(order)}  # fmt: skip
    assert [name for name, _ in pool.sent].count("robot_planar") == 1 and "robot_saturation" not in submitted
    assert dict(pool.sent)["robot_planar"] == sorted(k for k in first if k[0] in planar)


def test_a_helper_process_ends_with_the_study_that_forked_it(tmp_path):
    """A study killed outright (SIGKILL: nothing of it runs after) takes its helper processes
    with it, on Linux: they do not live on holding a copy of its memory."""
    import signal
    import subprocess
    import sys
    import time

    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    code = f"""
import os, time
from elsync._processes import helper_pool
pool = helper_pool(1)
open({str(tmp_path / "child")!r}, "w").write(str(pool.submit(os.getpid).result()))
time.sleep(60)
"""
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.monotonic() + 60
    while not (tmp_path / "child").exists() or not (tmp_path / "child").read_text():
        assert time.monotonic() < deadline and proc.poll() is None, "the helper never started"
        time.sleep(0.05)
    child = int((tmp_path / "child").read_text())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return
        try:
            with open(f"/proc/{child}/stat") as f:
                if f.read().split(") ")[1].split()[0] == "Z":  # (ended, not yet reaped by init)
                    return
        except FileNotFoundError:
            return
        time.sleep(0.05)
    os.kill(child, signal.SIGKILL)
    pytest.fail("the helper outlived its study")


def test_a_helper_process_s_collections_leave_what_it_inherited_alone():
    """A helper process freezes what it inherits (no garbage collection of its scans the
    study's objects again: a full one of a findings helper took 0.25 s), and only there: this
    process's collections are as they were; what the helper makes itself is still collected."""
    import gc

    from elsync._processes import helper_pool

    before = gc.get_freeze_count()
    objects = len(gc.get_objects())
    with helper_pool(1) as pool:
        frozen, collected = pool.submit(_frozen_and_collected).result()
    assert frozen >= objects // 2 and collected >= 1
    assert gc.get_freeze_count() == before


def _frozen_and_collected() -> tuple[int, int]:
    import gc

    cycle = []
    cycle.append(cycle)
    del cycle
    return gc.get_freeze_count(), gc.collect()
