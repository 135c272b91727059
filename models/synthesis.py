"""Fast synthesis of the sensor output's lines: a bank of spin (and polhode) lines evaluated at
arbitrary sample phases (:class:`LineSeries`) and, for a constant spin rate, sample by sample
in blocks (:class:`UniformSpinSynth`).

The full model (Eq. 11–12) is a two-dimensional Fourier series in the spin phase φ_s and the
polhode phase φ_p, the simplified model (Eq. 20–21) a one-dimensional one in φ_s (see
:mod:`models.readout`). Only n >= 0 is kept (H_{−n} = conj(H_n) for a real surface); the
series is evaluated with a non-uniform FFT (FINUFFT, type 2, tolerance ``NUFFT_TOLERANCE``
relative to the coefficient sum, FFTW plans chosen without timing so that the bits do not
change between processes).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import finufft
import numpy as np

from .phase import wrapped_phase
from .validation import InputShapeError, InputTypeError, fail, in_range

__all__ = ["NUFFT_TOLERANCE", "LineSeries", "UniformSpinSynth"]

NUFFT_TOLERANCE = 1e-14
# FFTW_ESTIMATE | FFTW_UNALIGNED: a plan chosen without timing runs and independent of the
# arrays' alignment, so the same inputs give the same bits in every process (FINUFFT's
# default, FFTW_MEASURE, picks plans by timing, which can change the last bits from one
# process to the next).
_FFTW_FLAGS = 64 | 2


@dataclass(frozen=True, eq=False)
class LineSeries:
    """A bank of spin (and polhode) lines evaluated at arbitrary sample phases.

    The value for sensor k at a sample with spin phase φ_s and polhode phase φ_p is

        s^k = Re[ Σ_q u_q Σ_{n>=0} Σ_j w_n c[q, k, n, j] e^{−inφ_s + ijφ_p} ],   w_0 = 1, w_n = 2,

    i.e. the real series Σ_{n=−∞}^{∞} of Eq. 11/20 for each term q, weighted per sample by
    u_q (1 for the static shape; attitude angles for their gradient terms).

    Parameters
    ----------
    coefficients : ndarray of complex, shape (Q, K, N+1, J)
        c[q, k, n, j + B] [m, or m/rad for gradient terms]; J = 2B + 1 (J = 1: no polhode).
    tolerance : float, optional
        Relative tolerance of the non-uniform FFT [1] (default ``NUFFT_TOLERANCE``).
    """

    coefficients: np.ndarray
    tolerance: float = NUFFT_TOLERANCE

    def __post_init__(self) -> None:
        object.__setattr__(self, "tolerance", in_range("tolerance", self.tolerance, 1e-16, 0.1, "1"))
        c = np.asarray(self.coefficients, dtype=complex)
        if c.ndim != 4 or c.shape[3] % 2 != 1:
            fail("coefficients", "shape (Q, K, N+1, 2B+1)", f"shape {c.shape}", InputShapeError, shown=True)
        c = c.copy()
        c[:, :, 1:, :] *= 2.0
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)
        q, k, n1, j = c.shape
        m1 = 2 * n1  # modes -n1 .. n1-1 along n; only n >= 0 filled
        grid = np.zeros((q * k, m1, j) if j > 1 else (q * k, m1), complex)
        if j > 1:
            grid[:, n1:, :] = c.reshape(q * k, n1, j)
        else:
            grid[:, n1:] = c.reshape(q * k, n1)
        grid.setflags(write=False)
        object.__setattr__(self, "_grid", grid)

    @property
    def n_terms(self) -> int:
        return self.coefficients.shape[0]

    @property
    def n_sensors(self) -> int:
        return self.coefficients.shape[1]

    def evaluate(self, spin_phase: np.ndarray, polhode_phase: np.ndarray | None = None,
                 weights: np.ndarray | None = None) -> np.ndarray:
        """Series values at the given phases.

        Parameters
        ----------
        spin_phase : ndarray, shape (T,)
            φ_s at each sample, wrapped to [−π, π) [rad].
        polhode_phase : ndarray, shape (T,), optional
            φ_p at each sample, wrapped [rad]; required when J > 1.
        weights : ndarray, shape (T, Q), optional
            u_q per sample; default: the first term only with weight 1.

        Returns
        -------
        ndarray, shape (T, K)
        """
        x = -np.asarray(spin_phase, dtype=float)
        t = x.size
        q, k, n1, j = self.coefficients.shape
        if t == 0:
            return np.zeros((0, k))
        grid = self._grid
        if j > 1:
            if polhode_phase is None:
                fail("polhode_phase", "phases for a series with polhode sidebands", None, InputTypeError)
            plan = finufft.Plan(2, (2 * n1, j), n_trans=q * k, eps=self.tolerance, isign=1,
                                nthreads=1, fftw=_FFTW_FLAGS)
            plan.setpts(x, np.asarray(polhode_phase, dtype=float))
        else:
            plan = finufft.Plan(2, (2 * n1,), n_trans=q * k, eps=self.tolerance, isign=1,
                                nthreads=1, fftw=_FFTW_FLAGS)
            plan.setpts(x)
        vals = plan.execute(grid).real.reshape(q, k, t)
        if weights is None:
            return vals[0].T.copy()
        w = np.asarray(weights, dtype=float)
        if w.shape != (t, q):
            fail("weights", f"shape ({t}, {q})", f"shape {w.shape}", InputShapeError, shown=True)
        return np.einsum("qkt,tq->tk", vals, w)


class UniformSpinSynth:
    """Spin lines of a 1-D :class:`LineSeries` at a constant spin rate, by blocks.

    For φ_s(i) = 2π(offset + r·i) the sample i = aP + b of block a has
    e^{−inφ_s(i)} = e^{−inφ_s(aP)} e^{−in·2πrb}: the second factor is one fixed
    (N+1) × P matrix for the whole run, so each block is a matrix product — exact, and
    faster than a non-uniform FFT. Blocks are computed in fixed groups aligned to absolute
    sample indices (and the last group is kept), so every sample has the same value
    whatever the chunking of the calls.

    Parameters
    ----------
    series : LineSeries
        With no polhode sidebands (J = 1).
    rate : float
        Spin rate [cycles/sample].
    offset : float
        Spin phase at sample 0 [cycles].
    block : int
        Samples per block P [1].
    group : int
        Blocks per matrix product [1].
    """

    def __init__(self, series: LineSeries, rate: float, offset: float, *, block: int = 1000, group: int = 20) -> None:
        c = series.coefficients
        if c.shape[3] != 1:
            fail("series", "a series without polhode sidebands (J = 1)", f"J = {c.shape[3]}", shown=True)
        self._c = c[..., 0]  # (Q, K, N+1), weights w_n included
        self._rate = float(rate)
        self._offset = float(offset)
        self._block = int(block)
        self._group = int(group)
        n = np.arange(self._c.shape[2])
        b = np.arange(self._block)
        ph = wrapped_phase(n[:, None] * b[None, :], self._rate)
        self._basis = np.vstack([np.cos(ph), np.sin(ph)])  # (2(N+1), P)
        self._n = n
        self._minus_in = -1j * n[None, :]  # (1, N+1)
        self._block_offsets = np.arange(self._group) * self._block
        q, k, n1 = self._c.shape
        # Work arrays reused by every group: the real block matrix and the product. The
        # cached group is the product itself (A, Q, K, P), read block by block.
        self._mat = np.empty((self._group, q, k, 2 * n1))
        self._out = np.empty((self._group * q * k, self._block))
        self._cached: tuple[int, np.ndarray] | None = None

    @property
    def span(self) -> int:
        """Samples per group [1]."""
        return self._block * self._group

    def _compute(self, g: int) -> np.ndarray:
        """Group g as (A, Q, K, P): blocks a of samples (gA + a)P + b."""
        q, k, n1 = self._c.shape
        starts = g * self.span + self._block_offsets
        phi = wrapped_phase(starts, self._rate, offset=self._offset)  # (A,)
        rot = np.exp(self._minus_in * phi[:, None])  # (A, N+1)
        coeff = self._c[None] * rot[:, None, None, :]  # (A, Q, K, N+1)
        mat = self._mat
        mat[..., :n1] = coeff.real
        mat[..., n1:] = coeff.imag
        out = np.matmul(mat.reshape(-1, 2 * n1), self._basis, out=self._out)
        return out.reshape(self._group, q, k, self._block)

    def _pieces(self, start: int, count: int) -> Iterator[tuple[int, np.ndarray, int, int]]:
        """Samples start … start+count−1 by block: yields (pos, lines, lo, take) with
        lines (Q, K, P) the block holding samples start+pos … start+pos+take−1 at lo … lo+take−1.
        A view into the cached group, valid until the next group is computed."""
        pos = 0
        span = self._block * self._group
        p = self._block
        while pos < count:
            i = start + pos
            g = i // span
            if self._cached is None or self._cached[0] != g:
                self._cached = None  # the work array is about to be overwritten
                self._cached = (g, self._compute(g))
            a, lo = divmod(i - g * span, p)
            take = min(p - lo, count - pos)
            yield pos, self._cached[1][a], lo, take
            pos += take

    def values(self, start: int, count: int) -> np.ndarray:
        """Line sums for samples start … start+count−1, shape (Q, K, count)."""
        q, k, _ = self._c.shape
        out = np.empty((q, k, count))
        for pos, lines, lo, take in self._pieces(start, count):
            out[:, :, pos: pos + take] = lines[:, :, lo: lo + take]
        return out

    def _subtract_from(self, z: np.ndarray, start: int) -> None:
        """z[t] −= line sum of the first term (q = 0) at sample start + t, in place; z (count, K).

        The same numbers as ``z -= values(start, count)[0].T``, without the copies."""
        for pos, lines, lo, take in self._pieces(start, z.shape[0]):
            z[pos: pos + take] -= lines[0, :, lo: lo + take].T
