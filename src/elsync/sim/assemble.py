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

from elsync._arrays import gain_matrix, is_diagonal
from elsync.control.leader import computed_torque, sine_reference
from elsync.observers import SCHEMES
from elsync.plants import ELPlant, cybership2
from elsync.plants.vessel import rotation
from elsync.scenario.schema import N_DOF, PlantConfig, Scenario
from elsync.sim.loop import LoopSpec, Signal, rk4
from elsync.sim.params import Slots

SX = ca.SX


def _rec(name: str, units, description: str, expr: SX) -> tuple[Signal, SX]:
    """A recorded per-DOF signal."""
    return Signal(name, N_DOF, units, description), expr


def make_plant(cfg: PlantConfig) -> ELPlant:
    return cybership2(inertia_scale=cfg.inertia_scale, damping=cfg.damping)


def _gain(P: Slots, name: str, value) -> SX:
    mat = gain_matrix(value, N_DOF, name)
    return P.gain(name, N_DOF, diagonal=is_diagonal(mat))


def _gain_structure(values: dict) -> str:
    return ",".join(f"{k}:{'d' if is_diagonal(gain_matrix(v, N_DOF, k)) else 'f'}"
                    for k, v in values.items())  # fmt: skip


def _leader(sc: Scenario, P: Slots, t: SX, xm: SX, vm: SX):
    """The leader block: reference, computed-torque controller, plant. Returns the state
    derivatives, recorded signals and the functions for its default initial state."""
    plant = make_plant(sc.leader.plant)
    if sc.leader.reference.kind == "sine":
        U, varpi, amp = (P.scalar(f"reference.{k}") for k in ("U", "varpi", "amplitude"))
        xd, xd_dot, xd_ddot = sine_reference(t, U, varpi, amp)
    else:
        xd, xd_dot, xd_ddot = P.vector("reference.position", N_DOF), SX.zeros(N_DOF), SX.zeros(N_DOF)
    Kp = _gain(P, "leader.controller.Kp", sc.leader.controller.Kp)
    Kd = _gain(P, "leader.controller.Kd", sc.leader.controller.Kd)
    xm_dot = plant.velocity(xm, vm)
    tau = plant.native_force(xm, computed_torque(plant, xm, xm_dot, xd, xd_dot, xd_ddot, Kp, Kd))
    dxm, dvm = plant.forward(xm, vm, tau)
    signals = [
        _rec("leader_reference", plant.signals.position_units,
         "leader's own reference (unknown to the follower)", xd),
        _rec("leader_position", plant.signals.position_units,
         "leader position (true)", xm),
        _rec("leader_velocity", plant.signals.velocity_units,
         "leader velocity, earth frame (true)", xm_dot),
        _rec("leader_tau", plant.signals.force_units,
         "leader's actuator force, body frame", tau),
    ]  # fmt: skip
    start = (ca.substitute(xd, t, 0), ca.substitute(plant.native_velocity(xd, xd_dot), t, 0))
    return plant, (dxm, dvm), signals, start


def _leader_init(P: Slots, start: tuple[SX, SX]) -> ca.Function:
    """The leader's default initial state (on its reference at t = 0), built once every
    parameter slot exists."""
    return ca.Function("leader_init", [P.symbol()], list(start))


def leader_structure(sc: Scenario) -> str:
    gains = _gain_structure(sc.leader.controller.model_dump())
    return f"leader|{sc.leader.reference.kind}|{sc.leader.plant.model_dump_json()}|{gains}"


def leader_values(sc: Scenario) -> dict:
    r = sc.leader.reference
    return {"reference.U": r.U, "reference.varpi": r.varpi, "reference.amplitude": r.amplitude,
            "reference.position": r.position,
            "leader.controller.Kp": gain_matrix(sc.leader.controller.Kp, N_DOF, "Kp"),
            "leader.controller.Kd": gain_matrix(sc.leader.controller.Kd, N_DOF, "Kd")}  # fmt: skip


def leader_spec(sc: Scenario) -> LoopSpec:
    """The leader alone under its tracking controller (the first closed loop)."""
    P, W = Slots("parameters"), Slots("per-step inputs")
    t = SX.sym("t")
    xm, vm = SX.sym("xm", N_DOF), SX.sym("vm", N_DOF)
    plant, (dxm, dvm), signals, start = _leader(sc, P, t, xm, vm)
    return LoopSpec(
        name="leader", key=leader_structure(sc), t=t, X=ca.vertcat(xm, vm),
        states=[("xm", N_DOF), ("vm", N_DOF)], rhs=ca.vertcat(dxm, dvm), signals=signals,
        params=P, exo=W, dof_names=plant.signals.dof_names,
        helpers={"leader_init": _leader_init(P, start)},
    )  # fmt: skip


def coordination_structure(sc: Scenario, scheme: str) -> str:
    d, n = sc.disturbances, sc.noise
    return "|".join([
        "coord", scheme, leader_structure(sc), sc.follower.plant.model_dump_json(),
        sc.control.model_dump_json(),
        _gain_structure(getattr(sc.schemes, scheme).gains.model_dump()),
        f"cur{int(d.current.enabled)}force{int(d.force.enabled)}",
        f"noise{int(n.enabled)}{int(n.leader)}{int(n.follower)}wild{int(n.wild_probability > 0)}"
        f"sat{int(sc.saturation.enabled)}",
        f"sep{int(sc.follower.separation != 0)}sampled{int(sc.follower.sampled)}wf{int(sc.wave_filter.enabled)}",
    ])  # fmt: skip


def coordination_values(sc: Scenario, scheme: str) -> dict:
    vals = leader_values(sc)
    for k, v in sc.gains(scheme).items():
        vals[f"gains.{k}"] = v
    d, n = sc.disturbances, sc.noise
    vals.update({
        "follower.separation": sc.follower.separation,
        "current.bias": d.current.bias, "current.amplitude": d.current.amplitude,
        "current.frequency": d.current.frequency,
        "force.bias": d.force.bias, "force.amplitude": d.force.amplitude,
        "force.frequency": d.force.frequency, "force.std": d.force.std,
        "noise.amplitude": n.amplitude, "noise.frequency": n.frequency, "noise.std": n.std,
        "noise.wild_threshold": float(norm.isf(n.wild_probability / 2)) if n.wild_probability > 0 else np.inf,
        "noise.wild_magnitude": n.wild_magnitude,
        "saturation.limits": sc.saturation.limits,
        "wave_filter.omega": sc.wave_filter.omega, "wave_filter.zeta": sc.wave_filter.zeta,
    })  # fmt: skip
    return vals


def separation_offset(psi: SX, separation: SX) -> SX:
    """The follower's station relative to the leader: ``R(ψ_m) [0, d, 0]ᵀ`` (d > 0: starboard)."""
    return rotation(psi) @ ca.vertcat(0, separation, 0)


def coordination_spec(sc: Scenario, scheme_name: str, names: tuple[str, ...] | None = None) -> LoopSpec:
    """Leader, measurement, observer scheme, coordination controller, saturation, follower.
    ``names`` keeps only those recorded signals (all by default)."""
    scheme = SCHEMES[scheme_name]
    P, W = Slots("parameters"), Slots("per-step inputs")
    t = SX.sym("t")
    xm, vm, x, v = (SX.sym(s, N_DOF) for s in ("xm", "vm", "x", "v"))
    obs = {s: SX.sym(s, N_DOF) for s in scheme.state_names}
    leader, (dxm, dvm), signals, start = _leader(sc, P, t, xm, vm)
    follower, model = make_plant(sc.follower.plant), make_plant(sc.control)
    units = follower.signals

    # measurement (eq. 64): noise and wave-frequency motion on the position measurements
    n = sc.noise
    amp, freq, std = P.vector("noise.amplitude", N_DOF), P.scalar("noise.frequency"), P.scalar("noise.std")

    wild = n.enabled and n.wild_probability > 0
    if wild:  # a wild point where a standard normal sample exceeds the two-sided quantile of p
        w_level, w_mag = P.scalar("noise.wild_threshold"), P.scalar("noise.wild_magnitude")

    def measure(pos: SX, on: bool, who: str) -> SX:
        # the white-noise samples are a per-step input only where noise is on
        if not (n.enabled and on):
            return pos
        y = pos + amp * ca.sin(freq * t) + std * W.vector(f"noise.{who}", N_DOF)
        if wild:
            u = W.vector(f"wild.{who}", N_DOF)
            y = y + ca.if_else(ca.fabs(u) > w_level, w_mag * ca.sign(u), 0)
        return y

    y_m = measure(xm, n.leader, "leader")
    y_f = measure(x, n.follower, "follower")
    xdot = follower.velocity(x, v)

    # The follower's controller (separation, observer, coordination law, saturation) is written
    # once, on its own input symbols: what it is given is the measured leader position, the
    # follower's measured position and its velocity, nothing else. The loop substitutes the
    # measurements; elsync.deploy runs the same function on real ones.
    u_ym, u_yf, u_xdot = SX.sym("y_leader", N_DOF), SX.sym("y_follower", N_DOF), SX.sym("xdot", N_DOF)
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
            z, v_ = SX.sym(f"wf_{label}_z", N_DOF), SX.sym(f"wf_{label}_v", N_DOF)
            filt[f"wf_{label}_z"], filt[f"wf_{label}_v"] = z, v_
            filt_dot[f"wf_{label}_z"], filt_dot[f"wf_{label}_v"] = v_, om**2 * (u - z) - 2 * ze * om * v_
        f_target, f_yf = filt["wf_leader_z"], filt["wf_follower_z"]
    cfg = getattr(sc.schemes, scheme_name).gains
    gains = SimpleNamespace(**{k: _gain(P, f"gains.{k}", getattr(cfg, k)) for k in scheme.matrix_gains},
                            **{k: P.scalar(f"gains.{k}") for k in scheme.scalar_gains})  # fmt: skip
    out = scheme.evaluate(model, gains, f_target, f_yf, u_xdot, obs)
    u_tau_cmd = follower.native_force(u_yf, out.tau)
    limits = P.vector("saturation.limits", N_DOF)
    u_tau = ca.fmin(ca.fmax(u_tau_cmd, -limits), limits) if sc.saturation.enabled else u_tau_cmd
    controller_states = [*scheme.state_names, *filt]
    obs = {**obs, **filt}
    obs_vec = ca.vertcat(*obs.values())
    obs_dot = ca.vertcat(*(out.state_dot[s] for s in scheme.state_names), *filt_dot.values())
    # the observer advanced over one sample with its inputs held (zero-order hold), by RK4
    obs_next = rk4(obs_dot, SX.sym("t_unused"), obs_vec, sc.dt)
    inputs, measured = ca.vertcat(u_ym, u_yf, u_xdot), ca.vertcat(y_m, y_f, xdot)

    def measured_(expr: SX) -> SX:
        return ca.substitute(expr, inputs, measured)

    y_target, tau_cmd, tau = measured_(u_target), measured_(u_tau_cmd), measured_(u_tau)

    # disturbances on the follower's plant
    extra, dist_signals = {}, []
    d = sc.disturbances
    if d.current.enabled:
        cb, ca_, cf = (P.vector("current.bias", N_DOF), P.vector("current.amplitude", N_DOF),
                       P.scalar("current.frequency"))  # fmt: skip
        extra["current"] = cb + ca_ * ca.sin(cf * t)
        extra["current_rate"] = ca_ * cf * ca.cos(cf * t)
        dist_signals.append(_rec("current", units.velocity_units, "current V_c, earth frame", extra["current"]))
    if d.force.enabled:
        fb, fa, ff, fs = (P.vector("force.bias", N_DOF), P.vector("force.amplitude", N_DOF),
                          P.scalar("force.frequency"), P.scalar("force.std"))  # fmt: skip
        extra["force"] = fb + fa * ca.sin(ff * t) + fs * W.vector("force.white", N_DOF)
        dist_signals.append(_rec("force", units.force_units, "force disturbance w, earth frame", extra["force"]))
    tau_s = SX.sym("tau", N_DOF)  # the plants see τ as an input: held over a step when sampled
    dx, dv = follower.forward(x, v, tau_s, **extra)

    target = xm if sep is None else xm + separation_offset(xm[2], sep)
    target_dot = ca.jtimes(target, xm, leader.velocity(xm, vm))
    states = [("xm", N_DOF), ("vm", N_DOF), ("x", N_DOF), ("v", N_DOF)]
    states += [(s, N_DOF) for s in controller_states]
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
         "follower position (true)", x),
        _rec("follower_velocity", units.velocity_units,
         "follower velocity, earth frame (true)", xdot),
        _rec("leader_position_estimate", units.position_units,
         "scheme's estimate of the leader position", measured_(out.leader_position_estimate)),
        _rec("leader_velocity_estimate", units.velocity_units,
         "scheme's estimate of the leader velocity", measured_(out.leader_velocity_estimate)),
        _rec("tau", units.force_units,
         "follower's commanded force after saturation, body frame", tau),
        _rec("tau_command", units.force_units,
         "follower's commanded force before saturation, body frame", tau_cmd),
    ]  # fmt: skip
    signals += [(Signal(s, N_DOF, "", f"scheme state {s}"), obs[s]) for s in scheme.state_names]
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
    step = None
    if sc.follower.sampled:
        # sampled-data controller at the step rate: τ computed at t_k and held, the observer
        # advanced by its own RK4 step with the t_k measurements held (what elsync.deploy.Follower
        # does), the plants by RK4 under the held τ
        step = ca.vertcat(ca.substitute(plants_next, tau_s, tau), measured_(obs_next))
    measurement = ca.Function("measure", [t, X, W.symbol(), P.symbol()], [y_m, y_target, y_f, xdot])
    follower_step = ca.Function("follower_step", [u_ym, u_yf, u_xdot, obs_vec, P.symbol()], [u_tau, obs_next],
                                ["y_leader", "y_follower", "xdot", "state", "p"], ["tau", "state_next"])  # fmt: skip
    init = scheme.initial_state(u_target, u_yf, u_xdot)  # the filters start on the measurements, at rest
    init |= {k: (u_target if "leader" in k else u_yf) if k.endswith("_z") else 0 * u_yf for k in filt}
    follower_init = ca.Function("follower_init", [u_ym, u_yf, u_xdot, P.symbol()],
                                [ca.vertcat(*(init[s] for s in controller_states))],
                                ["y_leader", "y_follower", "xdot", "p"], ["state"])  # fmt: skip
    return LoopSpec(
        name=f"coord_{scheme_name}" + ("" if names is None else "_subset"), key=key, t=t, X=X,
        states=states, rhs=rhs, signals=signals, params=P, exo=W, dof_names=units.dof_names, step=step,
        helpers={"leader_init": _leader_init(P, start), "measure": measurement, "scheme": scheme,
                 "follower_step": follower_step, "follower_init": follower_init,
                 "plant_step": ca.Function("plant_step", [t, Xp, tau_s, W.symbol(), P.symbol()], [plants_next]),
                 "plant_measure": ca.Function("plant_measure", [t, Xp, W.symbol(), P.symbol()],
                                              [y_m, y_f, xdot, target])},
    )  # fmt: skip


def initial_leader(spec: LoopSpec, sc: Scenario, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x0, v0 = (np.asarray(a, dtype=float).reshape(-1) for a in spec.helpers["leader_init"](p))
    if sc.leader.x0 is not None:
        x0 = np.asarray(sc.leader.x0, dtype=float)
    if sc.leader.v0 is not None:
        v0 = np.asarray(sc.leader.v0, dtype=float)
    return x0, v0
