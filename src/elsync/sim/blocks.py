"""The closed loop's blocks around the schemes, each the one place its equation is written:
the position measurement (eq. 64) with wild points, the follower's station beside the leader,
the wave filter (Section 4.4), actuator saturation, and the current and force disturbances
(Section 4, eqs. 62–63).

Every function builds a CasADi expression from the symbols it is given (parameters, per-step
inputs, time); :mod:`elsync.sim.assemble` wires them into a loop.
"""

from __future__ import annotations

import casadi as ca

from elsync.plants.vessel import rotation

SX = ca.SX


def sine_and_noise(base: SX, t: SX, amplitude: SX, frequency: SX, std: SX, white: SX) -> SX:
    """``base + a sin(ω t) + σ w``, ``w`` a standard normal sample held over the step: the
    position measured with wave-frequency motion and white noise (eq. 64, ``base`` the true
    position) and the force disturbance (eq. 63, ``base`` its bias)."""
    return base + amplitude * ca.sin(frequency * t) + std * white


def wild_points(y: SX, u: SX, level: SX, magnitude: SX) -> SX:
    """An outlier of ``±magnitude`` (the sign of ``u``) added where a standard normal sample
    ``u`` exceeds ``level`` in magnitude (``level`` the two-sided quantile of the outlier
    probability)."""
    return y + ca.if_else(ca.fabs(u) > level, magnitude * ca.sign(u), 0)


def separation_offset(psi: SX, separation: SX) -> SX:
    """The follower's station relative to the leader: ``R(ψ_m) [0, d, 0]ᵀ`` (d > 0: starboard,
    to the leader's right when looking along its heading: north-east-down axes)."""
    return rotation(psi) @ ca.vertcat(0, separation, 0)


def wave_filter_rates(u: SX, z: SX, v: SX, omega: SX, zeta: SX) -> tuple[SX, SX]:
    """Section 4.4's wave filter, a second-order low-pass of the measurement ``u``:
    ``ż = v``, ``v̇ = ω² (u − z) − 2 ζ ω v`` (unit DC gain, natural frequency ω, damping ζ)."""
    return v, omega**2 * (u - z) - 2 * zeta * omega * v


def saturate(tau: SX, limits: SX) -> SX:
    """Each actuator's force clipped to ``[−limit, limit]``."""
    return ca.fmin(ca.fmax(tau, -limits), limits)


def current(t: SX, bias: SX, amplitude: SX, frequency: SX) -> tuple[SX, SX]:
    """The earth-frame current ``V_c = b + a sin(ω t)`` and its exact rate ``a ω cos(ω t)``."""
    return bias + amplitude * ca.sin(frequency * t), amplitude * frequency * ca.cos(frequency * t)

