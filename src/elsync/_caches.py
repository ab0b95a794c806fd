"""Every in-process cache of elsync, and the one call that clears them all (compiled loops,
loaded libraries, leader passes, plants). Disk caches are not touched."""

from __future__ import annotations

from collections.abc import Callable, Iterator, MutableMapping
from contextlib import contextmanager

_clears: list[Callable[[], None]] = []
_mappings: list[MutableMapping] = []


def register(clear: Callable[[], None]) -> Callable[[], None]:
    """Add a cache's ``clear`` to those :func:`clear_caches` calls; returns it."""
    _clears.append(clear)
    return clear


def register_mapping(cache: MutableMapping) -> MutableMapping:
    """A dictionary cache: cleared by :func:`clear_caches`, set aside by :func:`set_aside`."""
    _mappings.append(cache)
    register(cache.clear)
    return cache


def clear_caches() -> None:
    """Forget everything cached in this process: the next run builds its loop from nothing."""
    for clear in _clears:
        clear()


@contextmanager
def set_aside() -> Iterator[None]:
    """Run with empty dictionary caches and put back what they held afterwards (what the cost
    of a first build and compile is measured with, without losing the process's loops)."""
    saved = [dict(m) for m in _mappings]
    for m in _mappings:
        m.clear()
    try:
        yield
    finally:
        for m, s in zip(_mappings, saved, strict=True):
            m.clear()
            m.update(s)
