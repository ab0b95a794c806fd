"""Euler–Lagrange plants.

A plant is ``M(x) ẍ + C(x, ẋ) ẋ + D(x, ẋ) ẋ + g(x) = τ``  (paper eq. 3, with ``d = D ẋ``, eq. 4),
written in generalized (for ships: earth-fixed) coordinates ``x``, together with the kinematics
``ẋ = J(x) ν`` (eq. 7). Every matrix is a CasADi function: called with CasADi symbols it returns
symbols (that is how observers and controllers are assembled), called with numbers it returns
numpy arrays.

Simulation integrates a plant in its *native* state ``(x, v)``: ``v = ẋ`` for a plain plant, the
body-fixed ``ν`` for a vessel (so that currents enter through the relative velocity). The
coordination laws only ever see the generalized form.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from elsync._arrays import is_whole, square
from elsync.errors import InputError

SX = ca.SX
Expr = ca.SX | ca.MX


def _is_symbolic(value: object) -> bool:
    """CasADi in (symbols, or DM while a law is evaluated numerically): CasADi out."""
    return isinstance(value, ca.SX | ca.MX | ca.DM)


@dataclass(frozen=True)
class Envelope:
    """Ranges of positions and velocities over which properties are sampled (uniform boxes)."""

    x_low: tuple[float, ...]
    x_high: tuple[float, ...]
    xdot_max: tuple[float, ...]

    def sample(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi, vm = (np.asarray(a, dtype=float) for a in (self.x_low, self.x_high, self.xdot_max))
        x = rng.uniform(lo, hi, size=(count, lo.size))
        xdot = rng.uniform(-vm, vm, size=(count, vm.size))
        return x, xdot


def _check_dofs(n: object, where: str) -> int:
    if not is_whole(n) or n < 1:
        raise InputError(f"{where}: n must be the plant's number of DOFs, a whole number ≥ 1, got {n!r}")
    return int(n)


def _check_envelope(envelope: Envelope, n: int) -> None:
    """The envelope's boxes as the properties' sampling needs them (a NaN bound sampled NaN
    states, on which every property "held"; x_high below x_low, numpy's "low > high")."""
    if not isinstance(envelope, Envelope):
        raise InputError(f"envelope must be an elsync.plants.Envelope, got a {type(envelope).__name__}")
    bounds = {}
    for field in ("x_low", "x_high", "xdot_max"):
        try:
            value = np.asarray(getattr(envelope, field), dtype=float)
        except (TypeError, ValueError):
            value = np.array(np.nan)
        if value.shape != (n,) or not np.all(np.isfinite(value)):
            raise InputError(f"envelope.{field} must be {n} finite numbers, one per DOF, "
                             f"got {getattr(envelope, field)!r}")  # fmt: skip
        bounds[field] = value
    lo, hi, vm = bounds["x_low"], bounds["x_high"], bounds["xdot_max"]
    with np.errstate(over="ignore"):
        finite = np.all(np.isfinite(hi - lo)) and np.all(np.isfinite(2 * vm))
    if not finite:
        raise InputError(f"envelope: the ranges must be finite (x_high - x_low, 2 xdot_max: uniform samples of "
                         f"them), got x_low = {envelope.x_low!r}, x_high = {envelope.x_high!r}, "
                         f"xdot_max = {envelope.xdot_max!r}")  # fmt: skip
    if np.any(hi < lo):
        raise InputError(f"envelope.x_high must be ≥ x_low in every DOF, got x_low = {envelope.x_low!r}, "
                         f"x_high = {envelope.x_high!r}")  # fmt: skip
    if np.any(vm < 0):
        raise InputError(f"envelope.xdot_max must be ≥ 0 in every DOF, got {envelope.xdot_max!r}")


@dataclass(frozen=True)
class SignalInfo:
    """Names and units of a plant's degrees of freedom; ``pose_names``, ``pose_units``: the
    components of its pose where the pose is not a vector of its DOFs (an arm's position and
    quaternion; default: the DOFs and ``position_units``)."""

    dof_names: tuple[str, ...]
    position_units: tuple[str, ...]
    velocity_units: tuple[str, ...]
    force_units: tuple[str, ...]
    pose_names: tuple[str, ...] = ()
    pose_units: tuple[str, ...] = ()

    @property
    def pose(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(names, units)`` of the pose's components."""
        return (self.pose_names, self.pose_units) if self.pose_names else (self.dof_names, self.position_units)


class ELPlant:
    """An Euler–Lagrange plant ``M ẍ + C ẋ + D ẋ + g = τ``.

    Parameters
    ----------
    name:
        Short identifier, used in cache keys and results.
    M, C, D, g, J:
        CasADi functions ``M(x)``, ``C(x, ẋ)``, ``D(x, ẋ)`` (n×n), ``g(x)`` (n) and ``J(x)`` (n×n).
    christoffel:
        True when ``C`` is built from the Christoffel symbols of ``M`` (property P3 then applies).
    signals, envelope:
        Names/units of the DOFs, and the box of states used by the property checker.
    source:
        Where the model and its numbers come from.

    Notes
    -----
    Construction samples ``M`` at seeded states of the envelope and refuses a matrix that is not
    symmetric positive definite.
    """

    def __init__(
        self,
        name: str,
        *,
        M: ca.Function,
        C: ca.Function,
        D: ca.Function,
        g: ca.Function,
        J: ca.Function,
        christoffel: bool,
        signals: SignalInfo,
        envelope: Envelope,
        source: str = "",
    ) -> None:
        self.name = name
        # pragma: no mutate start (input validation: tests/plants check its messages)
        for label, fun in (("M", M), ("C", C), ("D", D), ("g", g), ("J", J)):
            if not isinstance(fun, ca.Function):  # (a plant's own M method, a lambda: from_lagrangian builds them)
                raise InputError(f"{label} must be a casadi.Function, got a {type(fun).__name__}; "
                                 "ELPlant.from_expressions or from_lagrangian builds them from expressions")
        self.n = int(M.size1_out(0))
        for label, fun, n_in in (("M", M, 1), ("C", C, 2), ("D", D, 2), ("g", g, 1), ("J", J, 1)):
            if fun.n_in() != n_in:
                raise InputError(f"{label} must take {n_in} argument(s), it takes {fun.n_in()}")
            for i in range(n_in):
                if fun.size_in(i) != (self.n, 1):
                    raise InputError(
                        f"{label} argument {i} must be a vector of length {self.n}, "
                        f"got shape {fun.size_in(i)}"
                    )
            want = (self.n, 1) if label == "g" else (self.n, self.n)
            if fun.size_out(0) != want:
                raise InputError(f"{label} must return shape {want}, got {fun.size_out(0)}")
        if not isinstance(signals, SignalInfo):  # (a list, say: "object has no attribute dof_names")
            raise InputError(f"signals must be an elsync.plants.SignalInfo, got a {type(signals).__name__}")
        if len(signals.dof_names) != self.n:
            raise InputError(f"signals.dof_names must name {self.n} DOFs")
        _check_envelope(envelope, self.n)
        # pragma: no mutate end
        self._M, self._C, self._D, self._g, self._J = M, C, D, g, J
        self.christoffel = christoffel
        self.signals = signals
        self.envelope = envelope
        self.source = source
        self._validate_inertia()

    # ---- the matrices: symbolic in, symbolic out; numbers in, numpy out -------------------
    def M(self, x):  # noqa: N802 - the paper's name
        """Inertia matrix ``M(x)``."""
        return self._call(self._M, (x,), ("x",))

    def C(self, x, xdot):  # noqa: N802
        """Coriolis–centripetal matrix ``C(x, ẋ)``."""
        return self._call(self._C, (x, xdot), ("x", "xdot"))

    def D(self, x, xdot):  # noqa: N802
        """Damping matrix ``D(x, ẋ)``, with ``d(x, ẋ) = D(x, ẋ) ẋ``."""
        return self._call(self._D, (x, xdot), ("x", "xdot"))

    def g(self, x):
        """Potential (gravity/restoring) forces ``g(x)``."""
        return self._call(self._g, (x,), ("x",))

    def J(self, x):  # noqa: N802
        """Kinematic Jacobian ``J(x)`` of ``ẋ = J(x) ν``."""
        return self._call(self._J, (x,), ("x",))

    def _call(self, fun: ca.Function, args: tuple, names: tuple[str, ...]):
        if any(_is_symbolic(a) for a in args):
            return fun(*args)
        vals = []
        for a, nm in zip(args, names, strict=True):
            arr = np.asarray(a, dtype=float)
            if arr.shape != (self.n,):
                raise InputError(f"{nm} must be a 1-D array of length {self.n}, got shape {arr.shape}")
            vals.append(arr)
        out = np.asarray(fun(*vals), dtype=float)
        return out.reshape(-1) if out.shape[1] == 1 else out

    # ---- matrix-vector products, for assembling laws (symbolic) -------------------------------
    # The laws only ever need M a, C y, D y and M⁻¹ b; a plant with structure (a vessel's
    # rotation of constant body matrices) overrides these to skip forming the n×n matrices.
    def inertia_times(self, x: Expr, a: Expr) -> Expr:
        """``M(x) a``."""
        return self.M(x) @ a

    def coriolis_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        """``C(x, ẋ) y``."""
        return self.C(x, xdot) @ y

    def damping_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        """``D(x, ẋ) y``."""
        return self.D(x, xdot) @ y

    def inertia_solve(self, x: Expr, b: Expr) -> Expr:
        """``M(x)⁻¹ b``."""
        return ca.solve(self.M(x), b)

    # ---- the pose ---------------------------------------------------------------------------
    # A plant's pose is a vector of its n DOFs here (a ship's position and heading, an arm's
    # roll–pitch–yaw pose), so that differences and rates are those of vectors; a plant whose
    # pose is not (an arm's position and unit quaternion) overrides the four below, and the
    # schemes and the leader's controller go through them (``Scheme.pose_aware``).
    @property
    def pose_size(self) -> int:
        """The number of the pose's components (n for a vector pose)."""
        return self.n

    def difference(self, a: Expr, b: Expr) -> Expr:
        """The error of pose ``a`` from pose ``b`` as a vector of n DOFs: ``a − b`` here."""
        return a - b

    def subtract(self, a: Expr, e: Expr) -> Expr:
        """The pose ``b`` with ``difference(a, b) = e``: ``a − e`` here."""
        return a - e

    def pose_rate(self, x: Expr, xdot: Expr) -> Expr:
        """The rate of the pose's components at pose ``x`` under the velocity ``xdot``: ``xdot``
        here."""
        return xdot

    # ---- native simulation form -----------------------------------------------------------
    def velocity(self, x: Expr, v: Expr) -> Expr:
        """Generalized velocity ``ẋ`` from the native velocity ``v`` (here ``v = ẋ``)."""
        return v

    def native_velocity(self, x: Expr, xdot: Expr) -> Expr:
        """Native velocity from ``ẋ`` (inverse of :meth:`velocity`)."""
        return xdot

    def native_force(self, x: Expr, tau_generalized: Expr) -> Expr:
        """Actuator force in native coordinates from a generalized force (identity here)."""
        return tau_generalized

    def generalized_force(self, x: Expr, tau_native: Expr) -> Expr:
        """Generalized force from a native actuator force (identity here)."""
        return tau_native

    def forward(
        self, x: Expr, v: Expr, tau_native: Expr, force: Expr | None = None, **_: Expr
    ) -> tuple[Expr, Expr]:
        """Native state derivative ``(ẋ, v̇)`` under actuator force ``tau_native`` and an
        external generalized ``force``: ``ẍ = M⁻¹ (τ + w − C ẋ − D ẋ − g)``."""
        rhs = tau_native - self.coriolis_times(x, v, v) - self.damping_times(x, v, v) - self.g(x)
        if force is not None:
            rhs = rhs + force
        return v, self.inertia_solve(x, rhs)

    # ---- construction checks ----------------------------------------------------------------
    def _validate_inertia(self) -> None:  # pragma: no mutate block
        rng = np.random.default_rng(12345)
        xs, _ = self.envelope.sample(rng, 16)
        for x in np.vstack([np.zeros(self.n), xs]):
            Mx = np.asarray(self._M(x), dtype=float)
            if not np.all(np.isfinite(Mx)):
                raise InputError(f"M(x) of plant '{self.name}' is not finite at x = {x.round(3).tolist()}")
            scale = max(1.0, float(np.abs(Mx).max()))
            if np.abs(Mx - Mx.T).max() > 1e-10 * scale:
                raise InputError(
                    f"M(x) of plant '{self.name}' is not symmetric at x = {x.round(3).tolist()}"
                )
            lam = float(np.linalg.eigvalsh(0.5 * (Mx + Mx.T)).min())
            if lam <= 0.0:
                raise InputError(
                    f"M(x) of plant '{self.name}' is not positive definite at "
                    f"x = {x.round(3).tolist()} (smallest eigenvalue {lam:.6g})"
                )

    def __repr__(self) -> str:  # pragma: no mutate block
        return f"ELPlant(name={self.name!r}, n={self.n}, christoffel={self.christoffel})"

    # ---- factories --------------------------------------------------------------------------
    @classmethod
    def from_expressions(
        cls,
        name: str,
        n: int,
        *,
        M: Callable[[SX], SX],
        C: Callable[[SX, SX], SX],
        D: Callable[[SX, SX], SX] | None = None,
        g: Callable[[SX], SX] | None = None,
        J: Callable[[SX], SX] | None = None,
        christoffel: bool = False,
        signals: SignalInfo | None = None,
        envelope: Envelope | None = None,
        source: str = "",
    ) -> ELPlant:
        """A plant from explicit expressions, each a function building a CasADi expression from
        the symbols ``x`` (and ``xdot``). Omitted ``D``, ``g`` are zero and ``J`` is ``I``."""
        n = _check_dofs(n, "from_expressions")
        x, xd = SX.sym("x", n), SX.sym("xdot", n)
        funs = plant_functions(
            n,
            x,
            xd,
            M(x),
            C(x, xd),
            D(x, xd) if D else SX.zeros(n, n),
            g(x) if g else SX.zeros(n, 1),
            J(x) if J else SX.eye(n),
        )
        return cls(
            name,
            **funs,
            christoffel=christoffel,
            signals=default_signals(n) if signals is None else signals,
            envelope=default_envelope(n) if envelope is None else envelope,
            source=source,
        )

    @classmethod
    def from_lagrangian(
        cls,
        name: str,
        n: int,
        *,
        inertia: Callable[[SX], SX],
        potential: Callable[[SX], SX] | None = None,
        dissipation: Callable[[SX, SX], SX] | None = None,
        J: Callable[[SX], SX] | None = None,
        signals: SignalInfo | None = None,
        envelope: Envelope | None = None,
        source: str = "",
    ) -> ELPlant:
        """A plant from its energies: kinetic ``½ ẋᵀ M(x) ẋ``, potential ``V(x)`` and the
        dissipation function ``F(x, ẋ)``.

        ``C`` comes from the Christoffel symbols of the first kind,
        ``C_ij = Σ_k ½ (∂M_ij/∂x_k + ∂M_ik/∂x_j − ∂M_jk/∂x_i) ẋ_k``, ``g = ∂V/∂x`` and
        ``d = ∂F/∂ẋ``, all by exact automatic differentiation. ``D`` is the secant matrix
        ``D(x, ẋ) = ∫₀¹ ∂d/∂ẋ(x, σẋ) dσ``, so that ``D ẋ = d(ẋ) − d(0)`` (eq. 4 needs ``d(0) = 0``);
        the integral is taken by 4-point Gauss–Legendre quadrature, exact for damping that is
        polynomial in ``σ`` along the ray up to degree 8 (linear, quadratic ``|v| v``, cubic).
        """
        n = _check_dofs(n, "from_lagrangian")
        x, xd = SX.sym("x", n), SX.sym("xdot", n)
        Mx = inertia(x)
        Cx = christoffel_matrix(Mx, x, xd)
        gx = ca.gradient(potential(x), x) if potential else SX.zeros(n, 1)
        if dissipation:
            d = ca.gradient(dissipation(x, xd), xd)
            Dx = secant_matrix(d, xd)
        else:
            Dx = SX.zeros(n, n)
        funs = plant_functions(n, x, xd, Mx, Cx, Dx, gx, J(x) if J else SX.eye(n))
        return cls(
            name,
            **funs,
            christoffel=True,
            signals=default_signals(n) if signals is None else signals,
            envelope=default_envelope(n) if envelope is None else envelope,
            source=source,
        )


def christoffel_matrix(Mx: SX, x: SX, xd: SX) -> SX:
    """``C(x, ẋ)`` from the Christoffel symbols of the first kind of ``M(x)``."""
    n = x.numel()
    dM = [ca.reshape(ca.jacobian(ca.vec(Mx), x)[:, k], n, n) for k in range(n)]  # ∂M/∂x_k
    Cx = SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            Cx[i, j] = sum(0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * xd[k] for k in range(n))
    return ca.simplify(Cx)


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)


def secant_matrix(d: SX, xd: SX) -> SX:
    """``∫₀¹ ∂d/∂ẋ(σẋ) dσ`` by Gauss–Legendre quadrature on [0, 1]."""
    jac = ca.jacobian(d, xd)
    out = 0
    for node, weight in zip(_GL_NODES, _GL_WEIGHTS, strict=True):
        sigma = 0.5 * (node + 1.0)
        out = out + 0.5 * weight * ca.substitute(jac, xd, sigma * xd)
    return out


def plant_functions(n: int, x: SX, xd: SX, Mx, Cx, Dx, gx, Jx, free: bool = False) -> dict[str, ca.Function]:
    """``M, C, D, g, J`` as functions of ``x`` (and ``ẋ``); ``free``: they may hold other
    symbols (a loop's parameters, see :class:`~elsync.plants.arm.Arm`'s ``friction_symbols``)."""

    def fn(label: str, args: Sequence[SX], expr) -> ca.Function:
        expr = SX(expr)
        if label != "g" and expr.shape != (n, n):  # pragma: no mutate block
            raise InputError(f"{label} must be {square(n)}, got shape {expr.shape}")
        if label == "g" and expr.shape not in ((n, 1), (1, n)):  # pragma: no mutate block
            raise InputError(f"g must be a vector of length {n}, got shape {expr.shape}")
        return ca.Function(label, list(args), [ca.vec(expr) if label == "g" else expr], {"allow_free": free})

    return {
        "M": fn("M", [x], Mx),
        "C": fn("C", [x, xd], Cx),
        "D": fn("D", [x, xd], Dx),
        "g": fn("g", [x], gx),
        "J": fn("J", [x], Jx),
    }


def default_signals(n: int) -> SignalInfo:  # pragma: no mutate block
    return SignalInfo(
        dof_names=tuple(f"q{i + 1}" for i in range(n)),
        position_units=("rad",) * n,
        velocity_units=("rad/s",) * n,
        force_units=("N m",) * n,
    )


def default_envelope(n: int) -> Envelope:
    return Envelope(x_low=(-np.pi,) * n, x_high=(np.pi,) * n, xdot_max=(2.0,) * n)
