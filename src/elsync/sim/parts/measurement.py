"""Position measurements: eq. (64)'s wave-frequency motion and white noise, and wild points.

Slots: ``noise.amplitude``, ``noise.frequency``, ``noise.std`` (always, shared by every
measurement), ``noise.wild_threshold``, ``noise.wild_magnitude`` (with wild points). Streams:
``noise.<who>`` and, with wild points, ``wild.<who>``, per measured position and follower.
Reads a true position; produces the measured one.
"""

from __future__ import annotations

import casadi as ca

from elsync.sim.blocks import sine_and_noise, wild_points
from elsync.sim.parts.context import Context

SX = ca.SX


class Measurement:
    """The measurement model of a loop, built once; :meth:`measure` for each measured position."""

    def __init__(self, ctx: Context, n: int, wild: bool) -> None:
        P = ctx.P
        self.ctx, self.n = ctx, n
        self.amp, self.freq = P.vector("noise.amplitude", n), P.scalar("noise.frequency")
        self.std = P.scalar("noise.std")
        self.wild = (P.scalar("noise.wild_threshold"), P.scalar("noise.wild_magnitude")) if wild else None

    def measure(self, pos: SX, on: bool, who: str, follower: int = 0) -> SX:
        """``pos`` as measured by follower ``follower``'s sensor (``who``: ``leader`` or
        ``follower``, what is measured); the true ``pos`` where this measurement is noise-free."""
        if not on:
            return pos
        y = sine_and_noise(pos, self.ctx.t, self.amp, self.freq, self.std,
                           self.ctx.stream(f"noise.{who}", self.n, follower))  # eq. (64)  # fmt: skip
        if self.wild is None:
            return y
        return wild_points(y, self.ctx.stream(f"wild.{who}", self.n, follower), *self.wild)
