"""Small shared helpers to validate numeric input and to build gain matrices."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

from elsync.errors import InputError

ArrayLike = float | Sequence[float] | Sequence[Sequence[float]] | np.ndarray


def is_whole(value: object) -> bool:
    """A whole number (numpy's included), and not a boolean (an int to Python)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def is_finite_real(value: object) -> bool:
    """A finite real number (numpy's included), and not a boolean (an int to Python)."""
    return not isinstance(value, bool | np.bool_) and isinstance(value, numbers.Real) and math.isfinite(value)


def as_vector(value: ArrayLike, n: int, field: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``n`` or raise naming ``field``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{field} must be a list of {n} numbers, got {value!r}") from None
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (n,):
        raise InputError(f"{field} must have length {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{field} must be finite, got {arr.tolist()}")
    return arr


def square(n: int) -> str:
    """"a 3x3 matrix", "an 8x8 matrix": the article as the number is said."""
    return f"{'an' if str(n).startswith('8') or n in (11, 18) else 'a'} {n}x{n} matrix"


def gain_matrix(value: ArrayLike, n: int, field: str) -> np.ndarray:
    """A gain given as a scalar (× I), a vector (diagonal) or a full matrix, as an n×n array.

    Raises :class:`InputError` naming ``field`` unless the result is finite, symmetric and
    positive definite.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{field} must be a number, a list of {n} numbers or {square(n)}"
        ) from None
    if arr.ndim == 0:
        mat = float(arr) * np.eye(n)
    elif arr.shape == (n,):
        mat = np.diag(arr)
    elif arr.shape == (n, n):
        mat = arr.copy()
    else:
        raise InputError(
            f"{field} must be a number, a list of {n} numbers or {square(n)}, "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(mat)):
        raise InputError(f"{field} must be finite, got {mat.tolist()}")
    if arr.ndim < 2:  # diagonal: its eigenvalues are its entries (eigvalsh's too, up to entries beyond 1e±150)
        lam_min = float(arr.min())
    else:
        if np.abs(mat - mat.T).max() > 1e-12 * max(1.0, np.abs(mat).max()):
            raise InputError(f"{field} must be symmetric, got {mat.tolist()}")
        lam_min = float(np.linalg.eigvalsh(mat).min())
    if lam_min <= 0.0:
        raise InputError(
            f"{field} must be positive definite, its smallest eigenvalue is {lam_min:.6g}"
        )
    return mat


def is_diagonal(mat: np.ndarray) -> bool:
    """True when ``mat`` has no non-zero off-diagonal entry."""
    return bool(np.all(mat == np.diag(np.diag(mat))))
