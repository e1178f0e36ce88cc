"""Parameter checks shared by the bead-model modules: each returns the value as a float or raises a
ValueError that names the parameter and the offending value."""
from __future__ import annotations

import math


def finite(name: str, value) -> float:
    """``float(value)`` if it is a finite number, else ValueError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {name}={value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {name}={value!r}")
    return v


def positive(name: str, value) -> float:
    """``float(value)`` if it is a finite number > 0, else ValueError naming ``name``."""
    v = finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be positive, got {name}={value!r}")
    return v
