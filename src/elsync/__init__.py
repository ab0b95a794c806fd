"""elsync: output coordination control of Euler–Lagrange systems.

A follower synchronizes to a leader of which only the position is measured, through a kinematic
observer (a virtual system) or a dynamic, model-based error observer (Kyrkjebø).

The public surface is what this module and the subpackages' ``__init__`` export:
:mod:`elsync.schemes` (the scheme contract and registry), :mod:`elsync.plants` (plants and the
plant registry), :mod:`elsync.scenario`, :mod:`elsync.sim` (loops); the rest are modules of the
implementation.
"""

from elsync import plants, schemes
from elsync._caches import clear_caches
from elsync._version import __version__
from elsync.analysis.metrics import coordination_metrics, follower_metrics, metrics, run_metrics
from elsync.errors import ElsyncError, InputError, SimulationDiverged
from elsync.scenario import Scenario, load_scenario, packaged_scenarios
from elsync.sim import run, run_leader, save
from elsync.sim.cf import per_dof

_LAZY = {"Follower": ("elsync.deploy", "Follower"), "codegen": ("elsync.deploy", "codegen"),
         "run_batch": ("elsync.batch", "run_batch"), "sweep": ("elsync.sweep", "sweep"),
         "check": ("elsync.analysis.conditions", "check"), "plot": ("elsync.plot", None)}  # fmt: skip


def __getattr__(name: str):
    """The deployable follower, batches, sweeps, the gain check and the figures (``elsync.plot``),
    imported on first use."""
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        loaded = importlib.import_module(module)
        return loaded if attr is None else getattr(loaded, attr)
    raise AttributeError(f"module 'elsync' has no attribute {name!r}")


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
