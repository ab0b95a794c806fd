"""The two observer schemes of the paper, each with its coordination controller."""

from elsync.observers.baselines import BackwardDifference, FilteredDerivative, HighGainObserver
from elsync.observers.common import Gains, SchemeOutput
from elsync.observers.dynamic import DynamicObserver
from elsync.observers.kinematic import KinematicObserver

SCHEMES = {"kinematic": KinematicObserver, "dynamic": DynamicObserver,
           "highgain": HighGainObserver, "derivative": FilteredDerivative,
           "difference": BackwardDifference}  # fmt: skip
PAPER_SCHEMES = ("kinematic", "dynamic")

__all__ = [
    "PAPER_SCHEMES",
    "SCHEMES",
    "BackwardDifference",
    "DynamicObserver",
    "FilteredDerivative",
    "Gains",
    "HighGainObserver",
    "KinematicObserver",
    "SchemeOutput",
]
