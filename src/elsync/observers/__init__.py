"""The two observer schemes of the paper, each with its coordination controller."""

from elsync.observers.common import Gains, SchemeOutput
from elsync.observers.dynamic import DynamicObserver
from elsync.observers.kinematic import KinematicObserver

SCHEMES = {"kinematic": KinematicObserver, "dynamic": DynamicObserver}

__all__ = ["SCHEMES", "DynamicObserver", "Gains", "KinematicObserver", "SchemeOutput"]
