"""The classical fourth-order Runge–Kutta step, the one place its tableau is written.

``z⁺ = z + h/6 (k1 + 2 k2 + 2 k3 + k4)`` with ``k1 = f(t, z)``, ``k2 = f(t + h/2, z + h/2 k1)``,
``k3 = f(t + h/2, z + h/2 k2)``, ``k4 = f(t + h, z + h k3)``. The symbolic step inlines ``f``
(:func:`rk4`, :func:`rk4_stages`); large loops call a compiled ``f`` at each stage instead
(:func:`rk4_tableau` with a stage that calls it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import casadi as ca

E = TypeVar("E", ca.SX, ca.MX)


def rk4_tableau(stage: Callable[[int, E, E], E], t: E, z: E, h: float) -> tuple[E, list[E]]:
    """One RK4 step from ``(t, z)``: ``stage(i, t_i, z_i)`` is ``f`` at the ``i``-th stage
    (0–3). Returns the next state and the four stage states."""
    k1 = stage(0, t, z)
    z2 = z + h / 2 * k1
    k2 = stage(1, t + h / 2, z2)
    z3 = z + h / 2 * k2
    k3 = stage(2, t + h / 2, z3)
    z4 = z + h * k3
    k4 = stage(3, t + h, z4)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), [z, z2, z3, z4]


def rk4(f: ca.SX, t: ca.SX, z: ca.SX, h: float, given: tuple[ca.SX, list[ca.SX]] | None = None) -> ca.SX:
    """One classical Runge–Kutta step of ``ż = f(t, z)`` from ``t``: every other symbol in
    ``f`` (parameters, per-step inputs, a held force) stays constant over the step, except
    ``given = (u, [u1, u2, u3, u4])``: ``u`` takes its own value at each stage (the states of a
    system stepped apart, at its own RK4 stages)."""
    return rk4_stages(f, t, z, h, given)[0]


def rk4_stages(f: ca.SX, t: ca.SX, z: ca.SX, h: float,
               given: tuple[ca.SX, list[ca.SX]] | None = None) -> tuple[ca.SX, list[ca.SX]]:  # fmt: skip
    """:func:`rk4`, and the four states its stages evaluate ``f`` at."""
    u, values = given if given is not None else (ca.SX(0, 1), [ca.SX(0, 1)] * 4)
    args = ca.vertcat(t, z, u)

    def stage(i: int, tt: ca.SX, zz: ca.SX) -> ca.SX:
        if i == 0:  # f itself at (t, z): no substitution of the state by itself
            return f if given is None else ca.substitute(f, u, values[0])
        return ca.substitute(f, args, ca.vertcat(tt, zz, values[i]))

    return rk4_tableau(stage, t, z, h)
