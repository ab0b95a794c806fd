"""Named slots in a flat parameter (or per-step input) vector.

The compiled closed loop takes one parameter vector ``p`` and one per-step exogenous vector
``w``; code that builds the loop asks a :class:`Slots` for named symbols, and the numbers are
packed by name afterwards. Structure (which slots exist, diagonal or full gains) is part of the
compile-cache key; values are not, so one compile serves every run of that structure.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from elsync.errors import InputError


class Slots:
    def __init__(self, label: str) -> None:
        self.label = label
        self._slots: dict[str, tuple[int, int, tuple[int, ...]]] = {}
        self._syms: list[ca.SX] = []
        self._size = 0

    def vector(self, name: str, n: int, *, shared: bool = False) -> ca.SX:
        """A vector slot of length ``n``; ``shared``: the slot's symbol if it exists already
        (one value read by several parts, such as a current every follower is in)."""
        return self._add(name, n, (n,), shared)

    def scalar(self, name: str, *, shared: bool = False) -> ca.SX:
        return self._add(name, 1, (), shared)

    def gain(self, name: str, n: int, diagonal: bool) -> ca.SX:
        """An n×n gain: its diagonal as ``n`` numbers, or all ``n²`` entries."""
        if diagonal:
            return ca.diag(self._add(name, n, ("diag", n)))
        return ca.reshape(self._add(name, n * n, (n, n)), n, n)

    def _add(self, name: str, size: int, shape: tuple, shared: bool = False) -> ca.SX:
        if name in self._slots:
            if shared and self._slots[name][1:] == (size, shape):
                return self._syms[list(self._slots).index(name)]
            raise ValueError(f"slot {name!r} defined twice in {self.label}")
        sym = ca.SX.sym(name.replace(".", "_"), size)
        self._slots[name] = (self._size, size, shape)
        self._syms.append(sym)
        self._size += size
        return sym

    @property
    def size(self) -> int:
        return self._size

    @property
    def names(self) -> list[str]:
        return list(self._slots)

    def names_of(self, indices: tuple[int, ...]) -> tuple[str, ...]:
        """The slots holding any of these entries of the stacked vector, in slot order."""
        return tuple(name for name, (offset, size, _) in self._slots.items()
                     if any(offset <= i < offset + size for i in indices))  # fmt: skip

    def symbol(self) -> ca.SX:
        """All slots stacked in one column, the function argument."""
        return ca.vertcat(*self._syms) if self._syms else ca.SX(0, 1)

    def structure(self) -> str:
        return ";".join(f"{k}:{v[2]}" for k, v in self._slots.items())

    def pack(self, values: Mapping[str, object]) -> np.ndarray:
        """The numbers of every slot, by name, as one vector."""
        out = np.empty(self._size)
        missing = [k for k in self._slots if k not in values]  # extra values are unused slots
        if missing:
            raise InputError(f"{self.label}: no value for {', '.join(missing)}")
        for name, (offset, size, shape) in self._slots.items():
            arr = np.asarray(values[name], dtype=float)
            if shape and shape[0] == "diag":
                arr = np.diag(arr) if arr.ndim == 2 else arr
            flat = arr.reshape(-1, order="F")
            if flat.size != size:
                raise InputError(f"{self.label}: {name} needs {size} numbers, got {flat.size}")
            out[offset : offset + size] = flat
        return out

    def pack_steps(self, values: Mapping[str, np.ndarray], steps: int) -> np.ndarray:
        """Per-step inputs: each slot's value is an array (steps, size); returns (size, steps),
        laid out column by column (Fortran order, what the native code reads, so no copy). A slot
        without a value is an error (never zeros)."""
        missing = [k for k in self._slots if k not in values]
        if missing:
            raise InputError(f"{self.label}: no samples for {', '.join(missing)}")
        out = np.empty((steps, self._size)).T
        for name, (offset, size, _) in self._slots.items():
            out[offset : offset + size] = np.asarray(values[name], dtype=float).reshape(steps, size).T
        return out
