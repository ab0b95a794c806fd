"""The schemes' equations: the paper's two observer schemes, each with its coordination
controller, the baselines, and the paper's sufficient conditions. Registered by name in
:mod:`elsync.schemes`."""

from elsync.observers.baselines import BackwardDifference, FilteredDerivative, HighGainObserver
from elsync.observers.common import Gains, Scheme, SchemeOutput
from elsync.observers.dynamic import DynamicObserver
from elsync.observers.kinematic import KinematicObserver

__all__ = [
    "BackwardDifference",
    "DynamicObserver",
    "FilteredDerivative",
    "Gains",
    "HighGainObserver",
    "KinematicObserver",
    "Scheme",
    "SchemeOutput",
]
