"""Figures of merit for the MGRS estimators (paper Sec. VII).

Log-spaced ASDs of the mass-centre error ``p̂ − p`` against the sensor-noise floor,
per-decade ASD ratios with their statistical uncertainty, the Cramér–Rao bound on the
spin frequency, delayed batch means of a truth series, and the NEES of a filter.

Conventions: time series are ``(N,)`` or ``(N, C)``, time along axis 0.  Spectral
densities are one-sided: white noise of per-sample deviation σ at ``fs`` has PSD
``2σ²/fs``, so ``σ = asd·√(fs/2)``.  ``n_averages`` is the *equivalent* number of
independent averages of a PSD estimate: it is ``S·χ²_ν/ν`` with ``ν = 2·n_averages``.

LPSD library: :func:`asd_log` wraps ``speckit`` (Dovale & Heinzel, BSD-3), whose LTF
scheduler (Heinzel, S2-AEI-TN-3052) refines LPSD (Tröbs & Heinzel 2006).  Measured here
(Python 3.11, numpy 2.4, numba 0.68, 2 cores): it works on numpy 2.4; 2e5 samples, ~250
frequencies from 1e-4 Hz, take 0.4 s per channel (plus ~2 s of numba JIT on the first
call, cached on disk); it returns the equivalent degrees of freedom of every frequency
(Percival & Walden 1993, Eq. 292b), which confidence bands need; its normalisation
matches ``scipy.signal.welch`` and exact model spectra (``tests/test_metrics.py``); its
authors maintain it (2026).  ``pylpsd`` (MIT, 0.1.4, 2021) was rejected: no number of
averages, 1-D only, 3.5 s for 1000 frequencies of 2e5 samples.  Both are biased low where
a segment spans < ~2 Hann bins of the frequency (0.85 at bin 1 over 100 records), so
frequencies below the window's half main-lobe width (``min_bin``) are dropped.  Importing
``speckit`` sets ``OMP/MKL/OPENBLAS_NUM_THREADS=1`` in ``os.environ``; it is imported
lazily and those variables restored, so child processes keep their BLAS threads.

References: paper Sec. VII (1 kHz, 1 s batches, Eq. 22-25, < 3 pm/√Hz); Tröbs & Heinzel,
Measurement 39, 120 (2006); Kay, *Fundamentals of Statistical Signal Processing* I,
Sec. 3.11; Rife & Boorstyn, IEEE Trans. IT-20, 591 (1974); Bar-Shalom, Li &
Kirubarajan (2001), Sec. 5.4 (NEES).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from types import ModuleType
from typing import Final, Literal, NamedTuple, TypedDict

import numpy as np
import numpy.typing as npt
from scipy import linalg, stats

from models._format import show_value as _show
from models.sensors import geometry_matrix, mc_noise_floor

__all__ = [
    "DecadeRatio",
    "asd_log",
    "mc_noise_floor_asd",
    "batch_average_floor",
    "asd_ratio_by_decade",
    "spin_frequency_crlb",
    "crlb_from_asd",
    "truth_batch_average",
    "nees",
    "nees_band",
    "filtered_truth",
    "HarmonicInformation",
    "harmonic_information",
]

Window = Literal["hann", "kaiser"]
Detrend = Literal["none", "mean", "linear", "quadratic"]

_KAISER_PSLL: Final[float] = 200.0  # Kaiser peak side-lobe level [dB], speckit's default
_DETREND_ORDER: Final[dict[str, int]] = {"none": -1, "mean": 0, "linear": 1, "quadratic": 2}
_BLAS_THREADS: Final = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
_MAX_LAG: Final[int] = 12  # neighbours searched for correlated spectral estimates
_EDGE_TOLERANCE: Final[float] = 1e-6  # of the smallest sample spacing: "on an edge"


# --------------------------------------------------------------------------- checks
def _finite(name: str, value: object, unit: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number [{unit}], got {_show(value)}")
    return v


def _positive(name: str, value: object, unit: str) -> float:
    v = _finite(name, value, unit)
    if not v > 0.0:
        raise ValueError(f"{name} must be > 0 {unit}, got {_show(value)}")
    return v


def _count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {_show(value)}")
    return int(value)


def _per_channel(name: str, value: npt.ArrayLike, channels: int, unit: str) -> np.ndarray:
    """Scalar or ``(channels,)`` finite value > 0, returned as ``(channels,)``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != channels):
        raise ValueError(f"{name} must be a scalar or of shape ({channels},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{name} must be finite and > 0 {unit}, got {_show(value)}")
    return np.broadcast_to(arr, (channels,)).astype(float)


# ------------------------------------------------------------------- speckit, windows
@functools.cache
def _speckit() -> ModuleType:
    """Import speckit once, undoing its process-wide BLAS thread settings."""
    saved = {key: os.environ.get(key) for key in _BLAS_THREADS}
    try:
        import speckit
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return speckit


class _WindowProps(NamedTuple):
    half_width: float  # first zero of the transform [bins]
    overlap: float  # recommended segment overlap [1]
    squared: np.ndarray  # w²/Σw² of the periodic window, 256 samples


@functools.cache
def _window_props(window: Window) -> _WindowProps:
    """Hann: zero at 2 bins, 50% overlap.  Kaiser: zero at √(1 + α²) bins."""
    length = 256
    if window == "hann":
        w, half, olap = np.hanning(length + 1)[:-1], 2.0, 0.5
    else:
        from speckit.utils import kaiser_alpha, kaiser_rov

        alpha = float(kaiser_alpha(_KAISER_PSLL))
        w = np.kaiser(length + 1, alpha * math.pi)[:-1]
        half, olap = math.sqrt(1.0 + alpha**2), float(kaiser_rov(alpha))
    return _WindowProps(half, olap, w**2 / np.sum(w**2))


def _check_window(window: object) -> Window:
    if window not in ("hann", "kaiser"):
        raise ValueError(f"window must be 'hann' or 'kaiser', got {_show(window)}")
    return window  # type: ignore[return-value]


def _bin_correlation(window: Window, offset: np.ndarray) -> np.ndarray:
    """``ρ(Δ) = |Σ w² e^{-2πiΔn/L}|²/(Σ w²)²``: correlation of two one-segment PSD
    estimates of white noise ``Δ`` bins apart (Hann: 4/9 at 1 bin, 1/36 at 2)."""
    w2 = _window_props(window).squared
    n = np.arange(w2.shape[0]) / w2.shape[0]
    return np.abs(np.exp(-2j * math.pi * np.multiply.outer(offset, n)) @ w2) ** 2


# -------------------------------------------------------------------------- spectra
def asd_log(
    x: npt.ArrayLike,
    sample_rate: float,
    *,
    f_min: float = 1e-4,
    f_max: float | None = None,
    n_frequencies: int = 500,
    target_averages: int = 100,
    window: Window = "hann",
    overlap: float | None = None,
    detrend: Detrend = "mean",
    min_bin: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-sided ASD on a logarithmic frequency axis (LPSD/LTF via ``speckit``).

    Each frequency ``f_j`` has its own segment length ``L_j``, resolution
    ``r_j = fs/L_j`` and ``f_{j+1} = f_j + r_j``; overlapping windowed, detrended
    segments covering the record are transformed at ``f_j`` and averaged in power.

    Parameters
    ----------
    x : array_like
        ``(N,)`` or ``(N, C)`` finite samples [unit], channels on axis 1.
    sample_rate : float
        samples per second ``fs`` [Hz], > 0.
    f_min : float, optional
        lowest frequency wanted [Hz], ≥ 0; 0.1 mHz (science band) by default.  The
        first returned is the first scheduled frequency ≥ ``max(f_min, min_bin·fs/N)``:
        check ``f[0]`` when the band matters.
    f_max : float, optional
        highest frequency [Hz], ``f_min < f_max ≤ fs/2`` (default ``fs/2``).
    n_frequencies : int, optional
        target number of frequencies [1] over ``min_bin·fs/N .. fs/2`` (``Jdes``);
        fewer come back where the record length limits the resolution.
    target_averages : int, optional
        desired number of averaged segments [1] (``Kdes``).
    window : {'hann', 'kaiser'}, optional
        Hann, or Kaiser with 200 dB side lobes for steeply red spectra (``p`` itself).
    overlap : float, optional
        segment overlap [1] in [0, 1); 0.5 for Hann, 0.77 for Kaiser by default.
    detrend : {'none', 'mean', 'linear', 'quadratic'}, optional
        polynomial removed from each segment.
    min_bin : float, optional
        smallest ``f_j/r_j`` [bins], ≥ 1; by default the window's half main-lobe
        width (2 for Hann, 8.1 for Kaiser), below which estimates are biased.

    Returns
    -------
    f : numpy.ndarray
        ``(J,)`` increasing frequencies [Hz].
    asd : numpy.ndarray
        ``(J,)`` or ``(J, C)`` one-sided ASD [unit/√Hz].
    n_averages : numpy.ndarray
        ``(J,)`` equivalent independent averages [1] (``ν/2``), the same for every
        channel: use ``scipy.stats.chi2`` with ``ν = 2·n_averages``, or
        :func:`models.noise.psd_confidence_band` with ``floor(n_averages)`` (wider).

    Raises
    ------
    ValueError
        if ``x`` is not a finite 1-D or 2-D array, an option is out of range, or no
        scheduled frequency falls in ``[f_min, f_max]``.
    """
    data = np.asarray(x, dtype=float)
    if data.ndim not in (1, 2) or 0 in data.shape:
        raise ValueError(f"x must have shape (N,) or (N, C), got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        bad = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise ValueError(f"x must be finite, got a non-finite value at sample {bad}")
    columns = data[:, None] if data.ndim == 1 else data
    n = columns.shape[0]
    fs = _positive("sample_rate", sample_rate, "Hz")
    props = _window_props(_check_window(window))
    low = _finite("f_min", f_min, "Hz")
    if low < 0.0:
        raise ValueError(f"f_min must be >= 0 Hz, got {_show(f_min)}")
    high = 0.5 * fs if f_max is None else _positive("f_max", f_max, "Hz")
    if not low < high <= 0.5 * fs:
        raise ValueError(f"f_max must be in (f_min, fs/2] = ({low:g}, {0.5 * fs:g}] Hz, "
                         f"got {_show(f_max)}")
    j_des = _count("n_frequencies", n_frequencies, 2)
    k_des = _count("target_averages", target_averages, 1)
    olap = props.overlap if overlap is None else _finite("overlap", overlap, "1")
    if not 0.0 <= olap < 1.0:
        raise ValueError(f"overlap must be in [0, 1), got {_show(overlap)}")
    if detrend not in _DETREND_ORDER:
        raise ValueError(f"detrend must be one of {tuple(_DETREND_ORDER)}, got {_show(detrend)}")
    bmin = props.half_width if min_bin is None else _finite("min_bin", min_bin, "bins")
    if bmin < 1.0:
        raise ValueError(f"min_bin must be >= 1 bin, got {_show(min_bin)}")
    if high <= max(low, bmin * fs / n):
        raise ValueError(f"f_max must exceed max(f_min, min_bin*fs/N) = "
                         f"{max(low, bmin * fs / n):.6g} Hz (N = {n} samples at {fs:g} Hz), "
                         f"got {high:.6g} Hz")
    speckit = _speckit()
    psd = []
    for column in columns.T:
        try:
            result = speckit.compute_spectrum(
                np.ascontiguousarray(column), fs=fs, Jdes=j_des, Kdes=k_des, win=window,
                psll=_KAISER_PSLL, olap=olap, bmin=bmin, Lmin=1,
                order=_DETREND_ORDER[detrend], scheduler="ltf", band=(low, high))
        except ValueError as exc:
            raise ValueError(
                f"no LPSD frequency in [f_min, f_max] = [{low:g}, {high:g}] Hz for N = {n} "
                f"samples at {fs:g} Hz and n_frequencies = {j_des}: widen the band or "
                f"raise n_frequencies ({exc})") from exc
        psd.append(np.asarray(result.psd, dtype=float))
    asd = np.sqrt(np.column_stack(psd))
    freq = np.array(result.f, dtype=float)
    return freq, (asd[:, 0] if data.ndim == 1 else asd), 0.5 * np.array(result.nu, dtype=float)


# ---------------------------------------------------------------------------- floors
def mc_noise_floor_asd(directions: npt.ArrayLike, sensor_asd: float | npt.ArrayLike) -> np.ndarray:
    """Per-axis mass-centre floor ``asd·√diag((SᵀS)⁻¹)`` of ``p̂ = S† z₀`` (Eq. 25) [m/√Hz].

    Wraps :func:`models.sensors.mc_noise_floor` (raising as it does); isotropic layouts
    give ``asd·√(3/K)``: 3 pm/√Hz → 2.1, 1.5, 1.2 pm/√Hz for K = 6, 12, 18.

    Parameters
    ----------
    directions : array_like
        ``(K, 3)`` unit sensor directions [1].
    sensor_asd : float or array_like
        one-sided sensor noise ASD [m/√Hz], scalar or ``(K,)``, ≥ 0.

    Returns
    -------
    numpy.ndarray
        ``(3,)`` floor per axis [m/√Hz].
    """
    return mc_noise_floor(geometry_matrix(directions), sensor_asd)


def batch_average_floor(
    asd: float | npt.ArrayLike,
    sample_rate: float,
    batch_duration: float,
    *,
    design: npt.ArrayLike | None = None,
) -> np.ndarray | float:
    """ASD of a once-per-batch estimate of a constant in white noise [unit/√Hz].

    The mean of ``M = fs·T`` white samples of ASD ``a`` has variance ``σ²/M = a²/(2T)``;
    one value per batch is white at ``1/T`` with one-sided PSD ``2T·a²/(2T) = a²``.
    Batch-mean sampling keeps the ASD: 1 s means of 1 kHz samples, at 1 Hz, have the
    input's ASD up to 0.5 Hz (for white input aliasing undoes the mean's sinc exactly).
    A least-squares fit (Eq. 22) has variance ``σ²·[(AᵀA)⁻¹]₀₀`` for the constant, which
    scales the floor by ``√(M·[(AᵀA)⁻¹]₀₀)`` (1 for harmonics in whole cycles).

    Parameters
    ----------
    asd : float or array_like
        one-sided ASD of the white input [unit/√Hz], any shape, ≥ 0 (e.g. from
        :func:`mc_noise_floor_asd`: ``S†`` and the fit are both linear).
    sample_rate : float
        input rate ``fs`` [Hz].
    batch_duration : float
        ``T`` [s]; ``fs·T`` must be a whole number ``M`` of samples.
    design : array_like, optional
        ``(M, P)`` design matrix of the per-batch fit, column 0 the constant, e.g.
        ``[1, cos(nφ_s), sin(nφ_s), ...]`` (Eq. 22); the plain mean by default.

    Returns
    -------
    float or numpy.ndarray
        ASD of the batch estimate [unit/√Hz], shape of ``asd``, for ``f < 1/(2T)``.

    Raises
    ------
    ValueError
        on a negative or non-finite ``asd``, a non-positive rate or duration, a
        non-integer ``fs·T``, or a design of the wrong shape or rank.
    """
    a = np.asarray(asd, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ValueError(f"asd must be finite and >= 0 [unit/sqrt(Hz)], got {_show(asd)}")
    samples = _positive("sample_rate", sample_rate, "Hz") * _positive(
        "batch_duration", batch_duration, "s")
    m = int(round(samples))
    if m < 1 or abs(samples - m) > 1e-9 * m:
        raise ValueError(
            f"batch_duration*sample_rate must be a whole number of samples, got {samples:.12g}")
    factor = 1.0
    if design is not None:
        matrix = np.asarray(design, dtype=float)
        if matrix.ndim != 2 or matrix.shape[0] != m or not 1 <= matrix.shape[1] <= m:
            raise ValueError(f"design must have shape ({m}, P) with 1 <= P <= {m}, "
                             f"got shape {matrix.shape}")
        if not np.all(np.isfinite(matrix)):
            raise ValueError("design must be finite, got non-finite entries")
        r = np.linalg.qr(matrix, mode="r")
        diag = np.abs(np.diag(r))
        if diag.min() <= 1e-12 * diag.max():
            raise ValueError(f"design must have full column rank {matrix.shape[1]}, "
                             "got a rank-deficient matrix")
        # [(AᵀA)⁻¹]₀₀ = ‖row 0 of R⁻¹‖², the row solving Rᵀu = e₀.
        u = linalg.solve_triangular(r, np.eye(matrix.shape[1])[0], trans="T")
        factor = math.sqrt(m * float(u @ u))
    out = a * factor
    return float(out) if out.ndim == 0 else out


# ----------------------------------------------------------------------- band ratios
class DecadeRatio(TypedDict):
    """One band of :func:`asd_ratio_by_decade`."""

    f_low: float  # lower band edge [Hz]
    f_high: float  # upper band edge [Hz]
    ratio: float  # power-averaged ASD over the floor [1], NaN without points
    ratio_std: float  # 1σ statistical uncertainty of ratio [1]
    n_points: int  # spectral estimates in the band [1]


def _decade_edges(f_min: float, f_max: float) -> list[float]:
    powers = range(math.floor(math.log10(f_min)), math.ceil(math.log10(f_max)) + 1)
    inner = [10.0**k for k in powers if f_min * (1 + 1e-9) < 10.0**k < f_max * (1 - 1e-9)]
    return [f_min, *inner, f_max]


def asd_ratio_by_decade(
    f: npt.ArrayLike,
    asd: npt.ArrayLike,
    floor: float | npt.ArrayLike,
    n_averages: float | npt.ArrayLike,
    *,
    f_min: float,
    f_max: float,
    window: Window = "hann",
) -> list[DecadeRatio]:
    """ASD over a floor, averaged in power over each decade, with its 1σ uncertainty.

    Bands are the decades ``[10^k, 10^(k+1))`` between ``f_min`` and ``f_max``, partial
    at the ends.  For the M estimates of a band ``ratio = √(mean_j asd_j²/floor_j²)``
    (LPSD points are near-uniform in log f).  Estimate ``j`` has relative variance
    ``1/n_j``; neighbours, about one resolution bin apart, correlate by
    ``ρ_ij = |Σ w² e^{-2πiΔn/L}|²/(Σ w²)²`` at ``Δ = (f_j − f_i)/√(r_i r_j)`` [bins],
    ``r_j = f_{j+1} − f_j`` (the LTF spacing; ρ = 4/9 at one Hann bin).  Hence
    ``ratio_std = ratio·√(Σ_ij ρ_ij/√(n_i n_j))/(2M)``, for a ratio flat within the band.
    Correlation through overlapping segments of different lengths is neglected: over 200
    white records (N = 2e4, Hann) the scatter of ``ratio`` was 0.92–1.05 × ``ratio_std``
    in the four decades, within that Monte Carlo's ±5%.

    Parameters
    ----------
    f : array_like
        ``(J,)`` increasing frequencies [Hz], > 0, as from :func:`asd_log`.
    asd : array_like
        ``(J,)`` ASD of one channel [unit/√Hz], ≥ 0.
    floor : float or array_like
        reference ASD [unit/√Hz], scalar or ``(J,)``, > 0.
    n_averages : float or array_like
        equivalent independent averages [1], scalar or ``(J,)``, > 0.
    f_min, f_max : float
        band limits [Hz], ``0 < f_min < f_max`` (keyword-only).
    window : {'hann', 'kaiser'}, optional
        window of the spectrum, which sets ``ρ``.

    Returns
    -------
    list of DecadeRatio
        per band, low to high: ``f_low``, ``f_high`` [Hz], ``ratio``, ``ratio_std`` [1]
        (NaN for a band without estimates), ``n_points``.

    Raises
    ------
    ValueError
        on shapes that do not agree, a non-increasing or non-positive ``f``, negative or
        non-finite values, or ``f_min``, ``f_max`` out of order.
    """
    freq = np.asarray(f, dtype=float)
    if freq.ndim != 1 or freq.shape[0] < 1:
        raise ValueError(f"f must have shape (J,) with J >= 1, got shape {freq.shape}")
    j = freq.shape[0]
    if not np.all(np.isfinite(freq)) or freq[0] <= 0.0 or np.any(np.diff(freq) <= 0.0):
        raise ValueError(f"f must be finite, > 0 Hz and strictly increasing, got {_show(freq)}")
    amp = np.asarray(asd, dtype=float)
    if amp.shape != (j,):
        raise ValueError(f"asd must have shape ({j},) like f, got shape {amp.shape}")
    if not np.all(np.isfinite(amp)) or np.any(amp < 0.0):
        raise ValueError(f"asd must be finite and >= 0, got {_show(amp)}")
    power = (amp / _per_channel("floor", floor, j, "[unit/sqrt(Hz)]")) ** 2
    weight = 1.0 / np.sqrt(_per_channel("n_averages", n_averages, j, "[1]"))
    low, high = _positive("f_min", f_min, "Hz"), _positive("f_max", f_max, "Hz")
    if high <= low:
        raise ValueError(f"f_max must be > f_min = {low:g} Hz, got {high:g} Hz")
    win = _check_window(window)
    reach = _window_props(win).half_width + 1.0  # beyond it ρ < 1e-4
    spacing = np.diff(freq)
    resolution = np.append(spacing, spacing[-1]) if j > 1 else np.ones(1)
    edges = _decade_edges(low, high)
    bands: list[DecadeRatio] = []
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        top = freq <= hi if k == len(edges) - 2 else freq < hi
        idx = np.flatnonzero((freq >= lo) & top)
        m = idx.shape[0]
        if m == 0:
            bands.append(DecadeRatio(f_low=lo, f_high=hi, ratio=math.nan, ratio_std=math.nan,
                                     n_points=0))
            continue
        w = weight[idx]
        total = float(np.sum(w**2))
        for lag in range(1, min(m, _MAX_LAG + 1)):
            a, b = idx[:-lag], idx[lag:]
            offset = (freq[b] - freq[a]) / np.sqrt(resolution[a] * resolution[b])
            if offset.min() > reach:
                break
            total += 2.0 * float(np.sum(_bin_correlation(win, offset) * w[:-lag] * w[lag:]))
        ratio = math.sqrt(float(np.mean(power[idx])))
        bands.append(DecadeRatio(f_low=lo, f_high=hi, ratio=ratio,
                                 ratio_std=0.5 * ratio * math.sqrt(total) / m, n_points=m))
    return bands


# ------------------------------------------------------------------ Cramér-Rao bound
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
    of ``tests/test_metrics.py`` does not reach; it does reach this one.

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
        raise ValueError(f"amplitudes must have shape (K, N_h) or (N_h,), got shape {amp.shape}")
    if not np.all(np.isfinite(amp)):
        raise ValueError(f"amplitudes must be finite, got {_show(amp)}")
    s = _per_channel("sigma", sigma, amp.shape[0], "m")
    n = _count("n_samples", n_samples, 2)
    fs = _positive("sample_rate", sample_rate, "Hz")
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
    fs = _positive("sample_rate", sample_rate, "Hz")
    t = _positive("duration", duration, "s")
    n = int(round(t * fs))
    if n < 2:
        raise ValueError(f"duration must hold at least 2 samples at {fs:g} Hz, got {t:g} s")
    amp = np.asarray(amplitudes, dtype=float)
    sensors = amp.shape[0] if amp.ndim == 2 else 1
    sigma = _per_channel("asd", asd, sensors, "m/sqrt(Hz)") * math.sqrt(0.5 * fs)
    return spin_frequency_crlb(amp, sigma, n, fs)


# ----------------------------------------------------------------------- truth means
def truth_batch_average(
    time: npt.ArrayLike,
    values: npt.ArrayLike,
    starts: npt.ArrayLike,
    length: float,
    *,
    delay: float = 0.0,
) -> np.ndarray:
    """Truth averaged as a delayed batch-mean estimator sees it.

    A readout delaying the signal by ``delay`` (e.g. an anti-alias filter's group delay)
    records at ``t`` the truth at ``t − delay``.  Per batch, the samples ``t_i`` of
    ``time`` in ``[start, start + length)`` are taken and the truth, interpolated
    linearly at ``t_i − delay``, is averaged: the mean over ``[start − delay,
    start − delay + length)`` on the batch's own grid (exact for whole-sample delays).
    Samples within 1e-6 of the smallest spacing of an edge count as on it.

    Parameters
    ----------
    time : array_like
        ``(N,)`` strictly increasing sample times [s].
    values : array_like
        ``(N,)`` or ``(N, C)`` truth samples [unit] (e.g. ``p``, ``(N, 3)`` [m]).
    starts : array_like
        ``(B,)`` batch start times [s].
    length : float
        batch duration [s], > 0.
    delay : float, optional
        readout delay [s] (keyword-only).

    Returns
    -------
    numpy.ndarray
        ``(B,)`` or ``(B, C)`` batch means [unit].

    Raises
    ------
    ValueError
        on wrong shapes, a non-increasing ``time``, a batch without samples, or a
        delayed batch reaching outside ``time``.
    """
    t = np.asarray(time, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"time must have shape (N,) with N >= 2, got shape {t.shape}")
    step = np.diff(t)
    if not np.all(np.isfinite(t)) or np.any(step <= 0.0):
        raise ValueError("time must be finite and strictly increasing, got a non-increasing step")
    v = np.asarray(values, dtype=float)
    if v.ndim not in (1, 2) or v.shape[0] != t.shape[0] or not np.all(np.isfinite(v)):
        raise ValueError(f"values must be finite of shape ({t.shape[0]},) or ({t.shape[0]}, C), "
                         f"got shape {v.shape}")
    columns = v[:, None] if v.ndim == 1 else v
    s = np.asarray(starts, dtype=float)
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        raise ValueError(f"starts must be a finite array of shape (B,), got shape {s.shape}")
    span = _positive("length", length, "s")
    lag = _finite("delay", delay, "s")
    if s.shape[0] == 0:
        return np.empty((0,) + columns.shape[1:] if v.ndim == 2 else (0,))
    tol = _EDGE_TOLERANCE * float(step.min())
    lo = np.searchsorted(t, s - tol, side="left")
    hi = np.searchsorted(t, s + span - tol, side="left")
    count = hi - lo
    if np.any(count < 1):
        b = int(np.argmax(count < 1))
        raise ValueError(f"starts[{b}] = {s[b]:g} s: batch [start, start + length) holds no "
                         "sample of time")
    first, last = int(lo.min()), int(hi.max())
    shifted = t[first:last] - lag
    if shifted.min() < t[0] - tol or shifted.max() > t[-1] + tol:
        raise ValueError(f"delay = {lag:g} s moves a batch outside the truth series "
                         f"[{t[0]:g}, {t[-1]:g}] s")
    samples = np.column_stack([np.interp(shifted, t, col) for col in columns.T])
    # Centred cumulative sums keep the rounding at the scale of the variations.
    centre = samples.mean(axis=0)
    cumulative = np.zeros((samples.shape[0] + 1, samples.shape[1]))
    np.cumsum(samples - centre, axis=0, out=cumulative[1:])
    means = (cumulative[hi - first] - cumulative[lo - first]) / count[:, None] + centre
    return means[:, 0] if v.ndim == 1 else means


# ------------------------------------------------------------------------------ NEES
def nees(errors: npt.ArrayLike, covariances: npt.ArrayLike) -> np.ndarray:
    """Normalised estimation error squared ``ε_i = e_iᵀ P_i⁻¹ e_i`` (``χ²_d`` if consistent).

    Computed with Cholesky factors of the symmetrised ``P_i``, not by inversion.

    Parameters
    ----------
    errors : array_like
        ``(n, d)`` errors ``x̂ − x`` [unit], or ``(n,)`` for ``d = 1``.
    covariances : array_like
        ``(n, d, d)`` or shared ``(d, d)`` positive definite covariances [unit²]; for
        ``d = 1`` also ``(n,)`` or a scalar variance.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` NEES [1].

    Raises
    ------
    ValueError
        on shapes that do not agree, non-finite values, or a covariance that is not
        positive definite (naming the first such sample).
    """
    e = np.asarray(errors, dtype=float)
    e = e[:, None] if e.ndim == 1 else e
    if e.ndim != 2 or e.shape[1] < 1:
        raise ValueError(f"errors must have shape (n, d) or (n,), got shape {e.shape}")
    n, d = e.shape
    p = np.asarray(covariances, dtype=float)
    if d == 1 and p.ndim <= 1:
        p = p.reshape(-1, 1, 1)
    p = p[None] if p.ndim == 2 else p
    if p.ndim != 3 or p.shape[1:] != (d, d) or p.shape[0] not in (1, n):
        raise ValueError(f"covariances must have shape ({n}, {d}, {d}) or ({d}, {d}), "
                         f"got shape {np.shape(covariances)}")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(p))):
        raise ValueError("errors and covariances must be finite, got non-finite entries")
    sym = 0.5 * (p + np.swapaxes(p, 1, 2))
    try:
        chol = np.linalg.cholesky(sym)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(sym)[:, 0]
        bad = int(np.argmin(eig > 0.0)) if np.any(eig <= 0.0) else int(np.argmin(eig))
        raise ValueError(f"covariances must be positive definite, got smallest eigenvalue "
                         f"{eig[bad]:.3g} in sample {bad}") from None
    y = np.linalg.solve(np.broadcast_to(chol, (n, d, d)), e[:, :, None])[:, :, 0]
    return np.sum(y * y, axis=1)


def nees_band(dof: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided χ² band of the mean NEES over ``n`` independent samples [1].

    ``n·mean(ε)`` is ``χ²_{n·dof}`` for a consistent estimator, so the band is
    ``χ²_{n·dof}((1 ∓ c)/2)/n`` for ``dof`` ≥ 1 error dimensions, ``n`` ≥ 1 samples and
    ``confidence`` c in (0, 1); errors correlated in time need a wider band.  Returns
    ``(lower, upper)``; raises ``ValueError`` on arguments out of range.
    """
    total = _count("dof", dof, 1) * _count("n", n, 1)
    c = _finite("confidence", confidence, "1")
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {_show(confidence)}")
    return (float(stats.chi2.ppf(0.5 * (1.0 - c), total)) / n,
            float(stats.chi2.ppf(0.5 * (1.0 + c), total)) / n)


# ----------------------------------------------------------------------- compare helpers
def filtered_truth(
    read: Callable[[int, int], np.ndarray],
    n_samples: int,
    sample_rate: float,
    taps: npt.ArrayLike,
    times: npt.ArrayLike,
    *,
    start_time: float = 0.0,
    rows_per_read: int = 20_000,
) -> np.ndarray:
    """A truth series seen through an estimator's output filter, at the estimate times.

    Row ``i`` is ``Σ_j h_j x(t_i + (j − (L−1)/2)/fs)``, the taps ``h`` centred on
    ``t_i`` (sample positions interpolated linearly between neighbours): what an
    estimate at ``t_i`` made through that filter would show without noise.  Rows whose
    window leaves the record are NaN.  The truth is read in slices, so memory stays
    bounded for long records.

    Parameters
    ----------
    read : callable
        ``read(start, stop)`` returns truth samples ``start..stop−1`` as ``(n, C)`` [unit].
    n_samples : int
        Samples in the record [1].
    sample_rate : float
        fs [Hz], > 0.
    taps : array_like
        ``(L,)`` filter taps [1].
    times : array_like
        ``(m,)`` estimate times [s].
    start_time : float
        Time of truth sample 0 [s].
    rows_per_read : int
        Estimates evaluated per slice read [1].
    """
    fs = _positive("sample_rate", sample_rate, "Hz")
    h = np.asarray(taps, dtype=float)
    if h.ndim != 1 or h.size < 1:
        raise ValueError(f"taps must be a non-empty 1-D array, got shape {h.shape}")
    t = np.asarray(times, dtype=float)
    length = h.size
    pos = (t - start_time) * fs - 0.5 * (length - 1)  # window start, fractional samples
    first = np.floor(pos).astype(np.int64)
    frac = pos - first
    ok = np.isfinite(pos) & (first >= 0) & (first + length < n_samples)
    out: np.ndarray | None = None
    idx = np.flatnonzero(ok)
    for k in range(0, idx.size, max(1, int(rows_per_read))):
        rows = idx[k : k + rows_per_read]
        lo, hi = int(first[rows].min()), int(first[rows].max()) + length + 1
        x = np.asarray(read(lo, hi), dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        if out is None:
            out = np.full((t.size, x.shape[1]), np.nan)
        win = np.lib.stride_tricks.sliding_window_view(x, length, axis=0)  # (n, C, L)
        a = win[first[rows] - lo] @ h
        b = win[first[rows] - lo + 1] @ h
        out[rows] = (1.0 - frac[rows, None]) * a + frac[rows, None] * b
    if out is None:
        probe = np.asarray(read(0, min(1, n_samples)), dtype=float)
        out = np.full((t.size, 1 if probe.ndim == 1 else probe.shape[1]), np.nan)
    return out


class HarmonicInformation(NamedTuple):
    """Spin-frequency information of a record, from :func:`harmonic_information`.

    amplitudes : ``(K, N_h)`` peak amplitudes [m]; noise : ``(K, N_h)`` per-sample noise
    deviation at each harmonic, σ_{n,k} = √(S_k(n f)·fs/2) [m]; information : Σ n² a²/(2σ²)
    [1]; sample_rate [Hz].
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


def harmonic_information(
    z: npt.ArrayLike,
    phase: npt.ArrayLike,
    sample_rate: float,
    frequency: float,
    *,
    n_harmonics: int | None = None,
    segment: float = 1.0,
) -> HarmonicInformation:
    """Harmonic amplitudes and the noise at each harmonic, for the spin-frequency bound.

    Fits Σ_n a cos nφ + b sin nφ (φ the true spin phase), with a cubic for the MC drift, to
    each sensor's record; the residual's PSD (Welch, ``segment`` [s] Hann segments) at
    n·f, averaged over ±1 Hz, gives σ_{n,k}. The bound of :func:`spin_frequency_crlb`
    with this coloured noise (each harmonic weighted by its own SNR) is then
    ``var f̂ ≥ 12 fs²/((2π)² N(N²−1) Σ_{k,n} n² a²_{n,k}/(2σ²_{n,k}))``. Sensors with
    non-finite samples are left out.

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
    """
    from scipy import signal

    fs = _positive("sample_rate", sample_rate, "Hz")
    f0 = _positive("frequency", frequency, "Hz")
    x = np.asarray(z, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    ph = np.asarray(phase, dtype=float)
    if ph.shape != (x.shape[0],):
        raise ValueError(f"phase must have shape ({x.shape[0]},), got {ph.shape}")
    good = np.all(np.isfinite(x), axis=0)
    x = x[:, good]
    n_h = int(n_harmonics) if n_harmonics is not None else int(math.floor((0.5 * fs - 1.0) / f0))
    if n_h < 1 or x.shape[1] == 0:
        raise ValueError("harmonic_information needs a harmonic below Nyquist and a sensor with finite samples")
    m = x.shape[0]
    t = np.linspace(-1.0, 1.0, m)
    h = np.arange(1, n_h + 1)
    arg = np.outer(ph, h)
    design = np.hstack([np.vander(t, 4, increasing=True), np.cos(arg), np.sin(arg)])
    coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    resid = x - design @ coef
    amp = np.hypot(coef[4 : 4 + n_h], coef[4 + n_h :]).T  # (K, N_h)
    nper = max(16, min(m, int(round(segment * fs))))
    freq, psd = signal.welch(resid, fs, nperseg=nper, axis=0)
    noise = np.empty_like(amp)
    for j, n in enumerate(h):
        band = np.abs(freq - n * f0) <= max(1.0, 1.5 * fs / nper)
        noise[:, j] = np.sqrt(psd[band].mean(axis=0) * fs / 2.0)
    info = float(np.sum((h[None, :] * amp) ** 2 / (2.0 * noise**2)))
    return HarmonicInformation(amp, noise, info, fs)
