"""Checks of the estimators' inputs (issue 8): a bad argument raises a ValueError that names
it, says what was expected and what came, before it can reach the numerics.

NaN in ``z`` is a missing sample and is legal; ±inf is not (data-format.md: finite or NaN).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from models.sensors import DIRECTION_NORM_TOLERANCE

__all__ = ["check_sample_rate", "check_directions", "check_time", "check_samples"]


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_sample_rate(value: Any) -> float:
    """``value`` as a sample rate [Hz]: a finite real number > 0."""
    if not (_is_real(value) and math.isfinite(value) and value > 0):
        raise ValueError(f"sample_rate must be a finite number > 0 Hz, got {value!r}")
    return float(value)


def check_time(name: str, value: Any) -> float:
    """``value`` as a time or duration [s]: a finite real number."""
    if not (_is_real(value) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
    return float(value)


def _real_array(name: str, value: Any) -> np.ndarray:
    """``value`` as an array of real numbers (ints or floats), not yet converted."""
    try:
        array = np.asarray(value)
    except ValueError:  # ragged nested sequences
        raise ValueError(f"{name} must be an array of real numbers, got a ragged sequence") from None
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold real numbers, got dtype {array.dtype}")
    return array


def check_directions(value: Any) -> np.ndarray:
    """``value`` as sensor directions ``(K, 3)`` [1]: finite unit vectors, K >= 3, spanning 3-D."""
    directions = _real_array("sensor_direction", value).astype(float)
    if directions.ndim != 2 or directions.shape[1] != 3 or directions.shape[0] < 3:
        raise ValueError(f"sensor_direction must have shape (K, 3) with K >= 3, got {directions.shape}")
    finite = np.isfinite(directions).all(axis=1)
    if not finite.all():
        row = int(np.argmin(finite))
        raise ValueError(f"sensor_direction must be finite, got {directions[row].tolist()} in row {row}")
    norm = np.linalg.norm(directions, axis=1)
    off = np.abs(norm - 1.0) > DIRECTION_NORM_TOLERANCE
    if off.any():
        row = int(np.argmax(off))
        raise ValueError(f"sensor_direction must hold unit vectors (|norm - 1| <= {DIRECTION_NORM_TOLERANCE:g}), "
                         f"got norm {norm[row]:.12g} in row {row}")
    rank = int(np.linalg.matrix_rank(directions))
    if rank < 3:
        raise ValueError(f"sensor_direction must span 3-D (rank 3), got rank {rank}")
    return directions


def check_samples(value: Any, n_sensors: int) -> np.ndarray:
    """``value`` as samples ``(n, K)`` [m] of ``n_sensors`` sensors, float64: finite or NaN."""
    z = _real_array("z", value).astype(float, copy=False)
    if z.ndim != 2 or z.shape[1] != n_sensors:
        raise ValueError(f"z must have shape (n, {n_sensors}), got {z.shape}")
    infinite = np.isinf(z)
    if infinite.any():
        i, k = (int(v) for v in np.argwhere(infinite)[0])
        raise ValueError(f"z must be finite or NaN for a missing sample [m], got z[{i}, {k}] = {float(z[i, k])!r}")
    return z
