"""Identities of code elsync did not write (a scheme or a plant of the user's own) for the
compile cache: the source of its module and the expressions it builds. Edit either (the code,
a constant it imports, a constructor argument) and the compiled loop is another one."""

from __future__ import annotations

import hashlib
import inspect
import sys

import casadi as ca

_held: dict[int, tuple[object, str]] = {}  # id → (the object, kept alive so that its id is not reused; digest)


def source_digest(module_name: str) -> str:
    """sha256 of a module's source (the module's identity where the source is not readable)."""
    module = sys.modules.get(module_name)
    try:
        return hashlib.sha256(inspect.getsource(module).encode()).hexdigest()[:16]
    except (OSError, TypeError):
        return f"id{id(module)}"


def expression_digest(inputs: list[ca.SX], outputs: list[ca.SX]) -> str:
    """sha256 of the serialized CasADi function of ``outputs`` in ``inputs``: the same numbers
    for the same expressions, whatever else differs."""
    return hashlib.sha256(ca.Function("fingerprint", inputs, outputs).serialize().encode()).hexdigest()[:16]


def held(obj: object, compute) -> str:
    """``compute()`` once per live object."""
    entry = _held.get(id(obj))
    if entry is None or entry[0] is not obj:
        entry = _held[id(obj)] = (obj, compute())
    return entry[1]
