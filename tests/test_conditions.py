"""The gain conditions against hand-computed cases, and `elsync check` on the shipped gains."""

import numpy as np
import pytest
from typer.testing import CliRunner

from elsync.analysis.conditions import check_dynamic, check_kinematic, dynamic_matrices, margin
from elsync.cli import app

I3 = np.eye(3)


def gains(L1, L2, lam, Kp, Kd):
    return {"L1": L1 * I3, "L2": L2 * I3, "lam": lam * I3, "Kp": Kp * I3, "Kd": Kd * I3}


def env(m=2.0, d=1.0):
    return [("here", m * I3, d * I3)]


def test_margin_is_the_quadratic_form_bound():
    assert margin(np.array([[2.0, 0], [0, 3]])) == pytest.approx(2.0)
    assert margin(np.array([[1.0, 4], [-4, 1]])) == pytest.approx(1.0)  # skew part does not count
    assert margin(np.array([[1.0, 2], [2, 1]])) == pytest.approx(-1.0)


def test_kinematic_zev_block_by_hand():
    l1, l2 = 0.6, 0.5  # [[l2/2, l1/4], [l1/4, l1 - 1/2]] per DOF
    a, b, c = l2 / 2, l1 / 4, l1 - 0.5
    expected = (a + c) / 2 - np.sqrt(((a - c) / 2) ** 2 + b**2)
    conds = {c.name: c for c in check_kinematic(gains(l1, l2, 1.0, 20, 20), env())}
    assert conds["Q[z,ev]"].margin == pytest.approx(expected, rel=1e-12) and conds["Q[z,ev]"].holds
    assert conds["L2_m > 1/4 (V_v, Theorem 1)"].margin == pytest.approx(0.25)
    assert conds["Q[s] = D + Kd"].margin == pytest.approx(21.0)
    bad = {c.name: c for c in check_kinematic(gains(0.4, 0.5, 1.0, 20, 20), env())}
    assert not bad["Q[z,ev]"].holds  # L1 < 1/2 makes L1 − ½I indefinite


def test_dynamic_conditions_by_hand():
    ok = {c.name: c for c in check_dynamic(gains(1.0, 2.0, 0.5, 2.0, 2.0), env())}
    assert ok["(41) L2_m > (L1_M)²"].holds and ok["(41) L2_m > (L1_M)²"].margin == pytest.approx(1.0)
    bad = {c.name: c for c in check_dynamic(gains(2.0, 2.0, 0.5, 2.0, 2.0), env())}
    assert not bad["(41) L2_m > (L1_M)²"].holds and bad["(41) L2_m > (L1_M)²"].margin == pytest.approx(-2.0)
    # Q3 per DOF: [[d + kd, −m l2], [−m l2, c l2 l3]] is PD iff (d + kd) c l2 l3 > (m l2)²
    m, d, kd, l1, l2, lam, eps = 2.0, 1.0, 300.0, 0.1, 0.05, 0.5, 50.0
    q3 = dynamic_matrices(gains(l1, l2, lam, 2.0, kd), m * I3, d * I3, eps)["Q3"]
    c = (eps - 1) / eps
    a, b, e = d + kd, -m * l2, c * l2 * (lam + l1)
    assert margin(q3) == pytest.approx((a + e) / 2 - np.sqrt(((a - e) / 2) ** 2 + b**2), rel=1e-10)
    assert (margin(q3) > 0) == (a * e > b * b)


def test_check_passes_shipped_kinematic_gains_and_names_L2_when_too_small():
    runner = CliRunner()
    res = runner.invoke(app, ["check", "paper/nominal", "--scheme", "kinematic", "--samples", "20"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["check", "paper/nominal", "--scheme", "kinematic", "--samples", "20",
                              "--set", "schemes.kinematic.gains.L2=0.2"])  # fmt: skip
    assert res.exit_code == 1
    assert "L2_m > 1/4" in res.output and "change L2" in res.output


def test_shipped_dynamic_gains_fail_the_sufficient_conditions():
    """A finding, pinned: the protocol's dynamic gains (L1 = L2 = 2, Kp = Kd = 2) break (41),
    and Q2 cannot hold with Kd = 2 since Cybership II's sym(D) reaches about −3.9."""
    res = CliRunner().invoke(app, ["check", "paper/nominal", "--scheme", "dynamic", "--samples", "20"])
    assert res.exit_code == 1
    assert "(41)" in res.output and "Q3" in res.output


def test_kinematic_ultimate_bound_by_hand():
    """1×1 case, all gains 1, M = 1, D = 0: P = diag(1, 1, [[1, ½], [½, 1]]) has eigenvalues
    ½ … 3/2, Q = diag(1, 1, [[½, ¼], [¼, ½]]) has λmin = ¼, b = √(1 + 5/4) V_M = 3 for V_M = 2,
    so the bound is √3 · 3 / ¼."""
    from elsync.analysis.conditions import kinematic_bound

    one = np.eye(1)
    g = {k: one for k in ("L1", "L2", "lam", "Kp", "Kd")}
    b = kinematic_bound(g, [("here", one, 0 * one)], V_M=2.0, simulated=0.1)
    assert b.q == pytest.approx(0.25) and b.p_ratio == pytest.approx(np.sqrt(3)) and b.b == pytest.approx(3.0)
    assert b.bound == pytest.approx(np.sqrt(3) * 3 / 0.25)
    g["L1"] = 0.4 * one  # Q[z,ev] indefinite: no bound
    assert kinematic_bound(g, [("here", one, 0 * one)], V_M=2.0, simulated=0.1) is None


def test_kinematic_bound_holds_on_the_shipped_gains():
    """Theorem 3 with the shipped gains (which pass every condition): the simulated error stays
    below the theory's ultimate bound, and `elsync check` prints both."""
    from elsync.analysis.conditions import check_with_bound
    from elsync.scenario import load_scenario

    conditions, bound = check_with_bound(load_scenario("paper/nominal"), "kinematic", samples=50)
    assert all(c.holds for c in conditions)
    assert 0 < bound.simulated < bound.bound
    res = CliRunner().invoke(app, ["check", "paper/nominal", "--scheme", "kinematic", "--samples", "20"])
    assert res.exit_code == 0 and "ultimate bound" in res.output and "simulated" in res.output


def test_dynamic_gains_that_pass_the_conditions_exist_but_are_unusable():
    """Pinned finding (paper/nominal.toml): gains found by a search on the conditions' margins
    pass every dynamic condition with Kd < 100, and that loop misses the leader by metres."""
    from elsync.sim.run import run_metrics

    gains = {"L1": 0.0233, "L2": 0.3567, "lam": 8.8945, "Kp": 1.0408, "Kd": 96.7112}
    sets = [a for k, v in gains.items() for a in ("--set", f"schemes.dynamic.gains.{k}={v}")]
    res = CliRunner().invoke(app, ["check", "paper/nominal", "--scheme", "dynamic", "--samples", "20", *sets])
    assert res.exit_code == 0 and "every condition holds" in res.output, res.output
    m = run_metrics("paper/nominal", "dynamic", **{f"schemes.dynamic.gains.{k}": v for k, v in gains.items()})
    assert m["coordination_error_region"] > 1.0 and max(m["tau_peak"]) > 1000
