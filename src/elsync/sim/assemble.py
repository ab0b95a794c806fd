"""The closed loop assembled from its parts (:mod:`elsync.sim.parts`): the leader, then for
each follower its measurements, its controller, the disturbances on it and its plant.

Information structure: a follower's controller is written on its own input symbols and given
the *measured* leader position and its own measurements; the leader's model, controller,
reference and velocity never enter it, nor does another follower (``tests/sim`` checks this on
the assembled expressions). The loop reads the structure only from the resolved
:class:`~elsync.sim.resolve.LoopStructure`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from elsync.errors import InputError
from elsync.plants.registry import Platform, make_plant, plant_from_key
from elsync.scenario.schema import Scenario
from elsync.sim import cf
from elsync.sim.blocks import separation_offset
from elsync.sim.integrate import rk4
from elsync.sim.loop import HeldStep, LeadView, LoopSpec, Signal
from elsync.sim.parts import Context, controller, disturbances, leader
from elsync.sim.parts.context import pose_record, record
from elsync.sim.parts.controller import Controller
from elsync.sim.parts.measurement import Measurement
from elsync.sim.resolve import FollowerStructure, LoopStructure, resolve

SX = ca.SX


@dataclass
class FollowerParts:
    """One follower of an assembled loop: its controller (the object ``elsync.deploy`` runs),
    its state names, and ``measure(t, X, w, p) -> (y_leader, own measurements…)``: what its
    controller is given."""

    config: FollowerStructure
    controller: Controller
    states: tuple[str, ...]  # its plant's then its controller's, as named in the loop's state
    measure: ca.Function | None  # (set once the loop's state exists)


@dataclass
class LoopParts:
    """The typed parts of an assembled loop: the leader's default initial state from the
    parameters, the followers, and the plant side alone (what ``elsync udp-plant`` runs):
    ``plant_step(t, Xp, tau, w, p)`` one RK4 step of the plants under held forces and
    ``plant_measure(t, Xp, w, p)``, the followers' controller inputs and coordination targets."""

    leader_init: ca.Function
    followers: tuple[FollowerParts, ...]
    plant_step: ca.Function
    plant_measure: ca.Function


def _joint_names(plat: Platform) -> tuple[str, ...]:
    return plat.plant.signals.dof_names if plat.arm else ()


def leader_spec(cfg: LoopStructure) -> LoopSpec:
    """The leader alone under its tracking controller (the first closed loop)."""
    ctx = Context(SX.sym("t"))
    lead = leader.build(cfg.leader, ctx, cfg.n)
    return LoopSpec(
        name="leader", key=repr(cfg.leader), t=ctx.t, X=ca.vertcat(lead.xm, lead.vm),
        states=[("xm", cfg.n), ("vm", cfg.n)], rhs=ca.vertcat(*lead.rhs), signals=lead.signals,
        params=ctx.P, exo=ctx.W, dof_names=lead.platform.model.signals.dof_names,
        joint_names=_joint_names(lead.platform), streams=ctx.streams, pose_names=lead.platform.model.signals.pose_names,
        parts=LoopParts(lead.initial_function(ctx), (), *_no_plant_side(ctx)),
    )  # fmt: skip


def _no_plant_side(ctx: Context) -> tuple[ca.Function, ca.Function]:
    empty = ca.Function("none", [ctx.t], [ctx.t])
    return empty, empty


@dataclass
class _Follower:
    """One follower wired into the loop: its plant's states and derivatives under the held force
    ``tau_s``, its controller's force, states and their rates with the measurements substituted
    (``measured``: what its controller is given), its coordination target and recorded signals."""

    parts: FollowerParts | None
    states: list[tuple[str, int]]
    X: SX
    rhs: SX
    tau_s: SX
    tau: SX
    state: SX
    state_dot: SX
    state_next: SX
    measured: tuple[SX, ...]
    target: SX
    signals: list[tuple[Signal, SX]]


def _follower(f: FollowerStructure, ctx: Context, lead: leader.Leader, lead_out: SX, measurement: Measurement,
              n: int, many: bool) -> _Follower:  # fmt: skip
    """Follower ``f``: its measurements of the leader's output ``lead_out`` and of itself, its
    controller, the disturbances on it and its plant; ``many``: one of several (named slots,
    states and signals)."""
    pre, own = (f"followers.{f.name}.", f"{f.name}.") if many else ("", "")  # (resolve.slot_prefix)
    plat = Platform.of_plant(plant_from_key(f.plant))
    units, plant = plat.model.signals, plat.plant
    x, v = SX.sym(own + "x", n), SX.sym(own + "v", n)
    y_m = measurement.measure(lead_out, f.noise_leader, "leader", f.index)
    x_out, xdot = plat.output(x), plat.output_velocity(x, v)
    y_f = measurement.measure(x_out, f.noise_follower, "follower", f.index)
    ctl = controller.build(f.controller, ctx, n, pre)
    measured = (y_m, x, v) if plat.arm else (y_m, y_f, xdot)

    # the controller's outputs at the measurements, in one substitution: one pass over their
    # shared graph, and what they share (the model at the joints, the observer's errors) shared
    # in the loop, not copied per output
    damping = ctl.platform.model.damping_level(ctl.at) if plat.arm else SX(0, 1)
    tau, tau_cmd, estimate, velocity_estimate, state_dot, state_next, damping = ca.substitute(
        [ctl.tau, ctl.tau_command, ctl.position_estimate, ctl.velocity_estimate, ctl.state_dot, ctl.state_next,
         damping], [ca.vertcat(*ctl.inputs)], [ca.vertcat(*measured)])  # fmt: skip
    extra, disturbance_signals = disturbances.build(f, ctx, n, plat)
    tau_s = SX.sym(own + "tau", n)  # the plants see τ as an input: held over a step when sampled
    dx, dv = plant.forward(x, v, tau_s, **extra)
    for name, slot in getattr(plant, "slots", {}).items():  # a large arm's friction and masses' scale (plant_key)
        dv = ca.substitute(dv, slot, ctx.P.vector(pre + "plant." + name, slot.numel()))
    sep = ctx.P.scalar(pre + "follower.separation", shared=True) if f.controller.separation else None
    target = lead.output if sep is None else lead.output + separation_offset(lead.xm[2], sep)
    pose_units, pose_dims = pose_record(plat)
    vector_pose = pose_dims == ("dof",)
    # (a quaternion pose's rate is not its velocity: the leader's operational velocity itself)
    target_dot = ca.jtimes(target, lead.xm, lead.rhs[0]) if vector_pose else lead.velocity
    frame = "operational space" if plat.arm else "earth frame"
    tau_frame, tau_dims = ("joint torques", ("joint",)) if plat.arm else ("body frame", ("dof",))
    rows = [
        record("leader_position_measured", pose_units,
               "measured leader position (the follower's only information about the leader)", y_m, pose_dims),
        record("follower_position_measured", pose_units, "the follower's measured position", y_f, pose_dims),
        record("coordination_target", pose_units,
               "where the follower should be: leader position + separation offset", target, pose_dims),
        record("coordination_target_velocity", units.velocity_units, "velocity of the coordination target",
               target_dot),
        record("follower_position", pose_units, "follower position (true)", x_out, pose_dims),
        record("follower_velocity", units.velocity_units, f"follower velocity, {frame} (true)", xdot),
        record("leader_position_estimate", pose_units, "scheme's estimate of the leader position", estimate,
               pose_dims),
        record("leader_velocity_estimate", units.velocity_units, "scheme's estimate of the leader velocity",
               velocity_estimate),
        record("tau", plant.signals.force_units, f"follower's commanded force after saturation, {tau_frame}",
               tau, tau_dims),
        record("tau_command", plant.signals.force_units,
               f"follower's commanded force before saturation, {tau_frame}", tau_cmd, tau_dims),
    ]  # fmt: skip
    if plat.arm:
        rows += [
            (Signal("follower_joints", n, plant.signals.position_units, "follower joint angles", ("joint",)), x),
            (Signal("dls_lambda2", 1, "", "λ² of the follower model's damped mobility J Mq⁻¹ Jᵀ + λ² I", ()),
             damping),
            (Signal("manipulability", 1, "", "|det J| of the follower", ()), ca.fabs(ca.det(plant.jacobian(x)))),
        ]  # fmt: skip
    if not vector_pose:  # the errors as the metrics take them, with the orientation's on SO(3)
        model = ctl.platform.model
        rows += [
            record("coordination_error", units.position_units, "follower pose from the coordination target "
                   "(orientation: 2 sin(θ/2) about the axis of the rotation θ between them)",
                   model.difference(x_out, target)),
            record("estimation_error", units.position_units, "scheme's estimate of the leader pose from the "
                   "coordination target (orientation as in coordination_error)", model.difference(estimate, target)),
        ]  # fmt: skip
    kinds = ctl.scheme.state_kinds

    def state_signal(s: str) -> Signal:
        pose = s in ctl.scheme.pose_states and not vector_pose
        return Signal(s, ctl.state_by_name[s].numel(), pose_units if pose else cf.state_units(
            kinds.get(s), units.position_units), f"scheme state {s}" + (f" ({kinds[s]})" if s in kinds else ""),
            pose_dims if pose else ("dof",))  # fmt: skip

    rows += [(state_signal(s), ctl.state_by_name[s]) for s in ctl.scheme.state_names]
    rows += disturbance_signals
    if many:
        rows = [(Signal(sig.name, sig.size, sig.units, sig.description, sig.dims, f.name), e) for sig, e in rows]
    states = [(own + "x", n), (own + "v", n)]
    controller_states = [(own + s, size) for s, size in ctl.states]
    names = tuple(s for s, _ in states + controller_states)
    return _Follower(FollowerParts(f, ctl, names, None), states + controller_states, ca.vertcat(x, v),
                     ca.vertcat(dx, dv), tau_s, tau, ctl.state, state_dot, state_next,
                     measured, target, rows)  # fmt: skip


def build_loop(cfg: LoopStructure) -> LoopSpec:
    """The coordination loop of ``cfg``: the leader, then each follower (:func:`_follower`),
    stacked: ``X = [xm, vm, x_1, v_1, …, controller_1, …]``."""
    N, ctx = cfg.n, Context(SX.sym("t"))
    t = ctx.t
    lead = leader.build(cfg.leader, ctx, N)
    many = len(cfg.followers) > 1
    measurement = Measurement(ctx, N, cfg.followers[0].wild)
    # what the rest of the loop reads of the leader: its output (an arm's pose), a symbol until
    # the end, so that a compiled loop can compute it in the leader's own pass (LeadView)
    lead_out = SX.sym("leader_output", lead.platform.model.pose_size)
    fs = [_follower(f, ctx, lead, lead_out, measurement, N, many) for f in cfg.followers]
    states = [("xm", N), ("vm", N), *(s for f in fs for s in f.states[:2]), *(s for f in fs for s in f.states[2:])]
    signals = list(lead.signals) + [row for f in fs for row in f.signals]
    if cfg.signals is not None:
        signals = [(sig, expr) for sig, expr in signals if sig.name in cfg.signals]
    tau_s, tau = ca.vertcat(*(f.tau_s for f in fs)), ca.vertcat(*(f.tau for f in fs))
    Xp = ca.vertcat(lead.xm, lead.vm, *(f.X for f in fs))
    rhs_p = ca.vertcat(*lead.rhs, *(f.rhs for f in fs))
    X = ca.vertcat(Xp, *(f.state for f in fs))
    rhs = ca.vertcat(ca.substitute(rhs_p, tau_s, tau), *(f.state_dot for f in fs))
    plants_next = rk4(rhs_p, t, Xp, cfg.dt)  # one RK4 step of the plants under a held τ

    view = LeadView(lead_out, lead.output, rhs, [expr for _, expr in signals])
    sampled = cfg.followers[0].controller.sampled  # (the scenario has every follower sampled or none)
    # the leader's output resolved in everything at once (one pass over the shared graph)
    resolved = iter(ca.substitute(
        [rhs, tau, *(e for _, e in signals), *(e for f in fs for e in f.measured), *(f.target for f in fs),
         *([ca.vertcat(*(f.state_next for f in fs))] if sampled else [])], [lead_out], [lead.output]))  # fmt: skip
    rhs, tau = next(resolved), next(resolved)
    signals = [(sig, next(resolved)) for sig, _ in signals]
    measured = [[next(resolved) for _ in f.measured] for f in fs]
    targets = [next(resolved) for _ in fs]
    step = held = None
    if sampled:
        # sampled-data controllers at the step rate: τ computed at t_k and held, the observer
        # advanced by its own RK4 step with the t_k measurements held (what elsync.deploy.Follower
        # does), the plants by RK4 under the held τ
        obs_next_k = next(resolved)
        step = ca.vertcat(ca.substitute(plants_next, tau_s, tau), obs_next_k)
        held = HeldStep(Xp, tau_s, rhs_p, tau, obs_next_k)
    W, P = ctx.W.symbol(), ctx.P.symbol()
    for f, m in zip(fs, measured, strict=True):
        f.parts.measure = ca.Function(f"measure_{f.parts.config.index}", [t, X, W, P], m)
    plant_out = [e for m in measured for e in m] + targets
    return LoopSpec(
        name="coord_" + "_".join(f.controller.scheme for f in cfg.followers) + (
            "" if cfg.signals is None else "_subset"),
        key=cfg.key, t=t, X=X, states=states, rhs=rhs, signals=signals, params=ctx.P, exo=ctx.W,
        dof_names=lead.platform.model.signals.dof_names, joint_names=_joint_names(lead.platform), step=step,
        pose_names=lead.platform.model.signals.pose_names,
        held=held, lead=("xm", "vm"), lead_view=view, lead_key=cfg.lead_key, streams=ctx.streams,
        followers=tuple(f.name for f in cfg.followers) if many else (),
        parts=LoopParts(lead.initial_function(ctx), tuple(f.parts for f in fs),
                        ca.Function("plant_step", [t, Xp, tau_s, W, P], [plants_next]),
                        ca.Function("plant_measure", [t, Xp, W, P], plant_out)),
    )  # fmt: skip


def coordination_spec(sc: Scenario, scheme: str, names: tuple[str, ...] | None = None) -> LoopSpec:
    """The loop of a scenario and scheme (:func:`build_loop` of its :func:`resolve`)."""
    return build_loop(resolve(sc, scheme, names))


def initial_leader(spec: LoopSpec, sc: Scenario, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The leader's initial native state: as given, else on its reference at t = 0 (an arm's
    joints by inverse kinematics from ``leader.q_guess``, else from the follower's ``x0``)."""
    x0, v0 = (np.asarray(a, dtype=float).reshape(-1) for a in spec.parts.leader_init(p))
    if sc.is_arm and sc.leader.x0 is None:
        arm = make_plant(sc.leader.plant)
        try:
            q0 = arm.inverse_kinematics(x0, sc.leader.q_guess or sc.follower.x0)
        except InputError as exc:
            raise InputError(f"leader.reference: the path's start is out of the leader's reach ({exc}); move the path "
                             "(center, radius) or give leader.x0 (joint angles)") from None  # fmt: skip
        x0, v0 = q0, np.linalg.solve(arm.jacobian(q0), v0)
    if sc.leader.x0 is not None:
        x0 = np.asarray(sc.leader.x0, dtype=float)
    if sc.leader.v0 is not None:
        v0 = np.asarray(sc.leader.v0, dtype=float)
    return x0, v0
