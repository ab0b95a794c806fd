"""The two observer schemes of the paper, each with its coordination controller."""

from elsync.observers.baselines import FilteredDerivative, HighGainObserver
from elsync.observers.common import Gains, SchemeOutput
from elsync.observers.dynamic import DynamicObserver
from elsync.observers.kinematic import KinematicObserver

SCHEMES = {"kinematic": KinematicObserver, "dynamic": DynamicObserver,
           "highgain": HighGainObserver, "derivative": FilteredDerivative}  # fmt: skip
PAPER_SCHEMES = ("kinematic", "dynamic")

__all__ = [
    "PAPER_SCHEMES",
    "SCHEMES",
    "DynamicObserver",
    "FilteredDerivative",
    "Gains",
    "HighGainObserver",
    "KinematicObserver",
    "SchemeOutput",
]
