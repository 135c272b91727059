"""Single-sample glitches in sensor data: found by their two large first
differences of opposite sign, and handed to the estimators as missing samples."""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["mark_spikes"]

GLITCH_FACTOR = 30.0  # times the robust scatter of the first differences


def mark_spikes(z: np.ndarray, previous: np.ndarray | None = None, *, factor: float = GLITCH_FACTOR) -> np.ndarray:
    """A copy of ``z`` (M, K) with its single-sample spikes set to NaN.

    Sample i of a sensor is a spike when both differences z[i] − z[i−1] and z[i+1] − z[i]
    exceed ``factor`` times the robust scatter of that sensor's differences in ``z``
    (1.4826 × median |Δz|: the noise and the spin lines' own slope) and have opposite
    signs: a step, a slope or the spin lines never do that, white noise at 30σ never
    does. ``previous`` (K,) is the sample before ``z`` (so its first sample can be
    tested); the last sample cannot be, having no successor here.
    """
    z = np.asarray(z, dtype=float)
    x = z if previous is None else np.vstack([np.asarray(previous, dtype=float)[None, :], z])
    if x.shape[0] < 3:
        return z.copy()
    d = np.diff(x, axis=0)
    ad = np.abs(d)
    if np.isfinite(ad).all():  # the usual case: a partition is 10x faster than a median
        scatter = 1.4826 * np.partition(ad, ad.shape[0] // 2, axis=0)[ad.shape[0] // 2]
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a sensor with no data at all
            scatter = 1.4826 * np.nanmedian(ad, axis=0)
    threshold = factor * np.where(np.isfinite(scatter) & (scatter > 0), scatter, np.inf)
    with np.errstate(invalid="ignore"):
        big = ad > threshold[None, :]
    if not big.any():
        return z.copy()
    spike = big[:-1] & big[1:] & (np.sign(d[:-1]) != np.sign(d[1:]))
    mask = np.zeros(x.shape, dtype=bool)
    mask[1:-1] = spike
    out = x.copy()
    out[mask] = np.nan
    return out[x.shape[0] - z.shape[0]:]
