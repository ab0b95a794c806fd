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


def test_batched_dynamic_check_equals_the_matrices_built_point_by_point():
    """The check evaluates every ε at every envelope point at once; here the four matrices are
    built by np.block for one point and one ε at a time, on random SPD gains and a random
    envelope, and the worst margins compared."""
    from elsync.analysis.conditions import EPSILONS

    rng = np.random.default_rng(4)

    def spd(scale):
        a = rng.normal(size=(3, 3))
        return scale * (a @ a.T / 3 + 0.2 * I3)

    g = {"L1": spd(0.3), "L2": spd(1.0), "lam": spd(0.5), "Kp": spd(2.0), "Kd": spd(50.0)}
    envelope = [(f"p{i}", spd(20.0), rng.normal(size=(3, 3)) * 3) for i in range(5)]
    eps_grid = EPSILONS[::40]
    conds = {c.name: c for c in check_dynamic(g, envelope, eps_grid)}
    L1, L2, lam, Kp, Kd = (g[k] for k in ("L1", "L2", "lam", "Kp", "Kd"))
    L3 = lam + L1
    best = None
    for eps in eps_grid:
        c = (eps - 1) / eps
        worst = {"Q1b": np.inf, "Q2": np.inf, "Q3": np.inf, "Q4": np.inf}
        for _, M, D in envelope:
            off = np.linalg.inv(M) @ Kp - L3.T @ L1
            q = {"Q1b": np.block([[2 * L1, off], [off.T, 2 / eps * L2 @ L3 - L1 @ (np.linalg.inv(M) @ Kp + L2)]]),
                 "Q2": np.block([[D + Kd, np.zeros((3, 3))], [np.zeros((3, 3)), lam.T @ Kp]]),
                 "Q3": np.block([[D + Kd, -M @ L2], [-(M @ L2).T, c * L2 @ L3]]),
                 "Q4": np.block([[lam.T @ Kp, -L1.T @ Kp], [-Kp.T @ L1, c * L2 @ L3]])}  # fmt: skip
            for k, A in q.items():
                worst[k] = min(worst[k], float(np.linalg.eigvalsh((A + A.T) / 2)[0]))
        if best is None or min(worst.values()) > min(best.values()):
            best = worst
    for key, name in (("Q1b", "Q1β (43)"), ("Q2", "Q2"), ("Q3", "Q3"), ("Q4", "Q4")):
        assert conds[name].margin == pytest.approx(best[key], rel=1e-9, abs=1e-12)


def test_batched_kinematic_check_and_bound_equal_the_matrices_built_point_by_point():
    """P (26) and Q (28) are checked at every envelope point at once; here they are built by
    np.block for one point at a time, on random gains and a random envelope: each condition's
    margin and the point it names (the first of the worst), and Theorem 3's bound's q, P ratio
    and M_M, to the last bit."""
    from elsync.analysis.conditions import kinematic_bound

    rng = np.random.default_rng(7)

    def spd(scale):
        a = rng.normal(size=(3, 3))
        return scale * (a @ a.T / 3 + 0.2 * I3)

    g = {"L1": 0.7 * I3 + spd(0.1), "L2": I3 + spd(0.5), "lam": 0.5 * I3, "Kp": spd(2.0), "Kd": spd(5.0)}
    envelope = [(f"p{i}", spd(20.0), spd(2.0) + rng.normal(size=(3, 3))) for i in range(6)]
    Z = np.zeros((3, 3))
    L1, L2, lam, Kp, Kd = (g[k] for k in ("L1", "L2", "lam", "Kp", "Kd"))
    worst = int(np.argmin([np.linalg.eigvalsh(0.5 * (D + D.T) + Kd)[0] for _, _, D in envelope]))
    envelope.append(("again", *envelope[worst][1:]))  # a tie for Q[s] (and Q): the first one is named
    zb, qb = np.block([[L2, I3 / 2], [I3 / 2, I3]]), np.block([[L2 / 2, L1 / 4], [L1 / 4, L1 - I3 / 2]])
    by_point = {"P (26)": [], "Q (28)": [], "Q[e] = ΛᵀKp": [], "Q[s] = D + Kd": [], "Q[z,ev]": []}
    P_eigs = []
    for where, M, D in envelope:
        P = np.block([[Kp, Z, np.zeros((3, 6))], [Z, M, np.zeros((3, 6))], [np.zeros((6, 6)), zb]])
        Q = np.block([[lam.T @ Kp, Z, np.zeros((3, 6))], [Z, D + Kd, np.zeros((3, 6))], [np.zeros((6, 6)), qb]])
        for name, A in (("P (26)", P), ("Q (28)", Q), ("Q[e] = ΛᵀKp", lam.T @ Kp), ("Q[s] = D + Kd", D + Kd),
                        ("Q[z,ev]", qb)):  # fmt: skip
            by_point[name].append((float(np.linalg.eigvalsh(0.5 * (A + A.T))[0]), where))
        P_eigs.append(np.linalg.eigvalsh(P))
    conds = {c.name: c for c in check_kinematic(g, envelope)}
    for name, points in by_point.items():
        m, where = min(points, key=lambda v: v[0])
        assert (conds[name].margin, conds[name].worst, conds[name].holds) == (m, where, m > 0), name
    assert conds["Q[s] = D + Kd"].worst == f"p{worst}"
    assert conds["Q (28)"].holds  # (the draw is made for it: else there is no bound to compare)
    b = kinematic_bound(g, envelope, V_M=1.0, simulated=0.0)
    assert b.q == min(m for m, _ in by_point["Q (28)"])
    assert b.p_ratio == float(np.sqrt(max(e[-1] for e in P_eigs) / min(e[0] for e in P_eigs)))
    M_M = max(float(np.linalg.norm(M, 2)) for _, M, _ in envelope)
    assert b.b == float(np.sqrt((M_M * np.linalg.norm(L1, 2)) ** 2 + 1.25))


def test_check_passes_the_theorem4_dynamic_gains_and_names_Kd_when_too_small():
    """paper/theorem4's dynamic gains (`elsync tune … --objective protocol --diagonal`, see its
    file) pass every condition of Theorem 4, the headline ones of paper/nominal do not (they were
    chosen from the gain space, not for the theorem); with Kd = 2 (the first protocol's value)
    Q3 fails, and Q2 too, since Cybership II's sym(D) is indefinite."""
    runner = CliRunner()
    res = runner.invoke(app, ["check", "paper/theorem4", "--scheme", "dynamic"])
    assert res.exit_code == 0 and "every condition holds" in res.output, res.output
    res = runner.invoke(app, ["check", "paper/nominal", "--scheme", "dynamic"])
    assert res.exit_code == 1 and "fails:" in res.output, res.output
    res = runner.invoke(app, ["check", "paper/theorem4", "--scheme", "dynamic", "--set", "schemes.dynamic.gains.Kd=2"])
    assert res.exit_code == 1
    assert "Q3 (change Kd" in res.output and "Q2 (change Kd" in res.output


def test_stiffness_by_hand():
    """dt · λmax(M⁻¹Kd): M = diag(2, 4, 1), Kd = diag(100, 100, 10), dt = 0.01 → 0.5."""
    from elsync.analysis.tuning import stiffness
    from elsync.scenario import load_scenario

    sc = load_scenario("paper/nominal", {"schemes.dynamic.gains.Kd": [100.0, 100.0, 10.0]})
    M = np.diag([2.0, 4.0, 1.0])  # noqa: N806
    assert stiffness(sc, "dynamic", [("here", M, 0 * M)]) == pytest.approx(0.5)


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
    from elsync.analysis.conditions import check, check_with_bound
    from elsync.scenario import load_scenario

    conditions, bound = check_with_bound(load_scenario("paper/nominal"), "kinematic", samples=50)
    assert all(c.holds for c in conditions)
    assert 0 < bound.simulated < bound.bound
    assert check(load_scenario("paper/nominal"), "kinematic", samples=50) == conditions  # (without the bound)
    res = CliRunner().invoke(app, ["check", "paper/nominal", "--scheme", "kinematic", "--samples", "20"])
    assert res.exit_code == 0 and "ultimate bound" in res.output and "simulated" in res.output
