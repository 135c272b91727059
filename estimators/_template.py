"""Template algebra of the Kalman estimator: the harmonic design of a block, its Gram
matrix in closed form, the design rotated to a block's phase, and the Gauss–Newton refinement
of the acquisition frequency (Eq. 22 with all harmonics).

Designs ``(M, 2N)``: columns cos nφ_j for n = 1…N, then sin nφ_j; coefficients ``(2N, K)``
(α_n, then β_n, per sensor).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.signal.windows import dpss

from .spin_acquisition import initial_spin_frequency

__all__ = [
    "SLOPE_TOLERANCE",
    "BlockDesign",
    "acquisition_frequency",
    "derivative",
    "harmonic_exponentials",
    "low_frequency_basis",
    "phase_gram",
    "refine_frequency",
]

_TWO_PI = 2.0 * math.pi


def harmonic_exponentials(phi0: float, delta: float, m: int, n: int, index: np.ndarray) -> np.ndarray:
    """Real block design X = [cos nφ_j | sin nφ_j]_{n=1..N} (M, 2N), φ_j = φ0 + Δ·index_j.

    Built by doubling, e^{i(n+k)φ} = e^{inφ}·e^{ikφ}: log₂N vector products.

    Parameters
    ----------
    phi0 : float
        Phase of the first sample [rad].
    delta : float
        Phase advance per sample [rad].
    m, n : int
        Samples M and harmonics N [1].
    index : numpy.ndarray
        ``(M,)`` sample indices 0 … M−1 as floats.
    """
    e = np.empty((m, n), dtype=complex)
    e[:, 0] = np.exp(1j * (phi0 + delta * index))
    k = 1
    while k < n:
        take = min(k, n - k)
        np.multiply(e[:, :take], e[:, k - 1 : k], out=e[:, k : k + take])
        k += take
    x = np.empty((m, 2 * n))
    x[:, :n] = e.real
    x[:, n:] = e.imag
    return x


def derivative(coef: np.ndarray, harmonic: np.ndarray) -> np.ndarray:
    """Coefficients (2N, K) of ∂T/∂φ for a template ``coef``: (α, β)_n → (nβ, −nα)_n;
    ``harmonic`` is n = 1 … N as floats."""
    n = harmonic.size
    h = harmonic[:, None]
    return np.vstack([h * coef[n:], -h * coef[:n]])


@functools.lru_cache(maxsize=8)
def gram_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.arange(1, n + 1)
    diff = k[:, None] - k[None, :]
    return np.abs(diff), diff < 0, k[:, None] + k[None, :]


def phase_gram(phi0: float, delta: float, m: int, n: int) -> np.ndarray:
    """XᵀX of the block design X = [cos kφ_j, sin kφ_j]_{k=1..n}, φ_j = φ0 + Δ j, j < m,
    from closed-form sums S_q = Σ_j e^{iqφ_j}, q = 0 … 2n."""
    q = np.arange(2 * n + 1)
    step = np.exp(1j * q * delta)
    den = 1.0 - step
    small = np.abs(den) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        geo = np.where(small, m, (1.0 - np.exp(1j * q * delta * m)) / np.where(small, 1.0, den))
    if np.any(small & (q > 0)):  # q·Δ a multiple of 2π: sum directly
        j = np.arange(m)
        for i in np.flatnonzero(small & (q > 0)):
            geo[i] = np.exp(1j * q[i] * delta * j).sum()
    s = np.exp(1j * q * phi0) * geo
    absdiff, negative, total = gram_indices(n)
    d_re = s.real[absdiff]
    d_im = s.imag[absdiff]
    d_im[negative] *= -1.0  # S_{−q} = conj S_q
    t_re = s.real[total]
    t_im = s.imag[total]
    out = np.empty((2 * n, 2 * n))
    out[:n, :n] = 0.5 * (d_re + t_re)
    out[n:, n:] = 0.5 * (d_re - t_re)
    cs = 0.5 * (t_im - d_im)  # Σ cos(kφ) sin(lφ), rows k, columns l
    out[:n, n:] = cs
    out[n:, :n] = cs.T
    return out


def refine_frequency(z: np.ndarray, fs: float, f0: float, f0_std: float, n: int,
                      iterations: int = 3) -> tuple[float, float]:
    """Gauss–Newton steps of the multi-harmonic fit (Eq. 22 with all N harmonics, a cubic
    for the MC drift) on the frequency, common to all sensors with complete data.

    Returns the refined frequency and its standard deviation [Hz]; the input unchanged if
    a step is not smaller than the stated uncertainty allows.
    """
    good = np.all(np.isfinite(z), axis=0)
    if not good.any():
        return f0, f0_std
    zg = z[:, good]
    m = z.shape[0]
    t = (np.arange(m) - 0.5 * (m - 1)) / fs
    poly = np.vander(t / max(abs(t[0]), 1e-300), 4, increasing=True)
    h = np.arange(1, n + 1)
    f = f0
    std = f0_std
    for _ in range(iterations):
        arg = _TWO_PI * np.outer(f * t, h)
        cos, sin = np.cos(arg), np.sin(arg)
        x = np.hstack([poly, cos, sin])
        coef, *_ = np.linalg.lstsq(x, zg, rcond=None)
        resid = zg - x @ coef
        sigma2 = np.einsum("ij,ij->j", resid, resid) / (m - x.shape[1])
        a, b = coef[4 : 4 + n], coef[4 + n :]
        # ∂z/∂f = 2π t Σ n (−a sin + b cos), projected off the design.
        g = _TWO_PI * t[:, None] * ((-sin * h) @ a + (cos * h) @ b)
        q, _ = np.linalg.qr(x)
        g_perp = g - q @ (q.T @ g)
        r_perp = resid  # already orthogonal to the design
        info = float(np.sum(np.einsum("ij,ij->j", g_perp, g_perp) / sigma2))
        if not info > 0:
            break
        step = float(np.sum(np.einsum("ij,ij->j", g_perp, r_perp) / sigma2)) / info
        std = 1.0 / math.sqrt(info)
        if abs(step) > 5.0 * max(f0_std, std) + 0.5 / (m / fs):
            return f0, f0_std  # not converging: keep the interpolated estimate
        f += step
        if abs(step) < 0.01 * std:
            break
    return f, std


SLOPE_TOLERANCE = 1e-6  # rad: see KalmanEstimator._design


class BlockDesign:
    """X = X_b·R and G̃ = Rᵀ G̃_b R for R the per-harmonic rotation by nφ_c
    (cos nφ_c, sin nφ_c = ``c``, ``s``), applied without forming X."""

    __slots__ = ("_gram", "_gram_base", "base", "c", "s")

    def __init__(self, base: np.ndarray, gram_base: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
        self.base = base
        self._gram_base = gram_base
        self.c = c[:, None]
        self.s = s[:, None]
        self._gram: np.ndarray | None = None

    def _rt(self, y: np.ndarray) -> np.ndarray:
        """Rᵀ y for y (2N, ·): [c·a − s·b; s·a + c·b]."""
        return _rotate(self.c, self.s, y, inverse=False)

    def _r(self, y: np.ndarray) -> np.ndarray:
        """R y: [c·a + s·b; c·b − s·a], the rotation by −s (negation and the order of a
        sum's terms change no bit)."""
        return _rotate(self.c, self.s, y, inverse=True)

    def rhs(self, zp: np.ndarray) -> np.ndarray:
        """Xᵀ zp (2N, K)."""
        return self._rt(self.base.T @ zp)

    def values(self, coef: np.ndarray) -> np.ndarray:
        """X coef (M, ·)."""
        return self.base @ self._r(coef)

    @property
    def gram(self) -> np.ndarray:
        """Rᵀ G_b R (G_b symmetric), column-major: the rotation of the rows of G_b, then of
        the rows of its transpose, held column-major as that transpose is (a product's
        rounding depends on its operands' order).

        Both rotations run on C-order operands with the cosines and sines repeated along
        the rows: products of operands of one shape run faster than ones broadcast from
        (N, 1) or on the halves of a column-major array, by more than the two copies cost.
        The numbers are those of the elementwise formula either way."""
        if self._gram is None:
            width = self._gram_base.shape[1]
            c = np.repeat(self.c, width, axis=1)
            s = np.repeat(self.s, width, axis=1)
            once = _rotate(c, s, self._gram_base, inverse=False)
            self._gram = np.asfortranarray(_rotate(c, s, np.ascontiguousarray(once.T), inverse=False))
        return self._gram


def _rotate(c: np.ndarray, s: np.ndarray, y: np.ndarray, *, inverse: bool) -> np.ndarray:
    """[c·a − s·b; s·a + c·b] (``inverse``: [c·a + s·b; c·b − s·a]) for y = [a; b] (2N, W)
    and c, s (N, 1) or (N, W), into a new array of y's memory order (a product's rounding
    depends on its operands' order)."""
    n = c.shape[0]
    a, b = y[:n], y[n:]
    out = np.empty_like(y)
    top, bottom = out[:n], out[n:]
    tmp = np.empty(a.shape)
    np.multiply(c, a, out=top)
    np.multiply(s, b, out=tmp)
    np.multiply(c, b, out=bottom)
    if inverse:
        np.add(top, tmp, out=top)
        np.multiply(s, a, out=tmp)
        np.subtract(bottom, tmp, out=bottom)
    else:
        np.subtract(top, tmp, out=top)
        np.multiply(s, a, out=tmp)
        np.add(bottom, tmp, out=bottom)
    return out


def acquisition_frequency(acquisition: np.ndarray, fs: float, initial: float | None,
                          block_duration: float) -> tuple[float, float]:
    """The spin frequency of the acquisition data and its standard deviation [Hz].

    Without ``initial``: :func:`estimators.spin_acquisition.initial_spin_frequency` over all lines.
    With it, a guess checked against the data: the spectrum's line within one block
    resolution 1/``block_duration`` of it (a guess off by ±0.4/T_block still converges); if
    the acquisition finds no line there, the guess is used as given.
    """
    if initial is not None:
        f0 = float(initial)
        f0_std = 1.0 / (acquisition.shape[0] / fs)
        width = 1.0 / block_duration
        try:
            found = initial_spin_frequency(acquisition, fs, f_min=max(f0 - width, 5.0 * fs / acquisition.shape[0]),
                                           f_max=f0 + width)
            f0, f0_std = found.frequency, max(found.uncertainty, 1e-9 * found.frequency)
        except ValueError:
            pass
    else:
        guess = initial_spin_frequency(acquisition, fs)
        f0 = guess.frequency
        f0_std = max(guess.uncertainty, 1e-9 * f0)
    return f0, f0_std


def low_frequency_basis(m: int, nw: float, tau: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``(M, b)`` of the low-frequency subspace projected out of every block:
    the constant, the slope ``tau`` (M,) [s] and discrete prolate spheroidal sequences of
    time-half-bandwidth ``nw`` = W·T [1].

    A block shorter than 1/(2W) holds less than one degree of freedom of the band (Shannon
    number 2WT < 1): the constant alone. A slope or a taper would lie almost inside the span
    of the harmonics of a block a few spin periods long (a ramp over one period is a
    sawtooth) and leave the template's normal equations singular in that direction, for
    ever at a whole number of periods.
    """
    if 2.0 * nw < 1.0:
        return np.full((m, 1), 1.0 / math.sqrt(m))
    count = max(2, math.ceil(2.0 * nw) + 1)
    basis = dpss(m, max(nw, 0.5), Kmax=count, sym=False).T
    q, _ = np.linalg.qr(np.column_stack([np.ones(m), tau, basis]))
    return q
