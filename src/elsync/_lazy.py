"""A package's names imported on first use (PEP 562 ``__getattr__``): ``elsync``'s and ``elsync.sim``'s."""

from __future__ import annotations

import importlib
import importlib.util
import sys


def attribute(package: str, name: str, where: tuple[str, str | None] | None):
    """``package``'s attribute ``name``: ``where`` (a module, and its attribute: None, the module
    itself) imported now, else ``package``'s submodule of that name; kept as the package's own,
    so that this is asked once. AttributeError where there is neither."""
    if where is not None:
        module, attr = where
        loaded = importlib.import_module(module)
        value = loaded if attr is None else getattr(loaded, attr)
    elif not name.startswith("_") and importlib.util.find_spec(f"{package}.{name}") is not None:
        value = importlib.import_module(f"{package}.{name}")  # a submodule (elsync.sim, elsync.sim.loop, …)
    else:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    setattr(sys.modules[package], name, value)
    return value
