"""Every in-process cache of elsync, and the one call that clears them all (compiled loops,
loaded libraries, leader passes, plants). Disk caches are not touched."""

from __future__ import annotations

from collections.abc import Callable

_clears: list[Callable[[], None]] = []


def register(clear: Callable[[], None]) -> Callable[[], None]:
    """Add a cache's ``clear`` to those :func:`clear_caches` calls; returns it."""
    _clears.append(clear)
    return clear


def clear_caches() -> None:
    """Forget everything cached in this process: the next run builds its loop from nothing."""
    for clear in _clears:
        clear()
