"""Sensor layouts and readout geometry of the MGRS housing (paper Sec. V.A, VII.A).

The MGRS reads the test-mass (TM) mass-centre position with K optical displacement
sensors looking at the sphere from the housing.  Sensor k points along the unit vector
``ŝ^k`` from the geometric centre of the housing; its output contains ``p · ŝ^k``
(Eq. 23), where ``p`` is the vector from the TM mass centre to the housing centre.

Conventions
-----------
* A *layout* is a ``(K, 3)`` float array of unit vectors in the housing frame, one row per
  sensor; the layouts themselves are built in :mod:`models.layouts`.
* ``S`` is the geometry matrix of Eq. 24 (rows ``ŝ^kᵀ``), ``S†`` its pseudo-inverse
  (Eq. 25), so that ``p̂ = S† z₀``.
* Sensor histories ``z`` are ``(N, K)`` arrays [m]: time along axis 0.

The science and calibration modes of Sec. V.A combine each opposing pair ``(a, b)``:
half the difference keeps ``p · ŝ_a`` and the odd shape harmonics, half the sum cancels
``p`` and keeps the even ones, because ``Y_lm(-n̂) = (-1)^l Y_lm(n̂)``.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
import numpy.typing as npt

from .validation import InputShapeError, InputTypeError, fail, per_channel, positive, real_array, vector_rows

__all__ = [
    "DIRECTION_NORM_TOLERANCE",
    "geometry_matrix",
    "pseudo_inverse",
    "mc_noise_floor",
    "layout_anisotropy",
    "opposing_pairs",
    "science_mode",
    "calibration_mode",
    "science_geometry_matrix",
]

DIRECTION_NORM_TOLERANCE: Final[float] = 1e-6
"""Largest accepted deviation from 1 of the norm of a sensor direction that comes from
outside (a data file's ``sensor_direction``, a caller of the estimators) [1].

A norm off by ε scales the projection ``p · ŝ^k`` by ε: at |p| ≈ 300 nm (paper §III) 1e-6
gives 0.3 pm, a tenth of the 3 pm/√Hz sensor noise, and it admits directions written with
six decimals.  Looser than ``UNIT_NORM_TOLERANCE``, which is for layouts
computed here, not typed in a lab."""


# ---------------------------------------------------------------------- geometry, floor
def geometry_matrix(sensor_direction: npt.ArrayLike) -> np.ndarray:
    """Geometry matrix ``S`` with rows ``ŝ^kᵀ`` (Eq. 24).

    Parameters
    ----------
    sensor_direction : array_like
        ``(K, 3)`` unit sensor directions ŝ^k [1].

    Returns
    -------
    numpy.ndarray
        ``S``, ``(K, 3)`` [1], a float copy.

    Raises
    ------
    ValueError
        if ``sensor_direction`` is not a finite ``(K, 3)`` array.
    """
    return vector_rows("sensor_direction", sensor_direction).copy()


def pseudo_inverse(S: npt.ArrayLike) -> np.ndarray:
    """Least-squares pseudo-inverse ``S†`` such that ``p̂ = S† z₀`` (Eq. 25).

    Computed with ``numpy.linalg.lstsq`` (SVD), not by inverting ``SᵀS``.

    Parameters
    ----------
    S : array_like
        ``(K, 3)`` geometry matrix [1] of rank 3.

    Returns
    -------
    numpy.ndarray
        ``S†``, ``(3, K)`` [1].

    Raises
    ------
    ValueError
        if ``S`` is not a finite ``(K, 3)`` array of rank 3.
    """
    s = vector_rows("S", S)
    solution, _, rank, _ = np.linalg.lstsq(s, np.eye(s.shape[0]), rcond=None)
    if rank < 3:
        fail("S", "rank 3", f"rank {rank}", shown=True)
    return solution


def mc_noise_floor(S: npt.ArrayLike, asd: float | npt.ArrayLike) -> np.ndarray:
    """Per-axis mass-centre noise floor of ``p̂ = S† z₀`` for independent sensor noise.

    ``floor_i = sqrt(Σ_k S†_ik² asd_k²)``, which for equal ``asd`` is
    ``asd · sqrt(diag((SᵀS)⁻¹))``; isotropic layouts (``SᵀS = K/3 I``) give
    ``asd · sqrt(3/K)``.

    Parameters
    ----------
    S : array_like
        ``(K, 3)`` geometry matrix [1].
    asd : float or array_like
        one-sided sensor noise ASD [m/√Hz], scalar or ``(K,)``, ≥ 0.

    Returns
    -------
    numpy.ndarray
        ``(3,)`` one-sided ASD of each component of ``p̂`` [m/√Hz].

    Raises
    ------
    ValueError
        if ``S`` is not of rank 3 or ``asd`` is negative, not finite or of wrong shape.
    """
    pinv = pseudo_inverse(S)
    k = pinv.shape[1]
    a = per_channel("asd", asd, k, "m/√Hz")
    return np.sqrt((pinv * pinv) @ (a * a))


def layout_anisotropy(sensor_direction: npt.ArrayLike) -> float:
    """Ratio of the largest to the smallest eigenvalue of ``SᵀS`` [1].

    1 for an isotropic layout; the worst axis's noise floor exceeds the best one's by
    the square root of this ratio.
    """
    s = vector_rows("sensor_direction", sensor_direction)
    eig = np.linalg.eigvalsh(s.T @ s)
    if eig[0] <= 0.0:
        return math.inf
    return float(eig[-1] / eig[0])


# ------------------------------------------------------------------------ pairs, modes
def opposing_pairs(sensor_direction: npt.ArrayLike, tol: float = 1e-9) -> np.ndarray:
    """Find the opposing pairs ``(a, b)`` with ``ŝ_b = -ŝ_a``.

    Parameters
    ----------
    sensor_direction : array_like
        ``(K, 3)`` sensor directions ŝ^k [1], K even.
    tol : float, optional
        largest accepted ``|ŝ_a + ŝ_b|`` for a pair [1], > 0.

    Returns
    -------
    numpy.ndarray
        ``(K/2, 2)`` int array, ``a < b`` in each row, rows sorted by ``a``.

    Raises
    ------
    ValueError
        if ``tol`` is not positive, K is odd, or a sensor has no (or more than one)
        opposite within ``tol``.
    """
    positive("tol", tol)
    d = vector_rows("sensor_direction", sensor_direction)
    k = d.shape[0]
    if k % 2:
        fail("sensor_direction", "an even number of rows for pairs", f"{k} rows", shown=True)
    dist = np.linalg.norm(d[:, None, :] + d[None, :, :], axis=2)
    match = dist <= tol
    counts = match.sum(axis=1)
    bad = np.flatnonzero(counts != 1)
    if bad.size:
        row = int(bad[0])
        fail("sensor_direction", f"opposing pairs within tol={tol:g} (one opposite per row)",
             f"{int(counts[row])} opposites of row {row} ({d[row]})", shown=True)
    partner = np.argmax(match, axis=1)
    if np.any(partner == np.arange(k)):
        row = int(np.flatnonzero(partner == np.arange(k))[0])
        fail("sensor_direction", "rows that are not their own opposite (a zero vector?)",
             f"row {row} = {d[row]}", shown=True)
    first = np.flatnonzero(np.arange(k) < partner)
    return np.column_stack([first, partner[first]]).astype(np.intp)


def _pairs(pairs: npt.ArrayLike, k: int) -> np.ndarray:
    """Sensor index pairs ``(P, 2)``, checked: integers indexing 0..k−1, each sensor once."""
    p = np.asarray(pairs)
    if not np.issubdtype(p.dtype, np.integer):
        fail("pairs", "an integer array of shape (P, 2)", f"dtype {p.dtype}", InputTypeError, shown=True)
    if p.ndim != 2 or p.shape[1] != 2:
        fail("pairs", "shape (P, 2)", f"shape {p.shape}", InputShapeError, shown=True)
    if p.size and (p.min() < 0 or p.max() >= k):
        fail("pairs", f"sensor indices 0..{k - 1}", f"values {p.min()}..{p.max()}", shown=True)
    if np.unique(p).size != p.size:
        fail("pairs", "each sensor at most once", "repeated indices", shown=True)
    return p


def _outputs(z: npt.ArrayLike) -> np.ndarray:
    """Sensor outputs ``(..., K)`` [m] as float, NaN (missing) allowed."""
    arr = real_array("z", z, unit="m", finite=False)
    if arr.ndim < 1:
        fail("z", "shape (N, K)", f"shape {arr.shape}", InputShapeError, shown=True)
    return arr


def science_mode(z: npt.ArrayLike, pairs: npt.ArrayLike) -> np.ndarray:
    """Science-mode outputs ``½ (z_a - z_b)`` of opposing pairs (Sec. V.A).

    ``p · ŝ_a`` and the odd shape harmonics survive; even harmonics (uniform expansion,
    housing and TM even deformations) cancel.

    Parameters
    ----------
    z : array_like
        ``(N, K)`` sensor outputs [m] (any leading shape, sensors on the last axis).
    pairs : array_like
        ``(P, 2)`` int sensor index pairs, e.g. from :func:`opposing_pairs`.

    Returns
    -------
    numpy.ndarray
        ``(N, P)`` science outputs [m].

    Raises
    ------
    ValueError
        if ``pairs`` is malformed or indexes outside ``z``'s last axis.
    """
    arr = _outputs(z)
    p = _pairs(pairs, arr.shape[-1])
    return 0.5 * (arr[..., p[:, 0]] - arr[..., p[:, 1]])


def calibration_mode(z: npt.ArrayLike, pairs: npt.ArrayLike) -> np.ndarray:
    """Calibration-mode outputs ``½ (z_a + z_b)`` of opposing pairs (Sec. V.A).

    ``p`` cancels (unobservable) together with the odd shape harmonics; the even
    harmonics remain for calibration.

    Parameters
    ----------
    z : array_like
        ``(N, K)`` sensor outputs [m] (any leading shape, sensors on the last axis).
    pairs : array_like
        ``(P, 2)`` int sensor index pairs.

    Returns
    -------
    numpy.ndarray
        ``(N, P)`` calibration outputs [m].

    Raises
    ------
    ValueError
        if ``pairs`` is malformed or indexes outside ``z``'s last axis.
    """
    arr = _outputs(z)
    p = _pairs(pairs, arr.shape[-1])
    return 0.5 * (arr[..., p[:, 0]] + arr[..., p[:, 1]])


def science_geometry_matrix(sensor_direction: npt.ArrayLike, pairs: npt.ArrayLike) -> np.ndarray:
    """Geometry matrix of the science-mode outputs: rows ``ŝ_aᵀ``, ``(P, 3)`` [1].

    ``science_mode(z, pairs) ≈ p @ S_sciᵀ``, so ``p̂ = pseudo_inverse(S_sci) @ z_sci``.
    With independent sensor noise of ASD ``a`` the science outputs have ASD ``a/√2`` and
    the same mass-centre floor as the full layout.

    Raises
    ------
    ValueError
        if ``sensor_direction`` or ``pairs`` is malformed.
    """
    d = vector_rows("sensor_direction", sensor_direction)
    p = _pairs(pairs, d.shape[0])
    return d[p[:, 0]].copy()
