"""elsync: output coordination control of Euler–Lagrange systems.

A follower synchronizes to a leader of which only the position is measured, through a kinematic
observer (a virtual system) or a dynamic, model-based error observer (Kyrkjebø).
"""

from elsync import schemes
from elsync._version import __version__
from elsync.analysis.metrics import coordination_metrics, run_metrics
from elsync.errors import ElsyncError, InputError, SimulationDiverged
from elsync.scenario import Scenario, load_scenario, packaged_scenarios
from elsync.sim import run, run_leader, save

__all__ = [
    "ElsyncError",
    "InputError",
    "Scenario",
    "SimulationDiverged",
    "__version__",
    "load_scenario",
    "schemes",
    "packaged_scenarios",
    "coordination_metrics",
    "run",
    "run_metrics",
    "run_leader",
    "save",
]
