"""What every part is built in: the time symbol, the slots, the declared random streams."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from elsync.sim.loop import Signal
from elsync.sim.params import Slots

SX = ca.SX

# the random streams a loop may draw, each seeded with (seed, its index): the same seed gives a
# stream the same numbers whatever else is switched on. Follower k > 0 has its own copy of the
# per-follower streams, at index + len(STREAMS) k (the first follower's are today's streams).
STREAMS = ("noise.leader", "noise.follower", "force.white", "wild.leader", "wild.follower")


@dataclass
class Context:
    """The loop being built: time ``t``, parameter slots ``P``, per-step input slots ``W`` and
    the streams each per-step slot is drawn from (slot name → stream index)."""

    t: SX
    P: Slots = field(default_factory=lambda: Slots("parameters"))
    W: Slots = field(default_factory=lambda: Slots("per-step inputs"))
    streams: dict[str, int] = field(default_factory=dict)

    def stream(self, name: str, n: int, follower: int = 0) -> SX:
        """A per-step slot of ``n`` standard normal samples, drawn from the stream ``name`` of
        follower ``follower``."""
        base = STREAMS.index(name)
        slot = name if follower == 0 else f"{name}.{follower}"
        self.streams[slot] = base + len(STREAMS) * follower
        return self.W.vector(slot, n)


def pose_record(platform) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(units, dims)`` of a recorded pose of ``platform``'s (an
    :class:`~elsync.plants.Platform`): per DOF, or per pose component (``("pose",)``) where the
    pose is not a vector of the DOFs (an arm's position and quaternion)."""
    names, units = platform.model.signals.pose
    return units, ("dof",) if platform.model.pose_size == platform.model.n else ("pose",)


def record(name: str, units, description: str, expr: SX, dims: tuple[str, ...] = ("dof",)) -> tuple[Signal, SX]:
    """A recorded per-DOF signal (per joint with ``dims=("joint",)``, a scalar with ``()``)."""
    return Signal(name, expr.numel() if dims else 1, units, description, dims), expr
