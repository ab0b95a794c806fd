"""The leader-ship closed loop written the way a user would by hand: numpy, a Python RK4 loop,
3×3 matrix operations. It is the baseline of ``bench_leader.py`` and, being written
independently of the CasADi code (hand-derived reference derivatives, body-frame model), the
oracle of ``tests/sim/test_leader.py``."""

from __future__ import annotations

import numpy as np

from elsync.plants.vessel import Cybership2Params


def _rot(psi: float) -> np.ndarray:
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


def simulate(t_end: float = 100.0, dt: float = 0.01, U: float = 0.2, w: float = 0.1, a: float = 1.0,
             Kp: np.ndarray | None = None, Kd: np.ndarray | None = None,
             p: Cybership2Params | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Leader positions and body velocities at every step, shape (steps + 1, 3) each."""
    p = p or Cybership2Params()
    Kp = np.eye(3) if Kp is None else Kp
    Kd = 2 * np.eye(3) if Kd is None else Kd

    def f(t: float, x: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = _rot(x[2])
        M, C, D = _body(p, nu)
        xdot = R @ nu
        # earth-fixed computed torque, then body force
        Ms, Cs, Ds = R @ M @ R.T, R @ (C - M @ _S(nu[2])) @ R.T, R @ D @ R.T
        xd, vd, ad = reference(t, U, w, a)
        tau = R.T @ (Ms @ (ad - Kd @ (xdot - vd) - Kp @ (x - xd)) + Cs @ xdot + Ds @ xdot)
        return xdot, np.linalg.solve(M, tau - C @ nu - D @ nu)

    steps = round(t_end / dt)
    xd0, vd0, _ = reference(0.0, U, w, a)
    x, nu = xd0.copy(), _rot(xd0[2]).T @ vd0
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
