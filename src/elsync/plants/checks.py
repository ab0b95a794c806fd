"""Property checker: runs any plant over seeded random states of its envelope and reports the
properties the theory relies on, each with the number that decides it.

- P1: ``M = Mᵀ > 0``, with its eigenvalue bounds ``M_m``, ``M_M`` over the samples.
- P2: ``Ṁ − 2C`` skew-symmetric, ``Ṁ = Σ_k ∂M/∂x_k ẋ_k`` by exact derivative.
- P3: ``C(x, y) z = C(x, z) y`` (applies when ``C`` is the Christoffel one), and the estimate of
  ``C_M`` in ``‖C(x, ẋ)‖ ≤ C_M ‖ẋ‖``.
- Coriolis vector: ``C(x, ẋ) ẋ = Ṁ ẋ − ½ ∂(ẋᵀ M ẋ)/∂x``, the unique vector every valid
  factorization must give (this is what catches a ``C`` that is not Christoffel-consistent).
- Assumption 1: ``sym(∂d/∂ẋ) ⪰ k_d I`` with ``k_d ≥ 0``; the reported margin is the smallest
  eigenvalue found.
- ``g`` finite: the samples where ``g(x)`` is not (M, C and D that are not fail the properties
  above; the potential's gradient is in none of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from elsync._arrays import is_finite_real, is_whole
from elsync.errors import InputError
from elsync.plants.base import ELPlant


@dataclass(frozen=True)
class PropertyResult:
    """One property: does it hold on the samples, the deciding number, and where it is worst."""

    name: str
    holds: bool
    applies: bool
    value: float
    criterion: str
    worst_x: tuple[float, ...]
    worst_xdot: tuple[float, ...]


@dataclass(frozen=True)
class PropertyReport:
    plant: str
    samples: int
    seed: int
    results: tuple[PropertyResult, ...]
    extras: dict

    @property
    def ok(self) -> bool:
        """True when every property that applies holds."""
        return all(r.holds for r in self.results if r.applies)

    def __getitem__(self, name: str) -> PropertyResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(name)

    def table(self) -> str:
        rows = [f"plant {self.plant}: {self.samples} samples, seed {self.seed}"]
        for r in self.results:
            status = ("holds" if r.holds else "FAILS") if r.applies else "n/a"
            rows.append(f"  {r.name:<16} {status:<6} {r.criterion}: {r.value:.3e}")
        for k, v in self.extras.items():
            rows.append(f"  {k:<16} {v:.6g}")
        return "\n".join(rows)


def _sym_functions(plant: ELPlant) -> ca.Function:
    n = plant.n
    x, xd, y, z = (ca.SX.sym(s, n) for s in ("x", "xd", "y", "z"))
    Mx = plant.M(x)
    Cx = plant.C(x, xd)
    Mdot = ca.reshape(ca.jtimes(ca.vec(Mx), x, xd), n, n)
    N = Mdot - 2 * Cx
    coriolis = Mdot @ xd - 0.5 * ca.gradient(xd.T @ Mx @ xd, x)
    p3 = plant.C(x, y) @ z - plant.C(x, z) @ y
    d = plant.D(x, xd) @ xd
    dd = ca.jacobian(d, xd)
    return ca.Function(
        "props",
        [x, xd, y, z],
        [Mx, N + N.T, Cx @ xd - coriolis, p3, 0.5 * (dd + dd.T), Cx, plant.g(x)],
    )


def check_properties(
    plant: ELPlant, samples: int = 200, seed: int = 0, tol: float = 1e-9
) -> PropertyReport:
    """Check P1–P3, the Coriolis vector and Assumption 1 on ``samples`` seeded random states.

    Residuals are relative: divided by ``1 + ‖M‖`` over the samples, and compared with ``tol``.
    """
    if not is_whole(samples) or samples < 1:
        raise InputError(f"check_properties: samples must be a whole number ≥ 1, got {samples!r}")
    if not is_whole(seed) or not 0 <= seed < 2**63:
        raise InputError(f"check_properties: seed must be a whole number from 0 to 2^63 - 1, got {seed!r}")
    if not is_finite_real(tol) or tol < 0:  # (NaN: every property "FAILS" at 0.000e+00)
        raise InputError(f"check_properties: tol must be a finite number ≥ 0, got {tol!r}")
    rng = np.random.default_rng(seed)
    xs, xds = plant.envelope.sample(rng, samples)
    _, ys = plant.envelope.sample(rng, samples)
    _, zs = plant.envelope.sample(rng, samples)
    fun = _sym_functions(plant)
    worst = {k: (-np.inf, 0) for k in ("sym", "p2", "cor", "p3")}
    lam_min, lam_max, kd, cm = np.inf, 0.0, (np.inf, 0), 0.0
    lam_at, g_bad = 0, []
    for i in range(samples):
        Mx, skew, cor, p3, dsym, Cx, gx = (np.asarray(o, dtype=float) for o in fun(xs[i], xds[i], ys[i], zs[i]))
        if not np.all(np.isfinite(gx)):
            g_bad.append(i)
        scale = 1.0 + np.abs(Mx).max()
        for key, val in (
            ("sym", np.abs(Mx - Mx.T).max()),
            ("p2", np.abs(skew).max()),
            ("cor", np.abs(cor).max()),
            ("p3", np.abs(p3).max()),
        ):
            val = val / scale
            # (a NaN is the worst there is: compared, it lost to every number, and a plant with a
            # NaN D passed Assumption 1)
            if not val <= worst[key][0] and not np.isnan(worst[key][0]):
                worst[key] = (val, i)
        eig = np.linalg.eigvalsh(0.5 * (Mx + Mx.T)) if np.all(np.isfinite(Mx)) else np.array([np.nan])
        if not eig[0] >= lam_min and not np.isnan(lam_min):
            lam_min, lam_at = eig[0], i
        lam_max = max(lam_max, eig[-1])
        ekd = np.linalg.eigvalsh(dsym)[0] if np.all(np.isfinite(dsym)) else np.nan
        if not ekd >= kd[0] and not np.isnan(kd[0]):
            kd = (ekd, i)
        speed = np.linalg.norm(xds[i])
        if speed > 0 and np.all(np.isfinite(Cx)):
            cm = max(cm, np.linalg.norm(Cx, 2) / speed)

    def at(i: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return tuple(np.round(xs[i], 6)), tuple(np.round(xds[i], 6))

    results = (
        PropertyResult("P1 symmetric", worst["sym"][0] <= tol, True, worst["sym"][0],
                       "max |M - Mᵀ| (relative)", *at(worst["sym"][1])),
        PropertyResult("P1 positive", lam_min > 0, True, lam_min,
                       "min eigenvalue of M", *at(lam_at)),
        PropertyResult("P2 skew", worst["p2"][0] <= tol, True, worst["p2"][0],
                       "max |N + Nᵀ|, N = Ṁ - 2C (relative)", *at(worst["p2"][1])),
        PropertyResult("P3 symmetry", worst["p3"][0] <= tol, plant.christoffel, worst["p3"][0],
                       "max |C(x,y)z - C(x,z)y| (relative)", *at(worst["p3"][1])),
        PropertyResult("Coriolis vector", worst["cor"][0] <= tol, True, worst["cor"][0],
                       "max |Cẋ - (Ṁẋ - ½∂(ẋᵀMẋ)/∂x)| (relative)", *at(worst["cor"][1])),
        PropertyResult("Assumption 1", kd[0] >= -tol, True, kd[0],
                       "min eigenvalue of sym(∂d/∂ẋ) (k_d)", *at(kd[1])),
        PropertyResult("g finite", not g_bad, True, float(len(g_bad)),
                       "samples where g(x) is not finite", *at(g_bad[0] if g_bad else 0)),
    )  # fmt: skip
    extras = {"M_m": lam_min, "M_M": lam_max, "C_M (estimate)": cm}
    return PropertyReport(plant.name, samples, seed, results, extras)
