"""Scenarios: TOML files validated with pydantic.

A scenario says everything a run needs: horizon and step, the leader (plant, reference, its own
controller), the follower (plant, initial state, separation), the follower's *control model*
(the model its observers and controller believe in, which may differ from its plant),
disturbances, measurement noise, actuator limits, and the gains of each scheme. Every error
names the field and what was expected.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import ConfigDict, Field, PrivateAttr, StrictBool, ValidationError, create_model, model_validator

from elsync import schemes
from elsync._arrays import gain_matrix
from elsync._caches import register
from elsync._fields import N_DOF, Finite, GainValue, Model, NonNeg, Vec, Vec3, VecOrScalar
from elsync.errors import InputError
from elsync.plants.registry import ARM_MODELS, PlantConfig, make_plant, plant_dofs
from elsync.plants.vessel import Vessel

_T_END = 100.0  # (Scenario's default t_end, for a table that does not set it)


class ReferenceConfig(Model):
    """The leader's reference: ``sine`` is the ship path ``N = U t, E = a sin(ϖ t)`` with the
    heading along the tangent (Section 4); ``hold`` keeps the leader at ``position``; for arms,
    ``circle`` and ``eight`` are workspace paths about ``center`` (a full pose, one entry per
    operational coordinate) in the plane of its first two coordinates, of ``radius`` [m] at
    ``omega`` [rad/s]: circle ``c + r (cos ωt, sin ωt)``, figure eight ``c + r (sin ωt, ½ sin 2ωt)``;
    the other coordinates stay at the centre's. A 6-DOF arm's tool may turn as well: its
    orientation is ``R(t) = R_c Rz(spin t) Ry(tilt sin(tilt_omega t))`` (``R_c`` the centre's
    roll–pitch–yaw; ``Rz``, ``Ry`` about the tool's own axes): ``spin`` [rad/s] turns it about its
    axis, ``tilt`` [rad] pitches it to and fro. With ``orientation = "rpy"`` a path whose
    roll–pitch–yaw would pass ±π or pitch ±90° is refused (Remark 3)."""

    kind: Literal["sine", "hold", "circle", "eight"] = "sine"
    U: Annotated[Finite, Field(gt=0)] = 0.2
    varpi: Annotated[Finite, Field(gt=0)] = 0.1
    amplitude: Finite = 1.0
    position: Vec | None = None  # hold: default the origin
    center: Vec | None = None
    radius: Annotated[Finite, Field(gt=0)] = 0.1
    omega: Annotated[Finite, Field(gt=0)] = 1.0
    spin: Finite = 0.0
    tilt: Finite = 0.0
    tilt_omega: Annotated[Finite, Field(gt=0)] = 0.5

    @property
    def turns(self) -> bool:
        """Whether the tool's orientation moves (``spin`` or ``tilt``)."""
        return self.spin != 0 or self.tilt != 0


class TrackingGains(Model):
    Kp: GainValue = 1.0
    Kd: GainValue = 2.0


class LeaderConfig(Model):
    plant: PlantConfig = PlantConfig()
    reference: ReferenceConfig = ReferenceConfig()
    controller: TrackingGains = TrackingGains()
    # native coordinates (a ship's position and body velocity, an arm's joint angles and rates);
    # default: on the reference at t = 0 (for an arm, by inverse kinematics from q_guess)
    x0: Vec | None = None
    v0: Vec | None = None
    q_guess: Vec | None = None  # arms: where the inverse kinematics starts (default: the follower's x0)


class FollowerConfig(Model):
    plant: PlantConfig = PlantConfig()
    x0: Vec  # native: ship position, or arm joint angles
    v0: Vec | None = None  # native velocity; default zero
    separation: Finite = 0.0  # constant lateral offset from the leader, in the leader's frame [m]
    # False: the controller is part of the continuous closed loop (the paper's setting). True: a
    # sampled-data controller at the step rate (measurements and τ held over each step), the
    # discretization elsync.deploy.Follower runs.
    sampled: StrictBool = False


class FollowerEntry(FollowerConfig):
    """One of several followers (``[[followers]]``): its own table (plant, ``x0``, ``v0``,
    separation, sampled) over the scenario's ``[follower]`` defaults, and optionally its own
    control model (default: the scenario's ``control_model``, else its plant), scheme (default
    ``kinematic``; a scheme given to the run, ``--scheme``, replaces every follower's) and gains
    for its scheme (default and for another scheme: the scenario's ``[schemes.<scheme>.gains]``)."""

    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]
    scheme: str | None = None
    control_model: PlantConfig | None = None
    gains: dict[str, Any] | None = None


@dataclass(frozen=True)
class FollowerView:
    """A follower as a run sees it: its name and index (its random streams), its table, its
    control model, the scheme it runs and that scheme's gains (matrices)."""

    name: str
    index: int
    table: FollowerConfig
    control: PlantConfig
    scheme: str
    gains: dict[str, np.ndarray]


class CurrentConfig(Model):
    """Earth-frame current ``V_c(t) = bias + amplitude sin(frequency t)`` (eq. 62)."""

    enabled: StrictBool = False
    bias: Vec3 = [0.0, -0.2, 0.0]
    amplitude: Vec3 = [-0.1, -0.1, -0.1]
    frequency: NonNeg = 0.1


class ForceConfig(Model):
    """Earth-frame force ``w(t) = bias + amplitude sin(frequency t) + w_b``, ``w_b`` white
    Gaussian sampled per step with standard deviation ``std`` (eq. 63); on an arm, a wrench at
    the tool: force along x, y, z and moment about the base's axes for roll, pitch, yaw
    (``τq += Jgᵀ w``, the geometric Jacobian)."""

    enabled: StrictBool = False
    bias: Vec = [0.0, 0.1, 0.0]
    amplitude: VecOrScalar = 0.05
    frequency: NonNeg = 0.1
    std: Annotated[Finite, Field(ge=0)] = 0.05


class DisturbanceConfig(Model):
    current: CurrentConfig = CurrentConfig()
    force: ForceConfig = ForceConfig()


class NoiseConfig(Model):
    """Position measurements ``y = x + amplitude sin(frequency t) + v_y``, ``v_y`` Gaussian with
    standard deviation ``std``, sampled per step (eq. 64), on the leader and/or follower."""

    enabled: StrictBool = False
    amplitude: VecOrScalar = 0.01
    frequency: NonNeg = 1.0
    std: Annotated[Finite, Field(ge=0)] = 0.02
    leader: StrictBool = True
    follower: StrictBool = True
    # wild points (outliers): each component of each sample is, with this probability, off by
    # ± wild_magnitude (drawn per step, like the noise)
    wild_probability: Annotated[Finite, Field(ge=0, lt=1)] = 0.0
    wild_magnitude: Annotated[Finite, Field(ge=0)] = 0.5


SHIP_LIMITS = (2.0, 1.5, 1.5)  # Section 4.5: surge N, sway N, yaw N m


class SaturationConfig(Model):
    """Symmetric limits on the follower's actuator force ``τ`` (a ship's body-frame surge N, sway
    N, yaw N m; an arm's joint torques N m). Default: the paper's 2, 1.5, 1.5 for a ship, the
    joints' effort limits of its URDF for an arm."""

    enabled: StrictBool = False
    limits: Annotated[list[Annotated[Finite, Field(gt=0)]], Field(min_length=1)] | None = None


class WaveFilterConfig(Model):
    """The band-limiting filter Section 4.4 suggests: a second-order low-pass (natural frequency
    ``omega`` rad/s, damping ``zeta``) on both measured positions, inside the follower's controller."""

    enabled: StrictBool = False
    omega: Annotated[Finite, Field(gt=0)] = 5.0
    zeta: Annotated[Finite, Field(gt=0)] = 0.7


class SchemesConfig(Model):
    """The ``[schemes.NAME.gains]`` tables, one per registered scheme the scenario gives gains for
    (:mod:`elsync.schemes`); each table's fields are generated from the scheme's declared gains.
    The paper's two schemes are required."""

    model_config = ConfigDict(extra="allow", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _tables(cls, data: Any) -> Any:
        if isinstance(data, SchemesConfig):
            return data
        if not isinstance(data, dict):
            raise ValueError(f"must be a table of schemes, got {type(data).__name__}")
        for name in schemes.PAPER_SCHEMES:
            if data.get(name) is None:
                raise ValueError(f"@{name}: required")
        known = schemes.names()
        out = {}
        for name, table in data.items():
            if name not in known:
                raise ValueError(f"@{name}: not a registered scheme (known: {', '.join(known)})")
            if table is None:
                continue
            if not isinstance(table, dict | Model):
                raise ValueError(f"@{name}: must be a table [schemes.{name}.gains], got {table!r}")
            try:
                out[name] = scheme_table(schemes.get(name)).model_validate(table)
            except ValidationError as exc:
                loc, msg = _error_parts(exc)
                raise ValueError(f"@{'.'.join(p for p in (name, loc) if p)}: {msg}") from None
        return out

    def tables(self) -> dict[str, Model]:
        """Scheme name → its table (``table.gains``), in the scenario's order."""
        return dict(self.__pydantic_extra__ or {})


def scheme_table(scheme: schemes.Scheme) -> type[Model]:
    """The pydantic model of a scheme's ``[schemes.NAME]`` table, from its declared gains (built
    once per scheme object)."""
    cached = _TABLES.get(scheme.name)
    if cached is None or cached[0] is not scheme:
        fields: dict[str, Any] = {k: (GainValue, ...) for k in scheme.matrix_gains}
        for k in scheme.scalar_gains:
            default = scheme.scalar_defaults.get(k, ...)
            fields[k] = (Annotated[Finite, Field(gt=0)], default)
        gains = create_model(f"{scheme.name}_gains", __base__=_Gains, __doc__=type(scheme).__doc__, **fields)
        cached = _TABLES[scheme.name] = (scheme, create_model(f"{scheme.name}_table", __base__=_Table,
                                                               gains=(gains, ...)))  # fmt: skip
        gains._scheme = cached[1]._scheme = scheme.name
    return cached[1]


class _Table(Model):
    """A ``[schemes.NAME]`` table; its class is built at run time (:func:`scheme_table`), so
    pickle, which finds a class by its module and name, is given the scheme's name and the
    numbers instead (a Scenario could not go to another process, nor a Dask worker)."""

    _scheme: ClassVar[str] = ""

    def __reduce__(self):
        return _table_of, (self._scheme, self.model_dump())


class _Gains(_Table):
    def __reduce__(self):
        return _gains_of, (self._scheme, self.model_dump())


def _table_of(name: str, data: dict) -> Model:
    return scheme_table(schemes.get(name)).model_validate(data)


def _gains_of(name: str, data: dict) -> Model:
    return _table_of(name, {"gains": data}).gains


_TABLES: dict[str, tuple[schemes.Scheme, type[Model]]] = {}  # name → (the scheme object, its table)


def _with_orientation(data: Any) -> Any:
    """A scenario's table with its ``orientation`` set in every arm plant table that sets none
    (a table given as a model name alone becomes ``{model = ...}``)."""
    if not isinstance(data, dict) or data.get("orientation") not in ("rpy", "quaternion"):
        return data  # (a bad value: the field's own validation names it)
    kind = data["orientation"]

    def table(t: Any) -> Any:
        t = {"model": t} if isinstance(t, str) else t
        if isinstance(t, dict) and t.get("model") in ARM_MODELS and "orientation" not in t:
            return {**t, "orientation": kind}
        return t

    out = dict(data)
    for role in ("leader", "follower"):
        if isinstance(out.get(role), dict) and "plant" in out[role]:
            out[role] = {**out[role], "plant": table(out[role]["plant"])}
    if out.get("control_model") is not None:
        out["control_model"] = table(out["control_model"])
    if isinstance(out.get("followers"), list):
        out["followers"] = [{**e, **{k: table(e[k]) for k in ("plant", "control_model") if e.get(k) is not None}}
                            if isinstance(e, dict) else e for e in out["followers"]]  # fmt: skip
    return out


def rpy_singularity(r: ReferenceConfig, t_end: float, samples: int = 20001) -> str | None:
    """Where the turning tool's roll–pitch–yaw along the path leaves the region it represents
    smoothly (|pitch| within 1° of 90°, or roll or yaw through ±π), as a sentence; None if
    nowhere in [0, t_end]."""
    from elsync.plants.rotations import rpy_matrices

    t = np.linspace(0.0, t_end, samples)
    Rc = rpy_matrices(np.asarray(r.center[3:6], dtype=float))
    spin, tilt = r.spin * t, r.tilt * np.sin(r.tilt_omega * t)
    R = Rc @ rpy_matrices(np.stack([0 * t, 0 * t, spin], axis=-1)) @ rpy_matrices(np.stack([0 * t, tilt, 0 * t], -1))
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1, 1))
    roll, yaw = np.arctan2(R[:, 2, 1], R[:, 2, 2]), np.arctan2(R[:, 1, 0], R[:, 0, 0])
    near = np.abs(pitch) > np.radians(89.0)
    events = []
    if near.any():
        events.append((t[np.argmax(near)], "pitch comes within 1° of ±90°, where roll and yaw are not defined,"))
    for name, angle in (("roll", roll), ("yaw", yaw)):
        jump = np.abs(np.diff(angle)) > np.pi
        if jump.any():
            events.append((t[np.argmax(jump) + 1], f"{name} passes ±π, where the angle jumps by 2π,"))
    if not events:
        return None
    at, what = min(events)
    return f"the tool's {what} at t = {at:.2f} s"


class Scenario(Model):
    def __init__(self, **data: Any) -> None:
        # (built directly, elsync.Scenario(...): the sentence load_scenario gives, not pydantic's report)
        schemes.names()  # (ELSYNC_PLUGINS' schemes first, as validate() loads them)
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise InputError(_scenario_error(exc, data)) from None

    # pydantic's mark of an __init__ that only validates: model_validate (load_scenario's path)
    # then validates without calling it, each error with its field (not one wrapped in another)
    __init__.__pydantic_base_init__ = True  # type: ignore[attr-defined]

    name: str = "unnamed"
    description: str = ""
    t_end: Annotated[Finite, Field(gt=0)] = _T_END
    dt: Annotated[Finite, Field(gt=0)] = 0.01
    # [start, end] of the window the steady metrics are taken over; default [20, t_end] ([t_end/2,
    # t_end] for runs of 20 s or less); a t_end changed without it moves it (_window_follows_t_end)
    steady_window: Annotated[list[Finite], Field(min_length=2, max_length=2)] | None = None
    leader: LeaderConfig = LeaderConfig()
    follower: FollowerConfig
    followers: Annotated[list[FollowerEntry], Field(min_length=1)] | None = None  # [follower]: their defaults
    control_model: PlantConfig | None = None  # default: the follower's own plant
    disturbances: DisturbanceConfig = DisturbanceConfig()
    noise: NoiseConfig = NoiseConfig()
    saturation: SaturationConfig = SaturationConfig()
    wave_filter: WaveFilterConfig = WaveFilterConfig()
    schemes: SchemesConfig
    # every arm's orientation representation (PlantConfig.orientation), where its table sets none
    orientation: Literal["rpy", "quaternion"] | None = None
    _gains: dict = PrivateAttr(default_factory=dict)
    _memo: dict = PrivateAttr(default_factory=dict)  # values derived from this immutable scenario

    def memo(self, key: tuple, compute):
        """``compute()`` once per scenario object and ``key`` (the object is immutable)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    @model_validator(mode="before")
    @classmethod
    def _entries(cls, data: Any) -> Any:
        """``[[followers]]`` over the ``[follower]`` defaults; ``follower`` becomes the first;
        ``orientation`` into every arm's plant table that sets none."""
        data = _with_orientation(data)
        if not isinstance(data, dict) or not data.get("followers"):
            return data
        entries = data["followers"]
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise ValueError("@followers: must be an array of tables ([[followers]])")
        base = data.get("follower") or {}
        if not isinstance(base, dict):
            return data
        merged = [_over_defaults(base, e) for e in entries]
        first = {k: v for k, v in merged[0].items() if k in FollowerConfig.model_fields}
        return {**data, "followers": merged, "follower": first}

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        steps = round(self.t_end / self.dt)
        if abs(steps * self.dt - self.t_end) > 1e-9 * max(1.0, self.t_end):
            raise ValueError(f"t_end = {self.t_end} s is not a whole number of steps of dt = {self.dt} s")
        lo, hi = self.window
        if not 0 <= lo < hi <= self.t_end:
            raise ValueError(f"@steady_window: must satisfy 0 ≤ start < end ≤ t_end, got {[lo, hi]}")
        if math.floor(hi / self.dt + 1e-9) < math.ceil(lo / self.dt - 1e-9):
            raise ValueError(f"@steady_window: {[lo, hi]} holds no sample of dt = {self.dt} s")
        self._check_models()
        n = self.n
        for scheme, cfg in self.schemes.tables().items():
            for key in schemes.get(scheme).matrix_gains:
                gain_matrix(getattr(cfg.gains, key), n, f"schemes.{scheme}.gains.{key}")
        for key in ("Kp", "Kd"):
            gain_matrix(getattr(self.leader.controller, key), n, f"leader.controller.{key}")
        r, d = self.leader.reference, self.disturbances
        lengths = {"follower.x0": self.follower.x0, "follower.v0": self.follower.v0, "leader.x0": self.leader.x0,
                   "leader.v0": self.leader.v0, "leader.q_guess": self.leader.q_guess,
                   "leader.reference.position": r.position, "leader.reference.center": r.center,
                   "noise.amplitude": self.noise.amplitude}  # fmt: skip
        if d.force.enabled:
            lengths |= {"disturbances.force.bias": d.force.bias, "disturbances.force.amplitude": d.force.amplitude}
        for table, cfg in (("leader.plant", self.leader.plant), ("follower.plant", self.follower.plant),
                           ("control_model", self.control)):  # fmt: skip
            lengths |= {f"{table}.{k}": getattr(cfg, k) for k in ("friction_viscous", "friction_static")}
        if self.saturation.enabled and self.saturation.limits is not None:
            lengths["saturation.limits"] = self.saturation.limits
        if self.followers:  # [follower] is the first of them
            del lengths["follower.x0"], lengths["follower.v0"]
        for i, e in enumerate(self.followers or ()):
            lengths |= {f"followers.{i}.x0": e.x0, f"followers.{i}.v0": e.v0}
            for table, cfg in ((f"followers.{i}.plant", e.plant),
                               (f"followers.{i}.control_model", self._control_of(e))):  # fmt: skip
                lengths |= {f"{table}.{k}": getattr(cfg, k) for k in ("friction_viscous", "friction_static")}
        for key, value in lengths.items():
            if isinstance(value, list) and len(value) != n:
                raise ValueError(f"@{key}: must have {n} entries (one per DOF of {self.leader.plant.model}), "
                                 f"got {len(value)}")  # fmt: skip
        return self

    def _check_models(self) -> None:
        plants = {"leader.plant": self.leader.plant, "follower.plant": self.follower.plant,
                  "control_model": self.control}  # fmt: skip
        arm = self.leader.plant.is_arm
        simulated = [("leader.plant", self.leader.plant)]
        simulated += [(f"{k}.plant", t.plant) for k, t in self._follower_tables()]
        for key, cfg in simulated:
            if cfg.compensate_static_friction:
                raise ValueError(f"@{key}.compensate_static_friction: belongs to control_model (what the "
                                 "controller compensates), not to a plant")  # fmt: skip
        r = self.leader.reference
        if arm:
            if r.kind in ("circle", "eight") and r.center is None:
                raise ValueError(f"@leader.reference.center: required for a {r.kind} path")
            if r.kind == "hold" and r.position is None:  # (the default, the origin, is the arm's base: singular)
                raise ValueError("@leader.reference.position: required for an arm's 'hold' (the tool's place in "
                                 "the arm's base frame)")  # fmt: skip
            if r.kind == "sine":
                raise ValueError("@leader.reference.kind: an arm's path is 'circle', 'eight' or 'hold'")
            if self.disturbances.current.enabled:
                raise ValueError("@disturbances.current: applies to ships")
            if self.follower.separation != 0:
                raise ValueError("@follower.separation: applies to ships (an arm coordinates in its own base frame)")
            if self.noise.enabled and self.noise.follower:
                raise ValueError("@noise.follower: an arm's own pose comes from its joint encoders; "
                                 "set noise.follower = false")  # fmt: skip
            self._check_orientation()
        elif r.kind in ("circle", "eight") and not self.leader.plant.custom:
            raise ValueError(f"@leader.reference.kind: {r.kind!r} is an arm's path; ships take 'sine' or 'hold'")
        if not arm and (r.turns or self.orientation is not None):
            raise ValueError("@" + ("orientation" if self.orientation is not None else "leader.reference.spin")
                             + ": applies to a 6-DOF arm's tool, not to a ship or a plant of your own")  # fmt: skip
        self._check_custom(plants)
        if self.followers:
            self._check_entries(arm)
            for i, e in enumerate(self.followers):
                plants |= {f"followers.{i}.plant": e.plant, f"followers.{i}.control_model": self._control_of(e)}
        for key, cfg in plants.items():
            if cfg.is_arm != arm:
                raise ValueError(f"@{key}.model: {cfg.model} and leader.plant {self.leader.plant.model} must both "
                                 "be ships or both arms")  # fmt: skip
        dims = {}
        for key, cfg in plants.items():
            try:
                dims[key] = plant_dofs(cfg)
            except InputError as exc:  # building the plant failed: name the table it came from
                raise ValueError(f"@{key}: {exc}") from None
        if len(set(dims.values())) != 1:  # (the odd one out named: most plants have the count meant)
            usual = max(set(dims.values()), key=list(dims.values()).count)
            odd = next(k for k, n in dims.items() if n != usual)
            raise ValueError(f"@{odd}: the plants must have the same number of DOFs; {odd} has {dims[odd]}, the "
                             f"others {usual} ({', '.join(f'{k} {n}' for k, n in dims.items())})")  # fmt: skip

    def _check_orientation(self) -> None:
        """One orientation representation for every arm (the measured pose is the leader's), and
        a turning tool only where it can be represented along the path."""
        tables = {"leader.plant": self.leader.plant, "control_model": self.control}
        tables |= {f"{k}.plant": t.plant for k, t in self._follower_tables()}
        tables |= {f"followers.{i}.control_model": self._control_of(e) for i, e in enumerate(self.followers or ())}
        kinds = {k: cfg.orientation for k, cfg in tables.items()}
        lead = kinds["leader.plant"]
        for key, kind in kinds.items():
            if kind != lead:
                raise ValueError(f"@{key}.orientation: {kind!r}, and leader.plant's is {lead!r}: the follower measures "
                                 "the leader's pose, so every arm holds its orientation the same way (set the "
                                 "scenario's orientation)")  # fmt: skip
        r, quaternion = self.leader.reference, lead == "quaternion"
        if quaternion and plant_dofs(self.leader.plant) != 6:
            raise ValueError(f"@leader.plant.orientation: 'quaternion' needs all six outputs of a 6-DOF arm (x, y, z, "
                             f"roll, pitch, yaw); {self.leader.plant.model} has {plant_dofs(self.leader.plant)}")
        for what, on in (("noise", self.noise.enabled), ("wave_filter", self.wave_filter.enabled)):
            if quaternion and on:
                raise ValueError(f"@{what}: not with orientation = 'quaternion' (noise on, or a filter of, a "
                                 "quaternion pose is not defined in elsync yet); use orientation = 'rpy'")  # fmt: skip
        if not r.turns:
            return
        if plant_dofs(self.leader.plant) != 6:
            raise ValueError("@leader.reference.spin: a turning tool needs a 6-DOF arm (x, y, z, roll, pitch, yaw)")
        if r.kind == "hold" or r.center is None:
            raise ValueError("@leader.reference.spin: a turning tool turns about a circle's or an eight's centre")
        if not quaternion and (where := rpy_singularity(r, self.t_end)):
            raise ValueError(f"@leader.reference: with orientation = 'rpy' {where} (Remark 3: roll–pitch–yaw is a "
                             "minimal representation, not a singularity-free one); set orientation = 'quaternion'")

    def _follower_tables(self) -> list[tuple[str, FollowerConfig]]:
        """Every follower's table with its field name (``follower`` or ``followers.i``)."""
        if not self.followers:
            return [("follower", self.follower)]
        return [(f"followers.{i}", e) for i, e in enumerate(self.followers)]

    def _check_custom(self, plants: dict[str, PlantConfig]) -> None:
        """What a plant of the user's own (not a ship, not an arm) can be given."""
        if self.is_arm or not any(cfg.custom for cfg in plants.values()):
            return
        n, r = self.n, self.leader.reference
        if r.kind == "sine" and n != N_DOF:
            raise ValueError(f"@leader.reference.kind: 'sine' is the ship path (north, east, heading); a plant of "
                             f"{n} DOFs takes 'circle', 'eight' or 'hold'")  # fmt: skip
        for key, table in self._follower_tables():
            if table.separation != 0 and n != N_DOF:
                raise ValueError(f"@{key}.separation: a lateral station needs a heading (the third DOF of a ship)")
        if self.disturbances.current.enabled and not all(isinstance(make_plant(c), Vessel) for c in plants.values()):
            raise ValueError("@disturbances.current: applies to ships (elsync.plants.Vessel)")
        custom = [cfg for cfg in plants.values() if cfg.custom]
        if self.saturation.enabled and self.saturation.limits is None and any(
                getattr(make_plant(cfg), "effort_limits", None) is None for cfg in custom):
            raise ValueError(f"@saturation.limits: required for a plant of your own without effort_limits "
                             f"({n} actuators)")  # fmt: skip

    def _check_entries(self, arm: bool) -> None:
        names = [e.name for e in self.followers]
        if len(set(names)) != len(names):
            raise ValueError(f"@followers: every follower needs its own name, got {names}")
        if len({e.sampled for e in self.followers}) > 1:
            raise ValueError("@followers: either every follower's controller is sampled or none is")
        for i, e in enumerate(self.followers):
            if e.scheme is not None and e.scheme not in schemes.names():
                raise ValueError(f"@followers.{i}.scheme: must be one of {', '.join(schemes.names())}, "
                                 f"got {e.scheme!r}")  # fmt: skip
            if e.gains is not None:
                if e.scheme is None:
                    raise ValueError(f"@followers.{i}.gains: name the scheme they are for (followers.{i}.scheme)")
                try:
                    table = scheme_table(schemes.get(e.scheme)).model_validate({"gains": e.gains})
                except ValidationError as exc:
                    loc, msg = _error_parts(exc)
                    raise ValueError(f"@followers.{i}.{loc}: {msg}") from None
                for key in schemes.get(e.scheme).matrix_gains:
                    gain_matrix(getattr(table.gains, key), self.n, f"followers.{i}.gains.{key}")
            if arm and e.separation != 0:
                raise ValueError(f"@followers.{i}.separation: applies to ships")

    @property
    def n(self) -> int:
        """Degrees of freedom of the coordination (3 for a ship, an arm's joint count)."""
        return plant_dofs(self.leader.plant)

    @property
    def is_arm(self) -> bool:
        return self.leader.plant.is_arm

    @property
    def saturation_limits(self) -> tuple[float, ...]:
        """The (first) follower's actuator limits (:meth:`limits_of`)."""
        return self.limits_of(self.follower.plant)

    def limits_of(self, plant: PlantConfig) -> tuple[float, ...]:
        """A follower's actuator limits: as given, else the ship's (Section 4.5) or the arm's
        joint effort limits from its URDF (a plant of your own: its ``effort_limits``)."""
        if self.saturation.limits is not None:
            return tuple(self.saturation.limits)
        if plant.custom or self.is_arm:
            limits = getattr(make_plant(plant), "effort_limits", None)
            if limits is None:
                raise InputError(f"saturation.limits: required for the plant {plant.model} (it has no effort_limits)")
            return tuple(limits)
        return SHIP_LIMITS

    @property
    def window(self) -> tuple[float, float]:
        """The steady window: as given, else ``[20, t_end]`` (``[t_end/2, t_end]`` for runs of
        20 s or less)."""
        if self.steady_window is None:
            return (20.0 if self.t_end > 20.0 else 0.5 * self.t_end, self.t_end)
        return (self.steady_window[0], self.steady_window[1])

    @property
    def control(self) -> PlantConfig:
        return self.control_model or self.follower.plant

    def _control_of(self, entry: FollowerEntry) -> PlantConfig:
        return entry.control_model or self.control_model or entry.plant

    def follower_views(self, scheme: str | None = None) -> list[FollowerView]:
        """Every follower of a run with ``scheme`` (None: each its own, else ``kinematic``;
        a scheme given sets every follower's): one for a scenario without ``[[followers]]``."""
        if not self.followers:
            name = scheme or "kinematic"
            return [FollowerView("follower", 0, self.follower, self.control, name, self.gains(name))]
        views = []
        for i, e in enumerate(self.followers):
            name = scheme or e.scheme or "kinematic"
            own = e.gains is not None and name == e.scheme
            gains = self._matrix_gains(name, e.gains, f"followers.{i}.gains") if own else self.gains(name)
            table = FollowerConfig(**{k: getattr(e, k) for k in FollowerConfig.model_fields})
            views.append(FollowerView(e.name, i, table, self._control_of(e), name, gains))
        return views

    def _matrix_gains(self, scheme: str, values: dict | Model, field: str) -> dict[str, np.ndarray]:
        """A gains table (validated against the scheme's, where given as a dict) as arrays: matrix
        gains n×n, scalar ones 0-d."""
        matrix = schemes.get(scheme).matrix_gains
        g = values if isinstance(values, Model) else scheme_table(schemes.get(scheme)).model_validate(
            {"gains": values}).gains  # fmt: skip
        out = {k: gain_matrix(getattr(g, k), self.n, f"{field}.{k}") for k in matrix}
        out.update({k: np.array(float(v)) for k, v in g.model_dump().items() if k not in matrix})
        return out

    def gains(self, scheme: str) -> dict[str, np.ndarray]:
        """The scheme's gains: matrix gains as n×n matrices, scalar ones as 0-d arrays (copies;
        built once per scenario object)."""
        if scheme not in self._gains:
            schemes.get(scheme)  # an unknown scheme is refused by name
            cfg = self.schemes.tables().get(scheme)
            if cfg is None:
                raise InputError(f"scenario {self.name} has no [schemes.{scheme}.gains] table")
            self._gains[scheme] = self._matrix_gains(scheme, cfg.gains, f"schemes.{scheme}.gains")
        return {k: v.copy() for k, v in self._gains[scheme].items()}

    def data(self) -> dict:
        """The scenario as the table it validates from (what ``to_toml`` writes): with several
        followers, each entry complete and no ``[follower]`` defaults (they are in the entries)."""
        data = self.model_dump(exclude_none=True)
        if self.followers:
            del data["follower"]
        return data

    def to_toml(self) -> str:
        return _dump_toml(self.data())


# ---- loading --------------------------------------------------------------------------------
PACKAGES = ("paper", "robot")


def packaged_scenarios() -> dict[str, str]:
    """Name → one-line description of every packaged scenario."""
    out = {}
    for package in PACKAGES:
        entries = resources.files("elsync.scenario").joinpath(package).iterdir()
        for entry in sorted(entries, key=lambda e: ("nominal" not in e.name, e.name)):
            if entry.name.endswith(".toml"):
                data = tomllib.loads(entry.read_text())
                out[f"{package}/{entry.name[:-5]}"] = data.get("description", "")
    return out


def _over_defaults(base: dict, entry: dict) -> dict:
    """A ``[[followers]]`` entry over the ``[follower]`` defaults: a plant or control model of
    another model replaces the default's table whole (its fields belong to the other model)."""
    out = _merge(base, entry)
    for key in ("plant", "control_model"):
        mine, theirs = entry.get(key), base.get(key)
        if mine is not None and theirs is not None and _model_of(mine) != _model_of(theirs):
            out[key] = mine
    return out


def _model_of(table: Any) -> Any:
    """The ``model`` of a plant table (or of its string shorthand)."""
    return table if isinstance(table, str) else table.get("model", "cybership2") if isinstance(table, dict) else None


def _window_follows_t_end(data: dict, old_end: Any) -> None:
    """The steady window of a scenario whose ``t_end`` is changed without its window
    (``--set t_end=40`` on robot/planar-nominal, or a file extending it with a t_end of its own), in
    place: a window ending at the old t_end ends at the new one, one ending past the new t_end
    ends there, and one left with less than half its length (a few seconds of a window meant to
    hold a period of the leader's path) gives way to the default rule for that length. What is
    not a number is left for validation to name."""
    window, new_end = data.get("steady_window"), data.get("t_end", _T_END)

    def real(v: Any) -> bool:
        try:
            return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        except OverflowError:  # (an integer beyond any float: validation names its field)
            return False

    if not (isinstance(window, list) and len(window) == 2 and all(map(real, [*window, old_end, new_end]))):
        return
    lo, hi = window
    end = new_end if hi == old_end or hi > new_end else hi
    if end - lo >= 0.5 * (hi - lo):
        data["steady_window"] = [lo, end]
    else:
        del data["steady_window"]


def _merge(base: dict, top: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in top.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _packaged(source: Any) -> bool:
    """Whether ``source`` names a packaged scenario (``paper/nominal``), not a file."""
    return isinstance(source, str) and source.split("/")[0] in PACKAGES and not source.endswith(".toml")


def _read(source: str | Path, depth: int = 0) -> tuple[dict, str]:
    """The raw table of a scenario, not to be changed by the caller (a packaged one is parsed once
    a process: a findings study loads thousands, and parsing was a third of each load);
    ``extends = "paper/nominal"`` starts from another one."""
    return _read_packaged(source, depth) if _packaged(source) else _read_extended(source, depth)


@cache
def _read_packaged(name: str, depth: int) -> tuple[dict, str]:
    return _read_extended(name, depth)


register(_read_packaged.cache_clear)


def _read_extended(source: str | Path, depth: int) -> tuple[dict, str]:
    data, label = _read_one(source)
    base = data.pop("extends", None)
    if base is not None:
        if not isinstance(base, str) or not base:
            raise InputError(f"scenario {label}: 'extends' must name a scenario (a packaged name or a TOML path), "
                             f"got {base!r}")  # fmt: skip
        if depth > 8:
            raise InputError(f"scenario {label}: 'extends' chain too deep (a cycle, or more than 8 levels)")
        if base.split("/")[0] not in PACKAGES and not Path(base).is_absolute() and Path(label).is_file():
            beside = Path(label).parent / base  # a relative path: from the file's own folder first,
            base = str(beside) if beside.is_file() else base  # then from the working directory
        parent = _read(base, depth + 1)[0]
        merged = _merge(parent, data)
        if "t_end" in data and "steady_window" not in data:
            _window_follows_t_end(merged, parent.get("t_end", _T_END))
        if "name" not in data and not _packaged(label):  # (its runs were labelled as the scenario it changes)
            merged["name"] = label
        data = merged
    return data, label


def _read_one(source: str | Path) -> tuple[dict, str]:
    text_source = str(source)
    if _packaged(text_source):
        entry = resources.files("elsync.scenario").joinpath(text_source + ".toml")
        if not entry.is_file():
            known = ", ".join(packaged_scenarios())
            raise InputError(f"no packaged scenario named {text_source!r}; known: {known}")
        return tomllib.loads(entry.read_text()), text_source
    if not isinstance(source, str | Path):
        raise InputError(f"scenario must be a packaged name, a TOML path or a Scenario, got {source!r}")
    path = Path(source)
    if not path.is_file():
        raise InputError(f"scenario {text_source!r} is neither a packaged name nor a file")
    return read_toml(path, "scenario file"), str(path)


def read_toml(path: str | Path, what: str) -> dict:
    """A TOML file's table; a file that is not UTF-8 TOML is refused in one sentence naming it
    (a byte-order mark, which some editors write first, is read past)."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8-sig"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {path} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"{what} {path}: {exc.strerror or exc}") from None


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax (numbers, booleans, lists, tables, quoted strings), else a
    bare string; a list or table that is not valid TOML is refused with the parser's reason."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError as exc:
        if text.lstrip().startswith(("[", "{", '"', "'")):
            raise InputError(f"value {text!r} is not valid TOML ({exc})") from None
        return text


def keyword_overrides(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``schemes__kinematic__gains__L2=0.8`` and ``**{"schemes.kinematic.gains.L2": 0.8}`` alike."""
    return {k.replace("__", "."): v for k, v in kwargs.items()}


def apply_overrides(data: dict, overrides: dict[str, Any]) -> dict:
    """``data`` with each dotted ``key = value`` set (nested tables created as needed; an entry
    of an array of tables by its index, ``followers.1.x0``)."""
    if not isinstance(overrides, Mapping):
        raise InputError(f"overrides must be a mapping of dotted field names to values, got {overrides!r}")
    out = copy.deepcopy(data)
    for key, value in overrides.items():
        if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
            raise InputError(f"override {key!r}: a field is named by a dotted string (schemes.kinematic.gains.Kp)")
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise InputError(f"override {key!r}: {part!r} is not an entry of the {len(node)} there")
                child = node[int(part)]
            else:
                child = node.setdefault(part, {})
            if not isinstance(child, dict | list):
                raise InputError(f"override {key!r}: {part!r} is not a table")
            node = child
        if isinstance(node, list):
            raise InputError(f"override {key!r}: name a field of an entry (followers.0.x0)")
        if isinstance(value, np.ndarray | np.generic):  # (numpy arrays and scalars: plain Python values)
            value = value.tolist()
        if isinstance(value, str):
            parsed = parse_value(value)
            # (a text field keeps its text: name = "2024" is a name, not a number to refuse)
            value = value if key in _TEXT_FIELDS and not isinstance(parsed, str) else parsed
        node[parts[-1]] = value
        _check_defaults_override(out, key)
    if "t_end" in overrides and "steady_window" not in overrides:
        _window_follows_t_end(out, data.get("t_end", _T_END))
    return out


_TEXT_FIELDS = {k for k, f in Scenario.model_fields.items() if f.annotation is str}  # name, description


def _check_defaults_override(data: dict, key: str) -> None:
    """A ``follower.*`` override where every ``[[followers]]`` entry sets that field would change
    nothing: refuse it, naming the entries' field."""
    entries = data.get("followers")
    if not key.startswith("follower.") or not isinstance(entries, list) or not entries:
        return
    path = key.split(".")[1:]

    def sets(entry: Any) -> bool:
        for part in path:
            if not isinstance(entry, dict) or part not in entry:
                return False
            entry = entry[part]
        return True

    if all(sets(e) for e in entries):
        raise InputError(f"override {key!r}: every follower of [[followers]] sets {'.'.join(path)}; set "
                         f"followers.<i>.{'.'.join(path)}")  # fmt: skip


def _error_parts(exc: ValidationError) -> tuple[str, str]:
    """The first error of a validation as (dotted field, what is wrong)."""
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith(("function-", "list[", "float")))
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        return loc, "not a known field"
    if err["type"] == "missing":
        return loc, "required"
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if msg.startswith("@"):  # a whole-table check that names its field: "@follower.x0: ..."
        field, _, msg = msg[1:].partition(": ")
        loc = ".".join(p for p in (loc, field) if p)
    return loc, msg


def _format_error(exc: ValidationError) -> str:
    loc, msg = _error_parts(exc)
    if msg == "not a known field":
        return f"scenario field '{loc}' is not a known field"
    if msg == "required":
        return f"scenario field '{loc}' is required"
    if loc:
        return f"scenario field '{loc}': {msg}"
    return f"scenario: {msg}"


def _scenario_error(exc: ValidationError, data: Any) -> str:
    message = _format_error(exc)
    if isinstance(data, dict) and data.get("followers"):  # [follower] is the first entry over its defaults
        message = message.replace("scenario field 'follower.", "scenario field 'followers.0.")
        message = message.replace("scenario field 'follower'", "scenario field 'followers.0'")
    return message


def validate(data: dict) -> Scenario:
    schemes.names()  # (ELSYNC_PLUGINS' schemes loaded first: a plugin's error its own, not 'scenario field ...')
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise InputError(_scenario_error(exc, data)) from None


def load_scenario(source: str | Path | Scenario, overrides: dict[str, Any] | None = None) -> Scenario:
    """A scenario by packaged name (``paper/nominal``), by path, or as an object, with dotted
    overrides (``{"schemes.kinematic.gains.L2": 0.8, "t_end": 50}``) applied before validation."""
    if isinstance(source, Scenario):
        if not overrides:
            return source  # already validated, and immutable
        data, label = source.data(), source.name
    else:
        data, label = _read(source)
    # (the default name before the overrides, as an override under it is refused; apply_overrides copies)
    return validate(apply_overrides(data if "name" in data else {**data, "name": label}, overrides or {}))


def _dump_toml(data: dict, prefix: str = "") -> str:
    """A minimal TOML writer for the resolved scenario (tables, numbers, strings, lists)."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    out = "\n".join(lines)
    for key, value in tables:
        name = f"{prefix}{_toml_key(key)}"
        body = _dump_toml(value, name + ".")
        out += f"\n\n[{name}]\n{body}" if body and not body.startswith("\n") else f"\n\n[{name}]{body}"
    return out.strip() + "\n" if not prefix else out


def _toml_key(key: str) -> str:
    """A key bare where TOML allows it, else quoted (a custom plant's option "max speed")."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_value(key)


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):  # a basic string: TOML's escapes, every other control character as \uXXXX
        return '"' + "".join(_TOML_ESCAPES.get(c) or (f"\\u{ord(c):04X}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                             for c in value) + '"'  # fmt: skip
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table (an entry of [[followers]])
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items() if v is not None) + "}"
    return repr(float(value)) if isinstance(value, float) else str(value)
