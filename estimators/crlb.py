"""The Cramér–Rao bound on the spin frequency: from sensor-noise levels and harmonic
amplitudes, from a noise ASD, and from data with a known phase (the bound a spin
estimator is scored against).

References: Kay, *Fundamentals of Statistical Signal Processing* I, Sec. 3.11; Rife &
Boorstyn, IEEE Trans. IT-20, 591 (1974).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import scipy.linalg
from scipy import signal

from models.validation import InputShapeError, fail, integer, positive

from ._inputs import per_channel
from ._polhode_search import distinct_lines

__all__ = ["HarmonicInformation", "PhaseNoiseBound", "crlb_from_asd", "harmonic_information", "spin_frequency_crlb"]


def spin_frequency_crlb(
    amplitudes: npt.ArrayLike,
    sigma: float | npt.ArrayLike,
    n_samples: int,
    sample_rate: float,
) -> float:
    """Cramér–Rao bound on the spin frequency from harmonics in white noise [Hz].

    Sensor ``k`` records ``Σ_n a_{n,k} cos(2π n f t + φ_{n,k})`` plus white Gaussian
    noise of deviation ``σ_k``; ``f``, all amplitudes and phases unknown.  Harmonic ``n``
    brings ``n²`` times its SNR ``a²/(2σ²)``; with the phases eliminated (Kay I, Sec.
    3.11; Rife & Boorstyn 1974), for N samples at ``fs``::

        var(f̂) ≥ 12 fs² / ((2π)² N (N² − 1) Σ_k Σ_n n² a_{n,k}² / (2 σ_k²))

    falling as ``T^(-3/2)``; ``a`` is the *peak* amplitude.  ``numbers.md`` writes
    ``a²/σ²`` for ``a²/(2σ²)``, a bound √2 lower in deviation that the Monte Carlo LS fit
    of ``tests/test_crlb_and_scores.py`` does not reach; it does reach this one.

    Parameters
    ----------
    amplitudes : array_like
        ``(K, N_h)`` peak amplitudes ``a_{n,k}`` [m] of harmonics ``n = 1..N_h`` on
        sensor ``k``, or ``(N_h,)`` for one sensor.
    sigma : float or array_like
        per-sample noise deviation [m], scalar or ``(K,)``, > 0.
    n_samples : int
        N [1], ≥ 2.
    sample_rate : float
        ``fs`` [Hz], > 0.

    Returns
    -------
    float
        bound on the deviation of an unbiased ``f̂`` [Hz]; ``inf`` without signal.

    Raises
    ------
    ValueError
        on shapes that do not agree or values out of range.
    """
    amp = np.asarray(amplitudes, dtype=float)
    amp = amp[None, :] if amp.ndim == 1 else amp
    if amp.ndim != 2 or 0 in amp.shape:
        fail("amplitudes", "shape (K, N_h) or (N_h,)", f"shape {amp.shape}", InputShapeError, shown=True)
    if not np.all(np.isfinite(amp)):
        fail("amplitudes", "finite values", amp)
    s = per_channel("sigma", sigma, amp.shape[0], "m")
    n = integer("n_samples", n_samples, minimum=2)
    fs = positive("sample_rate", sample_rate, "Hz")
    harmonic = np.arange(1, amp.shape[1] + 1, dtype=float)
    information = float(np.sum((harmonic * amp) ** 2 / (2.0 * s[:, None] ** 2)))
    if information == 0.0:
        return math.inf
    return math.sqrt(12.0 * fs**2 / ((2.0 * math.pi) ** 2 * n * (n * n - 1.0) * information))


def crlb_from_asd(
    amplitudes: npt.ArrayLike,
    asd: float | npt.ArrayLike,
    duration: float,
    sample_rate: float,
) -> float:
    """:func:`spin_frequency_crlb` with ``σ = asd·√(fs/2)``, ``N = round(T·fs)`` [Hz].

    ``amplitudes`` [m] and ``sample_rate`` [Hz] as there; ``asd`` is the white noise
    ASD per sensor [m/√Hz], scalar or ``(K,)``, > 0 (3 pm/√Hz at 1 kHz is σ = 67 pm);
    ``duration`` the record length T [s].  Raises ``ValueError`` as
    :func:`spin_frequency_crlb`, or if ``T·fs`` rounds to fewer than 2 samples.
    """
    fs = positive("sample_rate", sample_rate, "Hz")
    t = positive("duration", duration, "s")
    n = round(t * fs)
    if n < 2:
        fail("duration", f"at least 2 samples at {fs:g} Hz", f"{t:g} s", shown=True)
    amp = np.asarray(amplitudes, dtype=float)
    sensors = amp.shape[0] if amp.ndim == 2 else 1
    sigma = per_channel("asd", asd, sensors, "m/sqrt(Hz)") * math.sqrt(0.5 * fs)
    return spin_frequency_crlb(amp, sigma, n, fs)


# ----------------------------------------------------------------------- truth means


class HarmonicInformation(NamedTuple):
    """Spin-frequency information of a record, from :func:`harmonic_information`.

    amplitudes : ``(K, N_h)`` peak amplitudes [m]; noise : ``(K, N_h)`` per-sample noise
    deviation at each harmonic, σ_{n,k} = √(S_k(n f)·fs/2) [m]; information : Σ n² a²/(2σ²)
    [1] (with a polhode, that of every line with f_p unknown); sample_rate [Hz].
    """

    amplitudes: np.ndarray
    noise: np.ndarray
    information: float
    sample_rate: float

    def bound(self, duration: float | npt.ArrayLike) -> np.ndarray:
        """Cramér–Rao bound on the spin frequency for ``duration`` [s] of such data [Hz]."""
        n = np.round(np.asarray(duration, dtype=float) * self.sample_rate)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.sqrt(12.0 * self.sample_rate**2
                           / ((2.0 * math.pi) ** 2 * n * (n * n - 1.0) * self.information))


class PhaseNoiseBound(NamedTuple):
    """The spin-frequency bound of a record whose phase carries, besides the harmonics'
    white noise (``information``), a common phase noise of its own: the housing's rotation
    about the spin axis, which the sensors cannot tell from the spin phase.

    The phase is taken in blocks of ``block`` [s]: each block's mean phase has the white
    part's variance 1/(I·M) (M samples a block, I the per-sample information) and the
    rotation's block means, whose covariance across blocks is the sample autocovariance of
    ``phase_noise`` (its block means over the whole record, taken as stationary; the biased
    estimate, which keeps the covariance positive semi-definite). The bound
    is the generalised-least-squares variance of the phase's slope over the blocks of the
    duration: the Cramér–Rao bound of a Gaussian phase noise with that covariance.

    information : HarmonicInformation; phase_noise : ``(N,)`` the rotation [rad] at the
    sample rate; block [s].
    """

    information: HarmonicInformation
    phase_noise: np.ndarray
    block: float = 1.0

    @property
    def noise(self) -> np.ndarray:
        """The harmonics' noise, as :attr:`HarmonicInformation.noise`."""
        return self.information.noise

    def bound(self, duration: float | npt.ArrayLike) -> np.ndarray:
        """The bound on the spin frequency for ``duration`` [s] (one value per duration) [Hz]."""
        fs = self.information.sample_rate
        m = max(1, round(self.block * fs))
        n_blocks = self.phase_noise.size // m
        means = self.phase_noise[: n_blocks * m].reshape(n_blocks, m).mean(axis=1)
        means = means - means.mean()
        white = 1.0 / (self.information.information * m)
        out = []
        for t in np.atleast_1d(np.asarray(duration, dtype=float)):
            b = int(min(n_blocks, math.floor(t / self.block)))
            if b < 2:
                out.append(math.nan)
                continue
            lag = np.array([np.dot(means[: n_blocks - j], means[j:]) for j in range(b)]) / n_blocks  # biased: PSD
            cov = scipy.linalg.toeplitz(lag) + white * np.eye(b)
            h = np.column_stack([np.ones(b), np.arange(b) * self.block])
            info = h.T @ scipy.linalg.solve(cov, h)
            out.append(math.sqrt(scipy.linalg.solve(info, np.eye(2))[1, 1]) / (2.0 * math.pi))
        return np.asarray(out) if np.ndim(duration) else np.asarray(out[0])


def harmonic_information(
    z: npt.ArrayLike,
    phase: npt.ArrayLike,
    sample_rate: float,
    frequency: float,
    *,
    n_harmonics: int | None = None,
    segment: float = 1.0,
    polhode_phase: npt.ArrayLike | None = None,
    sidebands: int = 4,
) -> HarmonicInformation:
    """Harmonic amplitudes and the noise at each harmonic, for the spin-frequency bound.

    Fits Σ_n a cos nφ + b sin nφ (φ the true spin phase), with a cubic for the MC drift, to
    each sensor's record; the residual's PSD (Welch, ``segment`` [s] Hann segments) at
    n·f, averaged over ±1 Hz, gives σ_{n,k}. The bound of :func:`spin_frequency_crlb`
    with this coloured noise (each harmonic weighted by its own SNR) is then
    ``var f̂ ≥ 12 fs²/((2π)² N(N²−1) Σ_{k,n} n² a²_{n,k}/(2σ²_{n,k}))``. Sensors with
    non-finite samples are left out.

    With an undamped polhode (``polhode_phase`` given) the record has lines at
    n f + j f_p (Eq. 11–14): the sidebands |j| ≤ ``sidebands`` of every harmonic and the
    lines j f_p are fitted too (with the polhode phase), so that they are not taken for
    noise at the harmonics (at f_p ≈ 1.1–1.4 Hz they lie within the ±1 Hz average). Every
    line then brings information along its gradient (n, j) in (f, f_p), and with f_p
    unknown the information on f is J_ff − J_fp²/J_pp (J summed over lines and sensors);
    the noise at a line is the residual's PSD there. ``amplitudes`` and ``noise`` stay
    those of the harmonics (j = 0).

    Parameters
    ----------
    z : array_like
        ``(N, K)`` sensor samples [m].
    phase : array_like
        ``(N,)`` true spin phase [rad].
    sample_rate, frequency : float
        fs and the spin frequency [Hz] (the harmonics used lie below Nyquist).
    n_harmonics : int, optional
        Harmonics fitted (default all with n·f < fs/2 − 1 Hz).
    segment : float
        Welch segment [s].
    polhode_phase : array_like, optional
        ``(N,)`` true polhode phase φ_p [rad] (``truth/polhode_phase`` of a data file).
    sidebands : int
        Largest |j| fitted with a polhode [1].
    """

    fs = positive("sample_rate", sample_rate, "Hz")
    f0 = positive("frequency", frequency, "Hz")
    x, ph, n_h = _check_record(z, phase, fs, f0, n_harmonics)
    lines, f_p, arg = _line_phases(ph, fs, f0, n_h, polhode_phase, sidebands)
    coef, resid = _fit_lines(x, arg, polhode_phase is not None)
    nl = lines.shape[0]
    amp = np.hypot(coef[4 : 4 + nl], coef[4 + nl :]).T  # (K, lines)
    noise = _line_noise(resid, lines, f0, f_p, fs, segment)
    harmonic = lines[:, 1] == 0
    return HarmonicInformation(amp[:, harmonic], noise[:, harmonic], _information(lines, amp, noise,
                                                                                 polhode_phase is not None), fs)


def _check_record(z: npt.ArrayLike, phase: npt.ArrayLike, fs: float, f0: float, n_harmonics: int | None
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    """The sensors with finite samples (N, K'), the phase (N,) and the harmonics fitted."""
    x = np.asarray(z, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    ph = np.asarray(phase, dtype=float)
    if ph.shape != (x.shape[0],):
        fail("phase", f"shape ({x.shape[0]},)", f"shape {ph.shape}", InputShapeError, shown=True)
    good = np.all(np.isfinite(x), axis=0)
    x = x[:, good]
    n_h = int(n_harmonics) if n_harmonics is not None else math.floor((0.5 * fs - 1.0) / f0)
    if n_h < 1 or x.shape[1] == 0:
        fail("z", "a harmonic below Nyquist and a sensor with finite samples", "none", shown=True)
    return x, ph, n_h


def _line_phases(ph: np.ndarray, fs: float, f0: float, n_h: int, polhode_phase: npt.ArrayLike | None,
                 sidebands: int) -> tuple[np.ndarray, float, np.ndarray]:
    """The lines (n, j) fitted, f_p [Hz] (0 without a polhode) and each line's phase
    (N, lines) [rad] along the true phases."""
    m = ph.shape[0]
    lines = np.column_stack([np.arange(1, n_h + 1), np.zeros(n_h, int)])  # (n, j)
    if polhode_phase is None:
        return lines, 0.0, np.outer(ph, lines[:, 0])
    pp = np.unwrap(np.asarray(polhode_phase, dtype=float))
    if pp.shape != (m,):
        fail("polhode_phase", f"shape ({m},)", f"shape {pp.shape}", InputShapeError, shown=True)
    f_p = abs(float(pp[-1] - pp[0])) / (2.0 * math.pi) * fs / max(m - 1, 1)
    lines = _polhode_lines(f0, f_p, fs, n_h, integer("sidebands", sidebands, minimum=1), m / fs)
    sign = 1.0 if pp[-1] >= pp[0] else -1.0
    return lines, f_p, np.outer(ph, lines[:, 0]) + np.outer(sign * pp, lines[:, 1])


def _fit_lines(x: np.ndarray, arg: np.ndarray, polhode: bool) -> tuple[np.ndarray, np.ndarray]:
    """The coefficients [cubic | cos | sin] and the residual (N, K) [m] of the lines of phase
    ``arg`` fitted with a cubic for the MC drift."""
    t = np.linspace(-1.0, 1.0, x.shape[0])
    design = np.hstack([np.vander(t, 4, increasing=True), np.cos(arg), np.sin(arg)])
    if not polhode:
        coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    else:  # ~10x the columns: the normal equations (lines ≥ 2/T apart, well conditioned)
        coef = scipy.linalg.cho_solve(scipy.linalg.cho_factor(design.T @ design), design.T @ x)
    return coef, x - design @ coef


def _line_noise(resid: np.ndarray, lines: np.ndarray, f0: float, f_p: float, fs: float, segment: float
                ) -> np.ndarray:
    """σ (K, lines) [m] at each line: the residual's Welch PSD (``segment`` [s] Hann segments)
    averaged over ±1 Hz (or 1.5 bins) about the line, as a per-sample deviation."""
    m = resid.shape[0]
    nper = max(16, min(m, round(segment * fs)))
    freq, psd = signal.welch(resid, fs, nperseg=nper, axis=0)
    noise = np.empty((lines.shape[0], resid.shape[1])).T  # (K, lines) in the amplitudes' memory order
    for i, (n, j) in enumerate(lines):
        band = np.abs(freq - abs(n * f0 + j * f_p)) <= max(1.0, 1.5 * fs / nper)
        noise[:, i] = np.sqrt(psd[band].mean(axis=0) * fs / 2.0)
    return noise


def _information(lines: np.ndarray, amp: np.ndarray, noise: np.ndarray, polhode: bool) -> float:
    """Σ n² a²/(2σ²) over harmonics and sensors [1]; with a polhode that of every line (n, j)
    along its gradient in (f, f_p), f_p unknown: J_ff − J_fp²/J_pp."""
    if not polhode:
        return float(np.sum((lines[None, :, 0] * amp) ** 2 / (2.0 * noise**2)))
    snr = np.sum(amp**2 / (2.0 * noise**2), axis=0)  # per line, summed over sensors
    n_l, j_l = lines[:, 0].astype(float), lines[:, 1].astype(float)
    j_pp = float(np.sum(j_l**2 * snr))
    return float(np.sum(n_l**2 * snr)) - (float(np.sum(n_l * j_l * snr)) ** 2 / j_pp if j_pp > 0 else 0.0)


def _polhode_lines(f0: float, f_p: float, fs: float, n_h: int, sidebands: int, duration: float) -> np.ndarray:
    """The lines (n, j) n = 0 … n_h, |j| ≤ ``sidebands`` (j > 0 at n = 0) of a record with a
    polhode below fs/2 − 1 Hz, 2/``duration`` [Hz] clear of DC and of each other (of two
    closer, a nearly commensurate f/f_p, the one :func:`~estimators._polhode_search.distinct_lines`
    prefers: the harmonic, then the lower |j|)."""
    n, j = np.meshgrid(np.arange(n_h + 1), np.arange(-sidebands, sidebands + 1), indexing="ij")
    cand = np.column_stack([n.ravel(), j.ravel()])
    cand = cand[((cand[:, 0] > 0) | (cand[:, 1] > 0)) & (np.abs(cand[:, 0] * f0 + cand[:, 1] * f_p) < 0.5 * fs - 1.0)]
    return distinct_lines(cand, f0, f_p, fs, 0.25 * duration)  # its tolerance 1/(2 · duration/4) = 2/duration
