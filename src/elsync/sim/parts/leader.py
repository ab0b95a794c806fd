"""The leader: its reference, its computed-torque tracking controller, its plant.

Reads: the leader's native states ``xm``, ``vm``. Slots: ``reference.*`` (by kind),
``leader.controller.Kp``, ``leader.controller.Kd``. Produces: the state derivatives, the leader's
output (an arm's pose), its recorded signals, and its default initial state (on its reference at
t = 0). The follower never reads any of it but the output, through its measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from elsync.control.leader import computed_torque, path_reference, sine_reference, turning_reference
from elsync.plants.registry import Platform, plant_from_key
from elsync.sim.loop import Signal
from elsync.sim.parts.context import Context, pose_record, record
from elsync.sim.resolve import LeaderStructure

SX = ca.SX


@dataclass
class Leader:
    platform: Platform
    xm: SX
    vm: SX
    rhs: tuple[SX, SX]  # (ẋm, v̇m)
    output: SX  # the coordination coordinates of the leader (an arm's pose of its joints)
    velocity: SX  # its velocity in those coordinates (an arm's [ṗ; ω] with quaternion orientation)
    signals: list[tuple[Signal, SX]]
    start: tuple[SX, SX]  # the reference at t = 0: position and (native) velocity

    def initial_function(self, ctx: Context) -> ca.Function:
        """The default initial state from the parameters (built once every slot exists)."""
        return ca.Function("leader_init", [ctx.P.symbol()], list(self.start))


def build(cfg: LeaderStructure, ctx: Context, n: int) -> Leader:
    P, t = ctx.P, ctx.t
    xm, vm = SX.sym("xm", n), SX.sym("vm", n)
    plat = Platform.of_plant(plant_from_key(cfg.plant))
    plant, units = plat.plant, plat.model.signals
    kind, _, turning = cfg.reference.partition("+")
    quaternion = plat.model.pose_size != n
    if kind == "sine":
        U, varpi, amp = (P.scalar(f"reference.{k}") for k in ("U", "varpi", "amplitude"))
        xd, xd_dot, xd_ddot = sine_reference(t, U, varpi, amp)
    elif kind in ("circle", "eight"):
        center, radius = P.vector("reference.center", n), P.scalar("reference.radius")
        omega = P.scalar("reference.omega")
        xd, xd_dot, xd_ddot = path_reference(t, kind, center, radius, omega)
        if turning or quaternion:
            turn = [P.scalar(f"reference.{k}") for k in ("spin", "tilt", "tilt_omega")] if turning else []
            xd, xd_dot, xd_ddot = turning_reference(t, (xd, xd_dot, xd_ddot), quaternion, *turn)
    else:
        xd, xd_dot, xd_ddot = P.vector("reference.position", n), SX.zeros(n), SX.zeros(n)
        if quaternion:  # (a pose held: its roll–pitch–yaw as a quaternion)
            xd, xd_dot, xd_ddot = turning_reference(t, (xd, xd_dot, xd_ddot), True)
    Kp, Kd = (P.gain(f"leader.controller.{k}", n, diagonal=diag) for k, diag in cfg.gains)
    x_out, xm_dot = plat.output(xm), plat.output_velocity(xm, vm)
    at = ca.vertcat(xm, vm) if plat.arm else xm  # (an arm's model along its joints' own velocity)
    tau = plat.native_force(xm, computed_torque(plat.model, x_out, xm_dot, xd, xd_dot, xd_ddot, Kp, Kd, at=at))
    dxm, dvm = plant.forward(xm, vm, tau)
    frame = "operational space" if plat.arm else "earth frame"
    pose_units, pose_dims = pose_record(plat)
    signals = [
        record("leader_reference", pose_units, "leader's own reference (unknown to the follower)", xd, pose_dims),
        record("leader_position", pose_units, "leader position (true)", x_out, pose_dims),
        record("leader_velocity", units.velocity_units, f"leader velocity, {frame} (true)", xm_dot),
        record("leader_tau", plant.signals.force_units,
               "leader's actuator force, " + ("joint torques" if plat.arm else "body frame"), tau,
               ("joint",) if plat.arm else ("dof",)),
    ]  # fmt: skip
    if plat.arm:
        signals.append((Signal("leader_joints", n, plant.signals.position_units, "leader joint angles",
                               ("joint",)), xm))  # fmt: skip
        start = (ca.substitute(xd, t, 0), ca.substitute(xd_dot, t, 0))  # joints by inverse kinematics
    else:
        start = (ca.substitute(xd, t, 0), ca.substitute(plant.native_velocity(xd, xd_dot), t, 0))
    return Leader(plat, xm, vm, (dxm, dvm), x_out, xm_dot, signals, start)
