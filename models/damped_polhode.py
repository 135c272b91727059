"""The full model (Eq. 11–12) along a damped polhode: θ_p(t) = θ_0 e^{−γt} at constant L.

Model. With θ_p decaying (internal dissipation, paper Sec. II and the 0.6 µrad/s limit of
Sec. V.B) the line coefficients C^k_{n,j}(θ_p) of Eq. 12 change slowly through the
d-matrices d^l_{mn}(θ_p); the phases come from the damped motion
(:class:`~models.rigidbody.SymmetricMotion`: ψ_p linear, φ_p with its bounded excess).
The paper's Eq. 11–12 take θ_p constant; this module is the departure that lets it move,
at the instantaneous angles and without the θ_p' term of the angular velocity (as
SymmetricMotion). With γ = 0 (``order`` 0: no θ_p-derivative, one block for the whole run,
no bend) the same synthesis gives the undamped full model, faster than the two-dimensional
non-uniform FFT of :class:`~models.synthesis.LineSeries`; the plant uses it so for a
symmetric body without spin drift.

Blocks. Samples are grouped in blocks of a fixed number P of samples on the absolute
sample index (block a holds samples aP … aP + P − 1, whatever the caller's chunking). For
block a the coefficients and their θ-derivatives are computed once at the θ_p of its
middle sample, θ_a, and each sample t of the block is given the Taylor polynomial

    C(θ_p(t)) ≈ Σ_{k=0}^{K} C^{(k)}(θ_a) (θ_p(t) − θ_a)^k / k!

(K = ``TAYLOR_ORDER`` = 16). The derivatives are exact: d^l(θ) = exp(−iθJ_y), so
∂^k d^l = X^k d^l with X = −iJ_y, the real tridiagonal matrix
X_{m,m+1} = ½√(l(l+1) − m(m+1)), X_{m+1,m} = −X_{m,m+1} (:func:`taylor_harmonics`). The
polynomial is summed over the lines at each sample, sub-block by sub-block, by
:mod:`models.block_synthesis` (Chebyshev-weighted type-1 non-uniform FFTs).

Error bound. X has norm l (J_y has eigenvalues −l … l), the rows of d^l are unit vectors
and Σ_n |Y_ln|² = (2l+1)/4π, so the k-th θ-derivative of the shape term of Eq. 11 at any
phases is bounded by B_k = Σ_l l^k ‖A_l‖ √((2l+1)/4π) [m/rad^k] (:func:`derivative_bound`,
‖A_l‖ = √Σ_m |A_lm|²), and the Taylor remainder of a sample by

    |R| <= B_{K+1} |δ_a|^{K+1} / (K+1)!,    |δ_a| <= γ θ_0 P / (2 fs)

(the first block is the fastest). :func:`block_samples` chooses the largest P for which
this is below the tolerance (the scenario's ``line_tolerance``). The bound is for the
unfiltered surface summed over all lines; the kept lines (|n| <= N, |j| <= B chosen at
θ_0, which only shrink as θ_p falls) and the anti-alias gains (at most 1) are taken as
covered by it. The synthesis of the polynomial adds at most another ``line_tolerance``
per sample and sensor (:mod:`models.block_synthesis`), so a sample is within
2 × ``line_tolerance`` of the untruncated lines, besides the truncation the undamped full
model has too. Tested against the block polynomial summed line by line at every sample's
phases, and the whole against ``model = "direct"`` (Eq. 5 at every sample), in
tests/test_damped_polhode.py.

Filter. The lines' frequencies (nω_p + mΩ_p(θ_p))/2π move with θ_p (by ~Ω_p θ_p δ, a
µHz over a 500 s block at the paper's rates, which through the filter's 2.7 ms delay would
shift the ~100 nm n = 1 line by ~2e-15 m, above the tolerance), so the anti-alias gain of
each line is interpolated in θ_p as well (degree ``GAIN_DEGREE`` = 8 at Chebyshev nodes)
and multiplied into the Taylor polynomial (:func:`filtered_taylor`). Left out: the filter
acts on each line as if its amplitude were constant (the amplitudes change on a time scale
1/(γ θ_p l) ~ 1e3 s at l = 1000 and the paper's rate, against the filter's group delay of
milliseconds).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .block_synthesis import BlockLines, sub_block_length, synthesise
from .harmonics import sph_harm_columns, wigner_d_columns
from .phase import wrapped_phase
from .readout import _alm_rows
from .rigidbody import SymmetricMotion
from .testmass import TestMassShape, degree_norm
from .validation import fail, integer, positive

__all__ = ["GAIN_DEGREE", "SUB_BLOCK", "TAYLOR_ORDER", "DampedLines", "block_samples", "block_terms",
           "derivative_bound", "filtered_taylor", "taylor_harmonics"]

TAYLOR_ORDER = 16
"""Default highest θ-derivative K of the per-block expansion [1]."""

GAIN_DEGREE = 8
"""Degree of the anti-alias gain's polynomial in θ_p over a block [1] (:func:`filtered_taylor`)."""

_MAX_BLOCK = 2**30  # samples: the cap of a block (a slow decay needs no more than one)

SUB_BLOCK = 32768
"""Default longest sub-block M of the synthesis [samples] (:mod:`models.block_synthesis`)."""


def derivative_bound(shape: TestMassShape, order: int) -> float:
    """Bound B_k on the k-th θ_p-derivative of the shape term of Eq. 11 [m/rad^k].

    B_k = Σ_{l>=1} l^k ‖A_l‖ √((2l+1)/4π), from ‖∂^k d^l‖ = ‖J_y^k‖ = l^k (module notes).
    """
    k = integer("order", order, minimum=0)
    l = np.arange(shape.l_max + 1, dtype=float)
    norm = degree_norm(shape)
    norm[0] = 0.0
    return float(np.sum(l**k * norm * np.sqrt((2 * l + 1) / (4 * np.pi))))


def block_samples(shape: TestMassShape, theta_rate: float, sample_rate: float, tolerance: float, *,
                  order: int = TAYLOR_ORDER) -> int:
    """Largest block length P [samples] whose Taylor remainder bound stays below ``tolerance``.

    Parameters
    ----------
    shape : TestMassShape
    theta_rate : float
        Largest |θ_p'| of the run, γ θ_0 [rad/s], >= 0.
    sample_rate : float
        fs [Hz].
    tolerance : float
        Largest remainder allowed per sample [m].
    order : int
        Highest derivative K kept [1].

    Returns
    -------
    int
        P >= 1 with B_{K+1} (θ_rate P / (2 fs))^{K+1} / (K+1)! <= tolerance (capped at 2^30).
    """
    rate = float(theta_rate)
    if not math.isfinite(rate) or rate < 0:
        fail("theta_rate", "a finite rate >= 0 [rad/s]", theta_rate)
    fs = positive("sample_rate", sample_rate, "Hz")
    tol = positive("tolerance", tolerance, "m")
    k = integer("order", order, minimum=0) + 1
    bound = derivative_bound(shape, k)
    if rate == 0.0 or bound == 0.0:
        return _MAX_BLOCK
    delta = (tol * math.factorial(k) / bound) ** (1.0 / k)  # largest |θ_p − θ_a| [rad]
    return int(max(1, min(_MAX_BLOCK, math.floor(2.0 * fs * delta / rate))))


def _x_coefficients(l: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The entries of X = −iJ_y of degree l next to the rows m = ``rows``: X_{m, m+1} and
    −X_{m, m−1} (0 beyond |m| = l)."""
    lf = float(l)
    m = rows.astype(float)
    up = 0.5 * np.sqrt(np.clip(lf * (lf + 1) - m * (m + 1), 0.0, None))
    down = 0.5 * np.sqrt(np.clip(lf * (lf + 1) - m * (m - 1), 0.0, None))
    return up, down


def _x_apply(up: np.ndarray, down: np.ndarray, v: np.ndarray) -> np.ndarray:
    """X v along axis 0 of ``v``, from :func:`_x_coefficients` of its rows (neighbours m ± 1 one
    step along axis 0; the ends read 0)."""
    out = np.empty_like(v)
    np.multiply(up[:-1], v[1:], out=out[:-1])
    out[-1] = 0.0
    out[1:] -= down[1:] * v[:-1]
    return out


def _band_layout(l_max: int, n_top: int, reach: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                               tuple[np.ndarray, np.ndarray]]:
    """Where the band |m − n| <= ``reach`` of each d^l sits: the columns n, the rows m of the
    recursion (``wide``), the row m of entry (j', n) of the band, whether it is inside |m| <= l_max
    (d^l is 0 beyond, and X reads 0 there: exact), and its index into the rows of ``wide``."""
    cols = np.arange(n_top + 1)
    wide = np.arange(max(-reach, -l_max), min(n_top + reach, l_max) + 1)
    m_diag = np.arange(-reach, reach + 1)[:, None] + cols[None, :]
    inside = np.abs(m_diag) <= l_max
    at = (np.searchsorted(wide, np.clip(m_diag, wide[0], wide[-1])), np.broadcast_to(cols, m_diag.shape))
    return cols, wide, m_diag, inside, at


def taylor_harmonics(shape: TestMassShape, directions: np.ndarray, n_max: int, theta_p: float, *,
                     band: int, order: int, block: int = 16) -> np.ndarray:
    """The coefficients of Eq. 12 and their θ_p-derivatives, C^{(k)}_{n,j} = ∂^k C_{n,j}/∂θ_p^k.

    C_{n,j} = Σ_l A_{l,n+j} d^l_{n+j,n}(θ_p) Y_ln(ξ^k, η^k), as
    :func:`~models.readout.full_harmonics`; the derivatives through ∂^k d^l = X^k d^l
    (module notes). Only the band |m − n| <= band + order of each d^l is gathered, held by
    diagonal (j, n), so the sum over l costs (2·band + 1) per n, not all rows.

    Parameters
    ----------
    shape, directions, n_max, theta_p, band
        As for :func:`~models.readout.full_harmonics`: the shape A_lm [m], the sensor
        directions (K, 3) in the inertial frame [1], the highest n [1], θ_p [rad] and the
        highest |j| [1].
    order : int
        Highest derivative [1].
    block : int
        Degrees accumulated per matrix product [1].

    Returns
    -------
    ndarray of complex, shape (order + 1, K, n_max + 1, 2·band + 1)
        Entry [k, s, n, j + band] [m/rad^k].
    """
    order = integer("order", order, minimum=0)
    band = integer("band", band, minimum=0)
    l_max = shape.l_max
    n_max = integer("n_max", n_max, minimum=0)
    n_top = min(n_max, l_max)
    dirs = np.atleast_2d(directions)
    y = sph_harm_columns(l_max, n_top, dirs)  # (L+1, N+1, K)
    cols, wide, m_diag, inside, at = _band_layout(l_max, n_top, band + order)
    core = slice(order, order + 2 * band + 1)  # j = −band … band
    a_diag = _alm_rows(shape, np.clip(m_diag[core], -l_max, l_max).ravel()).reshape(l_max + 1, 2 * band + 1, -1)
    a_diag *= inside[core][None]
    n_dirs = dirs.shape[0]
    width = (order + 1) * (2 * band + 1)
    acc = np.zeros((n_top + 1, n_dirs, width), complex)  # [n, s, (k, j)]
    g_block = np.zeros((n_top + 1, block, order + 1, 2 * band + 1), complex)  # [n, l, k, j]
    y_block = np.zeros((n_top + 1, n_dirs, block), complex)  # [n, s, l]
    fill = 0
    powers = np.zeros((order + 1,) + m_diag.shape)  # X^k d^l on the band, [k, j', n]
    for l, d in wigner_d_columns(l_max, cols, theta_p, rows=wide):
        np.copyto(powers[0], np.where(inside, d[at], 0.0))  # d^l_{n+j', n}, (2·(band + order) + 1, N+1)
        up, down = _x_coefficients(l, m_diag)
        for k in range(order):
            powers[k + 1] = _x_apply(up, down, powers[k])
        g_block[:, fill] = (powers[:, core] * a_diag[l]).transpose(2, 0, 1)
        y_block[:, :, fill] = y[l]
        fill += 1
        if fill == block or l == l_max:  # all orders in one product per degree block
            acc += np.matmul(y_block[:, :, :fill], g_block[:, :fill].reshape(n_top + 1, fill, width))
            fill = 0
    out = np.zeros((order + 1, n_dirs, n_max + 1, 2 * band + 1), complex)
    out[:, :, : n_top + 1] = acc.reshape(n_top + 1, n_dirs, order + 1, 2 * band + 1).transpose(2, 1, 0, 3)
    return out


def filtered_taylor(coeff: np.ndarray, response: Callable[[float], np.ndarray], theta: float,
                    delta: float, *, degree: int | None = None) -> np.ndarray:
    """θ_p-derivatives of the filtered lines G(θ_p) C(θ_p), from those of C and a gain G.

    The gain of each line (the anti-alias response at the line's frequency, which moves with
    Ω_p(θ_p)) is interpolated by a polynomial of degree D = min(K, ``degree``) in θ_p − θ at
    D + 1 Chebyshev nodes over [θ − delta, θ + delta], and multiplied with the Taylor
    polynomial of C.

    Parameters
    ----------
    coeff : ndarray of complex, shape (K + 1, ..., N+1, J)
        ∂^k C/∂θ_p^k at ``theta`` [m/rad^k].
    response : callable
        ``response(theta_p)`` gives the gains G, shape (N+1, J) [1].
    theta, delta : float
        Expansion point and half-width of the interval of use [rad].
    degree : int, optional
        Highest degree of the gain's polynomial [1] (default K).

    Returns
    -------
    ndarray of complex, the shape of ``coeff``
        ∂^k (G C)/∂θ_p^k at ``theta`` [m/rad^k].
    """
    order = coeff.shape[0] - 1
    if delta <= 0.0 or order == 0:
        return coeff * response(theta)
    deg = order if degree is None else min(order, integer("degree", degree, minimum=0))
    x = np.cos(np.pi * (np.arange(deg + 1) + 0.5) / (deg + 1))  # nodes in [−1, 1]
    gains = np.stack([response(theta + delta * v) for v in x])  # (D+1, N+1, J)
    powers = np.linalg.solve(np.vander(x, increasing=True), gains.reshape(deg + 1, -1))
    powers = powers.reshape(gains.shape) / (delta ** np.arange(deg + 1))[:, None, None]  # G = Σ_i g_i δ^i
    extra = (1,) * (coeff.ndim - 3)
    out = np.zeros_like(coeff)
    for k in range(order + 1):  # (G C)^(k)/k! = Σ_{i+r=k} g_i C^(r)/r!
        for r in range(max(0, k - deg), k + 1):
            out[k] += powers[k - r].reshape(extra + powers.shape[1:]) * coeff[r] / math.factorial(r)
        out[k] *= math.factorial(k)
    return out


def block_terms(shape: TestMassShape, stacked: Callable[[Callable[[np.ndarray], np.ndarray]], np.ndarray],
                motion: SymmetricMotion, t: float, delta: float, n_max: int, band: int,
                response: Callable[[np.ndarray], np.ndarray] | None, *, order: int = TAYLOR_ORDER) -> np.ndarray:
    """The ``terms`` of :class:`DampedLines` for a plant: lines and θ_p-derivatives at θ_p(t), filtered.

    Parameters
    ----------
    shape : TestMassShape
    stacked : callable
        ``stacked(f)`` stacks ``f(directions)`` for the sensors and their attitude-gradient
        directions as (Q, ...) (:class:`~models.sensor_readout.SensorReadout` passes its own).
    motion : SymmetricMotion
    t, delta : float
        The block's middle time [s] and largest |θ_p − θ_p(t)| in it [rad].
    n_max, band : int
        Highest n and |j| kept [1].
    response : callable or None
        Anti-alias response at frequencies [Hz] (None: unfiltered).
    order : int
        Highest derivative K [1].

    Returns
    -------
    ndarray of complex, shape (K + 1, Q, S, n_max + 1, 2·band + 1)
    """
    theta = float(motion.theta(t))
    coeff = stacked(lambda dirs: taylor_harmonics(shape, dirs, n_max, theta, band=band, order=order)).swapaxes(0, 1)
    if response is None:
        return coeff
    # The line e^{−inφ_s + ijφ_p} = e^{inψ_p + i(n+j)φ_p} is at (nω_p + (n+j)Ω_p(θ))/2π [Hz].
    scale = float(motion.rates(t)[1]) / math.cos(theta)  # Ω_p(θ) = scale · cos θ
    n = np.arange(n_max + 1)[:, None]
    m = n + np.arange(-band, band + 1)[None, :]
    return filtered_taylor(coeff, lambda th: response((n * motion.psi_rate + m * scale * math.cos(th)) / (2 * math.pi)),
                           theta, delta, degree=GAIN_DEGREE)


class DampedLines:
    """The shape term of Eq. 11 along a damped polhode, by fixed blocks of samples.

    Parameters
    ----------
    motion : SymmetricMotion
        The damped motion (θ_p(t), φ_p(t), ψ_p(t)) [rad].
    sample_rate : float
        fs [Hz].
    terms : callable
        ``terms(t, delta)`` for a block's middle time t [s] and the largest |θ_p − θ_p(t)|
        of the block [rad] returns the line coefficients and their θ_p-derivatives at θ_p(t), shape (K + 1, Q, S, N+1, 2B+1) [m/rad^k, m/rad^(k+1)] (Q the
        static and attitude-gradient terms, S sensors), filtered at the lines' frequencies.
    block : int
        Samples per block P [1] (see :func:`block_samples`).
    tolerance : float
        Error allowed per sample for the synthesis of the Taylor polynomial (the terms left
        out, the weights' fit, the phase rounding and the non-uniform FFTs together) [m].
    order : int
        Highest derivative K in ``terms`` [1].
    sub_block : int
        Longest sub-block M [1] (:mod:`models.block_synthesis`).

    Notes
    -----
    A sub-block of M samples around its middle sample c is D + 1 fixed-frequency line sums
    (type-1 non-uniform FFTs) weighted by Chebyshev polynomials (:mod:`models.block_synthesis`); blocks and
    sub-blocks sit on the absolute sample index, so the value of a sample depends on its
    index only, whatever the chunking. One block's coefficients and one sub-block's values
    are kept at a time.
    """

    def __init__(self, motion: SymmetricMotion, sample_rate: float, terms: Callable[[float, float], np.ndarray], *,
                 block: int, tolerance: float, order: int = TAYLOR_ORDER, sub_block: int = SUB_BLOCK) -> None:
        self.motion = motion
        self.sample_rate = positive("sample_rate", sample_rate, "Hz")
        self.block = integer("block", block, minimum=1)
        self.tolerance = positive("tolerance", tolerance, "m")
        self.order = integer("order", order, minimum=0)
        self.sub_block = integer("sub_block", sub_block, minimum=1)
        self._terms = terms
        self._cached: tuple[int, BlockLines] | None = None
        self._values: tuple[int, int, np.ndarray] | None = None  # (start, count, (Q, S, count))
        self._plans: dict = {}  # non-uniform FFT plans by (length, transforms, tolerance)
        fs = self.sample_rate
        self._phi_rate = motion.phi_rate_final / (2 * math.pi * fs)  # [cycles/sample]
        self._psi_rate = motion.psi_rate / (2 * math.pi * fs)

    def phases(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spin phase φ_s = −(φ_p + ψ_p) and polhode phase φ_p at sample indices, wrapped to [−π, π) [rad]."""
        m = self.motion
        t = np.asarray(index, dtype=float) / self.sample_rate
        excess = m.phi_excess(t)
        polhode = _wrap(wrapped_phase(index, self._phi_rate, offset=m.phi0 / (2 * math.pi)) + excess)
        spin = _wrap(wrapped_phase(index, -(self._phi_rate + self._psi_rate),
                                   offset=-(m.phi0 + m.psi0) / (2 * math.pi)) - excess)
        return spin, polhode

    def _block_lines(self, a: int) -> BlockLines:
        """The lines of block a (computed when first needed)."""
        if self._cached is None or self._cached[0] != a:
            self._cached = None
            fs, p = self.sample_rate, self.block
            mid = (a * p + 0.5 * (p - 1)) / fs
            theta_a, first, last = (float(x) for x in self.motion.theta(np.array([mid, a * p / fs, (a * p + p - 1) / fs])))
            delta = max(first - theta_a, theta_a - last)
            self._cached = (a, BlockLines(np.asarray(self._terms(mid, delta)), mid, theta_a))
        return self._cached[1]

    def _sub_block(self, start: int, count: int) -> np.ndarray:
        """Series values (Q, S, count) of samples start … start+count−1 (one sub-block, kept)."""
        if self._values is None or self._values[:2] != (start, count):
            self._values = None
            lines = self._block_lines(start // self.block)
            self._values = (start, count, synthesise(self.motion, self.sample_rate, lines, start, count,
                                                     self.tolerance, self._plans))
        return self._values[2]

    def values(self, start: int, count: int, attitude: np.ndarray | None = None) -> np.ndarray:
        """Shape term Σ_n H_n^k e^{inψ_p} (+ attitude terms) at samples start … start+count−1, (count, S) [m].

        Parameters
        ----------
        start, count : int
            First sample index and number of samples [1].
        attitude : ndarray, shape (count, Q − 1), optional
            Housing rotation vector per sample [rad], for series with gradient terms.
        """
        start = integer("start", start, minimum=0)
        count = integer("count", count, minimum=0)
        out = None
        pos = 0
        while pos < count:
            i = start + pos
            a = i // self.block
            block_end = (a + 1) * self.block
            length = sub_block_length(self._block_lines(a), self.tolerance, self.sub_block)
            s0 = a * self.block + ((i - a * self.block) // length) * length
            s_len = min(length, block_end - s0)
            take = min(s0 + s_len - i, count - pos)
            vals = self._sub_block(s0, s_len)[:, :, i - s0: i - s0 + take]  # (Q, S, take)
            if out is None:
                out = np.zeros((count, vals.shape[1]))
            part = out[pos: pos + take]
            part += vals[0].T
            if attitude is not None:
                for q in range(1, vals.shape[0]):  # term by term, in a fixed order
                    part += vals[q].T * attitude[pos: pos + take, q - 1: q]
            pos += take
        return np.zeros((0, 0)) if out is None else out


def _wrap(x: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to [−π, π)."""
    return x - 2.0 * np.pi * np.floor((x + np.pi) / (2.0 * np.pi))
