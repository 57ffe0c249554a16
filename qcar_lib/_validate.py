"""Input validation helpers: every error names the parameter, its value and what was expected."""

from __future__ import annotations

import math
from numbers import Real

import numpy as np

__all__ = ["require_finite_positive", "require_finite", "require_array", "require_choice"]


def _fmt(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def require_finite(name: str, value, unit: str = "") -> float:
    """Return ``value`` as float, or raise ValueError naming ``name`` if it is not finite real."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        raise TypeError(f"{name} must be a real number{' in ' + unit if unit else ''}; got {_fmt(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite{' (' + unit + ')' if unit else ''}; got {value!r}")
    return value


def require_finite_positive(name: str, value, unit: str = "") -> float:
    """Return ``value`` as float, or raise ValueError unless it is finite and > 0."""
    value = require_finite(name, value, unit)
    if value <= 0:
        raise ValueError(
            f"{name} must be a finite positive number{' in ' + unit if unit else ''}; got {value!r}"
        )
    return value


def require_array(name: str, value, shape: tuple, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a float array of ``shape`` (``None`` entries free), or raise ValueError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape {shape}; got {_fmt(value)}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise ValueError(f"{name} must have shape {shape}; got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {_fmt(arr.tolist())}")
    return arr


def require_choice(name: str, value, choices) -> str:
    """Return ``value`` if it is one of ``choices``, else raise ValueError listing them."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}; got {_fmt(value)}")
    return value
