"""Orientation without singularities (Remark 3): Puma arms synchronized with unit quaternions
through a full turn of the wrist and a pitch through 90°, where roll–pitch–yaw is refused; the
schemes' laws and observers checked on the recorded signals with scipy's rotations as the
oracle of every orientation error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from elsync import run
from elsync.errors import InputError
from elsync.plants import make_plant, rotations
from elsync.scenario import load_scenario
from elsync.sim.cf import error, orientation_error_angle, per_dof, pose_error
from tests.conftest import shared

pytestmark = pytest.mark.mutation

SCHEMES = ("kinematic", "dynamic")
SHORT = {"t_end": 9.0, "steady_window": [4.0, 9.0]}  # (the wrist turns 6.75 rad, the pitch passes 90° and back)


@pytest.fixture(scope=shared)
def turns():
    return {(name, s): run(f"robot/puma-{name}", scheme=s, **SHORT) for name in ("wrist-turn", "pitch")
            for s in SCHEMES}  # fmt: skip


def _rot(quaternions: np.ndarray) -> Rotation:
    """scipy rotations of (… × 4) quaternions, scalar first."""
    return Rotation.from_quat(np.roll(quaternions, -1, axis=-1))


def _error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The pose error ``[pa − pb; 2 sin(θ/2) k]`` of (time × 7) poses, ``θ k`` the rotation
    vector of ``Ra Rbᵀ`` (scipy)."""
    v = (_rot(a[:, 3:]) * _rot(b[:, 3:]).inv()).as_rotvec()
    theta = np.linalg.norm(v, axis=1, keepdims=True)
    return np.hstack([a[:, :3] - b[:, :3], 2 * np.sin(theta / 2) * v / np.where(theta > 0, theta, 1)])


def _d(a: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central differences along time (two samples at each end left zero)."""
    d = np.zeros_like(a)
    d[2:-2] = (-a[4:] + 8 * a[3:-1] - 8 * a[1:-3] + a[:-4]) / (12 * dt)
    return d


def _angular_velocity(q: np.ndarray, dt: float) -> np.ndarray:
    """``ω`` in base axes of recorded quaternions, by central differences of the rotations."""
    r = _rot(q)
    w = np.zeros((len(q), 3))
    w[1:-1] = (r[2:] * r[:-2].inv()).as_rotvec() / (2 * dt)
    return w


@pytest.mark.parametrize("scheme", SCHEMES)
def test_both_schemes_follow_the_wrist_through_a_full_turn(turns, scheme):
    """The leader's tool turns 6.75 rad about its axis (roll–pitch–yaw would wrap at 4.2 s): the
    follower's orientation error, as an angle, settles below 0.1° and its position error stays in
    the nominal circle's region; the error is continuous through the whole turn."""
    ds = turns[("wrist-turn", scheme)]
    lead = per_dof(ds, "leader_position").values
    turned = _rot(lead[:, 3:])[-1] * _rot(lead[:, 3:])[0].inv()
    assert np.ptp(ds.leader_joints.sel(joint="joint6").values) > 2 * np.pi
    assert turned.magnitude() > 0.3  # (6.75 rad: a turn and 0.47 rad)
    angle = orientation_error_angle(ds)
    assert angle.attrs["units"] == "degree"
    assert float(angle.sel(time=slice(3.0, None)).max()) < 0.1
    e = error(ds).values
    assert np.abs(np.diff(e[ds.time.values > 0.5], axis=0)).max() < 1e-4  # no jump (a wrap would be ~4)
    position = np.sqrt((e[:, :3] ** 2).sum(axis=1))
    assert position[ds.time.values > 3.0].max() < 0.015
    q = per_dof(ds, "follower_position").values[:, 3:]
    assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-12  # the arm's own, from its joints


@pytest.mark.parametrize("scheme", SCHEMES)
def test_both_schemes_follow_a_pitch_through_ninety_degrees(turns, scheme):
    ds = turns[("pitch", scheme)]
    rel = _rot(per_dof(ds, "leader_position").values[:, 3:])
    pitch = np.degrees(rel.as_euler("xyz")[:, 1])  # roll–pitch–yaw as URDF's (scipy's extrinsic xyz)
    assert np.abs(pitch).max() > 89.9  # (|pitch| ≤ 90° by definition: the tilt passes 94.5°)
    angle = orientation_error_angle(ds)
    assert float(angle.sel(time=slice(3.0, None)).max()) < 0.5
    assert np.sqrt((error(ds).values[:, :3] ** 2).sum(axis=1))[ds.time.values > 3.0].max() < 0.015


def test_the_virtual_system_s_quaternion_stays_on_the_unit_sphere(turns):
    xv = per_dof(turns[("wrist-turn", "kinematic")], "xv").values[:, 3:]
    assert np.abs(np.linalg.norm(xv, axis=1) - 1).max() < 1e-9


@pytest.mark.parametrize("name, singular", [("pitch", "pitch comes within 1° of ±90°"),
                                            ("wrist-turn", "yaw passes ±π")])  # fmt: skip
def test_roll_pitch_yaw_is_refused_with_the_singularity_named(name, singular):
    with pytest.raises(InputError, match=f"with orientation = 'rpy' the tool's {singular.replace('±', '.')}"):
        load_scenario(f"robot/puma-{name}", {"orientation": "rpy"})


def test_quaternion_and_rpy_runs_agree_where_both_represent_the_path():
    """A tilt of 0.3 rad: roll–pitch–yaw is smooth along it, and the two representations are
    two coordinate systems for the same errors, equal to first order in the error: the position
    errors differ by 4e-5 m at the start's 0.06 m and by 1e-7 m once settled; the orientation
    error angles by 0.2 % of the start's 9° and by 1e-3° once settled (the schemes act on
    roll–pitch–yaw rates in one and on ω in the other: not the same laws on a turning path)."""
    small = {"leader.reference.tilt": 0.3, "t_end": 6.0, "steady_window": [3.0, 6.0]}
    q, r = (run("robot/puma-pitch", scheme="kinematic", orientation=o, **small) for o in ("quaternion", "rpy"))
    settled = q.time.values > 1.0
    eq, er = error(q).values[:, :3], error(r).values[:, :3]
    assert np.abs(eq - er).max() < 1e-3 * np.abs(er).max()
    assert np.abs(eq - er)[settled].max() < 1e-6
    aq, ar = orientation_error_angle(q).values, orientation_error_angle(r).values
    assert ar.max() > 5.0  # (degrees: the start's transient, not zeros)
    assert np.abs(aq - ar).max() < 5e-3 * ar.max()
    assert np.abs(aq - ar)[settled].max() < 3e-3


def _recorded(turns: dict, scheme: str):
    """A robot/puma-wrist-turn run of ``scheme``, its gains, the follower's operational model,
    the step, and the recorded leader pose, follower pose, velocity, joints and torques."""
    ds = turns[("wrist-turn", scheme)]
    sc = load_scenario("robot/puma-wrist-turn")
    signals = (per_dof(ds, "leader_position_measured").values, per_dof(ds, "follower_position").values,
               per_dof(ds, "follower_velocity").values, ds.follower_joints.values, ds.tau.values)  # fmt: skip
    return ds, sc.gains(scheme), make_plant(sc.control).operational, float(ds.time[1] - ds.time[0]), signals


def _law(op, q, qd, x_dot, yr_dot, yr_ddot, s, e, g) -> np.ndarray:
    """The coordination law (20)/(32) in operational space at one recorded state, as joint
    torques: ``Jᵀ (Mx ÿr + (Cx + Dx) ẏr + gx − Kd s − Kp e)``, Cx along the measured q̇."""
    tau_x = (op.M(q) @ yr_ddot + (op.coriolis_matrix(q, qd) + op.D(q, x_dot)) @ yr_dot + op.g(q)
             - g["Kd"] @ s - g["Kp"] @ e)  # fmt: skip
    return op.arm.jacobian(q).T @ tau_x


def test_kinematic_scheme_s_states_and_law_on_the_recorded_signals(turns):
    """(10), (11), (16)–(20) on SO(3): ``ev = xv ⊖ y`` and ``e = x ⊖ xv`` by scipy, ``ż = ev``,
    the virtual system moving at ``νv = −L1 ev − L2 z`` (its position by differences, its
    angular velocity from its quaternions), and τ the law with ``ẏv = νv − Λ e``,
    ``s = ẋ − ẏv``, ``ÿv = (L1² − L2) ev + L1 L2 z − Λ (ẋ − νv)``."""
    ds, g, op, dt, (y, x, xd, joints, tau) = _recorded(turns, "kinematic")
    xv, z = per_dof(ds, "xv").values, per_dof(ds, "z").values
    ev, e = _error(xv, y), _error(x, xv)
    nu_v = -(ev @ g["L1"].T) - z @ g["L2"].T
    k = np.arange(500, ds.sizes["time"] - 3, 37)
    np.testing.assert_allclose(_d(z, dt)[k], ev[k], atol=1e-7)
    np.testing.assert_allclose(_d(xv[:, :3], dt)[k], nu_v[k, :3], atol=1e-7)
    np.testing.assert_allclose(_angular_velocity(xv[:, 3:], dt)[k], nu_v[k, 3:], atol=1e-6)
    worst = 0.0
    for i in k:
        qd = np.linalg.solve(op.arm.jacobian(joints[i]), xd[i])
        yv_dot = nu_v[i] - g["lam"] @ e[i]
        yv_ddot = (g["L1"] @ g["L1"] - g["L2"]) @ ev[i] + g["L1"] @ g["L2"] @ z[i] - g["lam"] @ (xd[i] - nu_v[i])
        want = _law(op, joints[i], qd, xd[i], yv_dot, yv_ddot, xd[i] - yv_dot, e[i], g)
        worst = max(worst, np.abs(tau[i] - want).max() / (1 + np.abs(want).max()))
    assert worst < 1e-9, worst


def test_dynamic_scheme_s_observer_and_law_on_the_recorded_signals(turns):
    """(33), (38), (32) on SO(3): ``e = x ⊖ y`` by scipy, ``ẽ = e − ê``, ``dê/dt = ŝ − Λ ê + L1 ẽ``,
    ``dŝ/dt = −Mx⁻¹ ((Cx + Dx + Kd) ŝ + Kp ê) + L2 ẽ``, the leader's estimate the pose ``ŷ``
    with ``x ⊖ ŷ = ê``, and τ the law with ``ẏ = ẋ − ŝ``, ``ÿ = −Λ dê/dt``."""
    ds, g, op, dt, (y, x, xd, joints, tau) = _recorded(turns, "dynamic")
    e_hat, s_hat = per_dof(ds, "e_hat").values, per_dof(ds, "s_hat").values
    e = _error(x, y)
    e_t = e - e_hat
    de_hat = e_hat @ -g["lam"].T + s_hat + e_t @ g["L1"].T
    k = np.arange(500, ds.sizes["time"] - 3, 37)
    np.testing.assert_allclose(_d(e_hat, dt)[k], de_hat[k], atol=1e-6)
    np.testing.assert_allclose(_error(x, per_dof(ds, "leader_position_estimate").values)[k], e_hat[k], atol=1e-10)
    worst_s = worst_tau = 0.0
    ds_hat = _d(s_hat, dt)
    for i in k:
        qd = np.linalg.solve(op.arm.jacobian(joints[i]), xd[i])
        C, D = op.coriolis_matrix(joints[i], qd), op.D(joints[i], xd[i])
        want_s = -np.linalg.solve(op.M(joints[i]), (C + D + g["Kd"]) @ s_hat[i] + g["Kp"] @ e_hat[i]) + g["L2"] @ e_t[i]
        worst_s = max(worst_s, np.abs(ds_hat[i] - want_s).max() / (1e-3 + np.abs(want_s).max()))
        want = _law(op, joints[i], qd, xd[i], xd[i] - s_hat[i], -g["lam"] @ de_hat[i], s_hat[i], e[i], g)
        worst_tau = max(worst_tau, np.abs(tau[i] - want).max() / (1 + np.abs(want).max()))
    assert worst_s < 1e-5 and worst_tau < 1e-9, (worst_s, worst_tau)


def test_what_a_quaternion_pose_refuses():
    with pytest.raises(InputError, match="control_model.orientation': 'rpy', and leader.plant's is 'quaternion'"):
        load_scenario("robot/puma-nominal", {"leader.plant.orientation": "quaternion"})
    with pytest.raises(InputError, match="noise': not with orientation = 'quaternion'"):
        load_scenario("robot/puma-noise", {"orientation": "quaternion"})
    with pytest.raises(InputError, match="needs all six outputs"):
        load_scenario("robot/planar-nominal", {"orientation": "quaternion"})
    with pytest.raises(InputError, match="a turning tool needs a 6-DOF arm"):
        load_scenario("robot/planar-nominal", {"leader.reference.spin": 1.0})
    with pytest.raises(InputError, match="scheme 'highgain' treats poses as vectors"):
        run("robot/puma-wrist-turn", scheme="highgain", t_end=0.01, steady_window=[0.0, 0.01],
            **{f"schemes.highgain.gains.{k}": 10.0 for k in ("lam", "Kp", "Kd")})
    # the scenario's orientation reaches every arm's table
    sc = load_scenario("robot/puma-wrist-turn")
    assert {sc.leader.plant.orientation, sc.follower.plant.orientation, sc.control.orientation} == {"quaternion"}


def test_the_quaternion_dataset_is_cf_and_reads_back(turns):
    ds = turns[("wrist-turn", "kinematic")]
    assert ds.pose.values.tolist() == ["x", "y", "z", "qw", "qx", "qy", "qz"]
    assert ds.dof.values.tolist() == ["x", "y", "z", "rx", "ry", "rz"]
    assert ds.follower_orientation.dims == ("time", "quaternion") and ds.follower_orientation.attrs["units"] == "1"
    assert ds.follower_position.attrs["units"] == "m" and ds.follower_angular_velocity.attrs["units"] == "rad s-1"
    assert per_dof(ds, "follower_position").dims == ("time", "pose")
    # the metrics take the recorded errors: the region is the position error's largest norm
    from elsync import metrics

    m = metrics(ds)
    e = error(ds).sel(time=slice(4.0, 9.0)).values
    assert m["coordination_error_region"] == pytest.approx(np.sqrt((e[:, :3] ** 2).sum(axis=1)).max(), rel=1e-12)
    assert m["orientation_error_region"] == pytest.approx(np.sqrt((e[:, 3:] ** 2).sum(axis=1)).max(), rel=1e-12)
    assert m["dof"] == ["x", "y", "z", "rx", "ry", "rz"]
    assert rotations.error_angle(e[:, 3:]).max() < np.radians(0.1)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_the_orientation_error_moves_as_on_so3_not_as_a_difference(turns, scheme):
    """``ė = |η| (ω − ω_t) − ½ e × (ω + ω_t)`` with ``|η| = √(1 − |e|²/4)`` on the recorded error
    (docs/theory.md), not the proofs' ``ė = ẋ − ẏ``: the difference holds ``ω_t × e``, first order
    in ``e`` times the target's rate, and is not zero on a turning path (ω ≈ 0.75 rad/s); the
    norm's rate ``d|e|²/dt = 2 |η| eᵀ Δω`` is the vector-space one up to ``|η|``."""
    ds = turns[("wrist-turn", scheme)]
    dt = float(ds.time[1] - ds.time[0])
    e = error(ds).values[:, 3:]
    w, w_t = per_dof(ds, "follower_velocity").values[:, 3:], per_dof(ds, "coordination_target_velocity").values[:, 3:]
    eta = np.sqrt(1 - (e**2).sum(axis=1, keepdims=True) / 4)
    want = eta * (w - w_t) - 0.5 * np.cross(e, w + w_t)
    k = np.arange(300, ds.sizes["time"] - 3, 11)
    np.testing.assert_allclose(_d(e, dt)[k], want[k], atol=1e-7)
    dropped = np.abs(want - (w - w_t))[k].max()
    assert dropped > 1e-4  # (what a vector-space error rate would miss, on this run)
    norm_rate = _d((e**2).sum(axis=1), dt)
    np.testing.assert_allclose(norm_rate[k], 2 * eta[k, 0] * ((w - w_t) * e).sum(axis=1)[k], atol=1e-9)


def test_the_turning_reference_is_the_rotation_it_names_and_the_leader_tracks_it():
    """``R(t) = R_c Rz(spin t) Ry(tilt sin(ω t))`` with a centre orientation of its own, spin and
    tilt together: the recorded reference quaternion is scipy's composition, its velocity's ω the
    base-axes rate of it (central differences of the rotations), and the leader, started on it
    with its own exact model, stays on it (rotation angle 1e-9 rad)."""
    from elsync import run_leader

    over = {"t_end": 3.0, "steady_window": [1.0, 3.0], "leader.reference.center": [0.5, -0.15, 0.6, 0.2, -0.3, 0.4],
            "leader.reference.tilt": 0.6, "leader.reference.tilt_omega": 0.9}  # fmt: skip
    sc = load_scenario("robot/puma-wrist-turn", over)
    ds = run_leader(sc)
    t = ds.time.values
    r = sc.leader.reference
    want = (Rotation.from_euler("xyz", r.center[3:]) * Rotation.from_rotvec(np.outer(r.spin * t, [0, 0, 1]))
            * Rotation.from_rotvec(np.outer(r.tilt * np.sin(r.tilt_omega * t), [0, 1, 0])))  # fmt: skip
    ref = per_dof(ds, "leader_reference").values
    np.testing.assert_allclose(_error(ref, np.hstack([ref[:, :3], np.roll(want.as_quat(), 1, axis=1)]))[:, 3:], 0,
                               atol=1e-12)  # fmt: skip
    w = _angular_velocity(ref[:, 3:], float(t[1] - t[0]))
    np.testing.assert_allclose(w[1:-1], per_dof(ds, "leader_velocity").values[1:-1, 3:], atol=1e-5)
    assert rotations.error_angle(_error(per_dof(ds, "leader_position").values, ref)[:, 3:]).max() < 1e-9


def test_the_leader_s_quaternion_feedback_obeys_its_error_ode():
    """Started with its wrist off (over 0.2 rad from its orientation), the leader's computed
    torque on its exact model makes its angular error obey ``dω̃/dt + Kd ω̃ + Kp e = 0``
    (ω̃ = ω − ω_d, e = q ⊖ q_d by scipy) on the recorded signals, and the error goes to
    zero: the feedback in base axes, not body axes."""
    from elsync import run_leader

    sc = load_scenario("robot/puma-wrist-turn", {"t_end": 2.0, "steady_window": [1.0, 2.0]})
    q0 = np.asarray(sc.leader.q_guess) + np.r_[0, 0, 0, 0.3, -0.2, 0.25]  # the wrist off, at rest
    ds = run_leader(sc, **{"leader.x0": q0.tolist(), "leader.v0": [0.0] * 6})
    dt = float(ds.time[1] - ds.time[0])
    e = _error(per_dof(ds, "leader_position").values, per_dof(ds, "leader_reference").values)
    w_err = per_dof(ds, "leader_velocity").values[:, 3:] - _angular_velocity(per_dof(ds, "leader_reference").values[
        :, 3:], dt)  # fmt: skip
    Kp, Kd = sc.leader.controller.Kp, sc.leader.controller.Kd
    k = np.arange(5, ds.sizes["time"] - 5, 13)
    lhs = _d(w_err, dt)[k] + Kd * w_err[k] + Kp * e[k, 3:]
    assert np.abs(lhs).max() < 1e-3 * Kp * np.abs(e[:, 3:]).max(), np.abs(lhs).max()
    assert rotations.error_angle(e[:1, 3:])[0] > 0.2 and rotations.error_angle(e[-1:, 3:])[0] < 1e-4


def test_the_recorded_estimation_error_is_the_estimate_s_from_the_target(turns):
    for scheme in SCHEMES:
        ds = turns[("wrist-turn", scheme)]
        want = _error(per_dof(ds, "leader_position_estimate").values, per_dof(ds, "coordination_target").values)
        np.testing.assert_allclose(error(ds, "estimation").values, want, atol=1e-12)
        # the same error computed from the recorded poses (what `elsync leader` and figures use)
        again = pose_error(ds, "follower_position", "coordination_target").values
        np.testing.assert_allclose(again, error(ds).values, atol=1e-12)
        np.testing.assert_allclose(again, _error(per_dof(ds, "follower_position").values,
                                                 per_dof(ds, "coordination_target").values), atol=1e-12)  # fmt: skip


def test_the_deployed_follower_and_its_c_take_the_quaternion_pose(tmp_path):
    """``Follower.step(t, y_leader, q, qdot)`` with the leader's 7-number pose gives the sampled
    run's τ, and the generated C (``y_leader[7]``, ``xv[7]``) gives Python's to 1e-12."""
    import shutil
    import subprocess

    from elsync.deploy import Follower, codegen

    short = {"t_end": 0.3, "steady_window": [0.1, 0.3], "follower.sampled": True}
    ds = run("robot/puma-wrist-turn", scheme="kinematic", **short)
    f = Follower(load_scenario("robot/puma-wrist-turn", short), "kinematic")
    assert f.sizes == (7, 6, 6)
    with pytest.raises(InputError, match="y_leader must be a vector of length 7"):
        f.step(0.0, np.zeros(6), np.zeros(6), np.zeros(6))
    with pytest.raises(InputError, match=r"y_leader's orientation \[0.0, 0.0, 0.0, 0.0\] is no rotation"):
        f.step(0.0, [0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0], np.zeros(6), np.zeros(6))  # (blamed on the state)
    y, q = per_dof(ds, "leader_position_measured").values, ds.follower_joints.values
    arm = make_plant(load_scenario("robot/puma-wrist-turn").follower.plant)
    rows = []
    for k in range(ds.sizes["time"] - 1):
        qd = np.linalg.solve(arm.jacobian(q[k]), per_dof(ds, "follower_velocity").values[k])
        tau = f.step(float(ds.time[k]), y[k], q[k], qd)
        np.testing.assert_allclose(tau, per_dof(ds, "tau").values[k], rtol=1e-8, atol=1e-8)
        rows.append((float(ds.time[k]), y[k], q[k], qd, tau))
    f.restore(f.state())  # (a state of 7 + 6 numbers and a 7-number last pose round-trips)
    if shutil.which("cc") is None:
        return
    codegen(f, tmp_path)
    header = (tmp_path / "elsync_follower_api.h").read_text()
    assert "y_leader[7]" in header and "xv[7]" in header and "z[6]" in header
    subprocess.run(["make", "-C", str(tmp_path), "CFLAGS=-O2 -Wall -Werror"], check=True, capture_output=True)
    lines = "\n".join(" ".join(f"{v:.17g}" for v in (t, *a, *b, *c)) for t, a, b, c, _ in rows)
    out = subprocess.run([str(tmp_path / "follower")], input=lines, capture_output=True, text=True, check=True)
    c_tau = np.array([[float(v) for v in line.split()[1:]] for line in out.stdout.splitlines()])
    np.testing.assert_allclose(c_tau, np.array([r[4] for r in rows]), rtol=0, atol=1e-12)
