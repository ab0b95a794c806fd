"""Closed-loop assembly, compilation and runs."""

from elsync.sim.integrate import rk4
from elsync.sim.loop import CompiledLoop, LoopSpec, horizon_steps
from elsync.sim.run import coordination_loop, run, run_leader, save

__all__ = ["CompiledLoop", "LoopSpec", "coordination_loop", "horizon_steps", "rk4", "run", "run_leader", "save"]
