"""Checks of the estimators' inputs, in the one grammar of :mod:`models.validation`
(``name: expected …, got …``): a bad argument is refused, naming it, before it reaches the
numerics.

NaN in ``z`` is a missing sample and is legal; ±inf is not (data-format.md: finite or NaN).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.sensors import DIRECTION_NORM_TOLERANCE
from models.validation import (
    InputShapeError,
    InputValueError,
    choice,
    fail,
    positive,
    real,
    real_array,
    unit_vectors,
)

__all__ = ["check_block", "check_sample_rate", "check_samples", "check_sensor_direction", "check_time", "check_window",
           "per_channel"]

MIN_BLOCK_SAMPLES = 16  # fewest samples in a block or batch: a fit of a few harmonics needs more


def check_sample_rate(value: Any) -> float:
    """``value`` as a sample rate [Hz]: a finite real number > 0."""
    return positive("sample_rate", value, "Hz")


def check_time(name: str, value: Any) -> float:
    """``value`` as a time or duration [s]: a finite real number."""
    return real(name, value, "s")


def check_sensor_direction(value: Any) -> np.ndarray:
    """``value`` as sensor directions ``(K, 3)`` [1]: finite unit vectors, K >= 3, spanning 3-D
    (a copy: the caller's array may change afterwards)."""
    return np.array(unit_vectors("sensor_direction", value, DIRECTION_NORM_TOLERANCE, minimum_rows=3,
                                 span_3d=True))


def check_samples(value: Any, n_sensors: int) -> np.ndarray:
    """``value`` as samples ``(n, K)`` [m] of ``n_sensors`` sensors, float64: finite or NaN."""
    return real_array("z", value, (None, n_sensors), "m", allow_nan=True)


def check_block(duration: float, sample_rate: float) -> int:
    """Samples in a block of ``duration`` [s] at ``sample_rate`` [Hz]: at least
    :data:`MIN_BLOCK_SAMPLES`."""
    samples = round(duration * sample_rate)
    if samples < MIN_BLOCK_SAMPLES:
        fail("block_duration", f"at least {MIN_BLOCK_SAMPLES} samples per block at {sample_rate:g} Hz",
             f"{samples} samples ({duration:g} s)", InputValueError, shown=True)
    return samples


def check_window(window: Any) -> str:
    """``window`` as a spectral window name: ``"hann"`` or ``"kaiser"``."""
    return choice("window", window, ("hann", "kaiser"))


def per_channel(name: str, value: Any, channels: int, unit: str) -> np.ndarray:
    """``value`` as ``(channels,)`` finite values > 0 [``unit``]: a scalar or one per channel."""
    arr = real_array(name, value, finite=False)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != channels):
        fail(name, f"a scalar or shape ({channels},)", f"shape {arr.shape}", InputShapeError, shown=True)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        fail(name, f"finite values > 0 {unit}", value)
    return np.broadcast_to(arr, (channels,)).astype(float)
