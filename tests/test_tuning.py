"""Gain tuning: CMA-ES improves the objective and keeps the gain conditions; gains files."""

import math
import re

import numpy as np
import pytest
from typer.testing import CliRunner

import elsync
from elsync.analysis.tuning import gains_overrides
from elsync.cli import app
from elsync.errors import InputError


def test_tune_improves_the_objective_and_the_tuned_gains_pass_check(tmp_path):
    runner = CliRunner()
    out = tmp_path / "gains.toml"
    res = runner.invoke(app, ["tune", "paper/theorem4", "--scheme", "kinematic", "--generations", "4",
                              "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    overrides = gains_overrides(str(out))
    assert set(overrides) == {f"schemes.kinematic.gains.{k}" for k in ("L1", "L2", "lam", "Kp", "Kd")}
    from elsync.analysis.tuning import Weights, _measures, evaluate
    from elsync.scenario import load_scenario

    limited = load_scenario("paper/theorem4", {"saturation.enabled": True})
    ref = _measures(limited, "kinematic")
    shipped = {"L1": 0.6, "L2": 0.5, "lam": 1.0, "Kp": 20.0, "Kd": 20.0}
    tuned = {k.rsplit(".", 1)[1]: v for k, v in overrides.items()}
    before, _ = evaluate(limited, "kinematic", shipped, ref, Weights())
    after, info = evaluate(limited, "kinematic", tuned, ref, Weights())
    assert before == pytest.approx(2.0) and after < before and "fails" not in info
    res = runner.invoke(app, ["check", "paper/theorem4", "--scheme", "kinematic", "--samples", "30",
                              "--gains", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["run", "paper/theorem4", "--gains", str(out), "--out", str(tmp_path / "run"),
                              "--set", "t_end=30"])  # fmt: skip
    assert res.exit_code == 0, res.output


def test_bad_gains_file_refused(tmp_path):
    bad = tmp_path / "g.toml"
    bad.write_text("x = 1\n")
    with pytest.raises(InputError, match=r"only \[schemes.<scheme>.gains\] tables belong here, not \['x'\]"):
        gains_overrides(str(bad))
    bad.write_text("# nothing\n")
    with pytest.raises(InputError, match=r"has no \[schemes.<scheme>.gains\] table"):
        gains_overrides(str(bad))


def test_protocol_tune_per_dof_keeps_the_conditions_and_writes_diagonal_gains(tmp_path):
    """`--objective protocol --diagonal` from the shipped (passing) dynamic gains: per-DOF gains
    in the TOML, every condition still holding over the full check, and the file usable."""
    runner = CliRunner()
    out = tmp_path / "gains.toml"
    res = runner.invoke(app, ["tune", "paper/theorem4", "--scheme", "dynamic", "--objective", "protocol",
                              "--diagonal", "--generations", "2", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    overrides = gains_overrides(str(out))
    assert all(isinstance(v, list) and len(v) == 3 for v in overrides.values())
    res = runner.invoke(app, ["check", "paper/theorem4", "--scheme", "dynamic", "--gains", str(out)])
    assert res.exit_code == 0 and "every condition holds" in res.output, res.output


def test_candidates_failing_the_conditions_rank_between_feasible_and_diverging():
    """Feasibility first: a gain set that breaks (41) and Q3 scores INFEASIBLE + ln(1 +
    violation) whatever its objective or the weights, and says which conditions failed; one that
    passes, weighted heavily, still ranks before it (with 10 + ln(…), weights summing over 10
    ranked the failing set first: tune kept it and said nothing passed)."""
    import numpy as np

    from elsync.analysis.tuning import DIVERGED, INFEASIBLE, Weights, _measures, evaluate
    from elsync.scenario import load_scenario

    sc = load_scenario("paper/theorem4")
    ref = _measures(sc, "dynamic")
    first = {"L1": 2.0, "L2": 2.0, "lam": 0.311, "Kp": 2.0, "Kd": 2.0}  # the first protocol's gains
    heavy = Weights(region=20.0, estimation=5.0, effort=5.0)
    j, info = evaluate(sc, "dynamic", first, ref, heavy)
    assert INFEASIBLE * 30 < j < DIVERGED * 30 and "(41) L2_m > (L1_M)²" in info["fails"] and "Q3" in info["fails"]
    assert info["region"] < 0.1  # a good objective does not rescue it
    shipped = {k: np.diag(v).tolist() for k, v in sc.gains("dynamic").items()}  # (they pass Theorem 4)
    passing, info = evaluate(sc, "dynamic", shipped, ref, heavy)
    assert "fails" not in info and 10 < passing < j
    huge = Weights(region=1e7, estimation=0.0, effort=0.0)  # (a fixed 1e6 floor: the bug again)
    assert evaluate(sc, "dynamic", shipped, ref, huge)[0] < evaluate(sc, "dynamic", first, ref, huge)[0]


def test_the_protocol_objective_charges_an_error_still_converging_as_the_window_opens():
    """paper/theorem4's dynamic gains, tuned over 60–100 s, have converged there; over 20–100 s
    their error is still converging at 20 s (the region over 60–100 s a sixth of it). With the
    region on target, no angle above the kinematic bound and no effort term, the objective is
    what that costs, ln(CONVERGED · region / region_late), well above 0.1; over 60–100 s nothing."""
    import numpy as np

    from elsync.analysis.metrics import CONVERGED, run_metrics
    from elsync.analysis.tuning import Weights, evaluate
    from elsync.scenario import load_scenario

    for window, converging in (([20.0, 100.0], True), (None, False)):
        sc = load_scenario("paper/theorem4", {} if window is None else {"steady_window": window})
        m = run_metrics(sc, "dynamic")
        region, late = m["coordination_error_region"], m["coordination_error_region_late"]
        target = {"region": region, "angles": {}}
        gains = {k: np.diag(v).tolist() for k, v in sc.gains("dynamic").items()}
        j, info = evaluate(sc, "dynamic", gains, (region, 1.0, 1.0), Weights(effort=0.0), False, target)
        assert (late < CONVERGED * region) is converging and info["region"] == region
        assert j == pytest.approx(max(0.0, np.log(CONVERGED * region / late)), abs=1e-12)
        assert bool(j > 0.1) is converging


def test_tune_that_finds_nothing_feasible_says_so_and_keeps_the_closest(tmp_path):
    """Started (`--set`) from the first protocol's dynamic gains, far outside Theorem 4, one
    generation finds no passing candidate: exit 1, no gains file, the closest written beside it."""
    first = {"L1": 2.0, "L2": 2.0, "lam": 0.311, "Kp": 2.0, "Kd": 2.0}
    sets = [a for k, v in first.items() for a in ("--set", f"schemes.dynamic.gains.{k}={v}")]
    out = tmp_path / "gains.toml"
    res = CliRunner().invoke(app, ["tune", "paper/theorem4", "--scheme", "dynamic", "--objective", "protocol",
                                   "--generations", "1", "--out", str(out), *sets])  # fmt: skip
    assert res.exit_code == 1 and "no candidate passed" in res.output, res.output
    assert "(41) L2_m" in res.output  # the start's failures, in the before row
    assert not out.exists() and set(gains_overrides(str(tmp_path / "gains-infeasible.toml"))) == {
        f"schemes.dynamic.gains.{k}" for k in first}


@pytest.mark.parametrize(("overrides", "seed", "says"), [
    ({"schemes.kinematic.gains.Kp": [[30.0, 10.0, 0.0], [10.0, 30.0, 0.0], [0.0, 0.0, 30.0]]}, 0,
     "Kp of the kinematic scheme have off-diagonal terms; the search is over diagonal gains"),
    ({}, -1, "the CMA-ES seed must be a whole number in 0..2^32 - 1, got -1"),
])  # fmt: skip
def test_a_start_the_search_cannot_take_is_refused_before_it(overrides, seed, says):
    """CMA-ES asserted "invalid bounds" of a start outside its box and numpy refused a seed
    below 0, each from deep inside; a coupled gain's coupling was dropped without a word."""
    from elsync.analysis.tuning import tune

    sc = elsync.load_scenario("paper/nominal", {"t_end": 2.0, "steady_window": [1.0, 2.0], **overrides})
    with pytest.raises(InputError, match=re.escape(says)):
        tune(sc, "kinematic", generations=1, seed=seed)


def test_the_search_box_holds_every_start_a_decade_beyond_it():
    """The shipped dynamic Kp of 0.00072 (per DOF) was refused as "outside the search range
    0.001..10000" while the message printed their mean, inside it: a start is where the search
    begins, so the box reaches a decade beyond it, and is SEARCH_RANGE itself for a start inside."""
    from elsync.analysis.tuning import SEARCH_RANGE, search_box

    assert search_box({"Kp": [0.05, 2.0], "Kd": 300.0}) == SEARCH_RANGE
    assert search_box({"Kp": 0.005, "Kd": 1550.0}) == SEARCH_RANGE  # (within a decade of its edges: inside)
    assert search_box({"Kp": [0.00072, 0.07], "Kd": 20000.0}) == pytest.approx((7.2e-5, 2e5), rel=1e-12)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(InputError, match=r"tune: the starting gains Kp must be positive and finite"):
            search_box({"Kp": [1.0, bad], "Kd": 1.0})


def test_the_shipped_dynamic_gains_are_tuned_per_dof_from_where_they_are():
    from elsync.analysis.tuning import tune

    sc = elsync.load_scenario("paper/nominal", {"t_end": 2.0, "steady_window": [1.0, 2.0]})
    r = tune(sc, "dynamic", generations=1, diagonal=True, check_conditions=False)
    kp = np.diag(sc.gains("dynamic")["Kp"])
    assert kp.min() < 1e-3 and r["search_box"][0] == pytest.approx(kp.min() / 10) and r["before"]["gains"]["Kp"] == (
        kp.tolist())  # fmt: skip


def test_an_interrupted_tune_keeps_the_best_gains_so_far(tmp_path, monkeypatch):
    """Ctrl-C in the third candidate: the exception carries the best of the two before it (and
    the start), and `elsync tune` writes them beside --out, says so, and exits 130 (it said
    "what was complete is on disk" and had written nothing)."""
    from elsync.analysis import tuning

    real, calls = tuning.evaluate, []

    def interrupted(sc, scheme, gains, *args):
        calls.append(gains)
        if len(calls) == 3:  # (the start, then two candidates)
            raise KeyboardInterrupt
        return (-float(len(calls)), real(sc, scheme, gains, *args)[1])  # (each candidate better than the last)

    monkeypatch.setattr(tuning, "evaluate", interrupted)
    sc = elsync.load_scenario("paper/nominal", {"t_end": 2.0, "steady_window": [1.0, 2.0]})
    with pytest.raises(tuning.TuneInterrupted) as stop:
        tuning.tune(sc, "kinematic", generations=5, check_conditions=False)
    assert stop.value.generations == 0 and stop.value.result["after"]["gains"] == calls[1]
    assert isinstance(stop.value, KeyboardInterrupt)  # (a caller's Ctrl-C handling still sees one)
    calls.clear()
    out = tmp_path / "g.toml"
    res = CliRunner().invoke(app, ["tune", "paper/nominal", "--generations", "5", "--no-check", "--out", str(out),
                                   "--set", "t_end=2", "--set", "steady_window=[1.0, 2.0]"])  # fmt: skip
    kept = tmp_path / "g-interrupted.toml"
    assert res.exit_code == 130 and "after 0 of 5 generations" in res.output and kept.name in res.output, res.output
    assert not out.exists()
    assert gains_overrides(str(kept)) == {f"schemes.kinematic.gains.{k}": v for k, v in calls[1].items()}
