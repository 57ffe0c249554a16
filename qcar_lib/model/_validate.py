"""Input validation helpers: every error names the parameter, its value and what was expected."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

__all__ = ["require_finite_positive", "require_finite", "require_array", "require_choice", "require_int", "require_index", "require_rng"]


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


def require_int(name: str, value, minimum: int = 1) -> int:
    """Return ``value`` as int, or raise TypeError (not an integer; bool is not) / ValueError (below ``minimum``)."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer >= {minimum}; got {_fmt(value)}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def require_index(name: str, value, upper: int) -> int:
    """Return ``value`` as int, or raise TypeError (not an integer) / ValueError (outside ``[0, upper)``)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer in [0, {upper}); got {value!r}")
    if not 0 <= int(value) < upper:
        raise ValueError(f"{name} must be in [0, {upper}); got {value!r}")
    return int(value)


def require_rng(rng) -> np.random.Generator:
    """Return ``rng`` if it is a :class:`numpy.random.Generator`, else raise TypeError (nothing is seeded globally)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(seed)); "
                        f"got {_fmt(rng)} of type {type(rng).__name__}")
    return rng
