"""Errors raised by elsync: each carries one sentence naming what was wrong."""

from __future__ import annotations

from typing import Any


class ElsyncError(Exception):
    """Base class of every error elsync raises on purpose."""


class InputError(ElsyncError, ValueError):
    """Bad input: the message names the field and what was expected."""


class SimulationDiverged(ElsyncError, RuntimeError):
    """A run became non-finite.

    ``time`` and ``signal`` say where; ``partial`` holds the results computed up to (not
    including) that time, so nothing already computed is lost.
    """

    def __init__(self, time: float, signal: str, partial: Any = None, detail: str = "") -> None:
        self.time = time
        self.signal = signal
        self.partial = partial
        super().__init__(
            f"simulation diverged at t = {time:.6g} s: signal '{signal}' became non-finite" + detail
        )
