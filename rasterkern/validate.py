"""Checks run by the Python front end before any array reaches a Numba kernel.

Numba does no bounds checking: an index out of range or a NaN that reaches a kernel can corrupt
memory or produce a silently wrong image. Every public entry point validates its input with these
helpers, and every failure is a ``ValueError`` (or ``TypeError``) naming what is wrong.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

# The kernels work in float32 (largest value ~3.4e38) and multiply scene values together, so every
# coordinate, colour, intensity and coefficient must lie within this magnitude, and the camera's
# near distance (whose inverse is the nearest depth key) at least its inverse.
MAX_MAGNITUDE = 1e30
MIN_NEAR = 1.0 / MAX_MAGNITUDE


def _unwrapped(value):
    """A 0-d numpy array of integers or floats as its one number, as numpy itself takes it (a
    reduction such as ``arr.max()`` of an array gives a scalar, ``np.asarray(0.5)`` a 0-d
    array); anything else as it is."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        return value.item()  # (a float stays a float: an integer count still refuses 64.0)
    return value


def finite_number(value, name: str) -> float:
    """``value`` (a 0-d array too) as a float; raises ValueError unless it is a finite real
    number."""
    value = _unwrapped(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def positive_number(value, name: str) -> float:
    v = finite_number(value, name)
    if not v > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def nonnegative_number(value, name: str) -> float:
    v = finite_number(value, name)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def flag(value, name: str) -> bool:
    """``value`` as a bool; raises TypeError unless it is True or False (a numpy bool too):
    a string such as "no" would otherwise count as True."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def positive_int(value, name: str) -> int:
    value = _unwrapped(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v <= 0:
        raise ValueError(f"{name} must be >= 1, got {value!r}")
    return v


def thread_count(value, name: str = "threads") -> int:
    """A number of kernel threads: an integer in 1 .. NUMBA_NUM_THREADS (no more can run)."""
    v = positive_int(value, name)
    import numba
    if v > numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"{name} must be at most {numba.config.NUMBA_NUM_THREADS} "
                         f"(NUMBA_NUM_THREADS), got {v}")
    return v


def finite_vector(value, name: str, size: int = 3) -> np.ndarray:
    """``value`` as a float64 array of shape (size,); raises unless it is finite."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise ValueError(f"{name} must have {size} components, got {value!r}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def rgb(value, name: str) -> np.ndarray:
    """A scalar or an RGB triple as a (3,) float64 array of non-negative finite values, at most
    MAX_MAGNITUDE."""
    value = _unwrapped(value)
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        arr = np.full(3, finite_number(value, name))
    else:
        arr = finite_vector(value, name, 3)
    if (arr < 0.0).any():
        raise ValueError(f"{name} must not be negative, got {value!r}")
    if (arr > MAX_MAGNITUDE).any():
        raise ValueError(f"{name} must be at most {MAX_MAGNITUDE:g} (float32 range), got {value!r}")
    return arr


def at_most(value: float, name: str, limit: float = MAX_MAGNITUDE) -> float:
    """``value`` unchanged; raises ValueError if it exceeds ``limit`` (float32 range)."""
    if value > limit:
        raise ValueError(f"{name} must be at most {limit:g} (float32 range), got {value!r}")
    return value


def coordinate(value, name: str) -> np.ndarray:
    """A finite (3,) position whose components are at most MAX_MAGNITUDE in magnitude."""
    arr = finite_vector(value, name)
    if (np.abs(arr) > MAX_MAGNITUDE).any():
        raise ValueError(f"{name} must lie within ±{MAX_MAGNITUDE:g} (float32 range), "
                         f"got {tuple(float(x) for x in arr)}")
    return arr
