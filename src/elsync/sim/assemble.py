"""Assembling closed loops from a scenario: leader plant and controller, measurement, observer
scheme, coordination controller, saturation, follower plant, disturbances.

Information structure: the follower's scheme is evaluated on ``y_target`` (the *measured* leader
position, shifted by the separation) and the follower's own measured position and velocity.
The leader's model, controller, reference and velocity never enter it (``tests/sim`` checks
this on the assembled expressions).
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np
from scipy.stats import norm

from elsync import schemes
from elsync._arrays import as_vector, gain_matrix, is_diagonal
from elsync.control.leader import computed_torque, path_reference, sine_reference
from elsync.errors import InputError
from elsync.plants.registry import Platform, make_plant, plant_key
from elsync.scenario.schema import Scenario
from elsync.sim.blocks import (
    current,
    saturate,
    separation_offset,
    sine_and_noise,
    wave_filter_rates,
    wild_points,
)
from elsync.sim.integrate import rk4
from elsync.sim.loop import HeldStep, LeadView, LoopSpec, Signal
from elsync.sim.params import Slots

SX = ca.SX


def _rec(name: str, units, description: str, expr: SX, dims: tuple[str, ...] = ("dof",)) -> tuple[Signal, SX]:
    """A recorded per-DOF signal (per joint with ``dims=("joint",)``)."""
    return Signal(name, expr.numel(), units, description, dims), expr


def _gain(P: Slots, name: str, value, n: int) -> SX:
    mat = gain_matrix(value, n, name)
    return P.gain(name, n, diagonal=is_diagonal(mat))


def _gain_structure(values: dict, n: int) -> str:
    return ",".join(f"{k}:{'d' if is_diagonal(gain_matrix(v, n, k)) else 'f'}"
                    for k, v in values.items())  # fmt: skip


def _vec(value, n: int, field: str) -> np.ndarray:
    """A per-DOF vector field (a scalar applies to every DOF)."""
    return np.full(n, float(value)) if np.isscalar(value) else as_vector(value, n, field)


def _leader(sc: Scenario, P: Slots, t: SX, xm: SX, vm: SX):
    """The leader block: reference, computed-torque controller, plant. Returns the platform,
    state derivatives, recorded signals and the reference at t = 0 (position, velocity)."""
    n = sc.n
    plat = Platform.of(sc.leader.plant)
    plant, units = plat.plant, plat.model.signals
    kind = sc.leader.reference.kind
    if kind == "sine":
        U, varpi, amp = (P.scalar(f"reference.{k}") for k in ("U", "varpi", "amplitude"))
        xd, xd_dot, xd_ddot = sine_reference(t, U, varpi, amp)
    elif kind in ("circle", "eight"):
        center, radius = P.vector("reference.center", n), P.scalar("reference.radius")
        omega = P.scalar("reference.omega")
        xd, xd_dot, xd_ddot = path_reference(t, kind, center, radius, omega)
    else:
        xd, xd_dot, xd_ddot = P.vector("reference.position", n), SX.zeros(n), SX.zeros(n)
    Kp = _gain(P, "leader.controller.Kp", sc.leader.controller.Kp, n)
    Kd = _gain(P, "leader.controller.Kd", sc.leader.controller.Kd, n)
    x_out, xm_dot = plat.output(xm), plat.output_velocity(xm, vm)
    tau = plat.native_force(xm, computed_torque(plat.model, x_out, xm_dot, xd, xd_dot, xd_ddot, Kp, Kd, at=xm))
    dxm, dvm = plant.forward(xm, vm, tau)
    frame = "operational space" if plat.arm else "earth frame"
    signals = [
        _rec("leader_reference", units.position_units,
         "leader's own reference (unknown to the follower)", xd),
        _rec("leader_position", units.position_units,
         "leader position (true)", x_out),
        _rec("leader_velocity", units.velocity_units,
         f"leader velocity, {frame} (true)", xm_dot),
        _rec("leader_tau", plant.signals.force_units,
         "leader's actuator force, " + ("joint torques" if plat.arm else "body frame"), tau,
         ("joint",) if plat.arm else ("dof",)),
    ]  # fmt: skip
    if plat.arm:
        signals.append((Signal("leader_joints", n, plant.signals.position_units, "leader joint angles",
                               ("joint",)), xm))  # fmt: skip
        start = (ca.substitute(xd, t, 0), ca.substitute(xd_dot, t, 0))  # joints by inverse kinematics
    else:
        start = (ca.substitute(xd, t, 0), ca.substitute(plant.native_velocity(xd, xd_dot), t, 0))
    return plat, (dxm, dvm), signals, start


def _leader_init(P: Slots, start: tuple[SX, SX]) -> ca.Function:
    """The leader's default initial state (on its reference at t = 0), built once every
    parameter slot exists."""
    return ca.Function("leader_init", [P.symbol()], list(start))


def leader_structure(sc: Scenario) -> str:
    gains = _gain_structure(sc.leader.controller.model_dump(), sc.n)
    return f"leader|{sc.leader.reference.kind}|{plant_key(sc.leader.plant)}|{gains}"


def leader_values(sc: Scenario) -> dict:
    r, n = sc.leader.reference, sc.n
    return {"reference.U": r.U, "reference.varpi": r.varpi, "reference.amplitude": r.amplitude,
            "reference.position": np.zeros(n) if r.position is None else r.position,
            "reference.center": np.zeros(n) if r.center is None else r.center,
            "reference.radius": r.radius, "reference.omega": r.omega,
            "leader.controller.Kp": gain_matrix(sc.leader.controller.Kp, n, "Kp"),
            "leader.controller.Kd": gain_matrix(sc.leader.controller.Kd, n, "Kd")}  # fmt: skip


def _joint_names(plat: Platform) -> tuple[str, ...]:
    return plat.plant.signals.dof_names if plat.arm else ()


def leader_spec(sc: Scenario) -> LoopSpec:
    """The leader alone under its tracking controller (the first closed loop)."""
    P, W = Slots("parameters"), Slots("per-step inputs")
    t = SX.sym("t")
    n = sc.n
    xm, vm = SX.sym("xm", n), SX.sym("vm", n)
    plat, (dxm, dvm), signals, start = _leader(sc, P, t, xm, vm)
    return LoopSpec(
        name="leader", key=leader_structure(sc), t=t, X=ca.vertcat(xm, vm),
        states=[("xm", n), ("vm", n)], rhs=ca.vertcat(dxm, dvm), signals=signals,
        params=P, exo=W, dof_names=plat.model.signals.dof_names, joint_names=_joint_names(plat),
        helpers={"leader_init": _leader_init(P, start)},
    )  # fmt: skip


def coordination_structure(sc: Scenario, scheme: str) -> str:
    d, n = sc.disturbances, sc.noise
    return "|".join([
        "coord", scheme, leader_structure(sc), plant_key(sc.follower.plant), plant_key(sc.control),
        _gain_structure(getattr(sc.schemes, scheme).gains.model_dump(), sc.n),
        f"cur{int(d.current.enabled)}force{int(d.force.enabled)}",
        f"noise{int(n.enabled)}{int(n.leader)}{int(n.follower)}wild{int(n.wild_probability > 0)}"
        f"sat{int(sc.saturation.enabled)}",
        f"sep{int(sc.follower.separation != 0)}sampled{int(sc.follower.sampled)}wf{int(sc.wave_filter.enabled)}",
    ])  # fmt: skip


def coordination_values(sc: Scenario, scheme: str) -> dict:
    vals = leader_values(sc)
    for k, v in sc.gains(scheme).items():
        vals[f"gains.{k}"] = v
    d, n, k = sc.disturbances, sc.noise, sc.n
    vals.update({
        "follower.separation": sc.follower.separation,
        "current.bias": d.current.bias, "current.amplitude": d.current.amplitude,
        "current.frequency": d.current.frequency,
        "force.bias": d.force.bias, "force.amplitude": _vec(d.force.amplitude, len(d.force.bias), "force.amplitude"),
        "force.frequency": d.force.frequency, "force.std": d.force.std,
        "noise.amplitude": _vec(n.amplitude, k, "noise.amplitude"), "noise.frequency": n.frequency,
        "noise.std": n.std,
        "noise.wild_threshold": float(norm.isf(n.wild_probability / 2)) if n.wild_probability > 0 else np.inf,
        "noise.wild_magnitude": n.wild_magnitude,
        "saturation.limits": sc.saturation_limits,
        "wave_filter.omega": sc.wave_filter.omega, "wave_filter.zeta": sc.wave_filter.zeta,
    })  # fmt: skip
    return vals


def coordination_spec(sc: Scenario, scheme_name: str, names: tuple[str, ...] | None = None) -> LoopSpec:
    """Leader, measurement, observer scheme, coordination controller, saturation, follower.
    ``names`` keeps only those recorded signals (all by default)."""
    scheme = schemes.get(scheme_name)
    P, W = Slots("parameters"), Slots("per-step inputs")
    t = SX.sym("t")
    N = sc.n
    xm, vm, x, v = (SX.sym(s, N) for s in ("xm", "vm", "x", "v"))
    obs = {s: SX.sym(s, N) for s in scheme.state_names}
    leader_plat, (dxm, dvm), signals, start = _leader(sc, P, t, xm, vm)
    plat, control = Platform.of(sc.follower.plant), Platform.of(sc.control)
    follower, model = plat.plant, control.model
    units = plat.model.signals

    # measurement (eq. 64): noise and wave-frequency motion on the position measurements
    n = sc.noise
    amp, freq, std = P.vector("noise.amplitude", N), P.scalar("noise.frequency"), P.scalar("noise.std")

    wild = n.enabled and n.wild_probability > 0
    if wild:  # a wild point where a standard normal sample exceeds the two-sided quantile of p
        w_level, w_mag = P.scalar("noise.wild_threshold"), P.scalar("noise.wild_magnitude")

    def measure(pos: SX, on: bool, who: str) -> SX:
        # the white-noise samples are a per-step input only where noise is on
        if not (n.enabled and on):
            return pos
        y = sine_and_noise(pos, t, amp, freq, std, W.vector(f"noise.{who}", N))  # eq. (64)
        return wild_points(y, W.vector(f"wild.{who}", N), w_level, w_mag) if wild else y

    # what the rest of the loop reads of the leader: its output (an arm's pose), a symbol until
    # the end, so that a compiled loop can compute it in the leader's own pass (LeadView)
    lead_out = SX.sym("leader_output", N)
    y_m = measure(lead_out, n.leader, "leader")
    x_out, xdot = plat.output(x), plat.output_velocity(x, v)
    y_f = measure(x_out, n.follower, "follower")

    # The follower's controller (separation, observer, coordination law, saturation) is written
    # once, on its own input symbols: what it is given is the measured leader position and the
    # follower's own measurements, nothing else: a ship's measured position and its velocity, an
    # arm's joint angles and rates (its pose and operational velocity follow from them). The loop
    # substitutes the measurements; elsync.deploy runs the same function on real ones.
    u_ym = SX.sym("y_leader", N)
    if plat.arm:
        u_q, u_qd = SX.sym("q", N), SX.sym("qdot", N)
        own, own_names, own_measured = [u_q, u_qd], ["q", "qdot"], [x, v]
        u_yf, u_xdot, u_at = control.output(u_q), control.output_velocity(u_q, u_qd), u_q
    else:
        u_yf, u_xdot = SX.sym("y_follower", N), SX.sym("xdot", N)
        own, own_names, own_measured = [u_yf, u_xdot], ["y_follower", "xdot"], [y_f, xdot]
        u_at = u_yf
    # a zero separation is structure, not a parameter: its rotation would cost trig per stage
    sep = P.scalar("follower.separation") if sc.follower.separation != 0 else None
    u_target = u_ym if sep is None else u_ym + separation_offset(u_ym[2], sep)
    # wave filter (Section 4.4): a second-order low-pass on both measured positions, part of the
    # follower's controller: ż = v, v̇ = ω² (y − z) − 2 ζ ω v, the scheme sees z
    filt: dict[str, SX] = {}
    filt_dot: dict[str, SX] = {}
    f_target, f_yf = u_target, u_yf
    if sc.wave_filter.enabled:
        om, ze = P.scalar("wave_filter.omega"), P.scalar("wave_filter.zeta")
        for label, u in (("leader", u_target), ("follower", u_yf)):
            z, v_ = SX.sym(f"wf_{label}_z", N), SX.sym(f"wf_{label}_v", N)
            filt[f"wf_{label}_z"], filt[f"wf_{label}_v"] = z, v_
            filt_dot[f"wf_{label}_z"], filt_dot[f"wf_{label}_v"] = wave_filter_rates(u, z, v_, om, ze)
        f_target, f_yf = filt["wf_leader_z"], filt["wf_follower_z"]
    cfg = getattr(sc.schemes, scheme_name).gains
    gains = SimpleNamespace(**{k: _gain(P, f"gains.{k}", getattr(cfg, k), N) for k in scheme.matrix_gains},
                            **{k: P.scalar(f"gains.{k}") for k in scheme.scalar_gains})  # fmt: skip
    discrete = scheme.discrete
    if discrete and not sc.follower.sampled:
        raise InputError(f"scheme {scheme_name!r} is a discrete-time estimator: set follower.sampled = true")
    if discrete and sc.wave_filter.enabled:
        raise InputError(f"scheme {scheme_name!r} does not take the wave filter (a continuous-time filter)")
    extra_args = {"h": sc.dt} if discrete else {}
    out = scheme.evaluate(model, gains, f_target, f_yf, u_xdot, obs, at=u_at, **extra_args)
    u_tau_cmd = control.native_force(u_at, out.tau)
    if sc.control.compensate_static_friction:  # Remark 2: static friction compensated apart from D
        u_tau_cmd = u_tau_cmd + control.plant.static_friction(u_qd)
    u_tau = u_tau_cmd
    if sc.saturation.enabled:
        limits = P.vector("saturation.limits", N)
        u_tau = saturate(u_tau_cmd, limits)
    controller_states = [*scheme.state_names, *filt]
    obs = {**obs, **filt}
    obs_vec = ca.vertcat(*obs.values())
    obs_dot = ca.vertcat(*(out.state_dot[s] for s in scheme.state_names), *filt_dot.values())
    # the observer advanced over one sample with its inputs held (zero-order hold), by RK4; a
    # discrete-time estimator by its own update
    if discrete:
        obs_next = ca.vertcat(*(out.state_next[s] for s in scheme.state_names))
    else:
        obs_next = rk4(obs_dot, SX.sym("t_unused"), obs_vec, sc.dt)
    inputs, measured = ca.vertcat(u_ym, *own), ca.vertcat(y_m, *own_measured)

    def measured_(expr: SX) -> SX:
        return ca.substitute(expr, inputs, measured)

    y_target, tau_cmd, tau = measured_(u_target), measured_(u_tau_cmd), measured_(u_tau)

    # disturbances on the follower's plant
    extra, dist_signals = {}, []
    d = sc.disturbances
    if d.current.enabled:
        cb, ca_, cf = (P.vector("current.bias", N), P.vector("current.amplitude", N),
                       P.scalar("current.frequency"))  # fmt: skip
        extra["current"], extra["current_rate"] = current(t, cb, ca_, cf)
        dist_signals.append(_rec("current", units.velocity_units, "current V_c, earth frame", extra["current"]))
    if d.force.enabled:
        fb, fa, ff, fs = (P.vector("force.bias", N), P.vector("force.amplitude", N),
                          P.scalar("force.frequency"), P.scalar("force.std"))  # fmt: skip
        extra["force"] = sine_and_noise(fb, t, fa, ff, fs, W.vector("force.white", N))  # eq. (63)
        where = "operational space, at the tool" if plat.arm else "earth frame"
        dist_signals.append(_rec("force", units.force_units, f"force disturbance w, {where}", extra["force"]))
    tau_s = SX.sym("tau", N)  # the plants see τ as an input: held over a step when sampled
    dx, dv = follower.forward(x, v, tau_s, **extra)

    target = leader_plat.output(xm)
    target = target if sep is None else target + separation_offset(xm[2], sep)
    target_dot = ca.jtimes(target, xm, dxm)
    states = [("xm", N), ("vm", N), ("x", N), ("v", N)]
    states += [(s, N) for s in controller_states]
    frame = "operational space" if plat.arm else "earth frame"
    tau_frame = "joint torques" if plat.arm else "body frame"
    tau_dims = ("joint",) if plat.arm else ("dof",)
    signals += [
        _rec("leader_position_measured", units.position_units,
         "measured leader position (the follower's only information about the leader)", y_m),
        _rec("follower_position_measured", units.position_units,
         "the follower's measured position", y_f),
        _rec("coordination_target", units.position_units,
         "where the follower should be: leader position + separation offset", target),
        _rec("coordination_target_velocity", units.velocity_units,
         "velocity of the coordination target", target_dot),
        _rec("follower_position", units.position_units,
         "follower position (true)", x_out),
        _rec("follower_velocity", units.velocity_units,
         f"follower velocity, {frame} (true)", xdot),
        _rec("leader_position_estimate", units.position_units,
         "scheme's estimate of the leader position", measured_(out.leader_position_estimate)),
        _rec("leader_velocity_estimate", units.velocity_units,
         "scheme's estimate of the leader velocity", measured_(out.leader_velocity_estimate)),
        _rec("tau", follower.signals.force_units,
         f"follower's commanded force after saturation, {tau_frame}", tau, tau_dims),
        _rec("tau_command", follower.signals.force_units,
         f"follower's commanded force before saturation, {tau_frame}", tau_cmd, tau_dims),
    ]  # fmt: skip
    if plat.arm:
        signals += [
            (Signal("follower_joints", N, follower.signals.position_units, "follower joint angles", ("joint",)), x),
            (Signal("dls_lambda2", 1, "", "λ² of the follower controller's damped inverse (0: plain J⁻¹)", ()),
             measured_(model.damping_level(u_at))),
            (Signal("manipulability", 1, "", "|det J| of the follower", ()), ca.fabs(ca.det(follower.jacobian(x)))),
        ]  # fmt: skip
    signals += [(Signal(s, N, "", f"scheme state {s}"), obs[s]) for s in scheme.state_names]
    signals += dist_signals
    key = coordination_structure(sc, scheme_name)
    if names is not None:
        signals = [(sig, expr) for sig, expr in signals if sig.name in names]
        key += "|signals=" + ",".join(names)
    Xp = ca.vertcat(xm, vm, x, v)
    plant_rhs = ca.vertcat(dxm, dvm, dx, dv)
    X = ca.vertcat(Xp, obs_vec)
    rhs = ca.vertcat(ca.substitute(plant_rhs, tau_s, tau), measured_(obs_dot))
    plants_next = rk4(plant_rhs, t, Xp, sc.dt)  # one RK4 step of the plants under a held τ
    lead_value = leader_plat.output(xm)

    def resolve(expr: SX) -> SX:
        return ca.substitute(expr, lead_out, lead_value)

    view = LeadView(lead_out, lead_value, rhs, [expr for _, expr in signals])
    signals = [(sig, resolve(expr)) for sig, expr in signals]
    rhs, tau, y_m, y_target = (resolve(e) for e in (rhs, tau, y_m, y_target))
    step = held = None
    if sc.follower.sampled:
        # sampled-data controller at the step rate: τ computed at t_k and held, the observer
        # advanced by its own RK4 step with the t_k measurements held (what elsync.deploy.Follower
        # does), the plants by RK4 under the held τ
        obs_next_k = resolve(measured_(obs_next))
        step = ca.vertcat(ca.substitute(plants_next, tau_s, tau), obs_next_k)
        held = HeldStep(Xp, tau_s, plant_rhs, tau, obs_next_k)
    measurement = ca.Function("measure", [t, X, W.symbol(), P.symbol()], [y_m, y_target, *own_measured])
    follower_step = ca.Function("follower_step", [u_ym, *own, obs_vec, P.symbol()], [u_tau, obs_next],
                                ["y_leader", *own_names, "state", "p"], ["tau", "state_next"])  # fmt: skip
    init = scheme.initial_state(u_target, u_yf, u_xdot)  # the filters start on the measurements, at rest
    init |= {k: (u_target if "leader" in k else u_yf) if k.endswith("_z") else 0 * u_yf for k in filt}
    follower_init = ca.Function("follower_init", [u_ym, *own, P.symbol()],
                                [ca.vertcat(*(init[s] for s in controller_states))],
                                ["y_leader", *own_names, "p"], ["state"])  # fmt: skip
    return LoopSpec(
        name=f"coord_{scheme_name}" + ("" if names is None else "_subset"), key=key, t=t, X=X,
        states=states, rhs=rhs, signals=signals, params=P, exo=W, dof_names=units.dof_names,
        joint_names=_joint_names(plat), step=step, held=held, lead=("xm", "vm"), lead_view=view,
        lead_key=f"{leader_structure(sc)}|sep{int(sep is not None)}",
        helpers={"leader_init": _leader_init(P, start), "measure": measurement, "scheme": scheme,
                 "follower_step": follower_step, "follower_init": follower_init,
                 "plant_step": ca.Function("plant_step", [t, Xp, tau_s, W.symbol(), P.symbol()], [plants_next]),
                 "plant_measure": ca.Function("plant_measure", [t, Xp, W.symbol(), P.symbol()],
                                              [y_m, *own_measured, target])},
    )  # fmt: skip


def initial_leader(spec: LoopSpec, sc: Scenario, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The leader's initial native state: as given, else on its reference at t = 0 (an arm's
    joints by inverse kinematics from ``leader.q_guess``, else from the follower's ``x0``)."""
    x0, v0 = (np.asarray(a, dtype=float).reshape(-1) for a in spec.helpers["leader_init"](p))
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
