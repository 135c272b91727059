"""The full model (Eq. 11–12) along a damped polhode: θ_p(t) = θ_0 e^{−γt} at constant L.

Model. With θ_p decaying (internal dissipation, paper Sec. II and the 0.6 µrad/s limit of
Sec. V.B) the line coefficients C^k_{n,j}(θ_p) of Eq. 12 change slowly through the
d-matrices d^l_{mn}(θ_p); the phases come from the damped motion
(:class:`~models.rigidbody.SymmetricMotion`: ψ_p linear, φ_p with its bounded excess).
The paper's Eq. 11–12 take θ_p constant; this module is the departure that lets it move,
at the instantaneous angles and without the θ_p' term of the angular velocity (as
SymmetricMotion).

Blocks. Samples are grouped in blocks of a fixed number P of samples on the absolute
sample index (block a holds samples aP … aP + P − 1, whatever the caller's chunking). For
block a the coefficients and their θ-derivatives are computed once at the θ_p of its
middle sample, θ_a, and each sample t of the block uses the Taylor polynomial

    C(θ_p(t)) ≈ Σ_{k=0}^{K} C^{(k)}(θ_a) (θ_p(t) − θ_a)^k / k!,

evaluated as K + 1 :class:`~models.synthesis.LineSeries`, one per order, with the weights
δ^k/k! per sample, δ = θ_p(t) − θ_a (:class:`DampedLines`): no interpolation in time, and
the result of a sample depends only on its index. The derivatives are exact: d^l(θ) = exp(−iθJ_y), so
∂^k d^l = X^k d^l with X = −iJ_y, the real tridiagonal matrix
X_{m,m+1} = ½√(l(l+1) − m(m+1)), X_{m+1,m} = −X_{m,m+1} (:func:`taylor_harmonics`).

Error bound. X has norm l (J_y has eigenvalues −l … l), the rows of d^l are unit vectors
and Σ_n |Y_ln|² = (2l+1)/4π, so the k-th θ-derivative of the shape term of Eq. 11 at any
phases is bounded by B_k = Σ_l l^k ‖A_l‖ √((2l+1)/4π) [m/rad^k] (:func:`derivative_bound`,
‖A_l‖ = √Σ_m |A_lm|²), and the Taylor remainder of a sample by

    |R| <= B_{K+1} |δ|^{K+1} / (K+1)!,    |δ| <= γ θ_0 P / (2 fs)

(the first block is the fastest). :func:`block_samples` chooses the largest P for which
this is below the tolerance (the scenario's ``line_tolerance``). The bound is for the
unfiltered surface summed over all lines; the kept lines (|n| <= N, |j| <= B chosen at
θ_0, which only shrink as θ_p falls) and the anti-alias gains (at most 1) are taken as
covered by it. Each order's non-uniform FFT is given its share of the same tolerance, so
a sample is within about twice ``line_tolerance`` of the untruncated lines, besides the
truncation the undamped full model has too.

Filter. The lines' frequencies (nω_p + mΩ_p(θ_p))/2π move with θ_p (by ~Ω_p θ_p δ, a
µHz over a 500 s block at the paper's rates, which through the filter's 2.7 ms delay would
shift the ~100 nm n = 1 line by ~2e-15 m, above the tolerance), so the anti-alias gain of each
line is interpolated in θ_p as well and multiplied into the Taylor polynomial
(:func:`filtered_taylor`). Left out: the filter acts on each line as if its amplitude were
constant (the amplitudes change on a time scale 1/(γ θ_p l) ~ 1e3 s at l = 1000 and the
paper's rate, against the filter's group delay of milliseconds).

Speed (K = 12, l_max = 1000, θ_p = 0.01 rad falling at 0.6 µrad/s, one core): blocks of
524 s at K = 6; a line update (:func:`taylor_harmonics`) of ~3.5 s per block and seven
FFT evaluations per sample: ~29× real time against the undamped full model's 134× in the
same run of ``mgrs bench plant`` on this machine.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .harmonics import sph_harm_columns, wigner_d_columns
from .phase import wrapped_phase
from .readout import _alm_rows
from .rigidbody import SymmetricMotion
from .synthesis import LineSeries
from .testmass import TestMassShape, degree_norm
from .validation import fail, integer, positive

__all__ = ["TAYLOR_ORDER", "DampedLines", "block_samples", "block_terms", "derivative_bound", "filtered_taylor",
           "taylor_harmonics"]

TAYLOR_ORDER = 6
"""Default highest θ-derivative K of the per-block expansion [1]."""

_MAX_BLOCK = 2**30  # samples: the cap of a block (a slow decay needs no more than one)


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


def _x_apply(l: int, rows: np.ndarray, v: np.ndarray) -> np.ndarray:
    """X v for X = −iJ_y of degree l, along axis 0 of ``v``, whose entries sit on the rows m
    = ``rows`` (same shape) and whose neighbours m ± 1 are one step along axis 0; the ends read 0."""
    lf = float(l)
    m = rows.astype(float)
    up = 0.5 * np.sqrt(np.clip(lf * (lf + 1) - m * (m + 1), 0.0, None))  # X_{m, m+1}
    down = 0.5 * np.sqrt(np.clip(lf * (lf + 1) - m * (m - 1), 0.0, None))  # −X_{m, m−1}
    out = np.zeros_like(v)
    out[:-1] = up[:-1] * v[1:]
    out[1:] -= down[1:] * v[:-1]
    return out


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
    reach = band + order
    cols = np.arange(n_top + 1)
    wide = np.arange(max(-reach, -l_max), min(n_top + reach, l_max) + 1)  # the rows m of the recursion
    m_diag = np.arange(-reach, reach + 1)[:, None] + cols[None, :]  # row m of entry (j', n)
    inside = np.abs(m_diag) <= l_max  # d^l is 0 beyond, and X reads 0 there: exact
    at = (np.searchsorted(wide, np.clip(m_diag, wide[0], wide[-1])), np.broadcast_to(cols, m_diag.shape))
    core = slice(order, order + 2 * band + 1)  # j = −band … band
    a_diag = _alm_rows(shape, np.clip(m_diag[core], -l_max, l_max).ravel()).reshape(l_max + 1, 2 * band + 1, -1)
    a_diag *= inside[core][None]
    n_dirs = dirs.shape[0]
    acc = np.zeros((order + 1, n_top + 1, n_dirs, 2 * band + 1), complex)  # [k, n, s, j]
    g_block = np.zeros((order + 1, block, n_top + 1, 2 * band + 1), complex)  # [k, l, n, j]
    y_block = np.zeros((block, n_top + 1, n_dirs), complex)
    fill = 0
    for l, d in wigner_d_columns(l_max, cols, theta_p, rows=wide):
        g = np.where(inside, d[at], 0.0)  # d^l_{n+j', n}, (2·reach + 1, N+1)
        for k in range(order + 1):
            g_block[k, fill] = (a_diag[l] * g[core]).T
            if k < order:
                g = _x_apply(l, m_diag, g)
        y_block[fill] = y[l]
        fill += 1
        if fill == block or l == l_max:
            yt = y_block[:fill].transpose(1, 2, 0)  # (N+1, K, l)
            for k in range(order + 1):
                acc[k] += np.matmul(yt, g_block[k, :fill].transpose(1, 0, 2))
            fill = 0
    out = np.zeros((order + 1, n_dirs, n_max + 1, 2 * band + 1), complex)
    out[:, :, : n_top + 1] = acc.transpose(0, 2, 1, 3)
    return out


def filtered_taylor(coeff: np.ndarray, response: Callable[[float], np.ndarray], theta: float,
                    delta: float) -> np.ndarray:
    """θ_p-derivatives of the filtered lines G(θ_p) C(θ_p), from those of C and a gain G.

    The gain of each line (the anti-alias response at the line's frequency, which moves with
    Ω_p(θ_p)) is interpolated by a polynomial of degree K in θ_p − θ at K + 1 Chebyshev
    nodes over [θ − delta, θ + delta], and multiplied with the Taylor polynomial of C.

    Parameters
    ----------
    coeff : ndarray of complex, shape (K + 1, ..., N+1, J)
        ∂^k C/∂θ_p^k at ``theta`` [m/rad^k].
    response : callable
        ``response(theta_p)`` gives the gains G, shape (N+1, J) [1].
    theta, delta : float
        Expansion point and half-width of the interval of use [rad].

    Returns
    -------
    ndarray of complex, the shape of ``coeff``
        ∂^k (G C)/∂θ_p^k at ``theta`` [m/rad^k].
    """
    order = coeff.shape[0] - 1
    if delta <= 0.0 or order == 0:
        return coeff * response(theta)
    x = np.cos(np.pi * (np.arange(order + 1) + 0.5) / (order + 1))  # nodes in [−1, 1]
    gains = np.stack([response(theta + delta * v) for v in x])  # (K+1, N+1, J)
    powers = np.linalg.solve(np.vander(x, increasing=True), gains.reshape(order + 1, -1))
    powers = powers.reshape(gains.shape) / (delta ** np.arange(order + 1))[:, None, None]  # G = Σ_i g_i δ^i
    extra = (1,) * (coeff.ndim - 3)
    out = np.zeros_like(coeff)
    for k in range(order + 1):  # (G C)^(k)/k! = Σ_{i+r=k} g_i C^(r)/r!
        for r in range(k + 1):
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
        directions as (Q, ...) (``Plant._stacked``).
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
                           theta, delta)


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
        Error allowed per sample for the non-uniform FFTs of the K + 1 orders together [m].
    order : int
        Highest derivative K in ``terms`` [1].

    Notes
    -----
    Order k of block a is one :class:`~models.synthesis.LineSeries` with weights δ^k/k! (times
    the attitude angles for the gradient terms), at the FFT tolerance
    tolerance / ((K + 1) S_k δ_a^k/k!) (between 1e-14 and 1e-4), with S_k the sum of the
    order's |c| (gradient terms at 1 mrad) and δ_a the largest |θ_p − θ_a| of the block: the
    small high orders take cheap FFTs. The orders are summed in a fixed order, so a sample's
    value depends on its index only. One block is kept at a time.
    """

    def __init__(self, motion: SymmetricMotion, sample_rate: float, terms: Callable[[float], np.ndarray], *,
                 block: int, tolerance: float, order: int = TAYLOR_ORDER) -> None:
        self.motion = motion
        self.sample_rate = positive("sample_rate", sample_rate, "Hz")
        self.block = integer("block", block, minimum=1)
        self.tolerance = positive("tolerance", tolerance, "m")
        self.order = integer("order", order, minimum=0)
        self._terms = terms
        self._cached: tuple[int, float, list[LineSeries]] | None = None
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

    def _series(self, a: int) -> tuple[float, list[LineSeries]]:
        """θ_a and the series of each order of block a (computed when first needed)."""
        if self._cached is None or self._cached[0] != a:
            self._cached = None
            fs, p = self.sample_rate, self.block
            mid = (a * p + 0.5 * (p - 1)) / fs
            theta_a, first, last = (float(x) for x in self.motion.theta(np.array([mid, a * p / fs, (a * p + p - 1) / fs])))
            delta = max(first - theta_a, theta_a - last)
            c = np.asarray(self._terms(mid, delta))
            scale = np.array([1.0] + [1e-3] * (c.shape[1] - 1))[:, None, None, None]
            weight = np.where(np.arange(c.shape[3]) == 0, 1.0, 2.0)[:, None]
            series = []
            for k in range(self.order + 1):
                size = float(np.sum(np.abs(c[k]) * scale * weight)) * delta**k / math.factorial(k)
                eps = 1e-4 if size == 0.0 else min(1e-4, max(1e-14, self.tolerance / ((self.order + 1) * size)))
                series.append(LineSeries(c[k], tolerance=eps))
            self._cached = (a, theta_a, series)
        return self._cached[1], self._cached[2]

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
        index = np.arange(start, start + count, dtype=np.int64)
        spin, polhode = self.phases(index)
        theta = self.motion.theta(index / self.sample_rate)
        out = None
        pos = 0
        while pos < count:
            a = (start + pos) // self.block
            take = min((a + 1) * self.block - start - pos, count - pos)
            part = slice(pos, pos + take)
            theta_a, series = self._series(a)
            u = np.zeros((take, series[0].n_terms))
            u[:, 0] = 1.0
            if attitude is not None:
                u[:, 1:] = attitude[part]
            delta = theta[part] - theta_a
            for k, order_k in enumerate(series):
                vals = order_k.evaluate(spin[part], polhode[part], u * (delta**k / math.factorial(k))[:, None])
                if out is None:
                    out = np.zeros((count, vals.shape[1]))
                out[part] += vals
            pos += take
        return np.zeros((0, 0)) if out is None else out


def _wrap(x: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to [−π, π)."""
    return x - 2.0 * np.pi * np.floor((x + np.pi) / (2.0 * np.pi))
