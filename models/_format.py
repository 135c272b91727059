"""Formatting of received values in error messages (private)."""

from __future__ import annotations

import numpy as np


def show_value(value: object) -> str:
    """Readable form of a received value for error messages (numpy scalars unwrapped)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        return np.array2string(value, threshold=12)
    return repr(value)
