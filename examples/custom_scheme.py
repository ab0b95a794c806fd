"""A scheme elsync does not ship, defined outside the package and run beside the paper's two.

Levant's robust exact differentiator (A. Levant, "Higher-order sliding modes, differentiation
and output-feedback control", Int. J. Control 76, 2003), second order, estimates the measured
leader position's first two derivatives in finite time from the position alone:

    ż0 = v0,  v0 = −λ2 L^(1/3) |z0 − y|^(2/3) sgn(z0 − y) + z1
    ż1 = v1,  v1 = −λ1 L^(1/2) |z1 − v0|^(1/2) sgn(z1 − v0) + z2
    ż2 = −λ0 L sgn(z2 − v1)

exact after a finite time when ``|y'''| ≤ L`` (λ0, λ1, λ2 = 1.1, 1.5, 2). Sliding-mode
differentiators are the usual velocity estimators of leader–follower synchronization and
consensus without velocity measurements; here ``z1``, ``z2`` feed the paper's coordination law
(32) by certainty equivalence, as the packaged baselines do.

Run it: ``python examples/custom_scheme.py`` (from any folder, against an installed elsync).
"""

from __future__ import annotations

import casadi as ca

import elsync
from elsync.schemes import Scheme, SchemeOutput, certainty_equivalence, register

LAMBDAS = (1.1, 1.5, 2.0)


def _pow_sign(u, p: float):
    """``|u|^p sgn(u)``."""
    return ca.fabs(u) ** p * ca.sign(u)


class LevantDifferentiator(Scheme):
    """Levant's second-order robust exact differentiator of the measured leader position, with
    the coordination law (32) by certainty equivalence. Gains: ``lam``, ``Kp``, ``Kd`` (the law's)
    and ``L``, the bound on the leader position's third derivative."""

    name = "levant"
    state_names = ("z0", "z1", "z2")
    state_kinds = {"z0": "position", "z1": "velocity", "z2": "acceleration"}  # their units in result.nc
    matrix_gains = ("lam", "Kp", "Kd")
    scalar_gains = ("L",)
    scalar_defaults = {"L": 0.05}

    def initial_state(self, y_leader0, x0, xdot0):
        return {"z0": y_leader0, "z1": 0 * y_leader0, "z2": 0 * y_leader0}

    def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
        z0, z1, z2 = states["z0"], states["z1"], states["z2"]
        l0, l1, l2 = LAMBDAS
        v0 = -l2 * g.L ** (1 / 3) * _pow_sign(z0 - y_leader, 2 / 3) + z1
        v1 = -l1 * g.L ** (1 / 2) * _pow_sign(z1 - v0, 1 / 2) + z2
        return SchemeOutput(
            tau=certainty_equivalence(model, g, y_leader, x, xdot, z1, z2, at),
            state_dot={"z0": v0, "z1": v1, "z2": -l0 * g.L * ca.sign(z2 - v1)},
            leader_position_estimate=z0,
            leader_velocity_estimate=z1,
        )


register(LevantDifferentiator())

# the coordination law's gains of each scenario's kinematic scheme, and L for its leader
CASES = {
    "paper/nominal": 0.02,  # the ship's sine path: |y'''| ≈ 1e-3 m/s³ once under way
    "paper/noise": 0.02,  # the same with eq. (64)'s measurement noise: a differentiator's weak point
    "robot/planar-nominal": 0.5,  # a 0.15 m circle at 1 rad/s: r ω³ = 0.15 m/s³
}


def main() -> dict:
    results = {}
    for scenario, L in CASES.items():
        sc = elsync.load_scenario(scenario)
        law = {k: v for k, v in sc.schemes.kinematic.gains.model_dump().items() if k in ("lam", "Kp", "Kd")}
        sc = elsync.load_scenario(sc, {"schemes.levant.gains": {**law, "L": L}})
        print(f"{scenario}  (error region: max over the steady window {sc.window} s of the position error norm)")
        for scheme in ("kinematic", "dynamic", "levant"):
            m = elsync.run_metrics(sc, scheme=scheme)
            results[(scenario, scheme)] = m
            print(f"  {scheme:10s} region {m['coordination_error_region']:.4g} m   leader-velocity estimate bound "
                  f"{max(m['estimation_velocity_bound']):.4g}   settling {m['settling_time']:.3g} s   "
                  f"peak |tau| {max(m['tau_peak']):.3g}")
    return results


if __name__ == "__main__":
    main()
