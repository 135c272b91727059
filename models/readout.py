"""Sensor output models: the full model (Eq. 11–12), the simplified model (Eq. 20–21) and a
direct evaluation used to check both.

Frames. Sensor directions ŝ^k are given in the housing frame. The inertial frame of the
paper has its Z axis along the TM angular momentum (the spin axis); :func:`inertial_frame`
builds the rotation from housing to inertial coordinates for a given spin axis, and the
spherical angles (ξ^k, η^k) of Eq. 8–12 are those of R ŝ^k. The sensor output is reported
without the constant gap h^k − r_0 (sensors measure distance variations):

    z^k = p·ŝ^k − Σ_n H_n^k e^{inψ_p}           (full, Eq. 11; H_n^k of Eq. 12)
    z^k = p·ŝ^k − Σ_n H_n^k e^{−inφ_s}          (simplified, Eq. 20; H_n^k of Eq. 21)

One function per equation: :func:`inertial_surface` (Eq. 10, the surface seen from the
inertial frame), :func:`full_harmonics` (Eq. 12) and :func:`full_output` (Eq. 11),
:func:`simplified_harmonics` (Eq. 21) and :func:`simplified_output` (Eq. 20),
:func:`precession_average` (the n = 0 line of Eq. 13) and :func:`polhode_average`
(its m = 0 part, Eq. 14), :func:`direct_output` (Eq. 5 and 8 evaluated directly, the check).

Fast synthesis. With H_n^k = Σ_m C^k_{nm} e^{imφ_p} and j = m − n,
e^{inψ_p + imφ_p} = e^{−inφ_s} e^{ijφ_p} (φ_s = −(φ_p + ψ_p)), so the full model is a
two-dimensional Fourier series in the spin phase and the polhode phase, and the simplified
model a one-dimensional one in φ_s. Only n >= 0 is kept (H_{−n} = conj(H_n) for a real
surface), the series is evaluated at the sample phases with a non-uniform FFT (FINUFFT,
type 2, tolerance 1e-14 relative to the coefficient sum), and the analog anti-alias filter
multiplies each line by its response at the line's frequency (the series and the synthesis
are :mod:`models.synthesis`).
"""

from __future__ import annotations

import numpy as np

from .harmonics import (
    evaluate_surface,
    legendre_columns,
    sph_harm_columns,
    wigner_d_columns,
)
from .synthesis import LineSeries
from .testmass import TestMassShape, degree_norm
from .validation import fail, real_array

__all__ = [
    "direct_output",
    "full_harmonics",
    "full_output",
    "inertial_frame",
    "inertial_surface",
    "mc_projection",
    "polhode_average",
    "polhode_band",
    "precession_average",
    "rotate_about",
    "simplified_harmonics",
    "simplified_output",
]



def inertial_frame(spin_axis: np.ndarray) -> np.ndarray:
    """Rotation R from housing to inertial coordinates with inertial Z along ``spin_axis``.

    Parameters
    ----------
    spin_axis : array_like, shape (3,)
        Direction of the TM angular momentum in the housing frame [1].

    Returns
    -------
    ndarray, shape (3, 3)
        v_inertial = R @ v_housing; rows are the inertial X, Y, Z axes in housing coordinates.
    """
    u = real_array("spin_axis", spin_axis, (3,))
    norm = np.linalg.norm(u)
    if norm == 0:
        fail("spin_axis", "a non-zero 3-vector", spin_axis)
    z = u / norm
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.vstack([x, y, z])


def rotate_about(vectors: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotate row vectors (P, 3) about a unit ``axis`` by ``angle`` [rad] (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    v = np.asarray(vectors, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(k, v) * s + np.outer(v @ k, k) * (1.0 - c)


def _ylm_table(shape: TestMassShape, directions: np.ndarray, n_max: int) -> np.ndarray:
    """Y_ln(directions) for l <= l_max, 0 <= n <= n_max: shape (l_max+1, n_max+1, P)."""
    return sph_harm_columns(shape.l_max, n_max, directions)


def simplified_harmonics(shape: TestMassShape, directions: np.ndarray, n_max: int) -> np.ndarray:
    """Complex spin harmonics H_n^k of the simplified model, Eq. 21.

    Parameters
    ----------
    shape : TestMassShape
    directions : ndarray, shape (K, 3)
        Sensor directions in the inertial frame [1].
    n_max : int
        Highest harmonic [1].

    Returns
    -------
    ndarray of complex, shape (K, n_max + 1)
        H_n^k = Σ_{l>=max(n,1)} A_ln Y_ln(ξ^k, η^k) [m]; H_{−n} = conj(H_n).
    """
    n_top = min(int(n_max), shape.l_max)
    y = _ylm_table(shape, directions, n_top)  # (L+1, N+1, K)
    a = shape.alm[:, : n_top + 1].copy()
    a[0] = 0.0
    h = np.einsum("ln,lnk->kn", a, y)
    if n_max > n_top:
        h = np.concatenate([h, np.zeros((h.shape[0], n_max - n_top), complex)], axis=1)
    return h


def polhode_band(shape: TestMassShape, n_max: int, theta_p: float, *, tolerance: float) -> int:
    """Number B of polhode sidebands j = m − n (|j| <= B) whose terms can exceed ``tolerance`` [m].

    Runs the d-matrix recursion for the extreme columns n = 0 and n = n_max over all rows and
    keeps every |m − n| at which |A_l| √((2l+1)/4π) |d^l_{mn}(θ_p)| reaches the tolerance
    for some l (|A_l| the degree RMS times √(2l+1), an upper scale for Σ_m over one row).
    """
    l_max = shape.l_max
    if theta_p == 0.0:
        return 0
    scale = degree_norm(shape) * np.sqrt((2 * np.arange(l_max + 1) + 1) / (4 * np.pi))
    cols = np.unique([0, min(n_max, l_max)])
    rows = np.arange(-l_max, l_max + 1)
    best = 0
    for l, d in wigner_d_columns(l_max, cols, theta_p):
        if scale[l] == 0:
            continue
        big = np.abs(d) * scale[l] > tolerance
        if big.any():
            r, c = np.nonzero(big)
            best = max(best, int(np.max(np.abs(rows[r] - cols[c]))))
    return best


def full_harmonics(
    shape: TestMassShape,
    directions: np.ndarray,
    n_max: int,
    theta_p: float,
    *,
    band: int,
    block: int = 64,
) -> np.ndarray:
    """Coefficients C^k_{n,j} of the full model, Eq. 12, with m = n + j.

    H_n^k(φ_p) = Σ_j C^k_{n,j} e^{i(n+j)φ_p}, C^k_{n,j} = Σ_l A_{l,n+j} d^l_{n+j,n}(θ_p) Y_ln(ξ^k, η^k).

    Parameters
    ----------
    shape : TestMassShape
    directions : ndarray, shape (K, 3)
        Sensor directions in the inertial frame [1].
    n_max : int
        Highest precession harmonic n [1].
    theta_p : float
        Polhode angle [rad].
    band : int
        Highest |j| kept (see :func:`polhode_band`) [1].
    block : int
        Degrees accumulated per matrix product (memory/speed trade-off) [1].

    Returns
    -------
    ndarray of complex, shape (K, n_max + 1, 2·band + 1)
        Entry [k, n, j + band] [m].
    """
    l_max = shape.l_max
    n_top = min(int(n_max), l_max)
    d_dirs = np.atleast_2d(directions)
    y = _ylm_table(shape, d_dirs, n_top)  # (L+1, N+1, K)
    k_count = d_dirs.shape[0]
    rows = np.arange(-band, n_top + band + 1)
    rows = rows[np.abs(rows) <= l_max]
    cols = np.arange(n_top + 1)
    a_rows = _alm_rows(shape, rows)
    acc = np.zeros((n_top + 1, k_count, rows.size), complex)  # [n, k, m-row]
    g_block = np.zeros((block, n_top + 1, rows.size), complex)  # [l, n, m-row]
    y_block = np.zeros((block, n_top + 1, k_count), complex)
    fill = 0
    for l, d in wigner_d_columns(l_max, cols, theta_p, rows=rows):
        # d[row, col] = d^l_{m n}(θ_p)
        g_block[fill] = (a_rows[l][:, None] * d).T
        y_block[fill] = y[l]
        fill += 1
        if fill == block or l == l_max:
            # acc[n, k, m] += Σ_l y[l, n, k] g[l, n, m]
            acc += np.matmul(y_block[:fill].transpose(1, 2, 0), g_block[:fill].transpose(1, 0, 2))
            fill = 0
    return _to_sidebands(acc, rows, int(n_max), band)


def _alm_rows(shape: TestMassShape, rows: np.ndarray) -> np.ndarray:
    """A_lm on the orders m = ``rows`` of either sign (reality condition), (l_max+1, R) [m]; A_00 = 0."""
    a_rows = np.zeros((shape.l_max + 1, rows.size), complex)
    pos = rows >= 0
    a_rows[:, pos] = shape.alm[:, rows[pos]]
    neg = ~pos
    a_rows[:, neg] = ((-1.0) ** rows[neg])[None, :] * np.conj(shape.alm[:, -rows[neg]])
    a_rows[0] = 0.0
    return a_rows


def _to_sidebands(acc: np.ndarray, rows: np.ndarray, n_max: int, band: int) -> np.ndarray:
    """Sums acc[..., n, k, row of m] re-indexed to sidebands j = m − n: (..., K, n_max+1, 2·band+1)."""
    *lead, n1, k_count, _ = acc.shape
    out = np.zeros((*lead, k_count, n_max + 1, 2 * band + 1), complex)
    for n in range(n1):
        j = rows - n
        keep = np.abs(j) <= band
        out[..., n, j[keep] + band] = acc[..., n, :, :][..., keep]
    return out


def mc_projection(p: np.ndarray, sensor_direction: np.ndarray) -> np.ndarray:
    """The mass-centre term p·ŝ^k of the sensor output (Eq. 8, 11 and 20), to first order in p.

    Written as three products and two sums in a fixed order rather than as a matrix product:
    a BLAS product rounds differently for different numbers of rows on some kernels, and the
    sensor output must have the same bits whether it is computed one sample at a time (the
    FMU's stepper) or for a chunk of any length (the plant), on any machine.

    Parameters
    ----------
    p : ndarray, shape (n, 3)
        MC position in the frame of ``sensor_direction`` [m].
    sensor_direction : ndarray, shape (K, 3)
        Sensor unit vectors ŝ^k [1].

    Returns
    -------
    ndarray, shape (n, K)
        p·ŝ^k at each sample [m] (a new array).
    """
    z = p[:, 0:1] * sensor_direction[:, 0]
    z += p[:, 1:2] * sensor_direction[:, 1]
    z += p[:, 2:3] * sensor_direction[:, 2]
    return z


def simplified_output(p: np.ndarray, sensor_direction: np.ndarray, lines: np.ndarray,
                      attitude: np.ndarray | None = None) -> np.ndarray:
    """Sensor outputs of the simplified model, Eq. 20, from the spin-line sums.

    z^k_i = p_i·ŝ^k − L^k_0(i) − Σ_a α_{i,a} L^k_a(i),

    where L_0 = Σ_n H_n^k e^{−inφ_s} is the shape term of Eq. 20 (H_n^k of Eq. 21) at the
    sample's spin phase and L_a its derivative with respect to the housing rotation angle
    α_a (first order in α). The constant h^k − r_0 is left out (sensors measure distance
    variations). The line sums come from the fast synthesis (:class:`UniformSpinSynth`,
    :meth:`LineSeries.evaluate`); this function only combines them with the MC motion, in
    the same order for one sample as for a chunk, so both give the same bits.

    Parameters
    ----------
    p : ndarray, shape (n, 3)
        MC motion as the sensors see it (after the anti-alias filter) [m].
    sensor_direction : ndarray, shape (K, 3)
        Sensor unit vectors ŝ^k [1], in the frame of p.
    lines : ndarray, shape (Q, K, n)
        L_0 [m] and, for Q = 4, its gradients L_1..L_3 [m/rad]. With Q = 1 and no
        ``attitude``, L_0 may already hold the attitude terms.
    attitude : ndarray, shape (n, Q − 1), optional
        Housing rotation vector α per sample [rad]; None: no attitude terms.

    Returns
    -------
    ndarray, shape (n, K)
        z^k at each sample [m].
    """
    z = mc_projection(p, sensor_direction)
    z -= lines[0].T
    if attitude is not None:
        for q in range(1, lines.shape[0]):  # term by term, the same for one sample or many
            z -= lines[q].T * attitude[:, q - 1: q]
    return z


def full_output(p: np.ndarray, sensor_direction: np.ndarray, series: LineSeries, spin_phase: np.ndarray,
                polhode_phase: np.ndarray | None, attitude: np.ndarray | None = None) -> np.ndarray:
    """Sensor outputs of the full model, Eq. 11, from its line series.

    z^k = p·ŝ^k − Σ_n H_n^k(φ_p) e^{inψ_p}, with H_n^k(φ_p) = Σ_j C^k_{n,j} e^{i(n+j)φ_p}
    (Eq. 12, :func:`full_harmonics`); since e^{inψ_p + i(n+j)φ_p} = e^{−inφ_s} e^{ijφ_p}, the
    shape term is the two-dimensional series of ``series`` at (φ_s, φ_p). Attitude terms
    enter to first order through the series' gradient terms, as in :func:`simplified_output`.
    The constant h^k − r_0 is left out.

    Parameters
    ----------
    p : ndarray, shape (n, 3)
        MC motion as the sensors see it [m].
    sensor_direction : ndarray, shape (K, 3)
        Sensor unit vectors ŝ^k [1].
    series : LineSeries
        Coefficients (Q, K, N+1, 2B+1) [m, m/rad] (filtered by the anti-alias response).
    spin_phase : ndarray, shape (n,)
        φ_s = −(φ_p + ψ_p) at each sample, wrapped [rad].
    polhode_phase : ndarray, shape (n,), or None
        φ_p at each sample, wrapped [rad]; None for a series without sidebands (θ_p = 0,
        where Eq. 11 is Eq. 20).
    attitude : ndarray, shape (n, Q − 1), optional
        Housing rotation vector per sample [rad].

    Returns
    -------
    ndarray, shape (n, K)
        z^k [m].
    """
    weights = None if attitude is None else np.concatenate([np.ones((attitude.shape[0], 1)), attitude], axis=1)
    z = mc_projection(p, sensor_direction)
    z -= series.evaluate(spin_phase, polhode_phase, weights)
    return z


def inertial_surface(shape: TestMassShape, rotation: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The test-mass surface seen from the inertial frame, r(ξ^k, η^k) − r_0 of Eq. 10.

    Eq. 10 is Eq. 5 with the body-frame harmonics rotated by Eq. 9; for a given attitude it
    is the body-frame surface at the rotated direction R^T ŝ, which is how it is evaluated
    here (directly, O(l_max²) per direction: a reference, not the fast path).

    Parameters
    ----------
    shape : TestMassShape
    rotation : ndarray, shape (T, 3, 3)
        Body-to-inertial rotations R at T instants (``models.rotations.rotation_from_euler``
        of (φ_p, θ_p, ψ_p)) [1].
    directions : ndarray, shape (T, K, 3)
        Sensor unit vectors in the inertial frame at each instant [1].

    Returns
    -------
    ndarray, shape (T, K)
        Surface height above r_0 in each direction [m].
    """
    body = np.einsum("nji,nkj->nki", rotation, directions)  # R^T s
    return evaluate_surface(shape.alm, body.reshape(-1, 3)).reshape(body.shape[:-1])


def precession_average(shape: TestMassShape, directions: np.ndarray, theta_p: float,
                       phi_p: np.ndarray) -> np.ndarray:
    """The n = 0 precession harmonic H_0^k(φ_p) left in the output once the others are removed, Eq. 13.

    z^k_{n=0} = h^k + p·ŝ^k − r_0 − H_0^k(φ_p), H_0^k = Σ_{l≥1} Σ_m A_lm Y_l0(ξ^k, η^k)
    d^l_{m0}(θ_p) e^{imφ_p}: still modulated at the polhode frequency.

    Parameters
    ----------
    shape : TestMassShape
    directions : ndarray, shape (K, 3)
        Sensor unit vectors in the inertial frame [1].
    theta_p : float
        Polhode angle [rad].
    phi_p : ndarray, shape (T,)
        Polhode phases [rad].

    Returns
    -------
    ndarray, shape (T, K)
        H_0^k(φ_p) [m] (real for a real surface).
    """
    c0 = full_harmonics(shape, directions, 0, theta_p, band=shape.l_max)[:, 0, :]  # (K, 2L+1), j = m
    m = np.arange(-shape.l_max, shape.l_max + 1)
    phase = np.exp(1j * np.multiply.outer(np.asarray(phi_p, dtype=float), m))  # (T, 2L+1)
    return (phase @ c0.T).real


def polhode_average(shape: TestMassShape, directions: np.ndarray, theta_p: float) -> np.ndarray:
    """What is left once the polhode harmonics are removed too: the m = 0 term of Eq. 13, Eq. 14.

    z^k_{m=0} = h^k + p·ŝ^k − r_0 − Σ_{l≥1} A_l0 Y_l0(ξ^k, η^k) d^l_00(θ_p); with
    Y_l0 = c_l0 P_l(cos ξ) and d^l_00 = P_l(cos θ_p) this is Eq. 15 (the systematic-error
    analysis of Sec. V.B, :mod:`models.systematics`).

    Parameters
    ----------
    shape : TestMassShape
    directions : ndarray, shape (K, 3)
        Sensor unit vectors in the inertial frame [1].
    theta_p : float
        Polhode angle [rad].

    Returns
    -------
    ndarray, shape (K,)
        Σ_l A_l0 Y_l0(ξ^k) d^l_00(θ_p) [m].
    """
    cos_xi = np.clip(np.atleast_2d(np.asarray(directions, dtype=float))[:, 2], -1.0, 1.0)
    y_l0 = legendre_columns(shape.l_max, np.array([0]), cos_xi)[:, 0, :]  # (L+1, K): Y_l0, real
    d_00 = np.array([d[0, 0] for _, d in wigner_d_columns(shape.l_max, [0], theta_p, rows=[0])])
    a_l0 = shape.alm[:, 0].real.copy()
    a_l0[0] = 0.0
    return (a_l0 * d_00) @ y_l0


def direct_output(shape: TestMassShape, body_directions: np.ndarray) -> np.ndarray:
    """Independent check of the models: −(r − r_0) evaluated directly from A_lm, Eq. 5 and 8.

    Parameters
    ----------
    body_directions : ndarray, shape (T, K, 3)
        Each sensor's direction rotated into the body frame at each sample [1].

    Returns
    -------
    ndarray, shape (T, K)
        The shape part of z^k (without p·ŝ^k) [m].
    """
    b = np.asarray(body_directions, dtype=float)
    flat = b.reshape(-1, 3)
    return -evaluate_surface(shape.alm, flat).reshape(b.shape[:-1])
