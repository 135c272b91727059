"""Phases of long runs without loss of precision.

A 10 Hz spin sampled at 1 kHz for 1e5 s turns through 6e6 rad; forming ω·t in float64
there leaves errors of ~1e-9 rad. The phase is therefore kept in cycles and reduced
exactly: the rate per sample r is split into a head r_hi with few enough significant
bits that r_hi·i is exact for every sample index i < 2^31, whose fractional part is taken
exactly, and a small tail r_lo·i. The result is good to ~1e-15 cycles for any i < 2^31
(24 days at 1 kHz) and depends only on the index, so it is the same whatever the chunking.
"""

from __future__ import annotations

import math

import numpy as np

from .validation import fail

__all__ = ["split_rate", "wrapped_phase"]

_INDEX_BITS = 31


def split_rate(rate: float) -> tuple[float, float]:
    """Split a rate [cycles/sample] into (head, tail), head·i exact for integer i < 2^31."""
    if rate == 0.0 or not math.isfinite(rate):
        return float(rate), 0.0
    exponent = math.frexp(rate)[1]  # rate = m·2^e with 0.5 <= |m| < 1
    quantum = math.ldexp(1.0, exponent - (53 - _INDEX_BITS))
    head = math.floor(rate / quantum) * quantum
    return head, rate - head


def wrapped_phase(
    index: np.ndarray, rate: float, *, offset: float = 0.0, drift: float = 0.0
) -> np.ndarray:
    """2π·(offset + rate·i + ½·drift·i²), wrapped to [−π, π) [rad].

    Parameters
    ----------
    index : ndarray of int
        Sample indices i >= 0 (below 2^31) [1].
    rate : float
        Phase rate [cycles/sample].
    offset : float
        Phase at i = 0 [cycles].
    drift : float
        Rate of change of ``rate`` [cycles/sample²].

    Returns
    -------
    ndarray, shape of ``index``
    """
    i = np.asarray(index, dtype=np.int64)
    if i.size and (i.min() < 0 or i.max() >= 2**_INDEX_BITS):
        fail("index", f"sample indices in [0, 2^{_INDEX_BITS})", f"{i.min()}..{i.max()}", shown=True)
    f = i.astype(float)
    head, tail = split_rate(rate)
    cycles = np.modf(head * f)[0]  # exact
    cycles += tail * f
    if drift:
        cycles += 0.5 * drift * f * f
    cycles += offset
    cycles -= np.round(cycles)
    return 2.0 * np.pi * cycles
