"""Closed loops: a scenario resolved into its structure (:func:`resolve`), assembled from its
parts (:func:`build_loop`; the parts in :mod:`elsync.sim.parts`), compiled and run.

Each name is imported on its first use: ``elsync.sim.cf`` (what a dataset's signals are called,
all a figure needs) loads none of CasADi, pydantic or the plants (0.25 s of a drawing process's
start, for ``elsync run``'s figures)."""

import sys
import types
from typing import TYPE_CHECKING

# name -> the module of elsync.sim it is defined in
_LAZY = {
    "FollowerParts": "assemble", "LoopParts": "assemble", "build_loop": "assemble", "coordination_spec": "assemble",
    "rk4": "integrate",
    "CompiledLoop": "loop", "LoopSpec": "loop", "Signal": "loop", "horizon_steps": "loop",
    "Controller": "parts.controller",
    "ControllerStructure": "resolve", "FollowerStructure": "resolve", "LoopStructure": "resolve", "resolve": "resolve",
    "coordination_loop": "run", "exogenous_samples": "run", "prepare": "run", "run": "run", "run_leader": "run",
    "save": "run",
}  # fmt: skip

if TYPE_CHECKING:  # (what a type checker and an editor see: the same names, imported at once)
    from elsync.sim.assemble import FollowerParts, LoopParts, build_loop, coordination_spec
    from elsync.sim.integrate import rk4
    from elsync.sim.loop import CompiledLoop, LoopSpec, Signal, horizon_steps
    from elsync.sim.parts.controller import Controller
    from elsync.sim.resolve import ControllerStructure, FollowerStructure, LoopStructure, resolve
    from elsync.sim.run import coordination_loop, exogenous_samples, prepare, run, run_leader, save


if not TYPE_CHECKING:  # (a type checker sees the names above, not a catch-all)

    def __getattr__(name: str):
        from elsync._lazy import attribute

        return attribute(__name__, name, (f"{__name__}.{_LAZY[name]}", name) if name in _LAZY else None)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


class _Package(types.ModuleType):
    """``elsync.sim.run`` and ``elsync.sim.resolve`` are the functions, as they were when this
    package imported its names at once: the import system binds a submodule to its package's
    attribute of the same name once anything imports it, and that binding is taken as the
    function the submodule defines (the module stays in ``sys.modules``)."""

    def __setattr__(self, name: str, value) -> None:
        if isinstance(value, types.ModuleType) and _LAZY.get(name) == name and value.__name__ == f"{__name__}.{name}":
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = [
    "CompiledLoop",
    "Controller",
    "ControllerStructure",
    "FollowerParts",
    "FollowerStructure",
    "LoopParts",
    "LoopSpec",
    "LoopStructure",
    "Signal",
    "build_loop",
    "coordination_loop",
    "coordination_spec",
    "exogenous_samples",
    "horizon_steps",
    "prepare",
    "resolve",
    "rk4",
    "run",
    "run_leader",
    "save",
]
