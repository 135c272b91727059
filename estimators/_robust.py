"""Single-sample glitches in sensor data: found by their two large first
differences of opposite sign, and handed to the estimators as missing samples."""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import numpy as np

__all__ = ["mark_spikes", "screen_blocks", "screen_spikes"]

GLITCH_FACTOR = 30.0  # times the robust scatter of the first differences
_GROUP = 64  # blocks screened together by screen_blocks (its memory: 2 x 8 bytes a value)


def mark_spikes(z: np.ndarray, previous: np.ndarray | None = None, *, factor: float = GLITCH_FACTOR) -> np.ndarray:
    """A copy of ``z`` (M, K) with its single-sample spikes set to NaN.

    Sample i of a sensor is a spike when both differences z[i] − z[i−1] and z[i+1] − z[i]
    exceed ``factor`` times the robust scatter of that sensor's differences in ``z``
    (1.4826 × median |Δz|: the noise and the spin lines' own slope) and have
    opposite signs: a step, a slope or the spin lines never do that, white noise at 30σ
    never does. ``previous`` (K,) is the sample before ``z`` (so its first sample can be
    tested); the last sample cannot be, having no successor here.
    """
    out, _ = screen_spikes(z, previous, factor=factor)
    return out.copy() if out is z else out


def screen_spikes(z: np.ndarray, previous: np.ndarray | None = None, *,
                  factor: float = GLITCH_FACTOR) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mark_spikes` for the estimators' blocks: ``z`` itself (not a copy: do not write
    into it) when it has no spike, and which sensors have every sample.

    Returns
    -------
    marked : numpy.ndarray
        ``(M, K)`` ``z`` with its spikes set to NaN [m]; ``z`` itself when there are none.
    good : numpy.ndarray
        ``(K,)`` bool, the sensors whose samples in ``marked`` are all finite.

    The usual block (every sample finite, no difference above its threshold) costs one
    pass for the differences, a transposed copy of their magnitudes and a comparison of each
    sensor's row with a level that bounds its median from below: the largest |Δz| of a
    sensor below its threshold means no spike, and finite differences mean finite samples.
    """
    z = np.asarray(z, dtype=float)
    rows = z.shape[0] + (previous is not None)
    if rows < 3:
        return z, np.all(np.isfinite(z), axis=0)
    d = np.empty((rows - 1, z.shape[1]))
    if previous is None:
        np.subtract(z[1:], z[:-1], out=d)
    else:
        np.subtract(z[0], np.asarray(previous, dtype=float), out=d[0])
        np.subtract(z[1:], z[:-1], out=d[1:])
    mid = d.shape[0] // 2
    magnitude = np.abs(d.T, out=np.empty(d.shape[::-1]))  # (K, rows − 1): each sensor's |Δz| contiguous
    largest = magnitude.max(axis=1)
    if not np.isfinite(largest).all():  # a missing sample: the general path
        return _mark(z, previous, factor)
    # No |Δz| above its threshold factor·1.4826·median is decided without the median when
    # a level L with factor·1.4826·L >= the largest |Δz| is exceeded by at least half the
    # |Δz| (the median is then >= L): one comparison instead of a partition. L is raised by
    # 1e-12 of itself so that rounding cannot make factor·1.4826·L fall short of the largest.
    level = largest / (factor * 1.4826) * (1.0 + 1e-12)
    if (factor * (1.4826 * level) >= largest).all() and \
            ((magnitude >= level[:, None]).sum(axis=1) >= magnitude.shape[1] - mid).all():
        return z, np.ones(z.shape[1], dtype=bool)
    magnitude.partition(mid, axis=1)  # a partition, not a full median: only the middle is needed
    scatter = 1.4826 * magnitude[:, mid]
    threshold = factor * np.where(np.isfinite(scatter) & (scatter > 0), scatter, np.inf)
    if not (largest > threshold).any():
        return z, np.ones(z.shape[1], dtype=bool)
    return _mark(z, previous, factor)


def screen_blocks(z: np.ndarray, m: int, previous: np.ndarray | None = None, *,
                  factor: float = GLITCH_FACTOR) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """:func:`screen_spikes` of each block of ``m`` rows of ``z`` (the rows left over are not
    read), each with the row before it (``previous`` (K,) before the first): the same
    ``(marked, good)`` a block at a time, the usual blocks decided in groups.

    The test of the usual block (see :func:`screen_spikes`) is elementwise and its
    reductions are per block and sensor, so it is run on up to 64 blocks together, one
    NumPy call a step instead of one a step and block; a block it does not clear (a missing
    sample, a |Δz| near its threshold) goes through :func:`screen_spikes` itself.
    """
    z = np.asarray(z, dtype=float)
    blocks = z.shape[0] // m
    k = z.shape[1]
    mid = m // 2
    for g0 in range(0, blocks, _GROUP):
        count = min(_GROUP, blocks - g0)
        rows = z[g0 * m : (g0 + count) * m]
        before = previous if g0 == 0 else z[g0 * m - 1]
        if before is None or m < 2:
            clear = np.zeros(count, dtype=bool)
        else:
            d = np.empty(rows.shape)
            np.subtract(rows[0], np.asarray(before, dtype=float), out=d[0])
            np.subtract(rows[1:], rows[:-1], out=d[1:])
            magnitude = np.abs(d.reshape(count, m, k).transpose(0, 2, 1), out=np.empty((count, k, m)))
            largest = magnitude.max(axis=2)
            level = largest / (factor * 1.4826) * (1.0 + 1e-12)  # NaN (a missing sample) clears nothing
            clear = np.isfinite(largest).all(axis=1) & (factor * (1.4826 * level) >= largest).all(axis=1) \
                & ((magnitude >= level[:, :, None]).sum(axis=2) >= m - mid).all(axis=1)
        for j in range(count):
            block = rows[j * m : (j + 1) * m]
            if clear[j]:
                yield block, np.ones(k, dtype=bool)
            else:
                yield screen_spikes(block, previous if g0 + j == 0 else z[(g0 + j) * m - 1], factor=factor)


def _mark(z: np.ndarray, previous: np.ndarray | None, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The spikes of ``z`` set to NaN in a copy, whatever the data (missing samples too)."""
    x = z if previous is None else np.vstack([np.asarray(previous, dtype=float)[None, :], z])
    d = np.diff(x, axis=0)
    ad = np.abs(d)
    if np.isfinite(ad).all():
        scatter = 1.4826 * np.partition(ad, ad.shape[0] // 2, axis=0)[ad.shape[0] // 2]
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a sensor with no data at all
            scatter = 1.4826 * np.nanmedian(ad, axis=0)
    threshold = factor * np.where(np.isfinite(scatter) & (scatter > 0), scatter, np.inf)
    with np.errstate(invalid="ignore"):
        big = ad > threshold[None, :]
    if not big.any():
        out = z.copy()
    else:
        spike = big[:-1] & big[1:] & (np.sign(d[:-1]) != np.sign(d[1:]))
        mask = np.zeros(x.shape, dtype=bool)
        mask[1:-1] = spike
        marked = x.copy()
        marked[mask] = np.nan
        out = marked[x.shape[0] - z.shape[0]:]
    return out, np.all(np.isfinite(out), axis=0)
