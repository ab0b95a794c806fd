"""The Cybership II closed loops written the way a user would by hand: numpy, a Python RK4 loop,
3×3 matrix operations, straight from the paper's equations (hand-derived reference derivatives,
body-frame model). Independent of the CasADi code, they are the baselines of the benchmarks and
the oracles of ``tests/sim``."""

from __future__ import annotations

import numpy as np

from elsync.plants.vessel import Cybership2Params


def rot(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _S(r: float) -> np.ndarray:
    return np.array([[0.0, -r, 0.0], [r, 0.0, 0.0], [0.0, 0.0, 0.0]])


def _body(p: Cybership2Params, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v, r = nu
    M = np.array([[p.m - p.X_udot, 0, 0], [0, p.m - p.Y_vdot, p.m * p.xg - p.Y_rdot],
                  [0, p.m * p.xg - p.N_vdot, p.Iz - p.N_rdot]])  # fmt: skip
    c13 = -(p.m - p.Y_vdot) * v - (p.m * p.xg - p.Y_rdot) * r
    c23 = (p.m - p.X_udot) * u
    C = np.array([[0, 0, c13], [0, 0, c23], [-c13, -c23, 0]])
    au, av, ar = abs(u), abs(v), abs(r)
    D = np.array([
        [-p.X_u - p.X_absu_u * au - p.X_uuu * u * u, 0, 0],
        [0, -p.Y_v - p.Y_absv_v * av - p.Y_absr_v * ar, -p.Y_r - p.Y_absv_r * av - p.Y_absr_r * ar],
        [0, -p.N_v - p.N_absv_v * av - p.N_absr_v * ar, -p.N_r - p.N_absv_r * av - p.N_absr_r * ar],
    ])  # fmt: skip
    return M, C, D


def reference(t: float, U: float, w: float, a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    E, E1, E2, E3 = a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t), -a * w**3 * np.cos(w * t)
    q = U * U + E1 * E1
    psi, psi1 = np.arctan2(E1, U), U * E2 / q
    psi2 = U * (E3 * q - E2 * 2 * E1 * E2) / q**2
    return np.array([U * t, E, psi]), np.array([U, E1, psi1]), np.array([0.0, E2, psi2])


def simulate_leader(t_end: float = 100.0, dt: float = 0.01, U: float = 0.2, w: float = 0.1, a: float = 1.0,
             Kp: np.ndarray | None = None, Kd: np.ndarray | None = None,
             p: Cybership2Params | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Leader positions and body velocities at every step, shape (steps + 1, 3) each."""
    p = p or Cybership2Params()
    Kp = np.eye(3) if Kp is None else Kp
    Kd = 2 * np.eye(3) if Kd is None else Kd

    def f(t: float, x: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = rot(x[2])
        M, C, D = _body(p, nu)
        xdot = R @ nu
        # earth-fixed computed torque, then body force
        Ms, Cs, Ds = R @ M @ R.T, R @ (C - M @ _S(nu[2])) @ R.T, R @ D @ R.T
        xd, vd, ad = reference(t, U, w, a)
        tau = R.T @ (Ms @ (ad - Kd @ (xdot - vd) - Kp @ (x - xd)) + Cs @ xdot + Ds @ xdot)
        return xdot, np.linalg.solve(M, tau - C @ nu - D @ nu)

    steps = round(t_end / dt)
    xd0, vd0, _ = reference(0.0, U, w, a)
    x, nu = xd0.copy(), rot(xd0[2]).T @ vd0
    xs, nus = np.empty((steps + 1, 3)), np.empty((steps + 1, 3))
    for k in range(steps + 1):
        xs[k], nus[k] = x, nu
        t = k * dt
        k1x, k1v = f(t, x, nu)
        k2x, k2v = f(t + dt / 2, x + dt / 2 * k1x, nu + dt / 2 * k1v)
        k3x, k3v = f(t + dt / 2, x + dt / 2 * k2x, nu + dt / 2 * k2v)
        k4x, k4v = f(t + dt, x + dt * k3x, nu + dt * k3v)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        nu = nu + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return xs, nus


def earth(p: Cybership2Params, x: np.ndarray, xdot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M*, C*, D* of the earth-fixed form."""
    R = rot(x[2])
    nu = R.T @ xdot
    M, C, D = _body(p, nu)
    return R @ M @ R.T, R @ (C - M @ _S(nu[2])) @ R.T, R @ D @ R.T


def loop_blocks(sc, scheme: str):
    """The three blocks of the coordination loop as numpy functions:
    ``leader(t, [xm, vm]) -> d[xm, vm]``, ``controller(t, xm, x, xdot, obs) -> (tau_body, d obs)``
    and ``follower(x, v, tau_body) -> d[x, v]``."""
    p = Cybership2Params()
    ref = sc.leader.reference
    U, w, a = ref.U, ref.varpi, ref.amplitude
    Kpl, Kdl = np.diag(sc.leader.controller.Kp), np.diag(sc.leader.controller.Kd)
    g = sc.gains(scheme)
    L1, L2, lam, Kp, Kd = g["L1"], g["L2"], g["lam"], g["Kp"], g["Kd"]

    def law(x, xdot, yr_dot, yr_ddot, s, e):  # (20) / (32)
        M, C, D = earth(p, x, xdot)
        return M @ yr_ddot + C @ yr_dot + D @ yr_dot - Kd @ s - Kp @ e

    def controller(t, xm, x, xdot, obs):
        o1, o2 = obs[:3], obs[3:]
        R = rot(x[2])
        if scheme == "kinematic":
            xv, z = o1, o2
            ev = xv - xm
            xv_dot = -L1 @ ev - L2 @ z
            e = x - xv
            e_dot = xdot - xv_dot
            yv_dot = xv_dot - lam @ e
            s = xdot - yv_dot
            yv0_ddot = (L1 @ L1 - L2) @ ev + L1 @ L2 @ z - lam @ e_dot
            return R.T @ law(x, xdot, yv_dot, yv0_ddot, s, e), np.concatenate([xv_dot, ev])
        e_hat, s_hat = o1, o2
        e = x - xm
        et = e - e_hat
        M, C, D = earth(p, x, xdot)
        de = s_hat - lam @ e_hat + L1 @ et
        ds = -np.linalg.solve(M, (C + D + Kd) @ s_hat + Kp @ e_hat) + L2 @ et
        return R.T @ law(x, xdot, xdot - s_hat, -lam @ de, s_hat, e), np.concatenate([de, ds])

    def follower(x, v, tau):
        Mb, Cb, Db = _body(p, v)
        return np.concatenate([rot(x[2]) @ v, np.linalg.solve(Mb, tau - Cb @ v - Db @ v)])

    def leader(t, Xl):
        xm, vm = Xl[:3], Xl[3:]
        Rm = rot(xm[2])
        xm_dot = Rm @ vm
        Mm, Cm, Dm = earth(p, xm, xm_dot)
        xd, vd, ad = reference(t, U, w, a)
        tau_m = Rm.T @ (Mm @ (ad - Kdl @ (xm_dot - vd) - Kpl @ (xm - xd)) + Cm @ xm_dot + Dm @ xm_dot)
        return follower(xm, vm, tau_m)

    xd0, vd0, _ = reference(0.0, U, w, a)
    xm0, vm0 = xd0, rot(xd0[2]).T @ vd0
    x0 = np.asarray(sc.follower.x0, dtype=float)
    v0 = np.zeros(3) if sc.follower.v0 is None else np.asarray(sc.follower.v0, dtype=float)
    obs0 = np.concatenate([xm0, np.zeros(3)] if scheme == "kinematic" else [x0 - xm0, np.zeros(3)])
    return leader, controller, follower, np.concatenate([xm0, vm0, x0, v0, obs0])


def simulate_coordination(sc, scheme: str) -> dict[str, np.ndarray]:
    """Leader and follower positions and the follower's body force at every step (RK4)."""
    leader, controller, follower, X = loop_blocks(sc, scheme)

    def f(t, X):
        xm, x, v = X[0:3], X[6:9], X[9:12]
        xdot = rot(x[2]) @ v
        tau, dobs = controller(t, xm, x, xdot, X[12:])
        return np.concatenate([leader(t, X[:6]), follower(x, v, tau), dobs]), tau

    steps = round(sc.t_end / sc.dt)
    dt = sc.dt
    out = {k: np.empty((steps + 1, 3)) for k in ("leader_position", "follower_position", "tau")}
    for k in range(steps + 1):
        t = k * dt
        k1, tau = f(t, X)
        out["leader_position"][k], out["follower_position"][k], out["tau"][k] = X[0:3], X[6:9], tau
        k2, _ = f(t + dt / 2, X + dt / 2 * k1)
        k3, _ = f(t + dt / 2, X + dt / 2 * k2)
        k4, _ = f(t + dt, X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out
