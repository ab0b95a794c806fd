"""Closed loops: a scenario resolved into its structure (:func:`resolve`), assembled from its
parts (:func:`build_loop`; the parts in :mod:`elsync.sim.parts`), compiled and run."""

from elsync.sim.assemble import FollowerParts, LoopParts, build_loop, coordination_spec
from elsync.sim.integrate import rk4
from elsync.sim.loop import CompiledLoop, LoopSpec, Signal, horizon_steps
from elsync.sim.parts.controller import Controller
from elsync.sim.resolve import ControllerStructure, FollowerStructure, LoopStructure, resolve
from elsync.sim.run import coordination_loop, exogenous_samples, prepare, run, run_leader, save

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
