"""Scores of estimates against truth: the truth seen through an estimator's output filter
(batch means, FIR), and the normalised estimation error squared (NEES) with its χ² band.

References: Bar-Shalom, Li & Kirubarajan (2001), Sec. 5.4 (NEES).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import numpy as np
import numpy.typing as npt
from scipy import stats

from models.validation import InputShapeError, fail, integer, positive, real

__all__ = ["filtered_truth", "nees", "nees_band", "truth_batch_average"]

_EDGE_TOLERANCE: Final[float] = 1e-6  # of the smallest sample spacing: "on an edge"


def truth_batch_average(
    time: npt.ArrayLike,
    values: npt.ArrayLike,
    starts: npt.ArrayLike,
    length: float,
    *,
    delay: float = 0.0,
) -> np.ndarray:
    """Truth averaged as a delayed batch-mean estimator sees it.

    A readout delaying the signal by ``delay`` (e.g. an anti-alias filter's group delay)
    records at ``t`` the truth at ``t − delay``.  Per batch, the samples ``t_i`` of
    ``time`` in ``[start, start + length)`` are taken and the truth, interpolated
    linearly at ``t_i − delay``, is averaged: the mean over ``[start − delay,
    start − delay + length)`` on the batch's own grid (exact for whole-sample delays).
    Samples within 1e-6 of the smallest spacing of an edge count as on it.

    Parameters
    ----------
    time : array_like
        ``(N,)`` strictly increasing sample times [s].
    values : array_like
        ``(N,)`` or ``(N, C)`` truth samples [unit] (e.g. ``p``, ``(N, 3)`` [m]).
    starts : array_like
        ``(B,)`` batch start times [s].
    length : float
        batch duration [s], > 0.
    delay : float, optional
        readout delay [s] (keyword-only).

    Returns
    -------
    numpy.ndarray
        ``(B,)`` or ``(B, C)`` batch means [unit].

    Raises
    ------
    ValueError
        on wrong shapes, a non-increasing ``time``, a batch without samples, or a
        delayed batch reaching outside ``time``.
    """
    t, v, s = _check_series(time, values, starts)
    columns = v[:, None] if v.ndim == 1 else v
    span = positive("length", length, "s")
    lag = real("delay", delay, "s")
    if s.shape[0] == 0:
        return np.empty((0,) + columns.shape[1:] if v.ndim == 2 else (0,))
    tol = _EDGE_TOLERANCE * float(np.diff(t).min())
    lo, hi = _batch_samples(t, s, span, lag, tol)
    count = hi - lo
    first, last = int(lo.min()), int(hi.max())
    samples = np.column_stack([np.interp(t[first:last] - lag, t, col) for col in columns.T])
    # Centred cumulative sums keep the rounding at the scale of the variations.
    centre = samples.mean(axis=0)
    cumulative = np.zeros((samples.shape[0] + 1, samples.shape[1]))
    np.cumsum(samples - centre, axis=0, out=cumulative[1:])
    means = (cumulative[hi - first] - cumulative[lo - first]) / count[:, None] + centre
    return means[:, 0] if v.ndim == 1 else means


def _check_series(time: npt.ArrayLike, values: npt.ArrayLike, starts: npt.ArrayLike
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``time`` (N,), ``values`` (N,) or (N, C) and ``starts`` (B,) as float arrays, checked."""
    t = np.asarray(time, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        fail("time", "shape (N,) with N >= 2", f"shape {t.shape}", InputShapeError, shown=True)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        fail("time", "finite values, strictly increasing", "a non-increasing step", shown=True)
    v = np.asarray(values, dtype=float)
    if v.ndim not in (1, 2) or v.shape[0] != t.shape[0] or not np.all(np.isfinite(v)):
        fail("values", f"finite values of shape ({t.shape[0]},) or ({t.shape[0]}, C)", f"shape {v.shape}", shown=True)
    s = np.asarray(starts, dtype=float)
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        fail("starts", "a finite array of shape (B,)", f"shape {s.shape}", shown=True)
    return t, v, s


def _batch_samples(t: np.ndarray, starts: np.ndarray, span: float, lag: float, tol: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The sample range [lo, hi) of each batch; checks that each holds a sample and that the
    delayed batches stay inside the series."""
    lo = np.searchsorted(t, starts - tol, side="left")
    hi = np.searchsorted(t, starts + span - tol, side="left")
    count = hi - lo
    if np.any(count < 1):
        b = int(np.argmax(count < 1))
        fail(f"starts[{b}]", "a batch [start, start + length) that holds a sample of time", f"{starts[b]:g} s",
             shown=True)
    shifted = t[int(lo.min()) : int(hi.max())] - lag
    if shifted.min() < t[0] - tol or shifted.max() > t[-1] + tol:
        fail("delay", f"a delay that keeps every batch inside the truth series [{t[0]:g}, {t[-1]:g}] s",
             f"{lag:g} s", shown=True)
    return lo, hi


# ------------------------------------------------------------------------------ NEES
def nees(errors: npt.ArrayLike, covariances: npt.ArrayLike) -> np.ndarray:
    """Normalised estimation error squared ``ε_i = e_iᵀ P_i⁻¹ e_i`` (``χ²_d`` if consistent).

    Computed with Cholesky factors of the symmetrised ``P_i``, not by inversion.

    Parameters
    ----------
    errors : array_like
        ``(n, d)`` errors ``x̂ − x`` [unit], or ``(n,)`` for ``d = 1``.
    covariances : array_like
        ``(n, d, d)`` or shared ``(d, d)`` positive definite covariances [unit²]; for
        ``d = 1`` also ``(n,)`` or a scalar variance.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` NEES [1].

    Raises
    ------
    ValueError
        on shapes that do not agree, non-finite values, or a covariance that is not
        positive definite (naming the first such sample).
    """
    e = np.asarray(errors, dtype=float)
    e = e[:, None] if e.ndim == 1 else e
    if e.ndim != 2 or e.shape[1] < 1:
        fail("errors", "shape (n, d) or (n,)", f"shape {e.shape}", InputShapeError, shown=True)
    n, d = e.shape
    p = np.asarray(covariances, dtype=float)
    if d == 1 and p.ndim <= 1:
        p = p.reshape(-1, 1, 1)
    p = p[None] if p.ndim == 2 else p
    if p.ndim != 3 or p.shape[1:] != (d, d) or p.shape[0] not in (1, n):
        fail("covariances", f"shape ({n}, {d}, {d}) or ({d}, {d})", f"shape {np.shape(covariances)}", InputShapeError,
             shown=True)
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(p))):
        fail("errors, covariances", "finite values", "non-finite entries", shown=True)
    sym = 0.5 * (p + np.swapaxes(p, 1, 2))
    try:
        chol = np.linalg.cholesky(sym)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(sym)[:, 0]
        bad = int(np.argmin(eig > 0.0)) if np.any(eig <= 0.0) else int(np.argmin(eig))
        fail("covariances", "positive definite matrices", f"smallest eigenvalue {eig[bad]:.3g} in sample {bad}",
             shown=True)
    y = np.linalg.solve(np.broadcast_to(chol, (n, d, d)), e[:, :, None])[:, :, 0]
    return np.sum(y * y, axis=1)


def nees_band(dof: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided χ² band of the mean NEES over ``n`` independent samples [1].

    ``n·mean(ε)`` is ``χ²_{n·dof}`` for a consistent estimator, so the band is
    ``χ²_{n·dof}((1 ∓ c)/2)/n`` for ``dof`` ≥ 1 error dimensions, ``n`` ≥ 1 samples and
    ``confidence`` c in (0, 1); errors correlated in time need a wider band.  Returns
    ``(lower, upper)``; raises ``ValueError`` on arguments out of range.
    """
    total = integer("dof", dof, minimum=1) * integer("n", n, minimum=1)
    c = real("confidence", confidence, "1")
    if not 0.0 < c < 1.0:
        fail("confidence", "a number in (0, 1)", confidence)
    return (float(stats.chi2.ppf(0.5 * (1.0 - c), total)) / n,
            float(stats.chi2.ppf(0.5 * (1.0 + c), total)) / n)


# ----------------------------------------------------------------------- compare helpers
def _filter_rows(read: Callable[[int, int], np.ndarray], h: np.ndarray, first: np.ndarray, frac: np.ndarray,
                 idx: np.ndarray, n_rows: int, rows_per_read: int) -> np.ndarray | None:
    """Rows ``idx`` of the filtered truth (the others NaN), read slice by slice: each row the
    taps ``h`` over the windows starting at ``first`` and ``first + 1``, mixed by ``frac``.
    None without a row to evaluate."""
    length = h.size
    out: np.ndarray | None = None
    for k in range(0, idx.size, max(1, int(rows_per_read))):
        rows = idx[k : k + rows_per_read]
        lo, hi = int(first[rows].min()), int(first[rows].max()) + length + 1
        x = np.asarray(read(lo, hi), dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        if out is None:
            out = np.full((n_rows, x.shape[1]), np.nan)
        win = np.lib.stride_tricks.sliding_window_view(x, length, axis=0)  # (n, C, L)
        a = win[first[rows] - lo] @ h
        b = win[first[rows] - lo + 1] @ h
        out[rows] = (1.0 - frac[rows, None]) * a + frac[rows, None] * b
    return out


def filtered_truth(
    read: Callable[[int, int], np.ndarray],
    n_samples: int,
    sample_rate: float,
    taps: npt.ArrayLike,
    times: npt.ArrayLike,
    *,
    start_time: float = 0.0,
    rows_per_read: int = 20_000,
) -> np.ndarray:
    """A truth series seen through an estimator's output filter, at the estimate times.

    Row ``i`` is ``Σ_j h_j x(t_i + (j − (L−1)/2)/fs)``, the taps ``h`` centred on
    ``t_i`` (sample positions interpolated linearly between neighbours): what an
    estimate at ``t_i`` made through that filter would show without noise.  Rows whose
    window leaves the record are NaN.  The truth is read in slices, so memory stays
    bounded for long records.

    Parameters
    ----------
    read : callable
        ``read(start, stop)`` returns truth samples ``start..stop−1`` as ``(n, C)`` [unit].
    n_samples : int
        Samples in the record [1].
    sample_rate : float
        fs [Hz], > 0.
    taps : array_like
        ``(L,)`` filter taps [1].
    times : array_like
        ``(m,)`` estimate times [s].
    start_time : float
        Time of truth sample 0 [s].
    rows_per_read : int
        Estimates evaluated per slice read [1].
    """
    fs = positive("sample_rate", sample_rate, "Hz")
    h = np.asarray(taps, dtype=float)
    if h.ndim != 1 or h.size < 1:
        fail("taps", "a non-empty 1-D array", f"shape {h.shape}", InputShapeError, shown=True)
    t = np.asarray(times, dtype=float)
    length = h.size
    pos = (t - start_time) * fs - 0.5 * (length - 1)  # window start, fractional samples
    first = np.floor(pos).astype(np.int64)
    frac = pos - first
    ok = np.isfinite(pos) & (first >= 0) & (first + length < n_samples)
    out = _filter_rows(read, h, first, frac, np.flatnonzero(ok), t.size, rows_per_read)
    if out is None:
        probe = np.asarray(read(0, min(1, n_samples)), dtype=float)
        out = np.full((t.size, 1 if probe.ndim == 1 else probe.shape[1]), np.nan)
    return out
