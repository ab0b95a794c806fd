"""elsync: output coordination control of Euler–Lagrange systems.

A follower synchronizes to a leader of which only the position is measured, through a kinematic
observer (a virtual system) or a dynamic, model-based error observer (Kyrkjebø).
"""

__version__ = "0.1.0"

from elsync.errors import ElsyncError, InputError, SimulationDiverged  # noqa: E402
from elsync.scenario import Scenario, load_scenario, packaged_scenarios  # noqa: E402
from elsync.sim import run, run_leader, save  # noqa: E402

__all__ = [
    "ElsyncError",
    "InputError",
    "Scenario",
    "SimulationDiverged",
    "__version__",
    "load_scenario",
    "packaged_scenarios",
    "run",
    "run_leader",
    "save",
]
