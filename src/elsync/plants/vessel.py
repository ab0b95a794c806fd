"""Surface vessels in 3 DOF (surge, sway, yaw): ``M ν̇ + C(ν) ν + D(ν) ν = τ`` (paper eq. 58).

Positions ``x = [N, E, ψ]`` (north, east, heading) in the earth frame, body velocities
``ν = [u, v, r]``, ``ẋ = R(ψ) ν`` (eq. 59). The earth-fixed form used by the coordination laws is

    M*(x) = R M Rᵀ,   C*(x, ẋ) = R (C(ν) − M S(r)) Rᵀ,   D*(x, ẋ) = R D(ν) Rᵀ,   τ* = R τ,

with ``ν = Rᵀ ẋ`` and ``S(r)`` the skew matrix of the yaw rate.

Currents enter through the relative velocity ``ν_r = ν − ν_c`` (Fossen 2011, eq. 10.x):
``M_RB ν̇ + C_RB(ν) ν + M_A ν̇_r + C_A(ν_r) ν_r + D(ν_r) ν_r = τ``, where the current is given in
the earth frame, ``ν_c = Rᵀ V_c``, and ``ν̇_c = −S(r) ν_c + Rᵀ V̇_c`` is computed exactly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from elsync.errors import InputError
from elsync.plants.base import ELPlant, Envelope, Expr, SignalInfo

SX = ca.SX

CYBERSHIP2_SOURCE = (
    "Cybership II, 1:70 model supply vessel (L = 1.255 m, m = 23.8 kg): R. Skjetne, "
    "Ø. N. Smogeli and T. I. Fossen (2004), 'Modeling, identification, and adaptive maneuvering "
    "of Cybership II: a complete design with experiments', Modeling, Identification and "
    "Control 25(1)"
)

_INERTIA_FIELDS = ("m", "Iz", "X_udot", "Y_vdot", "Y_rdot", "N_vdot", "N_rdot")
_NONLINEAR_DAMPING_FIELDS = (
    "X_absu_u", "X_uuu", "Y_absv_v", "Y_absr_v", "Y_absv_r", "Y_absr_r",
    "N_absv_v", "N_absr_v", "N_absv_r", "N_absr_r",
)  # fmt: skip


@dataclass(frozen=True)
class Cybership2Params:
    """Parameters of the 3-DOF Cybership II model (SI units), names after Fossen's notation:
    ``X_udot`` is ``X_u̇``, ``Y_absv_v`` is ``Y_|v|v``, ``X_uuu`` is ``X_uuu`` and so on."""

    m: float = 23.8
    Iz: float = 1.76
    xg: float = 0.046
    X_udot: float = -2.0
    Y_vdot: float = -10.0
    Y_rdot: float = 0.0
    N_vdot: float = 0.0
    N_rdot: float = -1.0
    X_u: float = -0.72253
    X_absu_u: float = -1.32742
    X_uuu: float = -5.86643
    Y_v: float = -0.88965
    Y_absv_v: float = -36.47287
    Y_absr_v: float = -0.805
    Y_r: float = -7.250
    Y_absv_r: float = -0.845
    Y_absr_r: float = -3.450
    N_v: float = 0.03130
    N_absv_v: float = 3.95645
    N_absr_v: float = 0.130
    N_r: float = -1.900
    N_absv_r: float = 0.080
    N_absr_r: float = -0.750
    source: str = CYBERSHIP2_SOURCE

    def __post_init__(self) -> None:  # pragma: no mutate block
        for f in dataclasses.fields(self):
            if f.name == "source":
                continue
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise InputError(f"Cybership2Params.{f.name} must be a finite number, got {value!r}")
        if self.m <= 0 or self.Iz <= 0:
            raise InputError("Cybership2Params.m and Iz must be positive")

    def scaled_inertia(self, factor: float) -> Cybership2Params:
        """The parameters of ``M`` and ``C`` (mass, inertia, added mass) multiplied by ``factor``."""
        if not math.isfinite(factor) or factor <= 0:  # pragma: no mutate block
            raise InputError(f"inertia scale factor must be a positive number, got {factor!r}")
        return dataclasses.replace(self, **{k: getattr(self, k) * factor for k in _INERTIA_FIELDS})

    def linear_damping(self) -> Cybership2Params:
        """The same vessel with only its linear damping terms."""
        return dataclasses.replace(self, **dict.fromkeys(_NONLINEAR_DAMPING_FIELDS, 0.0))

    # ---- body-frame matrices --------------------------------------------------------------
    def M_RB(self) -> np.ndarray:  # noqa: N802
        m, xg = self.m, self.xg
        return np.array([[m, 0, 0], [0, m, m * xg], [0, m * xg, self.Iz]])

    def M_A(self) -> np.ndarray:  # noqa: N802
        return -np.array(
            [[self.X_udot, 0, 0], [0, self.Y_vdot, self.Y_rdot], [0, self.N_vdot, self.N_rdot]]
        )

    def C_RB(self, nu):  # noqa: N802
        u, v, r = nu[0], nu[1], nu[2]
        m, xg = self.m, self.xg
        return _skew3(-m * (xg * r + v), m * u)

    def C_A(self, nu):  # noqa: N802
        u, v, r = nu[0], nu[1], nu[2]
        return _skew3(self.Y_vdot * v + self.Y_rdot * r, -self.X_udot * u)

    def D(self, nu):  # noqa: N802
        u, v, r = nu[0], nu[1], nu[2]
        au, av, ar = ca.fabs(u), ca.fabs(v), ca.fabs(r)
        d11 = -self.X_u - self.X_absu_u * au - self.X_uuu * u * u
        d22 = -self.Y_v - self.Y_absv_v * av - self.Y_absr_v * ar
        d23 = -self.Y_r - self.Y_absv_r * av - self.Y_absr_r * ar
        d32 = -self.N_v - self.N_absv_v * av - self.N_absr_v * ar
        d33 = -self.N_r - self.N_absv_r * av - self.N_absr_r * ar
        return ca.vertcat(
            ca.horzcat(d11, 0, 0), ca.horzcat(0, d22, d23), ca.horzcat(0, d32, d33)
        )


def _skew3(c13, c23):
    """``[[0, 0, c13], [0, 0, c23], [−c13, −c23, 0]]``, the 3-DOF Coriolis shape."""
    return ca.vertcat(ca.horzcat(0, 0, c13), ca.horzcat(0, 0, c23), ca.horzcat(-c13, -c23, 0))


def rotation(psi):
    """``R(ψ)``, body to earth, eq. (59)."""
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def skew_r(r):
    """``S(r)`` with ``Ṙ = R S(r)``."""
    return ca.vertcat(ca.horzcat(0, -r, 0), ca.horzcat(r, 0, 0), ca.horzcat(0, 0, 0))


SHIP_SIGNALS = SignalInfo(
    dof_names=("x", "y", "psi"),
    position_units=("m", "m", "rad"),
    velocity_units=("m/s", "m/s", "rad/s"),
    force_units=("N", "N", "N m"),
)
SHIP_ENVELOPE = Envelope(x_low=(-10.0, -10.0, -np.pi), x_high=(10.0, 10.0, np.pi), xdot_max=(1.0, 1.0, 1.0))


class Vessel(ELPlant):
    """A 3-DOF surface vessel. ``M, C, D, g, J`` are the earth-fixed form; the simulation state is
    ``(x, ν)`` with body velocities, and the actuator force is the body-frame ``τ``."""

    def __init__(self, params: Cybership2Params, name: str = "cybership2") -> None:
        self.params = params
        self._Mb = SX(params.M_RB() + params.M_A())
        self._Mb_inv = SX(np.linalg.inv(params.M_RB() + params.M_A()))
        x, xd = SX.sym("x", 3), SX.sym("xdot", 3)
        R = rotation(x[2])
        nu = R.T @ xd
        Mb = SX(params.M_RB() + params.M_A())
        Cb = params.C_RB(nu) + params.C_A(nu)
        super().__init__(
            name,
            M=ca.Function("M", [x], [R @ Mb @ R.T]),
            C=ca.Function("C", [x, xd], [R @ (Cb - Mb @ skew_r(nu[2])) @ R.T]),
            D=ca.Function("D", [x, xd], [R @ params.D(nu) @ R.T]),
            g=ca.Function("g", [x], [SX.zeros(3, 1)]),
            J=ca.Function("J", [x], [R]),
            christoffel=False,
            signals=SHIP_SIGNALS,
            envelope=SHIP_ENVELOPE,
            source=params.source,
        )

    # earth-fixed products through the body frame: R (·) Rᵀ y without forming R (·) Rᵀ -----------
    def inertia_times(self, x: Expr, a: Expr) -> Expr:
        R = rotation(x[2])
        return R @ (self._Mb @ (R.T @ a))

    def coriolis_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        R = rotation(x[2])
        nu, yb = R.T @ xdot, R.T @ y
        p = self.params
        return R @ ((p.C_RB(nu) + p.C_A(nu)) @ yb - self._Mb @ (skew_r(nu[2]) @ yb))

    def damping_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        R = rotation(x[2])
        return R @ (self.params.D(R.T @ xdot) @ (R.T @ y))

    def inertia_solve(self, x: Expr, b: Expr) -> Expr:
        R = rotation(x[2])
        return R @ (self._Mb_inv @ (R.T @ b))

    # body-frame model -------------------------------------------------------------------------
    def body_forward(self, nu: Expr, tau: Expr, nu_c=None, nu_c_dot=None) -> Expr:
        """``ν̇`` of the body-frame model, with the current ``ν_c`` (body frame) and its rate."""
        p = self.params
        M_RB, M_A = SX(p.M_RB()), SX(p.M_A())
        nu_r = nu if nu_c is None else nu - nu_c
        rhs = tau - p.C_RB(nu) @ nu - p.C_A(nu_r) @ nu_r - p.D(nu_r) @ nu_r
        if nu_c_dot is not None:
            rhs = rhs + M_A @ nu_c_dot
        return ca.solve(M_RB + M_A, rhs)

    def velocity(self, x: Expr, v: Expr) -> Expr:
        return rotation(x[2]) @ v

    def native_velocity(self, x: Expr, xdot: Expr) -> Expr:
        return rotation(x[2]).T @ xdot

    def native_force(self, x: Expr, tau_generalized: Expr) -> Expr:
        return rotation(x[2]).T @ tau_generalized

    def generalized_force(self, x: Expr, tau_native: Expr) -> Expr:
        return rotation(x[2]) @ tau_native

    def forward(
        self,
        x: Expr,
        v: Expr,
        tau_native: Expr,
        force: Expr | None = None,
        current: Expr | None = None,
        current_rate: Expr | None = None,
    ) -> tuple[Expr, Expr]:
        """``(ẋ, ν̇)`` under body force ``τ``, an earth-frame force ``w`` and an earth-frame
        current ``V_c`` with rate ``V̇_c`` (paper eq. 62 is given in the inertial frame)."""
        R = rotation(x[2])
        tau = tau_native if force is None else tau_native + R.T @ force
        nu_c = nu_c_dot = None
        if current is not None:
            nu_c = R.T @ current
            nu_c_dot = -skew_r(v[2]) @ nu_c + R.T @ current_rate
        return R @ v, self.body_forward(v, tau, nu_c, nu_c_dot)


def cybership2(
    params: Cybership2Params | None = None, *, inertia_scale: float = 1.0, damping: str = "full"
) -> Vessel:
    """The Cybership II model (earth-fixed form, see :class:`Vessel`).

    ``inertia_scale`` multiplies the parameters of ``M`` and ``C``; ``damping="linear"`` keeps
    only the linear damping. Both make the *control models* of the paper's Section 4.1.
    """
    p = params or Cybership2Params()
    if damping not in ("full", "linear"):  # pragma: no mutate block
        raise InputError(f"damping must be 'full' or 'linear', got {damping!r}")
    if inertia_scale != 1.0:
        p = p.scaled_inertia(inertia_scale)
    if damping == "linear":
        p = p.linear_damping()
    return Vessel(p)
