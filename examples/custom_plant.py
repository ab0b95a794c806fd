"""A plant elsync does not ship, built from its energies and run with both schemes.

A pan–tilt camera head: pan ``q1`` about the vertical, tilt ``q2`` about the horizontal, the
camera's mass ``m`` off the tilt axis by ``l``. Kinetic energy ``½ q̇ᵀ M(q) q̇`` with

    M(q) = diag(I_pan + m l² cos² q2,  I_tilt + m l²),

potential ``V = m g l sin q2``, viscous friction ``F = ½ b |q̇|²``. ``ELPlant.from_lagrangian``
derives C (Christoffel symbols: Ṁ − 2C is skew), g and D from them. The follower head must point
where a leader head points, seeing only the leader's angles (a camera slaved to a spotter's).
Its control model believes the camera 20 % lighter than it is.

The scenario names the plant by import path, ``model = "custom_plant:pan_tilt"``, with its
keyword arguments as ``options``: this file is its own plant module.

Run it: ``python examples/custom_plant.py`` (from any folder, against an installed elsync).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import casadi as ca

import elsync
from elsync.plants import ELPlant, SignalInfo

G = 9.81


def pan_tilt(mass: float = 0.5, arm: float = 0.05, friction: float = 0.01) -> ELPlant:
    """The pan–tilt head with a camera of ``mass`` [kg] at ``arm`` [m] off the tilt axis."""
    i_pan, i_tilt = 0.002, 0.001  # the head's own inertias [kg m²]

    def inertia(q):
        return ca.diag(ca.vertcat(i_pan + mass * arm**2 * ca.cos(q[1]) ** 2, i_tilt + mass * arm**2))

    return ELPlant.from_lagrangian(
        "pan_tilt", 2, inertia=inertia, potential=lambda q: mass * G * arm * ca.sin(q[1]),
        dissipation=lambda q, qd: 0.5 * friction * ca.sumsqr(qd),
        signals=SignalInfo(("pan", "tilt"), ("rad", "rad"), ("rad/s", "rad/s"), ("N m", "N m")),
        source="examples/custom_plant.py",
    )  # fmt: skip


SCENARIO = """
name = "pan-tilt"
description = "a pan-tilt head slaved to a leader head tracing a figure eight"
t_end = 20.0
dt = 0.002
steady_window = [10.0, 20.0]

[leader]
plant = "custom_plant:pan_tilt"
x0 = [0.0, 0.0]

[leader.reference]
kind = "eight"
center = [0.0, 0.2]
radius = 0.4
omega = 1.0

[leader.controller]
Kp = 400.0
Kd = 40.0

[follower]
plant = "custom_plant:pan_tilt"
x0 = [0.3, -0.2]

[control_model]
model = "custom_plant:pan_tilt"
options = {mass = 0.4}

[schemes.kinematic.gains]
L1 = 10.0
L2 = 50.0
lam = 10.0
Kp = 4.0
Kd = 0.4

[schemes.dynamic.gains]
L1 = 20.0
L2 = 500.0
lam = 10.0
Kp = 4.0
Kd = 0.4
"""


def main() -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # the plant module: this file
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pan-tilt.toml"
        path.write_text(SCENARIO)
        sc = elsync.load_scenario(path)
    report = elsync.plants.check_properties(elsync.plants.make_plant(sc.follower.plant))
    print(f"plant {sc.follower.plant.model}: {sc.n} DOFs, properties P1-P3 {'hold' if report.ok else 'FAIL'}")
    results = {}
    for scheme in ("kinematic", "dynamic"):
        m = elsync.run_metrics(sc, scheme=scheme)
        results[scheme] = m
        print(f"  {scheme:10s} error region {m['coordination_error_region']:.4g} rad   error bound (pan, tilt) "
              f"{[round(v, 5) for v in m['coordination_error_bound']]} rad   peak |tau| {max(m['tau_peak']):.3g} N m")
    return results


if __name__ == "__main__":
    main()
