"""Sensor layouts and readout geometry of the MGRS housing (paper Sec. V.A, VII.A).

The MGRS reads the test-mass (TM) mass-centre position with K optical displacement
sensors looking at the sphere from the housing.  Sensor k points along the unit vector
``ŝ^k`` from the geometric centre of the housing; its output contains ``p · ŝ^k``
(Eq. 23), where ``p`` is the vector from the TM mass centre to the housing centre.

Conventions
-----------
* A *layout* is a ``(K, 3)`` float array of unit vectors in the housing frame, one row per
  sensor.  Layouts built here are ordered in opposing pairs: rows ``2i`` and ``2i + 1``
  look along opposite directions, ``dirs[1::2] == -dirs[0::2]``.
* ``S`` is the geometry matrix of Eq. 24 (rows ``ŝ^kᵀ``), ``S†`` its pseudo-inverse
  (Eq. 25), so that ``p̂ = S† z₀``.
* Sensor histories ``z`` are ``(N, K)`` arrays [m]: time along axis 0.

The science and calibration modes of Sec. V.A combine each opposing pair ``(a, b)``:
half the difference keeps ``p · ŝ_a`` and the odd shape harmonics, half the sum cancels
``p`` and keeps the even ones, because ``Y_lm(-n̂) = (-1)^l Y_lm(n̂)``.
"""

from __future__ import annotations

import functools
import math
from typing import Final

import numpy as np
import numpy.typing as npt
from scipy import optimize

from ._format import show_value as _show

__all__ = [
    "DIRECTION_NORM_TOLERANCE",
    "MAX_CONDITION_NUMBER",
    "UNIT_NORM_TOLERANCE",
    "octahedral_layout",
    "icosahedral_layout",
    "even_layout",
    "layout",
    "custom_layout",
    "geometry_matrix",
    "pseudo_inverse",
    "mc_noise_floor",
    "layout_anisotropy",
    "opposing_pairs",
    "science_mode",
    "calibration_mode",
    "science_geometry_matrix",
]

UNIT_NORM_TOLERANCE: Final[float] = 1e-9
"""Largest accepted deviation of a sensor direction's norm from 1 [1]."""

DIRECTION_NORM_TOLERANCE: Final[float] = 1e-6
"""Largest accepted deviation from 1 of the norm of a sensor direction that comes from
outside (a data file's ``sensor_direction``, a caller of the estimators) [1].

A norm off by ε scales the projection ``p · ŝ^k`` by ε: at |p| ≈ 300 nm (paper §III) 1e-6
gives 0.3 pm, a tenth of the 3 pm/√Hz sensor noise, and it admits directions written with
six decimals.  Looser than ``UNIT_NORM_TOLERANCE``, which is for layouts
computed here, not typed in a lab."""

MAX_CONDITION_NUMBER: Final[float] = 1e6
"""Default largest accepted condition number of ``S`` [1]: beyond it the mass-centre
noise floor of at least one axis exceeds the isotropic one by about this factor."""

_EVEN_LAYOUT_COUNTS: Final[tuple[int, ...]] = (6, 8, 10, 12, 14, 16, 18)
_GOLDEN_ANGLE: Final[float] = math.pi * (3.0 - math.sqrt(5.0))
_N_STARTS: Final[int] = 8




# ----------------------------------------------------------------------------- layouts
def _paired(axes: np.ndarray) -> np.ndarray:
    """Interleave axes ``(P, 3)`` with their opposites into a ``(2P, 3)`` layout."""
    out = np.empty((2 * axes.shape[0], 3))
    out[0::2] = axes
    out[1::2] = -axes
    return out


def octahedral_layout() -> np.ndarray:
    """Six sensors on the housing axes: ``+x, -x, +y, -y, +z, -z``.

    Returns
    -------
    numpy.ndarray
        ``(6, 3)`` unit vectors [1] in opposing pairs; ``SᵀS = 2 I``.
    """
    return _paired(np.eye(3))


def icosahedral_layout() -> np.ndarray:
    """Twelve sensors on the vertices of a regular icosahedron.

    The vertices are the cyclic permutations of ``(0, ±1, ±φ)``, ``φ`` the golden ratio,
    normalised; the six pair axes are listed with their opposites interleaved.

    Returns
    -------
    numpy.ndarray
        ``(12, 3)`` unit vectors [1] in opposing pairs; ``SᵀS = 4 I``.
    """
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    axes = np.array(
        [
            [0.0, 1.0, phi],
            [0.0, -1.0, phi],
            [1.0, phi, 0.0],
            [-1.0, phi, 0.0],
            [phi, 0.0, 1.0],
            [-phi, 0.0, 1.0],
        ]
    )
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return _paired(axes)


def _axis_energy(x: np.ndarray, n_axes: int) -> tuple[float, np.ndarray]:
    """Coulomb energy of the antipodal point set ``{±x_i/|x_i|}`` and its gradient.

    Two axes with ``c = â_i · â_j`` contribute ``(2 - 2c)^(-1/2) + (2 + 2c)^(-1/2)``, the
    inverse distances from ``â_i`` to ``±â_j`` (half the Coulomb energy of the 2P points
    up to a constant): the energy lives on the projective plane (each axis is one point,
    antipodes identified).
    """
    vec = x.reshape(n_axes, 3)
    norm = np.linalg.norm(vec, axis=1, keepdims=True)
    unit = vec / norm
    c = np.clip(unit @ unit.T, -1.0, 1.0)
    iu = np.triu_indices(n_axes, 1)
    cu = c[iu]
    energy = float(np.sum((2.0 - 2.0 * cu) ** -0.5 + (2.0 + 2.0 * cu) ** -0.5))
    dedc = np.zeros((n_axes, n_axes))
    dedc[iu] = (2.0 - 2.0 * cu) ** -1.5 - (2.0 + 2.0 * cu) ** -1.5
    dedc = dedc + dedc.T
    grad_unit = dedc @ unit
    radial = np.sum(grad_unit * unit, axis=1, keepdims=True)
    grad = (grad_unit - radial * unit) / norm
    return energy, grad.ravel()


def _spiral_start(n_axes: int, trial: int) -> np.ndarray:
    """Deterministic start: a golden-angle spiral on the upper hemisphere, ``(P, 3)``."""
    i = np.arange(n_axes) + 0.5
    z = 1.0 - i / n_axes
    r = np.sqrt(1.0 - z * z)
    azimuth = i * _GOLDEN_ANGLE + math.pi * trial / _N_STARTS
    tilt = 0.15 * trial / _N_STARTS
    pts = np.column_stack([r * np.cos(azimuth), r * np.sin(azimuth), z])
    # Tilt successive trials about x so that they do not share the spiral's pole.
    ct, st = math.cos(tilt), math.sin(tilt)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, ct, -st], [0.0, st, ct]])
    return pts @ rot.T


def _canonical_axes(axes: np.ndarray) -> np.ndarray:
    """Rotate and order optimised axes ``(P, 3)`` into a reproducible frame.

    Axis 0 becomes ``+z``, axis 1 lies in the ``xz``-plane with ``x > 0``.  Each axis is
    then signed so its first clearly non-zero component among ``(z, x, y)`` is positive,
    and the axes are sorted by decreasing ``z``, then decreasing ``x``.
    """
    e3 = axes[0]
    e1 = axes[1] - (axes[1] @ e3) * e3
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(e3, e1)
    local = axes @ np.column_stack([e1, e2, e3])
    tol = 1e-9
    for row in local:
        for comp in (2, 0, 1):
            if abs(row[comp]) > tol:
                if row[comp] < 0.0:
                    row *= -1.0
                break
    keys = np.round(local, 9)
    order = np.lexsort((-keys[:, 1], -keys[:, 0], -keys[:, 2]))
    return local[order]


def _polish(axes: np.ndarray) -> np.ndarray:
    """Refine unit axes ``(P, 3)`` by projected gradient steps with Barzilai-Borwein sizes.

    BFGS stops where the energy's rounding hides further decrease (tangential gradient
    ~1e-9); the gradient alone keeps converging, down to ~1e-15.
    """
    n_axes = axes.shape[0]
    a = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    g = _axis_energy(a.ravel(), n_axes)[1].reshape(n_axes, 3)
    step = 0.05
    for _ in range(5000):
        if np.max(np.abs(g)) < 1e-14:
            break
        a_new = a - step * g
        a_new /= np.linalg.norm(a_new, axis=1, keepdims=True)
        g_new = _axis_energy(a_new.ravel(), n_axes)[1].reshape(n_axes, 3)
        dx = (a_new - a).ravel()
        curvature = float(dx @ (g_new - g).ravel())
        step = float(dx @ dx) / curvature if curvature > 0.0 else 0.05
        a, g = a_new, g_new
    return a


@functools.lru_cache(maxsize=None)
def _even_axes(n_axes: int) -> tuple[tuple[float, float, float], ...]:
    """Minimum-energy pair axes for ``n_axes`` pairs (cached, immutable)."""
    results = []
    for trial in range(_N_STARTS):
        res = optimize.minimize(
            _axis_energy,
            _spiral_start(n_axes, trial).ravel(),
            args=(n_axes,),
            jac=True,
            method="BFGS",
            options={"gtol": 1e-12, "maxiter": 10_000},
        )
        results.append((float(res.fun), trial, res.x.reshape(n_axes, 3)))
    # Lowest energy wins; ties (equal within rounding) go to the earliest start.
    lowest = min(r[0] for r in results)
    best = next(r[2] for r in results if r[0] <= lowest + 1e-10)
    axes = _canonical_axes(_polish(best))
    return tuple(tuple(float(v) for v in row) for row in axes)


def even_layout(count: int) -> np.ndarray:
    """``count`` sensors in opposing pairs with the pair axes spread evenly.

    Construction: the ``P = count/2`` pair axes minimise the Coulomb energy of the
    antipodal point set ``{±â_i}`` (the Thomson problem restricted to antipodal
    configurations, i.e. a repulsive energy between axes on the projective plane).  The
    minimisation runs BFGS from eight deterministic golden-spiral starts on the upper
    hemisphere and keeps the lowest energy; the result is rotated into a canonical frame
    (first axis ``+z``, second in the ``xz``-plane).  For 6 and 12 sensors the Thomson
    minima are the octahedron and the icosahedron, both antipodal, so the construction
    returns them up to a rotation.  Results are cached.

    Parameters
    ----------
    count : int
        number of sensors K [1], even, 6 ≤ K ≤ 18.

    Returns
    -------
    numpy.ndarray
        ``(K, 3)`` unit vectors [1], rows ``2i`` and ``2i + 1`` opposite.

    Raises
    ------
    ValueError
        if ``count`` is not an even integer in [6, 18].
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
        raise ValueError(f"count must be an even integer in [6, 18], got {_show(count)}")
    if int(count) not in _EVEN_LAYOUT_COUNTS:
        raise ValueError(f"count must be an even integer in [6, 18], got {count}")
    axes = np.array(_even_axes(int(count) // 2))
    return _paired(axes)


def layout(name: str, count: int | None = None) -> np.ndarray:
    """Build a named layout.

    Parameters
    ----------
    name : str
        ``"octahedral"`` (K = 6), ``"icosahedral"`` (K = 12) or ``"even"``
        (any even K in [6, 18], see :func:`even_layout`).
    count : int, optional
        number of sensors K [1]; required for ``"even"``, and if given for the
        polyhedra it must equal their K.

    Returns
    -------
    numpy.ndarray
        ``(K, 3)`` unit vectors [1] in opposing pairs.

    Raises
    ------
    ValueError
        on an unknown name, a missing count for ``"even"`` or a count that does not
        match the polyhedron.
    """
    fixed = {"octahedral": (6, octahedral_layout), "icosahedral": (12, icosahedral_layout)}
    if name in fixed:
        k, build = fixed[name]
        if count is not None and count != k:
            raise ValueError(
                f"count for the {name} layout must be {k} or None, got {_show(count)}"
            )
        return build()
    if name == "even":
        if count is None:
            raise ValueError("count must be given for the 'even' layout, got None")
        return even_layout(count)
    raise ValueError(
        f"name must be one of 'octahedral', 'icosahedral', 'even', got {_show(name)}"
    )


def _as_directions(directions: npt.ArrayLike, name: str = "directions") -> np.ndarray:
    """Return ``directions`` as a finite float ``(K, 3)`` array (a copy)."""
    arr = np.array(directions, dtype=float, copy=True)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ValueError(f"{name} must have shape (K, 3) with K >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} must be finite, got {arr[bad]} in row {bad}")
    return arr


def custom_layout(
    directions: npt.ArrayLike,
    *,
    require_pairs: bool = False,
    max_condition: float = MAX_CONDITION_NUMBER,
) -> np.ndarray:
    """Validate user-supplied sensor directions and return them as a layout.

    Parameters
    ----------
    directions : array_like
        ``(K, 3)`` sensor directions ŝ^k [1] in the housing frame.
    require_pairs : bool, optional
        if true, every direction must have an opposite one in the set (any order; see
        :func:`opposing_pairs`).
    max_condition : float, optional
        largest accepted condition number of ``S`` [1].

    Returns
    -------
    numpy.ndarray
        ``(K, 3)`` float copy of ``directions`` [1].

    Raises
    ------
    ValueError
        if the shape is not ``(K, 3)``, a value is not finite, a row's norm differs from 1
        by more than ``UNIT_NORM_TOLERANCE`` (the message names the row and its norm), the
        directions do not span 3-D (rank < 3, or condition number of ``S`` above
        ``max_condition``), or pairs are required and missing.
    """
    arr = _as_directions(directions)
    norms = np.linalg.norm(arr, axis=1)
    off = np.abs(norms - 1.0)
    if np.any(off > UNIT_NORM_TOLERANCE):
        row = int(np.argmax(off > UNIT_NORM_TOLERANCE))
        raise ValueError(
            f"directions must be unit vectors (|norm - 1| <= {UNIT_NORM_TOLERANCE:g}), "
            f"got norm {_show(norms[row])} in row {row}"
        )
    rank = int(np.linalg.matrix_rank(arr))
    if rank < 3:
        raise ValueError(f"directions must span 3-D (rank 3), got rank {rank}")
    cond = float(np.linalg.cond(arr))
    if not cond <= max_condition:
        raise ValueError(
            f"directions must span 3-D with condition number of S <= {max_condition:g}, "
            f"got {cond:.3g}"
        )
    if require_pairs:
        opposing_pairs(arr)
    return arr


# ---------------------------------------------------------------------- geometry, floor
def geometry_matrix(directions: npt.ArrayLike) -> np.ndarray:
    """Geometry matrix ``S`` with rows ``ŝ^kᵀ`` (Eq. 24).

    Parameters
    ----------
    directions : array_like
        ``(K, 3)`` unit sensor directions [1].

    Returns
    -------
    numpy.ndarray
        ``S``, ``(K, 3)`` [1], a float copy.

    Raises
    ------
    ValueError
        if ``directions`` is not a finite ``(K, 3)`` array.
    """
    return _as_directions(directions)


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
    s = _as_directions(S, "S")
    solution, _, rank, _ = np.linalg.lstsq(s, np.eye(s.shape[0]), rcond=None)
    if rank < 3:
        raise ValueError(f"S must have rank 3, got rank {rank}")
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
    a = np.asarray(asd, dtype=float)
    if a.ndim > 1 or (a.ndim == 1 and a.shape[0] != k):
        raise ValueError(f"asd must be a scalar or of shape ({k},), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ValueError(f"asd must be finite and >= 0 m/sqrt(Hz), got {_show(asd)}")
    a = np.broadcast_to(a, (k,))
    return np.sqrt((pinv * pinv) @ (a * a))


def layout_anisotropy(directions: npt.ArrayLike) -> float:
    """Ratio of the largest to the smallest eigenvalue of ``SᵀS`` [1].

    1 for an isotropic layout; the worst axis's noise floor exceeds the best one's by
    the square root of this ratio.
    """
    s = _as_directions(directions)
    eig = np.linalg.eigvalsh(s.T @ s)
    if eig[0] <= 0.0:
        return math.inf
    return float(eig[-1] / eig[0])


# ------------------------------------------------------------------------ pairs, modes
def opposing_pairs(directions: npt.ArrayLike, tol: float = 1e-9) -> np.ndarray:
    """Find the opposing pairs ``(a, b)`` with ``ŝ_b = -ŝ_a``.

    Parameters
    ----------
    directions : array_like
        ``(K, 3)`` sensor directions [1], K even.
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
    if not (isinstance(tol, (int, float, np.floating)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a finite number > 0, got {_show(tol)}")
    d = _as_directions(directions)
    k = d.shape[0]
    if k % 2:
        raise ValueError(f"directions must have an even number of rows for pairs, got {k}")
    dist = np.linalg.norm(d[:, None, :] + d[None, :, :], axis=2)
    match = dist <= tol
    counts = match.sum(axis=1)
    bad = np.flatnonzero(counts != 1)
    if bad.size:
        row = int(bad[0])
        raise ValueError(
            f"directions must form opposing pairs within tol={tol:g}: row {row} "
            f"({d[row]}) has {int(counts[row])} opposite(s), expected 1"
        )
    partner = np.argmax(match, axis=1)
    if np.any(partner == np.arange(k)):
        row = int(np.flatnonzero(partner == np.arange(k))[0])
        raise ValueError(f"directions row {row} is its own opposite (zero vector?), got {d[row]}")
    first = np.flatnonzero(np.arange(k) < partner)
    return np.column_stack([first, partner[first]]).astype(np.intp)


def _check_pairs(pairs: npt.ArrayLike, k: int) -> np.ndarray:
    p = np.asarray(pairs)
    if p.ndim != 2 or p.shape[1] != 2 or not np.issubdtype(p.dtype, np.integer):
        raise ValueError(
            f"pairs must be an integer array of shape (P, 2), got {p.dtype} {p.shape}"
        )
    if p.size and (p.min() < 0 or p.max() >= k):
        raise ValueError(f"pairs must index sensors 0..{k - 1}, got values {p.min()}..{p.max()}")
    if np.unique(p).size != p.size:
        raise ValueError("pairs must use each sensor at most once, got repeated indices")
    return p


def _check_z(z: npt.ArrayLike) -> np.ndarray:
    arr = np.asarray(z, dtype=float)
    if arr.ndim < 1:
        raise ValueError(f"z must have shape (N, K), got shape {arr.shape}")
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
    arr = _check_z(z)
    p = _check_pairs(pairs, arr.shape[-1])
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
    arr = _check_z(z)
    p = _check_pairs(pairs, arr.shape[-1])
    return 0.5 * (arr[..., p[:, 0]] + arr[..., p[:, 1]])


def science_geometry_matrix(directions: npt.ArrayLike, pairs: npt.ArrayLike) -> np.ndarray:
    """Geometry matrix of the science-mode outputs: rows ``ŝ_aᵀ``, ``(P, 3)`` [1].

    ``science_mode(z, pairs) ≈ p @ S_sciᵀ``, so ``p̂ = pseudo_inverse(S_sci) @ z_sci``.
    With independent sensor noise of ASD ``a`` the science outputs have ASD ``a/√2`` and
    the same mass-centre floor as the full layout.

    Raises
    ------
    ValueError
        if ``directions`` or ``pairs`` is malformed.
    """
    d = _as_directions(directions)
    p = _check_pairs(pairs, d.shape[0])
    return d[p[:, 0]].copy()
