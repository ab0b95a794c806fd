"""Validated field types shared by the scenario tables (pydantic): finite numbers, per-DOF
vectors, gain values. Every scenario table is a frozen model that refuses unknown fields."""

from __future__ import annotations

import decimal
import math
import numbers
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

N_DOF = 3  # the ship's degrees of freedom; an arm's come from its model (Scenario.n)


class Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _finite(v: Any) -> Any:
    if isinstance(v, bool):  # (a bool is an int to Python; never a number here)
        raise ValueError(f"must be a number, got {str(v).lower()}")
    if isinstance(v, str | bytes):  # ("2" or "nan" in quotes: a string, not a number)
        raise ValueError(f"must be a number, got the string {v!r}")
    if isinstance(v, numbers.Number | decimal.Decimal) and not isinstance(v, numbers.Integral):
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"must be a real number, got {v!r}") from None
        if not math.isfinite(f):
            raise ValueError("must be a finite number")
        return f
    return v


Finite = Annotated[float, BeforeValidator(_finite)]
Vec3 = Annotated[list[Finite], Field(min_length=N_DOF, max_length=N_DOF)]
Vec = Annotated[list[Finite], Field(min_length=1)]  # one entry per DOF (length checked against Scenario.n)
VecOrScalar = Finite | Vec  # a scalar applies to every DOF
GainValue = Finite | list[Finite] | list[list[Finite]]
NonNeg = Annotated[Finite, Field(ge=0)]
