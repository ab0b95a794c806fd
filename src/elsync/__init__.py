"""elsync: output coordination control of Euler–Lagrange systems.

A follower synchronizes to a leader of which only the position is measured, through a kinematic
observer (a virtual system) or a dynamic, model-based error observer (Kyrkjebø).

The public surface is what this module and the subpackages' ``__init__`` export:
:mod:`elsync.schemes` (the scheme contract and registry), :mod:`elsync.plants` (plants and the
plant registry), :mod:`elsync.scenario`, :mod:`elsync.sim` (loops); the rest are modules of the
implementation.
"""

from typing import TYPE_CHECKING

from elsync._version import __version__

# Everything is imported on first use (``import elsync`` alone loads none of numpy, CasADi,
# pydantic or xarray): name -> (module, attribute; None: the module itself)
_LAZY = {
    "plants": ("elsync.plants", None), "schemes": ("elsync.schemes", None), "plot": ("elsync.plot", None),
    "clear_caches": ("elsync._caches", "clear_caches"),
    "coordination_metrics": ("elsync.analysis.metrics", "coordination_metrics"),
    "follower_metrics": ("elsync.analysis.metrics", "follower_metrics"),
    "metrics": ("elsync.analysis.metrics", "metrics"), "run_metrics": ("elsync.analysis.metrics", "run_metrics"),
    "ElsyncError": ("elsync.errors", "ElsyncError"), "InputError": ("elsync.errors", "InputError"),
    "SimulationDiverged": ("elsync.errors", "SimulationDiverged"),
    "Scenario": ("elsync.scenario", "Scenario"), "load_scenario": ("elsync.scenario", "load_scenario"),
    "packaged_scenarios": ("elsync.scenario", "packaged_scenarios"),
    "run": ("elsync.sim", "run"), "run_leader": ("elsync.sim", "run_leader"), "save": ("elsync.sim", "save"),
    "per_dof": ("elsync.sim.cf", "per_dof"),
    "Follower": ("elsync.deploy", "Follower"), "codegen": ("elsync.deploy", "codegen"),
    "run_batch": ("elsync.batch", "run_batch"), "sweep": ("elsync.sweeps", "sweep"),
    "check": ("elsync.analysis.conditions", "check"),
}  # fmt: skip

if TYPE_CHECKING:  # (what a type checker and an editor see: the same names, imported at once)
    from elsync import plants, plot, schemes
    from elsync._caches import clear_caches
    from elsync.analysis.conditions import check
    from elsync.analysis.metrics import coordination_metrics, follower_metrics, metrics, run_metrics
    from elsync.batch import run_batch
    from elsync.deploy import Follower, codegen
    from elsync.errors import ElsyncError, InputError, SimulationDiverged
    from elsync.scenario import Scenario, load_scenario, packaged_scenarios
    from elsync.sim import run, run_leader, save
    from elsync.sim.cf import per_dof
    from elsync.sweeps import sweep


def __getattr__(name: str):
    """The public names, each imported on first use (and then kept as the module's own)."""
    from elsync._lazy import attribute

    return attribute(__name__, name, _LAZY.get(name))


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "ElsyncError",
    "Follower",
    "InputError",
    "Scenario",
    "SimulationDiverged",
    "__version__",
    "check",
    "clear_caches",
    "codegen",
    "coordination_metrics",
    "follower_metrics",
    "load_scenario",
    "metrics",
    "packaged_scenarios",
    "per_dof",
    "plants",
    "plot",
    "run",
    "run_batch",
    "run_leader",
    "run_metrics",
    "save",
    "schemes",
    "sweep",
]
