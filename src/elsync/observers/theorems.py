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

from dataclasses import dataclass

import numpy as np

EPSILONS = np.geomspace(1.0 + 1e-3, 1e3, 200)


def margin(A: np.ndarray) -> float | np.ndarray:
    """Smallest eigenvalue of the symmetric part: > 0 iff ``yᵀ A y > 0`` for all ``y ≠ 0``.
    A stack ``(..., k, k)`` gives one margin per matrix."""
    A = np.asarray(A)
    lo = np.linalg.eigvalsh(0.5 * (A + np.swapaxes(A, -1, -2)))[..., 0]
    return float(lo) if lo.ndim == 0 else lo


def _block2(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``[[a, b], [c, d]]`` for stacks of square blocks (broadcast over the leading axes)."""
    a, b, c, d = np.broadcast_arrays(a, b, c, d)
    return np.concatenate([np.concatenate([a, b], -1), np.concatenate([c, d], -1)], -2)


def blockdiag(*blocks: np.ndarray) -> np.ndarray:
    """The block-diagonal matrix of square ``blocks``, or a stack of them where blocks are
    stacks ``(..., k, k)`` (broadcast over the leading axes)."""
    blocks = [np.asarray(b) for b in blocks]
    n = sum(b.shape[-1] for b in blocks)
    out, i = np.zeros(np.broadcast_shapes(*(b.shape[:-2] for b in blocks)) + (n, n)), 0
    for b in blocks:
        k = b.shape[-1]
        out[..., i : i + k, i : i + k] = b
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
    """P (26), Q (28) and their parts at one point of the envelope, or at every point of a
    stack (``M``, ``D`` of shape ``(P, n, n)``)."""
    n = M.shape[-1]
    I = np.eye(n)  # noqa: N806 - the paper's name
    z_block = np.block([[g["L2"], 0.5 * I], [0.5 * I, I]])
    q_block = np.block([[0.5 * g["L2"], 0.25 * g["L1"]], [0.25 * g["L1"], g["L1"] - 0.5 * I]])
    return {
        "P": blockdiag(g["Kp"], M, z_block),
        "Q": blockdiag(g["lam"].T @ g["Kp"], D + g["Kd"], q_block),
        "Q[e]": g["lam"].T @ g["Kp"], "Q[s]": D + g["Kd"], "Q[z,ev]": q_block,
    }  # fmt: skip


# ---- dynamic --------------------------------------------------------------------------------
def dynamic_matrices(g: dict, M: np.ndarray, D: np.ndarray, eps: float | np.ndarray) -> dict[str, np.ndarray]:
    """Q1β (43), Q2, Q3, Q4 (42) at points of the envelope and values of ε: ``M``, ``D`` one
    ``(n, n)`` matrix or a stack ``(P, n, n)``, ``eps`` a number or an array that broadcasts
    against the stack's leading axes (``(E, 1)`` for every ε at every point)."""
    L1, L2, lam, Kp, Kd = g["L1"], g["L2"], g["lam"], g["Kp"], g["Kd"]
    L3 = lam + L1
    MiKp = np.linalg.solve(M, np.broadcast_to(Kp, np.shape(M)))
    off = MiKp - L3.T @ L1
    eps = np.asarray(eps, dtype=float)[..., None, None]
    c = (eps - 1.0) / eps
    zero = np.zeros_like(Kd)
    ML2 = M @ L2  # noqa: N806
    return {
        "Q1b": _block2(2 * L1, off, np.swapaxes(off, -1, -2), (2 / eps) * (L2 @ L3) - L1 @ (MiKp + L2)),
        "Q2": _block2(D + Kd, zero, zero, lam.T @ Kp),
        "Q3": _block2(D + Kd, -ML2, -np.swapaxes(ML2, -1, -2), c * (L2 @ L3)),
        "Q4": _block2(lam.T @ Kp, -L1.T @ Kp, -(L1.T @ Kp).T, c * (L2 @ L3)),
    }


GAINS_TO_CHANGE = {
    "L2_m > 1/4 (V_v, Theorem 1)": "L2", "P (26)": "Kp or L2", "Q (28)": "see its blocks",
    "Q[e] = ΛᵀKp": "lam or Kp", "Q[s] = D + Kd": "Kd", "Q[z,ev]": "L1 or L2",
    "(41) L2_m > (L1_M)²": "L2 (up) or L1 (down)", "Q1β (43)": "lam (the filter) or L1, L2",
    "Q2": "Kd or lam, Kp", "Q3": "Kd (up) or L2 (down)", "Q4": "lam (up), L1 (down) or L2",
}  # fmt: skip


def _stacked(envelope: list[tuple[str, np.ndarray, np.ndarray]]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """An envelope's points as their names and the stacks of their M and D."""
    return ([w for w, _, _ in envelope], np.stack([m for _, m, _ in envelope]),
            np.stack([d for _, _, d in envelope]))  # fmt: skip


def check_kinematic(g: dict, envelope: list[tuple[str, np.ndarray, np.ndarray]]) -> list[Condition]:
    out = [Condition("L2_m > 1/4 (V_v, Theorem 1)", margin(g["L2"]) > 0.25, margin(g["L2"]) - 0.25, "gains only", "L2")]
    where, M, D = _stacked(envelope)  # noqa: N806
    mats = kinematic_matrices(g, M, D)  # every point at once
    for key, label in (("P", "P (26)"), ("Q", "Q (28)"), ("Q[e]", "Q[e] = ΛᵀKp"), ("Q[s]", "Q[s] = D + Kd"),
                       ("Q[z,ev]", "Q[z,ev]")):  # fmt: skip
        margins = np.broadcast_to(margin(mats[key]), (len(where),))  # (a block of the gains only: one margin)
        j = int(np.argmin(margins))  # the first of the worst, as min over the points gives
        out.append(Condition(label, bool(margins[j] > 0), float(margins[j]), where[j], GAINS_TO_CHANGE[label]))
    return out


def check_dynamic(g: dict, envelope: list[tuple[str, np.ndarray, np.ndarray]],
                  epsilons: np.ndarray = EPSILONS) -> list[Condition]:  # fmt: skip
    lhs, rhs = margin(g["L2"]), float(np.abs(np.linalg.eigvalsh(0.5 * (g["L1"] + g["L1"].T))).max()) ** 2
    out = [Condition("(41) L2_m > (L1_M)²", lhs > rhs, lhs - rhs, "gains only", GAINS_TO_CHANGE["(41) L2_m > (L1_M)²"])]
    where, M, D = _stacked(envelope)  # noqa: N806
    mats = dynamic_matrices(g, M, D, epsilons[:, None])  # every ε at every point at once
    keys = ("Q1b", "Q2", "Q3", "Q4")
    margins = {k: np.broadcast_to(margin(mats[k]), (epsilons.size, len(where))) for k in keys}  # (ε, point)
    worst_of_eps = np.min([margins[k].min(axis=1) for k in keys], axis=0)
    i = int(np.argmax(worst_of_eps))  # the ε > 1 that makes the worst of the four best
    for key, label in zip(keys, ("Q1β (43)", "Q2", "Q3", "Q4"), strict=True):
        j = int(np.argmin(margins[key][i]))
        m = float(margins[key][i, j])
        out.append(Condition(label, m > 0, m, f"{where[j]}, ε = {epsilons[i]:.4g}", GAINS_TO_CHANGE[label]))
    return out


@dataclass(frozen=True)
class UltimateBound:
    """Theorem 3's ultimate bound, made explicit (the kinematic scheme). With ``V = ½ ηᵀ P η``
    and the closed loop (21), (12): ``V̇ = −ηᵀ Q η − sᵀ M L1 ẋm − (½ z + ev)ᵀ ẋm``, so
    ``V̇ ≤ −q ‖η‖² + b ‖η‖`` with ``q = λmin(Q)`` and ``b = √((M_M L1_M)² + 5/4) V_M``
    (``V_M ≥ ‖ẋm‖``), and ``‖η‖`` ends below ``√(λmax(P)/λmin(P)) b / q`` (Khalil, Theorem 4.18,
    θ → 1). Every error of ``η = [e, s, z, ev]``, the coordination error ``e`` among them, is
    below it. ``simulated``: the largest ``‖e‖`` (all DOFs) over the steady window."""

    bound: float
    simulated: float
    q: float
    b: float
    p_ratio: float
    V_M: float


def kinematic_bound(g: dict, envelope: list[tuple[str, np.ndarray, np.ndarray]], V_M: float,  # noqa: N803
                    simulated: float) -> UltimateBound | None:  # fmt: skip
    """The bound of :class:`UltimateBound`, or None where Q is not positive definite."""
    _, Ms, Ds = _stacked(envelope)  # noqa: N806
    mats = kinematic_matrices(g, Ms, Ds)
    q = float(np.min(margin(mats["Q"])))
    if q <= 0:
        return None
    p = np.linalg.eigvalsh(mats["P"])
    p_max, p_min = float(p[:, -1].max()), float(p[:, 0].min())
    M_M = float(np.linalg.norm(Ms, 2, axis=(-2, -1)).max())  # noqa: N806
    b = float(np.sqrt((M_M * np.linalg.norm(g["L1"], 2)) ** 2 + 1.25) * V_M)
    ratio = float(np.sqrt(p_max / p_min))
    return UltimateBound(ratio * b / q, simulated, q, b, ratio, V_M)
