"""A scenario and scheme resolved once: the loop's structure as a frozen, typed configuration
(:class:`LoopStructure`) and its numbers by parameter slot (:func:`loop_values`).

The assembly (:mod:`elsync.sim.assemble`) and its parts read the structure only from the
configuration, never from the scenario, so the configuration *is* the compile-cache key: a
structural choice the assembly makes is a field here or it cannot be made. Everything else a
scenario says is a number in a parameter slot, and one compiled loop serves every value of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from elsync import schemes
from elsync._arrays import as_vector, gain_matrix, is_diagonal
from elsync.plants import registry
from elsync.plants.registry import friction_numbers, plant_key
from elsync.scenario.schema import FollowerView, Scenario


def _layout(values: dict, n: int) -> tuple[tuple[str, bool], ...]:
    """Each matrix gain's name and whether it is diagonal (n numbers in its slot, else n²)."""
    return tuple((k, is_diagonal(gain_matrix(v, n, k))) for k, v in values.items())


@dataclass(frozen=True)
class LeaderStructure:
    """The leader block: its plant, the kind of reference (``circle+turning`` where the tool
    turns as well: ``spin``, ``tilt``), its tracking gains' layout."""

    plant: str
    reference: str
    gains: tuple[tuple[str, bool], ...]


@dataclass(frozen=True)
class ControllerStructure:
    """The follower's controller: what :class:`~elsync.sim.parts.controller.Controller` is built
    from, alone (``elsync.deploy``) or inside a loop. ``scheme_source`` fingerprints a scheme
    defined outside the package (:func:`elsync.schemes.fingerprint`): an edited one is a new loop;
    ``dt`` is the sample time of a sampled controller (the observer's RK4 step, a discrete
    scheme's ``h``)."""

    scheme: str
    scheme_source: str
    gains: tuple[tuple[str, bool], ...]
    scalar_gains: tuple[str, ...]
    plant: str
    arm: bool
    separation: bool  # a zero separation is structure: its rotation would cost trig per stage
    wave_filter: bool
    saturation: bool
    sampled: bool
    dt: float


@dataclass(frozen=True)
class FollowerStructure:
    """One follower: its plant, its controller, the measurements it takes and the disturbances
    on it. ``index`` numbers its random streams (0: the streams of a one-follower scenario)."""

    name: str
    index: int
    plant: str
    controller: ControllerStructure
    noise_leader: bool
    noise_follower: bool
    wild: bool
    current: bool
    force: bool


@dataclass(frozen=True)
class LoopStructure:
    """The whole closed loop's structure. ``signals``: the recorded signals kept (None: all)."""

    leader: LeaderStructure
    followers: tuple[FollowerStructure, ...]
    n: int
    dt: float
    signals: tuple[str, ...] | None = None

    @property
    def key(self) -> str:
        """The configuration as text: the compile cache's key on disk."""
        return repr(self)

    @property
    def lead_key(self) -> str:
        """What the leader's pass is made of (loops that agree on it share its passes)."""
        return repr((self.leader, tuple(f.controller.separation for f in self.followers)))


def leader_structure(sc: Scenario) -> LeaderStructure:
    r = sc.leader.reference
    return LeaderStructure(plant_key(sc.leader.plant), r.kind + ("+turning" if r.turns else ""),
                        _layout(sc.leader.controller.model_dump(), sc.n))  # fmt: skip


def always_built(sc: Scenario) -> tuple[bool, bool]:
    """``(clip, leader noise)``: whether the loop has the actuators' clip and the leader's
    measurement noise whether they are switched on or not (off: limits ∞, noise 0; every finite
    number the same to the last bit, a NaN command is clipped to −∞). An arm of
    :data:`~elsync.plants.registry.SLOTTED_DOFS` joints or more has both (the noise where its
    pose is a vector, roll–pitch–yaw; not for a leader of your own, whose pose is unknown here),
    so that its cases that differ by these switches share one compile (the reasons:
    ``SLOTTED_DOFS``). A ship's and a planar arm's switches stay structure."""
    large = sc.is_arm and sc.n >= registry.SLOTTED_DOFS
    lead = sc.leader.plant
    return large, large and not lead.custom and lead.orientation != "quaternion"


def controller_structure(sc: Scenario, view: FollowerView) -> ControllerStructure:
    s = schemes.get(view.scheme)
    return ControllerStructure(
        scheme=view.scheme, scheme_source=schemes.fingerprint(s),
        gains=tuple((k, is_diagonal(view.gains[k])) for k in s.matrix_gains), scalar_gains=tuple(s.scalar_gains),
        plant=plant_key(view.control, "control"), arm=sc.is_arm, separation=view.table.separation != 0,
        wave_filter=sc.wave_filter.enabled, saturation=sc.saturation.enabled or always_built(sc)[0],
        sampled=view.table.sampled, dt=sc.dt,
    )  # fmt: skip


def resolve(sc: Scenario, scheme: str | None = None, signals: tuple[str, ...] | None = None) -> LoopStructure:
    """The structure of the closed loop of ``sc`` run with ``scheme`` (None: each follower its
    own, see :meth:`~elsync.scenario.Scenario.follower_views`)."""
    n, d = sc.noise, sc.disturbances
    noise_leader = (n.enabled and n.leader) or (not n.enabled and always_built(sc)[1])
    followers = tuple(FollowerStructure(
        name=v.name, index=v.index, plant=plant_key(v.table.plant, "simulated"),
        controller=controller_structure(sc, v),
        noise_leader=noise_leader, noise_follower=n.enabled and n.follower,
        wild=n.enabled and n.wild_probability > 0, current=d.current.enabled, force=d.force.enabled,
    ) for v in sc.follower_views(scheme))  # fmt: skip
    return LoopStructure(leader_structure(sc), followers, sc.n, float(sc.dt), signals)


def _vec(value, n: int, field: str) -> np.ndarray:
    """A per-DOF vector field (a scalar applies to every DOF)."""
    return np.full(n, float(value)) if np.isscalar(value) else as_vector(value, n, field)


def leader_values(sc: Scenario) -> dict:
    r, n = sc.leader.reference, sc.n
    return {"reference.U": r.U, "reference.varpi": r.varpi, "reference.amplitude": r.amplitude,
            "reference.position": np.zeros(n) if r.position is None else r.position,
            "reference.center": np.zeros(n) if r.center is None else r.center,
            "reference.radius": r.radius, "reference.omega": r.omega, "reference.spin": r.spin,
            "reference.tilt": r.tilt, "reference.tilt_omega": r.tilt_omega,
            "leader.controller.Kp": gain_matrix(sc.leader.controller.Kp, n, "Kp"),
            "leader.controller.Kd": gain_matrix(sc.leader.controller.Kd, n, "Kd")}  # fmt: skip


def controller_values(sc: Scenario, view: FollowerView, prefix: str = "") -> dict:
    """The numbers of a controller's slots: its gains, separation, wave filter and limits, and an
    arm's control-model friction and inertia scale (used where they are slots,
    :func:`~elsync.plants.registry.slotted`)."""
    vals = {f"gains.{k}": v for k, v in view.gains.items()}
    limits = sc.limits_of(view.table.plant) if sc.saturation.enabled else ()  # (no slot without the clip)
    if not sc.saturation.enabled and always_built(sc)[0]:
        limits = (np.inf,) * sc.n
    if sc.is_arm:
        vals["control_model.friction"] = friction_numbers(view.control, sc.n, "control")
        vals["control_model.inertia_scale"] = view.control.inertia_scale
    vals.update({"follower.separation": view.table.separation, "saturation.limits": limits,
                 "wave_filter.omega": sc.wave_filter.omega, "wave_filter.zeta": sc.wave_filter.zeta})  # fmt: skip
    return {prefix + k: v for k, v in vals.items()}


def slot_prefix(views: list[FollowerView]) -> list[str]:
    """Each follower's prefix of its controller's slots (none for a single follower)."""
    return [f"followers.{v.name}." if len(views) > 1 else "" for v in views]


def loop_values(sc: Scenario, scheme: str | None = None) -> dict:
    """The numbers of every parameter slot of the loop, by slot name (unused ones are ignored)."""
    views = sc.follower_views(scheme)
    vals = leader_values(sc)
    for view, prefix in zip(views, slot_prefix(views), strict=True):
        vals |= controller_values(sc, view, prefix)
        if sc.is_arm:
            vals[prefix + "plant.friction"] = friction_numbers(view.table.plant, sc.n, "simulated")
            vals[prefix + "plant.inertia_scale"] = view.table.plant.inertia_scale
    d, n, k = sc.disturbances, sc.noise, sc.n
    vals.update({
        "current.bias": d.current.bias, "current.amplitude": d.current.amplitude,
        "current.frequency": d.current.frequency,
        "force.bias": d.force.bias, "force.amplitude": _vec(d.force.amplitude, len(d.force.bias), "force.amplitude"),
        "force.frequency": d.force.frequency, "force.std": d.force.std,
        # (off: zeros, for a loop that has the channel all the same, always_built)
        "noise.amplitude": _vec(n.amplitude if n.enabled else 0.0, k, "noise.amplitude"),
        "noise.frequency": n.frequency, "noise.std": n.std if n.enabled else 0.0,
        # a wild point where a standard normal sample exceeds the two-sided quantile of p
        "noise.wild_threshold": -NormalDist().inv_cdf(n.wild_probability / 2) if n.wild_probability > 0 else np.inf,
        "noise.wild_magnitude": n.wild_magnitude,
    })  # fmt: skip
    return vals
