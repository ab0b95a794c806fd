"""The follower's controller: separation, wave filter, observer scheme, coordination law,
saturation, written once on its own input symbols.

Reads: the measured leader position ``y_leader`` and the follower's own measurements (a ship's
measured position ``y_follower`` and velocity ``xdot``; an arm's joint angles ``q`` and rates
``qdot``, its pose and operational velocity following from them), nothing else. Slots (under
``prefix``): ``follower.separation`` (a nonzero separation), ``wave_filter.omega``, ``.zeta``,
``gains.<name>`` for the scheme's declared gains, ``saturation.limits``, an arm's
``control_model.friction`` (its model's ``[Fv; Fs]``) and ``control_model.inertia_scale``
(:func:`~elsync.plants.registry.plant_key`).
States: the scheme's,
then the wave filter's. Produces the actuator force (native: a ship's body frame, an arm's joint
torques) before and after saturation, the states' derivatives and their value one sample on,
the leader estimates and the initial state.

The loop embeds a :class:`Controller` with the measurements substituted for its inputs;
:class:`elsync.deploy.Follower`, ``elsync codegen`` and the UDP follower build it alone.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import casadi as ca

from elsync import schemes
from elsync.errors import InputError
from elsync.plants.registry import Platform, plant_config, plant_from_key
from elsync.sim.blocks import saturate, separation_offset, wave_filter_rates
from elsync.sim.integrate import rk4
from elsync.sim.parts.context import Context
from elsync.sim.resolve import ControllerStructure

SX = ca.SX


@dataclass
class Controller:
    """A follower controller, as CasADi expressions of its inputs, states and parameters.

    ``inputs``/``input_names``: ``y_leader`` then the follower's own measurements; ``state``:
    every controller state stacked (``states``: their names and sizes); ``tau``: the force after
    saturation, ``tau_command`` before; ``state_dot``: the states' derivatives (continuous
    time); ``state_next``: their value one sample on with the inputs held (an RK4 step of
    ``state_dot``, a discrete scheme's own update); ``initial``: the states at t = 0 from the
    first measurements (the filters on them, at rest). ``platform``: the control model as the
    loop builds it (an arm of six joints or more holds its friction and its masses' scale as
    symbols, which these expressions have as the slots ``control_model.friction`` and
    ``control_model.inertia_scale``: evaluate it symbolically only)."""

    config: ControllerStructure
    scheme: schemes.Scheme
    platform: Platform
    inputs: tuple[SX, ...]
    input_names: tuple[str, ...]
    states: tuple[tuple[str, int], ...]
    state: SX
    state_by_name: dict[str, SX]
    tau: SX
    tau_command: SX
    state_dot: SX
    state_next: SX
    initial: SX
    target: SX  # the coordination target the scheme is given: y_leader shifted by the separation
    position_estimate: SX
    velocity_estimate: SX
    at: SX  # the configuration the control model is evaluated at (an arm's joints)

    def step_function(self, p: SX) -> ca.Function:
        """``follower_step(y_leader, own…, state, p) -> (tau, state_next)``."""
        return ca.Function("follower_step", [*self.inputs, self.state, p], [self.tau, self.state_next],
                           [*self.input_names, "state", "p"], ["tau", "state_next"])  # fmt: skip

    def initial_function(self, p: SX) -> ca.Function:
        """``follower_init(y_leader, own…, p) -> state``."""
        return ca.Function("follower_init", [*self.inputs, p], [self.initial],
                           [*self.input_names, "p"], ["state"])  # fmt: skip


def build(cfg: ControllerStructure, ctx: Context, n: int, prefix: str = "") -> Controller:
    """The controller of ``cfg``, its slots created in ``ctx.P`` under ``prefix``."""
    P = ctx.P
    scheme = schemes.get(cfg.scheme)
    control = Platform.of_plant(plant_from_key(cfg.plant))
    if scheme.discrete and not cfg.sampled:
        raise InputError(f"scheme {cfg.scheme!r} is a discrete-time estimator: set follower.sampled = true")
    if scheme.discrete and cfg.wave_filter:
        raise InputError(f"scheme {cfg.scheme!r} does not take the wave filter (a continuous-time filter)")
    n_pose = control.model.pose_size  # (an arm's position and quaternion: 7 for its 6 DOFs)
    if n_pose != n and not scheme.pose_aware:
        raise InputError(f"scheme {cfg.scheme!r} treats poses as vectors (it does not declare pose_aware = True), "
                         "and this arm's pose holds a quaternion: write the scheme with model.difference, "
                         "model.subtract and model.pose_rate, or run it with orientation = 'rpy' where the path "
                         "allows it")  # fmt: skip
    u_ym = SX.sym("y_leader", n_pose)
    if cfg.arm:
        u_q, u_qd = SX.sym("q", n), SX.sym("qdot", n)
        own, own_names = (u_q, u_qd), ("q", "qdot")
        # the model at the joints and their measured velocity (Cx along the arm's own motion)
        u_yf, u_xdot, u_at = control.output(u_q), control.output_velocity(u_q, u_qd), ca.vertcat(u_q, u_qd)
    else:
        u_yf, u_xdot = SX.sym("y_follower", n_pose), SX.sym("xdot", n)
        own, own_names = (u_yf, u_xdot), ("y_follower", "xdot")
        u_at = u_yf
    sizes = {s: n_pose if s in scheme.pose_states else n for s in scheme.state_names}
    obs = {s: SX.sym(s, sizes[s]) for s in scheme.state_names}
    sep = P.scalar(prefix + "follower.separation") if cfg.separation else None
    u_target = u_ym if sep is None else u_ym + separation_offset(u_ym[2], sep)
    # wave filter (Section 4.4): a second-order low-pass on both measured positions, the scheme
    # sees its output z
    filt: dict[str, SX] = {}
    filt_dot: dict[str, SX] = {}
    f_target, f_yf = u_target, u_yf
    if cfg.wave_filter:
        om, ze = P.scalar(prefix + "wave_filter.omega"), P.scalar(prefix + "wave_filter.zeta")
        for label, u in (("leader", u_target), ("follower", u_yf)):
            z, v_ = SX.sym(f"wf_{label}_z", n), SX.sym(f"wf_{label}_v", n)
            filt[f"wf_{label}_z"], filt[f"wf_{label}_v"] = z, v_
            filt_dot[f"wf_{label}_z"], filt_dot[f"wf_{label}_v"] = wave_filter_rates(u, z, v_, om, ze)
        f_target, f_yf = filt["wf_leader_z"], filt["wf_follower_z"]
    gains = schemes.SchemeGains(scheme.name, **{k: P.gain(f"{prefix}gains.{k}", n, diagonal=d) for k, d in cfg.gains},
                                **{k: P.scalar(f"{prefix}gains.{k}") for k in cfg.scalar_gains})  # fmt: skip
    extra = {"h": cfg.dt} if scheme.discrete else {}
    try:
        out = scheme.evaluate(control.model, gains, f_target, f_yf, u_xdot, obs, at=u_at, **extra)
    except RuntimeError as exc:  # (CasADi's: a scheme of one's own written for another number of DOFs)
        if type(scheme).__module__.startswith("elsync."):
            raise  # (a packaged scheme's failure is elsync's, not bad input)
        last = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        reason = re.sub(r"^\S*\.(?:hpp|cpp|h):\d+: ", "", last)  # (CasADi's source location off; the rest kept)
        raise InputError(f"scheme {scheme.name!r}: its evaluate() failed on this {n}-DOF plant "
                         f"({control.plant.name}): {reason}") from exc  # fmt: skip
    tau_cmd = control.native_force(u_at, out.tau)
    slot = getattr(control.plant, "friction_slot", None)  # (a large arm's friction: a slot; Fs = 0 when off)
    if plant_config(cfg.plant).compensate_static_friction or slot is not None:
        tau_cmd = tau_cmd + control.plant.static_friction(u_qd)  # Remark 2: compensated apart from D
    tau = saturate(tau_cmd, P.vector(prefix + "saturation.limits", n)) if cfg.saturation else tau_cmd
    names = (*scheme.state_names, *filt)
    by_name = {**obs, **filt}
    state = ca.vertcat(*by_name.values())
    state_dot = ca.vertcat(*(out.state_dot[s] for s in scheme.state_names), *filt_dot.values())
    # the observer advanced over one sample with its inputs held (zero-order hold), by RK4; a
    # discrete-time estimator by its own update
    if scheme.discrete:
        state_next = ca.vertcat(*(out.state_next[s] for s in scheme.state_names))
    else:
        state_next = rk4(state_dot, SX.sym("t_unused"), state, cfg.dt)
    model_kw = {"model": control.model} if scheme.pose_aware else {}
    init = scheme.initial_state(u_target, u_yf, u_xdot, **model_kw)  # the filters start on the measurements, at rest
    init |= {k: (u_target if "leader" in k else u_yf) if k.endswith("_z") else 0 * u_yf for k in filt}
    outputs = {"tau": tau, "tau_command": tau_cmd, "state_dot": state_dot, "state_next": state_next,
               "initial": ca.vertcat(*(init[s] for s in names)), "position_estimate": out.leader_position_estimate,
               "velocity_estimate": out.leader_velocity_estimate}  # fmt: skip
    slots = getattr(control.plant, "slots", {})  # (a large arm's friction, masses' scale)
    if slots:  # (all outputs in one substitution: what they share stays shared)
        values = [P.vector(prefix + "control_model." + name, symbol.numel()) for name, symbol in slots.items()]
        outputs = dict(zip(outputs, ca.substitute(list(outputs.values()), list(slots.values()), values), strict=True))
    return Controller(
        config=cfg, scheme=scheme, platform=control, inputs=(u_ym, *own), input_names=("y_leader", *own_names),
        states=tuple((s, sizes.get(s, n)) for s in names), state=state, state_by_name=by_name, target=u_target,
        at=u_at, **outputs,
    )  # fmt: skip
