"""The one registry of observer schemes: the paper's two, the baselines, and any a user brings.

A scheme is a :class:`Scheme` (its contract is written there). Registered, it is usable
everywhere a packaged one is: a scenario's ``[schemes.NAME.gains]`` table (validated against
the scheme's declared gains), ``elsync.run(..., scheme=NAME)``, ``elsync run --scheme NAME``,
batches, sweeps, :class:`elsync.deploy.Follower`, ``elsync codegen`` and ``elsync check``::

    import elsync
    from elsync.schemes import Scheme, SchemeOutput, register

    class MyObserver(Scheme):           # a sketch: examples/custom_scheme.py is a whole one
        name = "mine"
        state_names = ("xi",)
        matrix_gains = ("lam", "Kp", "Kd", "L")
        ...

    register(MyObserver())

A third-party package registers its schemes without an import by its users: an entry point in
the group ``elsync.schemes`` naming a :class:`Scheme` instance, subclass, or a callable that
returns one (``[project.entry-points."elsync.schemes"] mine = "mypkg.observers:MyObserver"``),
loaded the first time the registry is read. So are the modules named in the environment
variable ``ELSYNC_PLUGINS`` (comma-separated import names, each registering its schemes when
imported): the way to reach a scheme of your own from the command line, or from the workers of a
distributed sweep, without packaging it.
"""

from __future__ import annotations

import importlib
import os
import re
import warnings
from importlib.metadata import entry_points
from types import SimpleNamespace

import casadi as ca

from elsync._fingerprint import expression_digest, held, source_digest
from elsync.errors import InputError
from elsync.observers import (
    BackwardDifference,
    DynamicObserver,
    FilteredDerivative,
    Gains,
    HighGainObserver,
    KinematicObserver,
)
from elsync.observers.baselines import certainty_equivalence
from elsync.observers.common import STATE_KINDS, Scheme, SchemeOutput, coordination_law
from elsync.observers.theorems import Condition

__all__ = [
    "PAPER_SCHEMES",
    "Condition",
    "Gains",
    "Scheme",
    "SchemeOutput",
    "certainty_equivalence",
    "check_scheme",
    "coordination_law",
    "declares_conditions",
    "fingerprint",
    "get",
    "names",
    "register",
    "unregister",
]

PAPER_SCHEMES = ("kinematic", "dynamic")
_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_registry: dict[str, Scheme] = {}
_entry_points_loaded = False
_plugin_error: str | None = None  # an ELSYNC_PLUGINS module that failed: every later use says it again


def register(scheme: Scheme, *, replace: bool = False) -> Scheme:
    """Make ``scheme`` usable everywhere by its name; ``replace``: allow a new object under a name
    already registered. The declarations are checked, and the scheme is evaluated once on a
    symbolic 3-DOF ship (:func:`check_scheme`): a broken scheme fails here, naming what is
    wrong, not deep inside a run. Returns the scheme."""
    check_scheme(scheme)
    if scheme.name in _registry and not replace and _registry[scheme.name] is not scheme:
        raise InputError(f"a scheme named {scheme.name!r} is already registered; pass replace=True to replace it")
    _registry[scheme.name] = scheme
    return scheme


def unregister(name: str) -> None:
    """Forget a registered scheme (the packaged ones included)."""
    _registry.pop(name, None)


def get(name: str) -> Scheme:
    """The registered scheme called ``name``; an unknown name is refused with the known ones."""
    if not isinstance(name, str) or name not in _schemes():
        raise InputError(f"scheme must be one of {', '.join(_schemes())}, got {name!r}")
    return _registry[name]


def names() -> tuple[str, ...]:
    """Every registered scheme's name, the packaged ones first."""
    return tuple(_schemes())


def declares_conditions(scheme: Scheme) -> bool:
    """Whether the scheme implements :meth:`Scheme.conditions` (its gains can be checked)."""
    return type(scheme).conditions is not Scheme.conditions


def _schemes() -> dict[str, Scheme]:
    global _entry_points_loaded, _plugin_error
    if _plugin_error is not None:  # (said at every use, not the first only: the registry is loaded once)
        raise InputError(_plugin_error)
    if not _entry_points_loaded:
        _entry_points_loaded = True
        for ep in entry_points(group="elsync.schemes"):
            try:
                obj = ep.load()
                obj = obj() if callable(obj) and not isinstance(obj, Scheme) else obj
                register(obj)
            except Exception as exc:  # a broken plug-in must not stop the packaged schemes
                warnings.warn(f"elsync.schemes entry point {ep.name!r} ({ep.value}) not loaded: {exc}", stacklevel=2)
        for module in filter(None, (m.strip() for m in os.environ.get("ELSYNC_PLUGINS", "").split(","))):
            try:
                importlib.import_module(module)
            except ImportError as exc:
                _plugin_error = f"ELSYNC_PLUGINS: cannot import {module!r} ({exc})"
            except InputError as exc:  # (its register() refused a scheme: the module named beside the sentence)
                _plugin_error = f"ELSYNC_PLUGINS: {module!r}: {exc}"
            except Exception as exc:  # noqa: BLE001 - the module's own error (a bug, a SyntaxError), said as such
                _plugin_error = f"ELSYNC_PLUGINS: importing {module!r} raised {type(exc).__name__}: {exc}"
            if _plugin_error is not None:
                raise InputError(_plugin_error) from None
    return _registry


class SchemeGains(SimpleNamespace):
    """A scheme's gains as attributes; one it reads without declaring it is named, with where
    it is declared (``g.omega`` was an AttributeError of SimpleNamespace)."""

    __slots__ = ("_scheme",)  # (the scheme's name beside the gains, not among them: vars(g) is the gains)

    def __init__(self, scheme: str = "", **gains) -> None:
        super().__init__(**gains)
        self._scheme = scheme

    def __reduce__(self):  # (copy, deepcopy and pickle: the scheme's name kept, SimpleNamespace's own drops it)
        return type(self), (self._scheme,), dict(vars(self))

    def __getattr__(self, name: str):
        if name.startswith("__") or name == "_scheme":
            raise AttributeError(name)
        declared = sorted(vars(self))
        raise _UndeclaredGain(f"scheme {self._scheme!r} reads the gain {name!r}, which it does not declare (its "
                              f"matrix_gains and scalar_gains: {', '.join(declared)})")  # fmt: skip


class _UndeclaredGain(InputError, AttributeError):
    """(an AttributeError too: ``getattr(g, name, default)`` and ``hasattr`` keep their meaning)"""


def _fail(scheme: object, what: str) -> InputError:
    label = getattr(scheme, "name", None) or type(scheme).__name__
    return InputError(f"scheme {label!r}: {what}")


def _names(scheme: Scheme, field: str) -> tuple[str, ...]:
    value = getattr(scheme, field)
    if not isinstance(value, tuple | list) or not all(isinstance(v, str) and v.isidentifier() for v in value):
        raise _fail(scheme, f"{field} must be a tuple of identifiers, got {value!r}")
    if len(set(value)) != len(value):
        raise _fail(scheme, f"{field} names a state or gain twice: {value!r}")
    return tuple(value)


def check_scheme(scheme: Scheme, n: int = 3) -> None:
    """Check a scheme against the :class:`Scheme` contract: its declarations, then one symbolic
    evaluation on Cybership II (``n = 3``): every state has a derivative (a discrete scheme: a
    next value) of length ``n``, and ``tau`` and the leader estimates have length ``n``."""
    if not isinstance(scheme, Scheme):
        raise _fail(scheme, "must be an instance of a subclass of elsync.schemes.Scheme")
    if not isinstance(scheme.name, str) or not _NAME.match(scheme.name):
        raise _fail(scheme, f"name must be lower case letters, digits and _, starting with a letter, "
                            f"got {scheme.name!r}")  # fmt: skip
    states = _names(scheme, "state_names")
    if not states:
        raise _fail(scheme, "state_names is empty: a scheme has at least one internal state")
    matrix, scalar = _names(scheme, "matrix_gains"), _names(scheme, "scalar_gains")
    reserved = [k for k in (*matrix, *scalar) if k.startswith(("model_", "_"))]
    if reserved:
        raise _fail(scheme, f"gain names may not start with 'model_' or '_' (the scenario schema's own): {reserved}")
    if set(matrix) & set(scalar):
        raise _fail(scheme, f"gains declared both matrix and scalar: {sorted(set(matrix) & set(scalar))}")
    extra = set(scheme.scalar_defaults) - set(scalar)
    if extra:
        raise _fail(scheme, f"scalar_defaults for undeclared scalar gains: {sorted(extra)}")
    kinds = dict(scheme.state_kinds)
    if set(kinds) - set(states):
        raise _fail(scheme, f"state_kinds names states it does not declare: {sorted(set(kinds) - set(states))}")
    unknown = {s: k for s, k in kinds.items() if k not in STATE_KINDS}
    if unknown:
        raise _fail(scheme, f"state_kinds must be one of {', '.join(map(repr, STATE_KINDS))}; got {unknown}")
    poses = _names(scheme, "pose_states")
    if set(poses) - set(states) or (poses and not scheme.pose_aware):
        raise _fail(scheme, f"pose_states must name states it declares, with pose_aware = True; got {list(poses)}")
    _check_evaluation(scheme, states, matrix, scalar, n)


def _on_a_ship(scheme: Scheme, n: int) -> tuple[list[ca.SX], dict, SchemeOutput]:
    """The scheme evaluated on a symbolic Cybership II: its inputs, initial state and output."""
    from elsync.plants import cybership2

    y, x, xdot = ca.SX.sym("y", n), ca.SX.sym("x", n), ca.SX.sym("xdot", n)
    matrix = {k: ca.SX.sym(k, n) for k in scheme.matrix_gains}
    scalar = {k: ca.SX.sym(k) for k in scheme.scalar_gains}
    g = SchemeGains(scheme.name, **{k: ca.diag(s) for k, s in matrix.items()}, **scalar)
    st = {s: ca.SX.sym(s, n) for s in scheme.state_names}
    ship = cybership2()
    init = scheme.initial_state(y, x, xdot, **({"model": ship} if scheme.pose_aware else {}))
    out = scheme.evaluate(ship, g, y, x, xdot, st, at=x, **({"h": 0.01} if scheme.discrete else {}))
    return [y, x, xdot, *matrix.values(), *scalar.values(), *st.values()], init, out


def _check_evaluation(scheme: Scheme, states: tuple[str, ...], matrix, scalar, n: int) -> None:
    try:
        _, init, out = _on_a_ship(scheme, n)
    except _UndeclaredGain:  # (already a sentence naming the scheme)
        raise
    except Exception as exc:
        raise _fail(scheme, f"evaluating it on a symbolic {n}-DOF ship failed: {type(exc).__name__}: {exc}") from exc
    if not isinstance(out, SchemeOutput):
        raise _fail(scheme, f"evaluate must return a SchemeOutput, got {type(out).__name__}")
    required = {"initial_state": init, "state_dot": out.state_dot}
    if scheme.discrete:
        required["state_next"] = out.state_next
    for label, values in required.items():
        if not isinstance(values, dict) or set(values) != set(states):
            got = sorted(values) if isinstance(values, dict) else type(values).__name__
            raise _fail(scheme, f"{label} must give every state of {states}, got {got}")
        for s, v in values.items():
            _column(scheme, f"{label}[{s!r}]", v, n)
    for label in ("tau", "leader_position_estimate", "leader_velocity_estimate"):
        _column(scheme, label, getattr(out, label), n)


def _column(scheme: Scheme, label: str, value, n: int) -> None:
    """``value`` a column of ``n`` (a row of them passed the count, then failed in the
    controller's products with CasADi's "incompatible dimensions")."""
    shape = ca.SX(value).shape
    if shape != (n, 1):
        raise _fail(scheme, f"{label} has shape {shape[0]}×{shape[1]}, expected a column of {n} (n×1)")


def fingerprint(scheme: Scheme) -> str:
    """A scheme defined outside elsync as structure: its module's source and its expressions on a
    symbolic ship (constructor arguments and imported constants included); "" for the packaged
    ones (the package's own source is in every compiled tag already)."""
    module = type(scheme).__module__
    if module.startswith("elsync."):
        return ""

    def compute() -> str:
        inputs, init, out = _on_a_ship(scheme, 3)
        outputs = [ca.SX(v) for v in (out.tau, out.leader_position_estimate, out.leader_velocity_estimate,
                                      *out.state_dot.values(), *(out.state_next or {}).values(), *init.values())]
        return source_digest(module) + expression_digest(inputs, outputs)

    return held(scheme, compute)


for _scheme in (KinematicObserver(), DynamicObserver(), HighGainObserver(), FilteredDerivative(),
                BackwardDifference()):  # fmt: skip
    _registry[_scheme.name] = _scheme  # the packaged ones: trusted (their tests check them)
