"""The paper's sufficient conditions for the gains, evaluated numerically.

Kinematic scheme (Section 2.2): Theorem 1 needs ``L2_m > 1/4`` (so that ``V_v``, eq. 13, is
positive definite); Theorem 3 needs ``P`` (eq. 26) and ``Q`` (eq. 28) positive definite:

    P = blockdiag(Kp, M(x), [[L2, ½I], [½I, I]]),
    Q = blockdiag(Λᵀ Kp, D(x, ẋ) + Kd, [[½ L2, ¼ L1], [¼ L1, L1 − ½ I]]).

Dynamic scheme (Section 2.3, Theorem 4): eq. (41) ``P1_m L2_m > (P2_M)²`` with ``P1 = I``,
``P2 = L1``; and, for some ``ε > 1``, with ``L3 = Λ + L1``,

    Q1β = [[2 L1, M⁻¹Kp − L3ᵀL1], [·ᵀ, (2/ε) L2 L3 − L1 (M⁻¹Kp + L2)]],
    Q2 = blockdiag(D + Kd, Λᵀ Kp),
    Q3 = [[D + Kd, −M L2], [−M L2, ((ε−1)/ε) L2 L3]],
    Q4 = [[Λᵀ Kp, −L1ᵀ Kp], [−L1ᵀ Kp, ((ε−1)/ε) L2 L3]],

all positive definite. The extraction garbles the scalar forms (45)–(47), so the matrices are
checked directly. A matrix ``A`` is "positive definite" here in the quadratic-form sense the
Lyapunov proofs use, ``yᵀ A y > 0``: the smallest eigenvalue of its symmetric part. ``M(x)`` and
``D(x, ẋ)`` are those of the control model, sampled along the scenario's own run (the
operating envelope the follower visits).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from elsync.scenario.schema import Scenario

EPSILONS = np.geomspace(1.0 + 1e-3, 1e3, 200)


def margin(A: np.ndarray) -> float:
    """Smallest eigenvalue of the symmetric part: > 0 iff ``yᵀ A y > 0`` for all ``y ≠ 0``."""
    return float(np.linalg.eigvalsh(0.5 * (A + A.T))[0])


def blockdiag(*blocks: np.ndarray) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out, i = np.zeros((n, n)), 0
    for b in blocks:
        k = b.shape[0]
        out[i : i + k, i : i + k] = b
        i += k
    return out


@dataclass(frozen=True)
class Condition:
    name: str
    holds: bool
    margin: float
    worst: str  # where in the envelope (or which ε) it is worst
    gains: str  # the gains to change when it fails


# ---- kinematic ------------------------------------------------------------------------------
def kinematic_matrices(g: dict, M: np.ndarray, D: np.ndarray) -> dict[str, np.ndarray]:
    """P (26), Q (28) and their parts at one point of the envelope."""
    n = M.shape[0]
    I = np.eye(n)  # noqa: N806 - the paper's name
    z_block = np.block([[g["L2"], 0.5 * I], [0.5 * I, I]])
    q_block = np.block([[0.5 * g["L2"], 0.25 * g["L1"]], [0.25 * g["L1"], g["L1"] - 0.5 * I]])
    return {
        "P": blockdiag(g["Kp"], M, z_block),
        "Q": blockdiag(g["lam"].T @ g["Kp"], D + g["Kd"], q_block),
        "Q[e]": g["lam"].T @ g["Kp"], "Q[s]": D + g["Kd"], "Q[z,ev]": q_block,
    }  # fmt: skip


# ---- dynamic --------------------------------------------------------------------------------
def dynamic_matrices(g: dict, M: np.ndarray, D: np.ndarray, eps: float) -> dict[str, np.ndarray]:
    """Q1β (43), Q2, Q3, Q4 (42) at one point of the envelope and one ε."""
    L1, L2, lam, Kp, Kd = g["L1"], g["L2"], g["lam"], g["Kp"], g["Kd"]
    L3 = lam + L1
    MiKp = np.linalg.solve(M, Kp)
    off = MiKp - L3.T @ L1
    c = (eps - 1.0) / eps
    return {
        "Q1b": np.block([[2 * L1, off], [off.T, (2 / eps) * L2 @ L3 - L1 @ (MiKp + L2)]]),
        "Q2": blockdiag(D + Kd, lam.T @ Kp),
        "Q3": np.block([[D + Kd, -M @ L2], [-(M @ L2).T, c * L2 @ L3]]),
        "Q4": np.block([[lam.T @ Kp, -L1.T @ Kp], [-(L1.T @ Kp).T, c * L2 @ L3]]),
    }


GAINS_TO_CHANGE = {
    "L2_m > 1/4 (V_v, Theorem 1)": "L2", "P (26)": "Kp or L2", "Q (28)": "see its blocks",
    "Q[e] = ΛᵀKp": "lam or Kp", "Q[s] = D + Kd": "Kd", "Q[z,ev]": "L1 or L2",
    "(41) L2_m > (L1_M)²": "L2 (up) or L1 (down)", "Q1β (43)": "lam (the filter) or L1, L2",
    "Q2": "Kd or lam, Kp", "Q3": "Kd (up) or L2 (down)", "Q4": "lam (up), L1 (down) or L2",
}  # fmt: skip


def _worst(points: list[tuple[str, np.ndarray]], fn: Callable[[np.ndarray], float]) -> tuple[float, str]:
    vals = [(fn(A), where) for where, A in points]
    return min(vals, key=lambda v: v[0])


def check_kinematic(g: dict, envelope: list[tuple[str, np.ndarray, np.ndarray]]) -> list[Condition]:
    out = [Condition("L2_m > 1/4 (V_v, Theorem 1)", margin(g["L2"]) > 0.25, margin(g["L2"]) - 0.25, "gains only", "L2")]
    mats = [(where, kinematic_matrices(g, M, D)) for where, M, D in envelope]
    for key, label in (("P", "P (26)"), ("Q", "Q (28)"), ("Q[e]", "Q[e] = ΛᵀKp"), ("Q[s]", "Q[s] = D + Kd"),
                       ("Q[z,ev]", "Q[z,ev]")):  # fmt: skip
        m, where = _worst([(w, ms[key]) for w, ms in mats], margin)
        out.append(Condition(label, m > 0, m, where, GAINS_TO_CHANGE[label]))
    return out


def check_dynamic(g: dict, envelope: list[tuple[str, np.ndarray, np.ndarray]]) -> list[Condition]:
    lhs, rhs = margin(g["L2"]), float(np.abs(np.linalg.eigvalsh(0.5 * (g["L1"] + g["L1"].T))).max()) ** 2
    out = [Condition("(41) L2_m > (L1_M)²", lhs > rhs, lhs - rhs, "gains only", GAINS_TO_CHANGE["(41) L2_m > (L1_M)²"])]
    best: tuple[float, float, dict] | None = None
    for eps in EPSILONS:  # the ε > 1 that makes the worst of the four best
        worst = {}
        for key in ("Q1b", "Q2", "Q3", "Q4"):
            worst[key] = _worst([(w, dynamic_matrices(g, M, D, eps)[key]) for w, M, D in envelope], margin)
        score = min(v[0] for v in worst.values())
        if best is None or score > best[0]:
            best = (score, eps, worst)
    assert best is not None
    _, eps, worst = best
    for key, label in (("Q1b", "Q1β (43)"), ("Q2", "Q2"), ("Q3", "Q3"), ("Q4", "Q4")):
        m, where = worst[key]
        out.append(Condition(label, m > 0, m, f"{where}, ε = {eps:.4g}", GAINS_TO_CHANGE[label]))
    return out


def envelope_from_run(sc: Scenario, scheme: str, samples: int = 200) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The control model's M(x) and D(x, ẋ) at ``samples`` states the follower visits in the
    scenario's own run with these gains."""
    from elsync.sim.assemble import make_plant
    from elsync.sim.run import run

    ds = run(sc, scheme=scheme)
    model = make_plant(sc.control)
    idx = np.linspace(0, ds.sizes["time"] - 1, samples).astype(int)
    x, xd = ds.follower_position.values, ds.follower_velocity.values
    return [(f"t = {ds.time.values[i]:.2f} s, ẋ = {np.round(xd[i], 3).tolist()}", model.M(x[i]), model.D(x[i], xd[i]))
            for i in idx]  # fmt: skip


def check(sc: Scenario, scheme: str, samples: int = 200) -> list[Condition]:
    """Every condition of the scheme's theorems for the scenario's gains and control model."""
    g = sc.gains(scheme)
    env = envelope_from_run(sc, scheme, samples)
    return check_kinematic(g, env) if scheme == "kinematic" else check_dynamic(g, env)
