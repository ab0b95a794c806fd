"""The plant table of a scenario (``leader.plant``, ``follower.plant``, ``control_model``)."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from elsync._fields import Finite, Model, NonNeg, Vec3, VecOrScalar

SHIP_MODELS = ("cybership2",)
ARM_MODELS = ("planar2", "puma560", "urdf")

_ARM_FIELDS = ("payload", "friction_viscous", "friction_static", "friction_smoothing", "urdf", "base", "tip",
               "outputs", "orientation_offset", "singular_damping", "singular_threshold",
               "compensate_static_friction")  # fmt: skip


class PlantConfig(Model):
    """A plant model.

    Ships (``cybership2``): ``inertia_scale`` multiplies the parameters of M and C, ``damping`` is
    ``full`` (linear + nonlinear) or ``linear``.

    Arms (``planar2``, ``puma560``, ``urdf``): ``inertia_scale`` multiplies every link's mass and
    inertia; ``payload`` is a point mass at the tool [kg]; friction ``Fv q̇ + Fs sgn(q̇)`` per joint
    (``friction_viscous``, ``friction_static``: a number for every joint, a list, or
    ``"published"`` for the Puma's own; ``friction_smoothing = w > 0`` uses ``tanh(q̇/w)``);
    ``urdf``, ``base``, ``tip``, ``outputs``, ``orientation_offset`` describe a URDF arm; the
    damped least-squares inverse starts below manipulability ``singular_threshold`` (0: off) with
    damping up to ``singular_damping``. ``compensate_static_friction`` (control model only): add
    the model's ``Fs sgn(q̇)`` to the command (Remark 2)."""

    model: Literal["cybership2", "planar2", "puma560", "urdf"] = "cybership2"
    inertia_scale: Annotated[Finite, Field(gt=0)] = 1.0
    damping: Literal["full", "linear"] = "full"
    payload: NonNeg = 0.0
    friction_viscous: VecOrScalar | Literal["published"] = 0.0
    friction_static: VecOrScalar | Literal["published"] = 0.0
    friction_smoothing: NonNeg = 0.0
    urdf: str | None = None
    base: str | None = None
    tip: str | None = None
    outputs: list[str] | None = None
    orientation_offset: Vec3 | None = None
    singular_damping: NonNeg = 0.05
    singular_threshold: NonNeg = 0.0
    compensate_static_friction: bool = False

    @property
    def is_arm(self) -> bool:
        return self.model in ARM_MODELS

    @model_validator(mode="after")
    def _fields_of_kind(self) -> PlantConfig:
        defaults = PlantConfig.model_construct()
        if self.is_arm:
            if self.damping != "full":
                raise ValueError(f"@damping: applies to ships; {self.model} has friction_viscous/friction_static")
        else:
            for key in _ARM_FIELDS:
                if getattr(self, key) != getattr(defaults, key):
                    raise ValueError(f"@{key}: applies to arms, not to the ship model {self.model}")
        if self.model == "urdf" and not self.urdf:
            raise ValueError("@urdf: model = 'urdf' needs urdf = PATH")
        if self.model != "urdf" and any(getattr(self, k) is not None for k in ("urdf", "base", "tip", "outputs")):
            raise ValueError(f"urdf, base, tip and outputs describe model = 'urdf', not {self.model}")
        for key in ("friction_viscous", "friction_static"):
            v = getattr(self, key)
            if v == "published" and self.model != "puma560":
                raise ValueError(f"@{key}: 'published' exists for puma560 only")
            if not isinstance(v, str) and min(np.atleast_1d(v)) < 0:
                raise ValueError(f"@{key}: must be ≥ 0")
        return self
