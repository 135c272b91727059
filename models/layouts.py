"""Sensor layouts of the MGRS housing: where the K sensors look (paper Sec. V.A, Fig. 1).

A *layout* is a ``(K, 3)`` float array of unit vectors ŝ^k in the housing frame, one row
per sensor.  Layouts built here are ordered in opposing pairs: rows ``2i`` and ``2i + 1``
look along opposite directions, ``dirs[1::2] == -dirs[0::2]`` (the pairs the science and
calibration modes of :mod:`models.sensors` combine).  :func:`custom_layout` checks a
user's directions.
"""

from __future__ import annotations

import functools
import math
from typing import Final

import numpy as np
import numpy.typing as npt

from .sensors import opposing_pairs  # the pairing rule lives with the modes that use it
from .validation import InputTypeError, choice, fail, integer, unit_vectors, vector_rows

__all__ = [
    "MAX_CONDITION_NUMBER",
    "UNIT_NORM_TOLERANCE",
    "custom_layout",
    "even_layout",
    "icosahedral_layout",
    "layout",
    "octahedral_layout",
]

UNIT_NORM_TOLERANCE: Final[float] = 1e-9
"""Largest accepted deviation of a sensor direction's norm from 1 [1]."""


MAX_CONDITION_NUMBER: Final[float] = 1e6
"""Default largest accepted condition number of ``S`` [1]: beyond it the mass-centre
noise floor of at least one axis exceeds the isotropic one by about this factor."""

_EVEN_LAYOUT_COUNTS: Final[tuple[int, ...]] = (6, 8, 10, 12, 14, 16, 18)
_GOLDEN_ANGLE: Final[float] = math.pi * (3.0 - math.sqrt(5.0))
_N_STARTS: Final[int] = 8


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


@functools.cache
def _even_axes(n_axes: int) -> tuple[tuple[float, float, float], ...]:
    """Minimum-energy pair axes for ``n_axes`` pairs (cached, immutable)."""
    from scipy import optimize  # here: a scenario or a named polyhedron needs no scipy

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
    count = integer("count", count)
    if count not in _EVEN_LAYOUT_COUNTS:
        fail("count", "an even integer in [6, 18]", count)
    axes = np.array(_even_axes(count // 2))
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
    choice("name", name, ("octahedral", "icosahedral", "even"))
    fixed = {"octahedral": (6, octahedral_layout), "icosahedral": (12, icosahedral_layout)}
    if name in fixed:
        k, build = fixed[name]
        if count is not None and count != k:
            fail("count", f"{k} or None for the {name} layout", count)
        return build()
    if count is None:
        fail("count", "an even integer in [6, 18] for the 'even' layout", None, InputTypeError)
    return even_layout(count)


def custom_layout(
    sensor_direction: npt.ArrayLike,
    *,
    require_pairs: bool = False,
    max_condition: float = MAX_CONDITION_NUMBER,
) -> np.ndarray:
    """Validate user-supplied sensor directions and return them as a layout.

    Parameters
    ----------
    sensor_direction : array_like
        ``(K, 3)`` sensor directions ŝ^k [1] in the housing frame.
    require_pairs : bool, optional
        if true, every direction must have an opposite one in the set (any order; see
        :func:`opposing_pairs`).
    max_condition : float, optional
        largest accepted condition number of ``S`` [1].

    Returns
    -------
    numpy.ndarray
        ``(K, 3)`` float copy of ``sensor_direction`` [1].

    Raises
    ------
    ValueError
        if the shape is not ``(K, 3)``, a value is not finite, a row's norm differs from 1
        by more than ``UNIT_NORM_TOLERANCE`` (the message names the row and its norm), the
        directions do not span 3-D (rank < 3, or condition number of ``S`` above
        ``max_condition``), or pairs are required and missing.
    """
    arr = vector_rows("sensor_direction", sensor_direction).copy()
    unit_vectors("sensor_direction", arr, UNIT_NORM_TOLERANCE)
    rank = int(np.linalg.matrix_rank(arr))
    if rank < 3:
        fail("sensor_direction", "directions spanning 3-D (rank 3)", f"rank {rank}", shown=True)
    cond = float(np.linalg.cond(arr))
    if not cond <= max_condition:
        fail("sensor_direction", f"directions spanning 3-D (condition number of S <= {max_condition:g})",
             f"condition number {cond:.3g}", shown=True)
    if require_pairs:
        opposing_pairs(arr)
    return arr

