"""Euler–Lagrange plants: the base class, the property checker and the models."""

from elsync.plants.arm import Arm, OperationalSpace, SingularityDamping, from_urdf, planar2, puma560
from elsync.plants.base import ELPlant, Envelope, SignalInfo, christoffel_matrix
from elsync.plants.checks import PropertyReport, check_properties
from elsync.plants.registry import PlantConfig, Platform, make_plant, plant_dofs
from elsync.plants.vessel import Cybership2Params, Vessel, cybership2

__all__ = [
    "Arm",
    "OperationalSpace",
    "SingularityDamping",
    "from_urdf",
    "planar2",
    "puma560",
    "Cybership2Params",
    "ELPlant",
    "Envelope",
    "PlantConfig",
    "Platform",
    "PropertyReport",
    "SignalInfo",
    "Vessel",
    "check_properties",
    "christoffel_matrix",
    "cybership2",
    "make_plant",
    "plant_dofs",
]
