"""Plants by name: the scenario's plant table (:class:`~elsync.plants.config.PlantConfig`) made
into a model, once per distinct table (and URDF file content) a process.

:class:`Platform` is what a closed loop needs of a plant, ship or arm: the plant in its native
coordinates and its Euler–Lagrange model in the coordination coordinates.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca

from elsync._caches import register
from elsync.plants.arm import OUTPUTS, PUMA560_FRICTION, Arm, SingularityDamping, from_urdf, planar2, puma560
from elsync.plants.base import ELPlant
from elsync.plants.config import PlantConfig
from elsync.plants.vessel import cybership2

SX = ca.SX
N_SHIP = 3


def make_plant(cfg: PlantConfig) -> ELPlant:
    """The plant of a scenario's plant table (built once per distinct table and URDF file)."""
    return _make_plant(plant_key(cfg))


def plant_key(cfg: PlantConfig) -> str:
    """The plant table as structure: its fields, and for a URDF arm the file's content digest
    (an edited file under the same path is another plant, not a stale compiled loop)."""
    key = cfg.model_dump_json()
    if cfg.model == "urdf":
        path = Path(cfg.urdf)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else "missing"
        key += f"#urdf={digest}"
    return key


@lru_cache(maxsize=32)
def _make_plant(key: str) -> ELPlant:
    cfg = PlantConfig.model_validate_json(key.split("#urdf=")[0])
    if not cfg.is_arm:
        return cybership2(inertia_scale=cfg.inertia_scale, damping=cfg.damping)
    published = dict(zip(("friction_viscous", "friction_static"), PUMA560_FRICTION, strict=True))
    friction = tuple(published[k] if getattr(cfg, k) == "published" else getattr(cfg, k)
                     for k in ("friction_viscous", "friction_static"))  # fmt: skip
    opts = {"payload": cfg.payload, "mass_scale": cfg.inertia_scale, "friction": friction,
            "friction_smoothing": cfg.friction_smoothing,
            "damping": SingularityDamping(cfg.singular_damping, cfg.singular_threshold)}  # fmt: skip
    if cfg.orientation_offset is not None:
        opts["orientation_offset"] = tuple(cfg.orientation_offset)
    if cfg.model == "planar2":
        return planar2(**opts)
    if cfg.model == "puma560":
        return puma560(**opts)
    return from_urdf(cfg.urdf, cfg.base, cfg.tip, outputs=tuple(cfg.outputs or OUTPUTS), **opts)


register(_make_plant.cache_clear)


@dataclass(frozen=True)
class Platform:
    """What a closed loop needs of a plant, ship or arm. ``plant`` is simulated in its native
    coordinates (a ship's position and body velocity, an arm's joints); ``model`` is the
    Euler–Lagrange model in the coordination coordinates, its methods evaluated at the native
    position (for a ship the same object; for an arm its operational space)."""

    plant: ELPlant
    model: ELPlant

    @classmethod
    def of(cls, cfg: PlantConfig) -> Platform:
        plant = make_plant(cfg)
        return cls(plant, plant.operational if isinstance(plant, Arm) else plant)

    @property
    def arm(self) -> bool:
        return isinstance(self.plant, Arm)

    def output(self, q: SX) -> SX:
        """Coordination coordinates from the native position (``x = f(q)`` for an arm)."""
        return self.plant.pose(q) if self.arm else q

    def output_velocity(self, q: SX, v: SX) -> SX:
        return self.model.velocity(q, v)

    def native_force(self, q: SX, tau: SX) -> SX:
        return self.model.native_force(q, tau)




def plant_dofs(cfg: PlantConfig) -> int:
    """Degrees of freedom of a plant model (a URDF arm's by loading it)."""
    if not cfg.is_arm:
        return N_SHIP
    if cfg.model == "urdf":
        return make_plant(cfg).n
    return {"planar2": 2, "puma560": 6}[cfg.model]
