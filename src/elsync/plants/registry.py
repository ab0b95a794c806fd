"""Plants by name: the scenario's plant table (:class:`PlantConfig`: a packaged model, a URDF arm
or a plant of your own by import path) made into a model, once per distinct table (and URDF
file or plant module content) a process.

:class:`Platform` is what a closed loop needs of a plant, ship or arm: the plant in its native
coordinates and its Euler–Lagrange model in the coordination coordinates.
"""

from __future__ import annotations

import hashlib
import importlib
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

import casadi as ca
import numpy as np
from pydantic import Field, StrictBool, model_validator

from elsync._caches import register
from elsync._fields import Finite, Model, NonNeg, Vec3, VecOrScalar
from elsync._fingerprint import expression_digest, held, source_digest
from elsync.plants.arm import OUTPUTS, PUMA560_FRICTION, Arm, SingularityDamping, from_urdf, planar2, puma560
from elsync.plants.base import ELPlant
from elsync.plants.vessel import cybership2

SHIP_MODELS = ("cybership2",)
ARM_MODELS = ("planar2", "puma560", "urdf")
PACKAGED_MODELS = SHIP_MODELS + ARM_MODELS

_ARM_FIELDS = ("payload", "friction_viscous", "friction_static", "friction_smoothing", "urdf", "base", "tip",
               "outputs", "orientation_offset", "singular_damping", "singular_threshold",
               "compensate_static_friction", "orientation")  # fmt: skip


class PlantConfig(Model):
    """A plant model.

    Ships (``cybership2``): ``inertia_scale`` multiplies the parameters of M and C, ``damping`` is
    ``full`` (linear + nonlinear) or ``linear``.

    Arms (``planar2``, ``puma560``, ``urdf``): ``inertia_scale`` multiplies every link's mass and
    inertia; ``payload`` is a point mass at the tool [kg]; friction ``Fv q̇ + Fs sgn(q̇)`` per joint
    (``friction_viscous``, ``friction_static``: a number for every joint, a list, or
    ``"published"`` for the Puma's own; ``friction_smoothing = w > 0`` uses ``tanh(q̇/w)``);
    ``urdf``, ``base``, ``tip``, ``outputs``, ``orientation_offset`` describe a URDF arm;
    ``orientation`` is how a 6-DOF arm's pose holds its orientation: ``"rpy"`` (roll–pitch–yaw,
    singular at pitch ±90° and wrapping at ±π) or ``"quaternion"`` (Remark 3; the scenario's
    ``orientation`` sets it for every arm of the scenario); the
    damped least-squares inverse starts below manipulability ``singular_threshold`` (0: off) with
    damping up to ``singular_damping``. ``compensate_static_friction`` (control model only): add
    the model's ``Fs sgn(q̇)`` to the command (Remark 2).

    A plant of your own: ``model = "mypkg.ships:my_vessel"``, the import path of a callable that
    returns an :class:`~elsync.plants.ELPlant` (for example built with
    :meth:`~elsync.plants.ELPlant.from_lagrangian`) or an :class:`~elsync.plants.Arm`, called with
    ``options`` as keyword arguments. A plant table may be given as that string alone
    (``plant = "mypkg.ships:my_vessel"``). The module's source is part of the plant's identity:
    an edited plant is a new compiled loop."""

    model: str = "cybership2"
    options: dict[str, Any] = {}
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
    compensate_static_friction: StrictBool = False
    orientation: Literal["rpy", "quaternion"] = "rpy"

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        return {"model": data} if isinstance(data, str) else data

    @property
    def custom(self) -> bool:
        """A plant of the user's own, by import path."""
        return self.model not in PACKAGED_MODELS

    @property
    def is_arm(self) -> bool:
        if self.custom:
            return isinstance(_load_custom(self.model, self.options), Arm)
        return self.model in ARM_MODELS

    @model_validator(mode="after")
    def _fields_of_kind(self) -> PlantConfig:
        defaults = PlantConfig.model_construct()
        if self.custom:
            try:  # (they key the plant as JSON: a TOML date or time has no JSON form)
                json.dumps(self.options)
            except TypeError as exc:
                raise ValueError(f"@options: numbers, strings, booleans, lists and tables only ({exc})") from None
            _load_custom(self.model, self.options)  # refuses a bad import path, naming it
            for key in ("inertia_scale", "damping", *_ARM_FIELDS):
                if getattr(self, key) != getattr(defaults, key):
                    raise ValueError(f"@{key}: a plant of your own ({self.model}) takes its settings as options")
            return self
        if self.options:
            raise ValueError(f"@options: for a plant of your own (model = 'module:callable'), not {self.model}")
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


SX = ca.SX
N_SHIP = 3


@lru_cache(maxsize=32)
def _load_custom_cached(path: str, options: str) -> ELPlant:
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"@model: must be one of {', '.join(PACKAGED_MODELS)}, or the import path of a plant "
                         f"of your own as 'module:callable', got {path!r}")  # fmt: skip
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"@model: cannot import {module_name!r} for the plant {path!r} ({exc})") from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ValueError(f"@model: {module_name!r} has no callable {attr!r}")
    try:
        plant = fn(**json.loads(options))
    except Exception as exc:
        raise ValueError(f"@model: {path}({options}) failed: {type(exc).__name__}: {exc}") from None
    if not isinstance(plant, ELPlant):
        raise ValueError(f"@model: {path} must return an elsync.plants.ELPlant, got {type(plant).__name__}")
    return plant


def _load_custom(path: str, options: dict) -> ELPlant:
    return _load_custom_cached(path, json.dumps(options, sort_keys=True))


register(_load_custom_cached.cache_clear)


def _custom_digest(cfg: PlantConfig) -> str:
    """A plant of the user's own as structure: its module's source and the expressions of its
    model (M, C, D, g, J and the forward dynamics; an arm's pose and Jacobian too)."""
    plant = _load_custom(cfg.model, cfg.options)

    def compute() -> str:
        n = plant.n
        x, v, tau = SX.sym("x", n), SX.sym("v", n), SX.sym("tau", n)
        outs = [plant.M(x), plant.C(x, v), plant.D(x, v), plant.g(x), plant.J(x), *plant.forward(x, v, tau)]
        if isinstance(plant, Arm):
            outs += [plant.pose(x), plant.jacobian(x)]
        return source_digest(cfg.model.partition(":")[0]) + expression_digest([x, v, tau], outs)

    return held(plant, compute)


def make_plant(cfg: PlantConfig) -> ELPlant:
    """The plant of a scenario's plant table (built once per distinct table and URDF file)."""
    return _make_plant(plant_key(cfg))


def plant_from_key(key: str) -> ELPlant:
    """The plant of a :func:`plant_key` (built once per key)."""
    return _make_plant(key)


def plant_key(cfg: PlantConfig, role: str = "both") -> str:
    """The plant table as structure, in canonical form: its fields less those without effect
    given the others and the plant's ``role``, and for a URDF arm the file's content digest
    (an edited file under the same path is another plant, not a stale compiled loop).

    Without effect: the friction smoothing without static friction, the damped inverse's
    damping where it is off, an orientation offset without orientation outputs; for a plant
    that is only simulated (``role="simulated"``, a follower's plant) its damped inverse, which
    is never taken; for a control model only (``role="control"``) static friction and its
    smoothing unless it compensates them (Remark 2: they are not part of its ``D``). A leader's
    plant is both (``"both"``). The friction coefficients of a follower's plant and control
    model that are a packaged arm of :data:`SLOTTED_DOFS` joints or more are not structure but a
    parameter slot (:func:`friction_numbers`), and so is its ``inertia_scale`` (the key ends in
    :data:`SLOTS`): its cases with and without friction or a model error of its masses are one
    compiled loop. ``tests/sim/test_structure.py`` holds this to
    the assembled loops: the key changes exactly when the loop does."""
    data, slot = cfg.model_dump(mode="json"), slotted(cfg, role)
    if cfg.is_arm:
        unset = PlantConfig.model_construct()

        def drop(*keys: str) -> None:
            data.update({k: getattr(unset, k) for k in keys})

        static = cfg.friction_static
        if role == "control" and not cfg.compensate_static_friction:
            drop("friction_static", "friction_smoothing")
        elif static != "published" and not np.any(np.atleast_1d(static)):
            drop("friction_smoothing", "compensate_static_friction")
        if cfg.singular_threshold == 0 or role == "simulated":
            drop("singular_damping", "singular_threshold")
        if slot:  # (compensation: always built, by a slot of 0 when off)
            drop("friction_viscous", "friction_static", "compensate_static_friction", "inertia_scale")
        outputs = cfg.outputs or (("x", "z") if cfg.model == "planar2" else OUTPUTS)
        if not {"roll", "pitch", "yaw"} & set(outputs):
            data["orientation_offset"] = None
    if data.get("orientation") == "rpy":  # (the default: keys as before the option existed)
        del data["orientation"]
    key = json.dumps(data, sort_keys=True)
    if slot:
        key += SLOTS
    if cfg.custom:
        key += f"#source={_custom_digest(cfg)}"
    if cfg.model == "urdf":
        path = Path(cfg.urdf)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else "missing"
        key += f"#urdf={digest}"
    return key


def plant_config(key: str) -> PlantConfig:
    """The (canonical) plant table of a :func:`plant_key`."""
    return PlantConfig.model_validate_json(key.split("#")[0])


def _friction(cfg: PlantConfig) -> tuple:
    """``(Fv, Fs)`` as given (a number or one per joint), the Puma's own where ``"published"``."""
    published = dict(zip(("friction_viscous", "friction_static"), PUMA560_FRICTION, strict=True))
    return tuple(published[k] if getattr(cfg, k) == "published" else getattr(cfg, k)
                 for k in ("friction_viscous", "friction_static"))  # fmt: skip


SLOTS = "#slots=friction,inertia_scale"
# The arms whose loops hold some numbers that could be structure as parameters (their friction
# and the scale of their masses here; their clip and leader noise, elsync.sim.resolve.always_built),
# so that the cases that differ by them share one compile: where compiling costs far more than
# the terms add to a run.
# A Puma's loop is 5 s of gcc, the friction's terms 1-3 % of its step and the masses' scale 4-6 %
# of a run; a planar arm's compiles in about a second and they were 15 % of its step (a ship's: 0.4 s).
SLOTTED_DOFS = 6


def slotted(cfg: PlantConfig, role: str) -> bool:
    """Whether a plant table's friction and inertia scale are parameter slots in the ``role`` (:func:`plant_key`)."""
    return (role in ("simulated", "control") and cfg.is_arm and not cfg.custom
            and plant_dofs(cfg) >= SLOTTED_DOFS)  # fmt: skip


def friction_numbers(cfg: PlantConfig, n: int, role: str) -> np.ndarray:
    """``[Fv; Fs]`` of an arm's plant table (the Puma's own where ``"published"``), 2n numbers:
    the slot's values under :func:`plant_key` (a control model that does not compensate its
    static friction has ``Fs = 0``: Remark 2, it is not part of its ``D``)."""
    Fv, Fs = (np.broadcast_to(np.asarray(f, dtype=float), (n,)) for f in _friction(cfg))
    if role == "control" and not cfg.compensate_static_friction:
        Fs = np.zeros(n)
    return np.concatenate([Fv, Fs])


@lru_cache(maxsize=32)
def _make_plant(key: str) -> ELPlant:
    cfg = plant_config(key)
    if cfg.custom:
        return _load_custom(cfg.model, cfg.options)
    if not cfg.is_arm:
        return cybership2(inertia_scale=cfg.inertia_scale, damping=cfg.damping)
    opts = {"payload": cfg.payload, "mass_scale": cfg.inertia_scale, "friction": _friction(cfg),
            "friction_smoothing": cfg.friction_smoothing, "friction_symbols": SLOTS in key,
            "mass_symbols": SLOTS in key,
            "damping": SingularityDamping(cfg.singular_damping, cfg.singular_threshold)}  # fmt: skip
    if cfg.orientation_offset is not None:
        opts["orientation_offset"] = tuple(cfg.orientation_offset)
    if cfg.orientation != "rpy":
        opts["orientation"] = cfg.orientation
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
    def of_plant(cls, plant: ELPlant) -> Platform:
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
    if cfg.custom or cfg.model == "urdf":
        return make_plant(cfg).n
    if not cfg.is_arm:
        return N_SHIP
    return {"planar2": 2, "puma560": 6}[cfg.model]
