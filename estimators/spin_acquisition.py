"""Spin-frequency acquisition from the sensor spectra (paper Sec. VII.B–C).

Sec. VII.C needs a first spin-frequency estimate better than 1/(2T) (T the record length)
for phase differencing (Eq. 26–27) to take over. :func:`initial_spin_frequency` makes it
from one batch, or several concatenated, of the K sensor outputs in three steps.

1. **Lines.** Each record, offset and drift removed, is transformed with a four-term
   Blackman–Harris window (sidelobes −92 dB: a 250 nm fundamental over 10 pm noise leaves
   no spurious peak) and divided by a local floor, the larger 25 % quantile of two 64-bin
   windows flanking the bin (near DC, of the bins nearer DC: red noise such as the
   drag-free residual is no line). Local maxima of the sensor average above λ are lines; λ
   makes a line from white noise as likely as ``false_alarm`` (union bound over bins and
   sensors, exact for a floor that is an order statistic of exponential bins).
2. **Fundamental.** Candidates are the ``n_peaks`` strongest lines divided by
   1…``max_harmonic``. A candidate f explains a line p ≈ h·f (0.6 bin; f refined by least
   squares over the lines matched so far) and scores Σ ln(C/λ) over them: the log lets a
   weak fundamental or odd harmonic count nearly as much as a strong line. The fundamental
   is the **highest** candidate within ``tie_fraction`` of the best score: f/2, f/3 explain
   the same lines and lose the tie, 2f, 3f miss the other harmonics. No line is needed at f
   itself. *Failure modes*: (i) odd harmonics carrying under ``tie_fraction`` of the score
   (≈ 60 dB below the even ones, 8 harmonics, 1 s) give 2f; (ii) foreign lines (aliases,
   tones) at odd multiples of f/2 carrying more give f/2; (iii) harmonics under ~8 bins
   apart (f < 8/T) crowd: only the strongest stand out of the window skirts and decide;
   (iv) under 5 cycles per record, a drift over a bin, or lines under red noise: no line.
3. **Refinement.** On the rectangular-window DFT each harmonic h ≤ ``max_harmonic`` of each
   sensor is interpolated from three bins (Quinn's second estimator by default) once the
   leakage of all other lines (the other harmonics, all negative-frequency images, a drift;
   least-squares fitted at the current estimate) is subtracted from them. The estimates
   (m + δ)·fs/(N·h) are averaged with their inverse variances h²·SNR; the uncertainty is the
   propagated Cramér–Rao noise times the Birge ratio of their scatter (Sec. VII.C: the
   spread over the sensors measures the error).

Records ``z`` are ``(N, K)`` arrays [m], time along axis 0; a 1-D record is one sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
from numpy.lib.stride_tricks import sliding_window_view
from scipy.optimize import brentq
from threadpoolctl import threadpool_limits

from models.validation import InputShapeError, choice, fail, in_range, integer, positive

__all__ = ["SpinFrequencyGuess", "initial_spin_frequency", "jacobsen", "macleod", "quinn_second"]

_BLACKMAN_HARRIS = (0.35875, 0.48829, 0.14128, 0.01168)
_FLOOR_GUARD = 5  # bins: the Blackman–Harris main lobe is ±4 bins
_FLOOR_WIDTH = 64  # bins in each flanking window of the noise floor (±25 % at 1σ)
_FLOOR_QUANTILE = 0.25  # of an exponential (χ²₂) bin: _Q_MEAN × its mean
_Q_MEAN = -math.log1p(-_FLOOR_QUANTILE)
_MATCH_TOLERANCE = 0.6  # bins between a line and a candidate's harmonic
_MIN_LINE_SNR = 100.0  # on-bin SNR (N|c|²/σ²) below which a line is not interpolated (outliers)
_MAX_FIT_HARMONICS = 120  # harmonics in the least-squares leakage model
_MAX_FIT_SIZE = 8_000_000  # entries of its design matrix (64 MB)
_CRB_BINS = 6.0 / (4.0 * math.pi**2)  # var(δ) × SNR for a tone, Cramér–Rao [bin²]


# --------------------------------------------------------------------- 3-bin interpolators
def _tau(x: np.ndarray) -> np.ndarray:
    r = math.sqrt(2.0 / 3.0)
    return 0.25 * np.log(3 * x * x + 6 * x + 1) - math.sqrt(6.0) / 24 * np.log((x + 1 - r) / (x + 1 + r))


def _quinn(xm: np.ndarray, x0: np.ndarray, xp: np.ndarray) -> np.ndarray:
    ap, am = (xp / x0).real, (xm / x0).real
    dp, dm = -ap / (1 - ap), am / (1 - am)
    return (dp + dm) / 2 + _tau(dp * dp) - _tau(dm * dm)


def _macleod(xm: np.ndarray, x0: np.ndarray, xp: np.ndarray) -> np.ndarray:
    rm, r0, rp = ((v * np.conj(x0)).real for v in (xm, x0, xp))
    g = (rm - rp) / (2 * r0 + rm + rp)
    return 2 * g / (np.sqrt(1 + 8 * g * g) + 1)  # = (√(1+8γ²) − 1)/(4γ), also at γ = 0


def _jacobsen(xm: np.ndarray, x0: np.ndarray, xp: np.ndarray) -> np.ndarray:
    return ((xm - xp) / (2 * x0 - xm - xp)).real


_INTERPOLATORS = {"quinn": _quinn, "macleod": _macleod, "jacobsen": _jacobsen}


def _three_bins(spectrum: npt.ArrayLike, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(spectrum)
    if x.ndim != 1 or x.size < 3:
        fail("spectrum", "a 1-D array of at least 3 DFT values", f"shape {x.shape}", InputShapeError, shown=True)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= x.size - 2:
        fail("k", f"an integer bin from 1 to {x.size - 2} (len(spectrum) - 2)", k)
    if x[k] == 0:
        fail(f"spectrum[{k}]", f"a tone at the peak bin k={k}", "0", shown=True)
    return tuple(np.asarray(x[k + i], dtype=complex) for i in (-1, 0, 1))


def quinn_second(spectrum: npt.ArrayLike, k: int) -> float:
    """Quinn's second estimator of a tone's fractional bin offset.

    With α₋ = Re(X[k−1]/X[k]), α₊ = Re(X[k+1]/X[k]), δ₋ = α₋/(1−α₋), δ₊ = −α₊/(1−α₊):
    δ = (δ₊+δ₋)/2 + τ(δ₊²) − τ(δ₋²), with
    τ(x) = ¼ ln(3x²+6x+1) − (√6/24) ln((x+1−√(2/3))/(x+1+√(2/3))).
    The τ terms favour the estimate from the larger neighbour, whose noise is smaller;
    swapped (τ(δ₋²) − τ(δ₊²)) they multiply the variance by ten.

    Parameters
    ----------
    spectrum : array_like, shape (M,)
        Complex DFT X[j] = Σ_n x_n e^{−2πijn/N} of a rectangular-windowed record [any unit].
    k : int
        The peak bin, 1 ≤ k ≤ M − 2 [1].

    Returns
    -------
    float
        δ [bin]: the tone is at bin k + δ, frequency (k + δ)·fs/N; |δ| ≤ ½ when k is the
        largest bin. Exact for a noise-free complex tone up to O(δ/N²).

    Raises
    ------
    ValueError
        if ``spectrum`` is not 1-D with ≥ 3 values, ``k`` not an inner bin, or X[k] = 0.

    References
    ----------
    B. G. Quinn, IEEE Trans. Signal Process. 45, 814 (1997).
    """
    return float(_quinn(*_three_bins(spectrum, k)))


def macleod(spectrum: npt.ArrayLike, k: int) -> float:
    """Macleod's 3-bin estimator: with R_j = Re(X[k+j]·conj(X[k])),
    γ = (R₋₁ − R₁)/(2R₀ + R₋₁ + R₁), δ = (√(1+8γ²) − 1)/(4γ) [bin]. Arguments and errors as
    :func:`quinn_second`. M. D. Macleod, IEEE Trans. Signal Process. 46, 141 (1998).
    """
    return float(_macleod(*_three_bins(spectrum, k)))


def jacobsen(spectrum: npt.ArrayLike, k: int) -> float:
    """Jacobsen's estimator δ = Re[(X[k−1] − X[k+1]) / (2X[k] − X[k−1] − X[k+1])] [bin].
    Arguments and errors as :func:`quinn_second`. E. Jacobsen, P. Kootsookos, IEEE Signal
    Process. Mag. 24(3), 123 (2007).
    """
    return float(_jacobsen(*_three_bins(spectrum, k)))


# --------------------------------------------------------------------------- the result
@dataclass(frozen=True)
class SpinFrequencyGuess:
    """An initial spin-frequency estimate (paper Sec. VII.C, first step).

    frequency : the spin fundamental [Hz]; uncertainty : its 1σ estimate [Hz];
    harmonic : the harmonic order carrying most weight in the refinement [1];
    harmonics : the orders interpolated [1]; coarse_frequency : the fundamental from the
    line pattern, before the 3-bin refinement [Hz]; resolution : fs/N [Hz];
    record_length : T = N/fs [s]; candidates : (frequency [Hz], score [1]) of every
    candidate fundamental, by frequency; per sensor (length K): sensor_frequency [Hz] (NaN
    when no harmonic of the sensor is strong enough), sensor_weight : share of the
    combination [1], noise_rms : noise σ per sample around the fundamental (±8 bins of the
    line-free residual, white-equivalent) [m], missing : non-finite samples replaced by the
    column mean [1].
    """

    frequency: float
    uncertainty: float
    harmonic: int
    harmonics: tuple[int, ...]
    coarse_frequency: float
    resolution: float
    record_length: float
    candidates: tuple[tuple[float, float], ...]
    sensor_frequency: tuple[float, ...]
    sensor_weight: tuple[float, ...]
    noise_rms: tuple[float, ...]
    missing: tuple[int, ...]

    def __post_init__(self) -> None:
        positive("frequency", self.frequency, "Hz")
        if not self.uncertainty >= 0:
            fail("uncertainty", "a number >= 0 [Hz]", self.uncertainty)

    @property
    def n_missing(self) -> int:
        """Total number of replaced samples [1]."""
        return sum(self.missing)


# ------------------------------------------------------------------------ the estimator
def _prepare(z: npt.ArrayLike) -> tuple[np.ndarray, tuple[int, ...], np.ndarray]:
    """Mean-removed (N, K) record with non-finite samples replaced by the column mean."""
    x = np.array(z, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        fail("z", "shape (N,) or (N, K)", f"shape {x.shape}", InputShapeError, shown=True)
    if x.shape[0] < 32 or x.shape[1] < 1:
        fail("z", "at least 32 samples of at least one sensor", f"shape {x.shape}", InputShapeError, shown=True)
    bad = ~np.isfinite(x)
    missing = tuple(int(c) for c in bad.sum(axis=0))
    live = bad.sum(axis=0) < x.shape[0]
    if not live.any():
        fail("z", "a finite sample", "none (every sensor is missing)", shown=True)
    x[bad] = 0.0
    mean = x.sum(axis=0) / np.maximum(x.shape[0] - bad.sum(axis=0), 1)
    x = np.where(bad, mean, x) - mean
    return x, missing, live


def _noise_floor(power: np.ndarray) -> np.ndarray:
    """Mean noise power per bin (M, K) of Blackman–Harris spectra.

    The larger of the 25 % quantiles of two windows of _FLOOR_WIDTH bins flanking the bin
    beyond the main lobe; next to DC, where the lower window is cut off, the same quantile of
    the bins nearer DC (≥ 4 bins away, −55 dB down the main lobe) if larger, so that noise
    rising towards DC (the drag-free residual) is not taken for a line.
    """
    g, w = _FLOOR_GUARD, _FLOOR_WIDTH
    m, k = power.shape
    pad = np.full((g + w, k), np.inf)
    p = np.vstack([pad, power, pad])
    p[g + w] = np.inf  # DC
    win = np.sort(sliding_window_view(p, w, axis=0), axis=-1)  # start i covers bins i−g−w…
    count = np.isfinite(win).sum(axis=-1)
    pick = np.floor(_FLOOR_QUANTILE * (np.maximum(count, 1) - 1)).astype(int)
    q = np.where(count < w // 2, np.nan, np.take_along_axis(win, pick[..., None], axis=-1)[..., 0] / _Q_MEAN)
    lower, upper = q[:m], q[2 * g + w + 1: 2 * g + w + 1 + m]
    floor = np.fmax(lower, upper)
    for j in np.flatnonzero(np.isnan(lower[:, 0]) & (np.arange(m) >= 5) & (np.arange(m) < m // 2)):
        floor[j] = np.fmax(floor[j], np.quantile(power[1: j - 3], _FLOOR_QUANTILE, axis=0) / _Q_MEAN)
    fallback = np.quantile(power[1:], _FLOOR_QUANTILE, axis=0) / _Q_MEAN
    return np.where(np.isfinite(floor), floor, fallback[None, :])


def _local_mean(power: np.ndarray, half: int = 8) -> np.ndarray:
    """Mean of bins j − half … j + half (DC excluded) per bin (M, K): the noise level of a
    spectrum whose lines have been fitted out, red noise included."""
    c = np.vstack([np.zeros((2, power.shape[1])), np.cumsum(power[1:], axis=0)])  # c[i] = Σ power[1:i]
    j = np.arange(power.shape[0])
    a, b = np.clip(j - half, 1, power.shape[0]), np.clip(j + half + 1, 1, power.shape[0])
    return (c[b] - c[a]) / (b - a)[:, None]


def _line_threshold(p: float) -> float:
    """λ with P(E/F > λ) = p for E ~ Exp(1) and F the detection floor of pure noise.

    F is the r-th smallest of n = _FLOOR_WIDTH exponential bins over −ln(0.75), so
    P(E > sX_(r)) = Π_{i<r} (n−i)/(n−i+s) (a sum of exponential spacings); the larger of
    two flanks only lowers the probability.
    """
    n = _FLOOR_WIDTH
    r = math.floor(_FLOOR_QUANTILE * (n - 1)) + 1
    return _Q_MEAN * brentq(lambda s: sum(math.log1p(s / (n - i)) for i in range(r)) + math.log(p), 0.0, 1e15)


def _dirichlet(x: np.ndarray, n: int) -> np.ndarray:
    """D(x) = Σ_{m<n} e^{2πixm/n}: the DFT at bin j of e^{2πiνm/n} is D(ν − j)."""
    s = np.sin(np.pi * x / n)
    near = np.abs(s) < 1e-12  # x a multiple of n: the limit is n
    return np.exp(1j * np.pi * x * (n - 1) / n) * np.where(near, n, np.sin(np.pi * x) / np.where(near, 1.0, s))


def _match(seed: int, order: int, peaks: np.ndarray, evidence: np.ndarray, df: float,
           top: float) -> tuple[float, float]:
    """Candidate ``peaks[seed] / order`` [Hz]: (score [1], refined frequency [Hz]).

    Harmonics h = 1, 2, … up to ``top`` are matched to the strongest unused line within
    _MATCH_TOLERANCE bins, f refined after each match by least squares over the pairs
    (h, p), the seed line being harmonic ``order``.
    """
    hs, ps, used = [order], [peaks[seed]], {seed}
    f = peaks[seed] / order
    h = 1
    while h * f <= top:
        near = np.flatnonzero(np.abs(peaks - h * f) <= _MATCH_TOLERANCE * df)
        if h != order and near.size:
            i = int(near[np.argmax(evidence[near])])
            if i not in used:
                hs.append(h)
                ps.append(peaks[i])
                used.add(i)
                f = float(np.dot(hs, ps) / np.dot(hs, hs))
        h += 1
    return float(evidence[list(used)].sum()), f


def _lines(x: np.ndarray, live: np.ndarray, window: np.ndarray, j_lo: int, j_hi: int,
           false_alarm: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Lines of the averaged normalised spectrum in bins j_lo…j_hi: (position [bin],
    evidence ln(C/λ) [1], λ [1], largest local maximum [1])."""
    n = x.shape[0]
    # An offset or drift left in the record leaks through the window's main lobe around DC
    # (±4 bins): remove them by a window-weighted fit, which a line hardly enters (−92 dB).
    trend = np.stack([np.ones(n), (np.arange(n) - n / 2) / n], axis=1)
    gram = trend.T @ (trend * window[:, None])
    x = x - trend @ np.linalg.solve(gram, trend.T @ (x * window[:, None]))
    power = np.abs(np.fft.rfft(x * window[:, None], axis=0)) ** 2
    floor = _noise_floor(power)
    scale = np.divide(1.0, floor, out=np.zeros_like(floor), where=floor > 0)[:, live]
    combined = np.mean(power[:, live] * scale, axis=1)  # harmonic sum, in one sensor's SNR
    band = np.arange(j_lo, j_hi + 1)
    lam = _line_threshold(false_alarm / (band.size * int(live.sum())))
    c0 = combined[band]
    local = (c0 >= combined[band - 1]) & (c0 > combined[band + 1])
    j = band[local & (c0 > lam)]
    # Position: parabola through the log power, the bins around j normalised by the floor
    # at j (the floor may jump between bins and move the maximum by one).
    q = np.log(np.stack([np.sum(power[j + i][:, live] * scale[j], axis=1) for i in range(-2, 3)], axis=1))
    at = 1 + np.argmax(q[:, 1:4], axis=1)
    lc, l0, lp = (q[np.arange(j.size), at + i] for i in (-1, 0, 1))
    curv = lc - 2 * l0 + lp
    offset = np.where(curv < 0, 0.5 * (lc - lp) / np.where(curv < 0, curv, -1.0), 0.0)
    peaks = j + at - 2 + np.clip(offset, -0.5, 0.5)
    return peaks, np.log(combined[j] / lam), lam, float(np.max(c0[local], initial=0.0))


def _refine(x: np.ndarray, live: np.ndarray, window: np.ndarray, f0: float, fs: float, orders: np.ndarray,
            interp, leakage_passes: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray] | None:
    """3-bin estimates of the harmonics ``orders`` on every sensor, leakage subtracted:
    (frequency [Hz], per-line frequencies (T, K) [Hz], weights (T, K) [1], noise variance
    per sample at the fundamental (K,) [m²]); None if no line can be interpolated."""
    n = x.shape[0]
    df, m = fs / n, np.arange(n)
    spectrum = np.fft.rfft(x, axis=0)
    n_fit = int(min(_MAX_FIT_HARMONICS, _MAX_FIT_SIZE // (2 * n), (fs / 2 - df) // f0))
    fit_h = np.arange(1, max(n_fit, int(orders.max())) + 1)
    tc = (m - (n - 1) / 2) / n
    f_hat, out = f0, None
    for _ in range(max(1, leakage_passes)):
        theta = 2 * np.pi * np.outer(m, fit_h) * f_hat / fs
        design = np.hstack([np.ones((n, 1)), tc[:, None], np.cos(theta), np.sin(theta)])
        with threadpool_limits(limits=1):  # a small QR: BLAS threads only contend
            coef = scipy.linalg.lstsq(design, x, lapack_driver="gelsy", check_finite=False)[0]
        amp = (coef[2: 2 + fit_h.size] - 1j * coef[2 + fit_h.size:]) / 2  # (H, K) e^{+iθ} parts
        resid = np.fft.rfft((x - design @ coef) * window[:, None], axis=0)
        sigma2 = _local_mean(np.abs(resid) ** 2) / float(np.sum(window**2))  # (M, K) [m²]
        centre = np.rint(orders * f_hat / df).astype(int)
        bins = centre[:, None] + np.arange(-1, 2)  # (T, 3)
        y = spectrum[bins]  # (T, 3, K)
        if leakage_passes:
            nu = fit_h * f_hat / df
            d_pos = _dirichlet(nu - bins[..., None], n)  # (T, 3, H)
            d_pos = np.where(fit_h == orders[:, None, None], 0.0, d_pos)  # not the line itself
            d_neg = _dirichlet(-nu - bins[..., None], n)
            ramp = 1 / (np.exp(-2j * np.pi * bins / n) - 1)  # DFT of (m − (N−1)/2)/N at bin j ≠ 0
            y = y - (d_pos @ amp + d_neg @ np.conj(amp) + ramp[..., None] * coef[1])
        with np.errstate(divide="ignore", invalid="ignore"):  # a dead sensor's zeros
            delta = interp(y[:, 0], y[:, 1], y[:, 2])  # (T, K)
            rho = n * np.abs(amp[orders - 1]) ** 2 / sigma2[centre]  # on-bin SNR
        ok = np.isfinite(delta) & (np.abs(delta) <= 1) & np.isfinite(rho) & live
        ok &= rho >= min(_MIN_LINE_SNR, float(np.max(rho, where=ok, initial=0.0)))
        if not ok.any():
            return None
        f_tk = np.where(ok, (centre[:, None] + delta) * df / orders[:, None], 0.0)
        wts = np.where(ok, orders[:, None] ** 2 * rho, 0.0)
        f_hat = float(np.sum(wts * f_tk) / np.sum(wts))
        if abs(f_hat - f0) > 0.5 * df:  # the interpolation left the line pattern
            return None
        out = (f_hat, f_tk, wts, sigma2[min(round(f_hat / df), sigma2.shape[0] - 1)])
    return out


def initial_spin_frequency(z: npt.ArrayLike, sample_rate: float, *, f_min: float | None = None,
                           f_max: float | None = None, max_harmonic: int = 10, n_peaks: int = 5,
                           false_alarm: float = 1e-6, tie_fraction: float = 0.1, interpolator: str = "quinn",
                           leakage_passes: int = 2) -> SpinFrequencyGuess:
    """Initial spin-frequency estimate from one or more batches of sensor data (Sec. VII.C).

    Parameters
    ----------
    z : array_like, shape (N, K) or (N,)
        Sensor outputs [m], N ≥ 32 samples (one batch or several concatenated); NaN/inf
        samples are replaced by their column mean.
    sample_rate : float
        Samples per second fs [Hz].
    f_min, f_max : float, optional
        Band of the fundamental [Hz]; defaults 5/T and fs/4. Lines are sought from 5/T
        (the window's main lobe is ±4 bins) to (max_harmonic + ½)·f_max.
    max_harmonic : int
        Largest divisor of a line giving a candidate; highest harmonic interpolated [1].
    n_peaks : int
        Number of strongest lines turned into candidates [1].
    false_alarm : float
        Probability that pure white noise gives a line anywhere in the band [1].
    tie_fraction : float
        A higher candidate wins if its score is within this fraction of the best [1].
    interpolator : {"quinn", "macleod", "jacobsen"}
        The 3-bin estimator of the refinement.
    leakage_passes : int
        Passes of leakage subtraction and interpolation; 0: one pass on the raw DFT [1].

    Returns
    -------
    SpinFrequencyGuess

    Raises
    ------
    ValueError
        on invalid arguments, and if no line stands above the noise in the band.
    """
    x, missing, live = _prepare(z)
    fs = _check_options(sample_rate, max_harmonic, n_peaks, leakage_passes, false_alarm, tie_fraction, interpolator)
    n = x.shape[0]
    df, nyquist = fs / n, fs / 2
    lo, hi = _band(f_min, f_max, df, fs)
    window = _blackman_harris(n)
    # 1. lines
    top = min(nyquist - 2 * df, (max_harmonic + 0.5) * hi)
    peaks, evidence = _found_lines(x, live, window, lo, top, df, false_alarm)
    # 2. the fundamental
    cands = _candidates(peaks, evidence, df, lo, hi, top, n_peaks, max_harmonic)
    best = max(s for _, s in cands)
    coarse = max(f for f, s in cands if s >= (1 - tie_fraction) * best)
    # 3. refinement
    orders = np.array([h for h in range(1, max_harmonic + 1) if 1.5 * df <= h * coarse <= nyquist - 2 * df])
    fit = _refine(x, live, window, coarse, fs, orders, _INTERPOLATORS[interpolator], leakage_passes)
    return SpinFrequencyGuess(coarse_frequency=coarse, resolution=df, record_length=n / fs,
                              candidates=tuple((float(f), float(sc)) for f, sc in cands), missing=missing,
                              harmonics=tuple(int(h) for h in orders),
                              **_refined(fit, coarse, orders, df, live))


def _check_options(sample_rate: float, max_harmonic: int, n_peaks: int, leakage_passes: int, false_alarm: float,
                   tie_fraction: float, interpolator: str) -> float:
    """The options of :func:`initial_spin_frequency` checked; fs [Hz]."""
    for name, value, low in (("max_harmonic", max_harmonic, 1), ("n_peaks", n_peaks, 1),
                             ("leakage_passes", leakage_passes, 0)):
        integer(name, value, minimum=low)
    fs = positive("sample_rate", sample_rate, "Hz")
    in_range("false_alarm", false_alarm, 0.0, 1.0, low_open=True, high_open=True)
    in_range("tie_fraction", tie_fraction, 0.0, 1.0, high_open=True)
    choice("interpolator", interpolator, _INTERPOLATORS)
    return fs


def _blackman_harris(n: int) -> np.ndarray:
    """The four-term Blackman–Harris window of ``n`` samples (periodic) [1]."""
    m = np.arange(n)
    return sum((-1) ** i * a * np.cos(2 * np.pi * i * m / n) for i, a in enumerate(_BLACKMAN_HARRIS))


def _band(f_min: float | None, f_max: float | None, df: float, fs: float) -> tuple[float, float]:
    """The band of the fundamental [Hz]: ``f_min`` (default 5 bins) to ``f_max`` (fs/4), checked."""
    nyquist = fs / 2
    lo = 5 * df if f_min is None else float(f_min)
    hi = fs / 4 if f_max is None else float(f_max)
    if not lo >= 2 * df:
        fail("f_min", f"a frequency >= 2 bins = {2 * df:g} Hz for this record", f"{lo:g} Hz", shown=True)
    if not lo < hi <= nyquist - 2 * df:
        fail("f_max", f"a frequency in (f_min, fs/2 − 2 bins] = ({lo:g}, {nyquist - 2 * df:g}] Hz", f"{hi:g} Hz",
             shown=True)
    return lo, hi


def _found_lines(x: np.ndarray, live: np.ndarray, window: np.ndarray, lo: float, top: float, df: float,
                 false_alarm: float) -> tuple[np.ndarray, np.ndarray]:
    """Step 1: the lines between ``lo`` and ``top`` [Hz] (:func:`_lines`: positions [bin] and
    evidence [1]); raises when none stands above the noise."""
    n = x.shape[0]
    j_lo, j_hi = max(int(lo / df), 5), min(math.ceil(top / df) + 1, n // 2 - 3)
    peaks, evidence, lam, largest = _lines(x, live, window, j_lo, j_hi, false_alarm)
    if not peaks.size:
        raise ValueError(
            f"no spectral line stands above the noise between {lo:g} and {top:g} Hz: the largest peak of the "
            f"normalised power averaged over {int(live.sum())} sensor(s) is {largest:.3g}, the detection "
            f"threshold {lam:.3g} (false_alarm={false_alarm:g}); check that z carries the spin signal, or widen "
            f"f_min/f_max")
    return peaks, evidence


def _candidates(peaks: np.ndarray, evidence: np.ndarray, df: float, lo: float, hi: float, top: float,
                n_peaks: int, max_harmonic: int) -> list[tuple[float, float]]:
    """Step 2: the candidate fundamentals in [lo, hi] [Hz] with their scores, by frequency:
    each of the ``n_peaks`` strongest lines divided by 1 … ``max_harmonic`` and matched."""
    cands: list[tuple[float, float]] = []
    for seed in np.argsort(evidence)[::-1][:n_peaks]:
        for order in range(1, max_harmonic + 1):
            if lo <= peaks[seed] * df / order <= hi:
                score, f = _match(int(seed), order, peaks * df, evidence, df, top)
                if lo <= f <= hi and all(abs(f - g) >= 0.25 * df for g, _ in cands):
                    cands.append((f, score))
    if not cands:
        raise ValueError(f"no candidate fundamental between f_min={lo:g} and f_max={hi:g} Hz explains the lines at "
                         f"{', '.join(f'{p * df:.4g}' for p in peaks[:8])} Hz; widen f_min/f_max")
    cands.sort()
    return cands


def _refined(fit: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None, coarse: float, orders: np.ndarray,
             df: float, live: np.ndarray) -> dict[str, object]:
    """Step 3's fields of :class:`SpinFrequencyGuess` from :func:`_refine`'s result (None: the
    coarse estimate, its uncertainty a bin over √12)."""
    k_all = live.shape[0]
    if fit is None:  # no line strong enough to interpolate: the coarse estimate
        f_hat, uncertainty, harmonic = coarse, df / math.sqrt(12), int(orders[0])
        share, sensor_f, noise = np.zeros(k_all), np.full(k_all, np.nan), np.full(k_all, np.nan)
    else:
        f_hat, f_tk, wts, sigma2 = fit
        used = wts > 0
        chi2 = float(np.sum(wts * (f_tk - f_hat) ** 2 * used)) / (_CRB_BINS * df * df)
        birge = math.sqrt(max(1.0, chi2 / (used.sum() - 1))) if used.sum() > 1 else 1.0
        uncertainty = df * math.sqrt(_CRB_BINS / wts.sum()) * birge
        per_sensor = wts.sum(axis=0)
        share = per_sensor / wts.sum()
        sensor_f = np.divide((wts * f_tk).sum(axis=0), per_sensor, out=np.full(k_all, np.nan), where=per_sensor > 0)
        harmonic = int(orders[np.argmax(wts.sum(axis=1))])
        noise = np.where(live, np.sqrt(sigma2), np.nan)
    return {"frequency": f_hat, "uncertainty": uncertainty, "harmonic": harmonic,
            "sensor_frequency": tuple(float(v) for v in sensor_f), "sensor_weight": tuple(float(v) for v in share),
            "noise_rms": tuple(float(v) for v in noise)}
