"""Spectra of estimator errors: log-spaced ASDs (LPSD), the sensor-noise floor of p̂ and of a
batch average, and per-decade ASD ratios with their statistical uncertainty.

Conventions: time series are ``(N,)`` or ``(N, C)``, time along axis 0.  Spectral
densities are one-sided: white noise of per-sample deviation σ at ``fs`` has PSD
``2σ²/fs``, so ``σ = asd·√(fs/2)``.  ``n_averages`` is the *equivalent* number of
independent averages of a PSD estimate: it is ``S·χ²_ν/ν`` with ``ν = 2·n_averages``.

LPSD library: :func:`asd_log` wraps ``speckit`` (Dovale & Heinzel, BSD-3), whose LTF
scheduler (Heinzel, S2-AEI-TN-3052) refines LPSD (Tröbs & Heinzel 2006).  It returns the
equivalent degrees of freedom of every frequency (Percival & Walden 1993, Eq. 292b), which
confidence bands need, and its normalisation matches ``scipy.signal.welch`` and exact model
spectra (``tests/test_spectra.py``).  LPSD is biased low where a segment spans < ~2 Hann
bins of the frequency, so frequencies below the window's half main-lobe width
(``min_bin``) are dropped.  Importing ``speckit`` sets
``OMP/MKL/OPENBLAS_NUM_THREADS=1`` in ``os.environ``; it is imported lazily and those
variables restored, so child processes keep their BLAS threads.

References: paper Sec. VII (1 kHz, 1 s batches, Eq. 22-25, < 3 pm/√Hz); Tröbs & Heinzel,
Measurement 39, 120 (2006).
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import sys
from types import ModuleType
from typing import Final, Literal, NamedTuple, TypedDict

import numpy as np
import numpy.typing as npt
from scipy import linalg

from models.sensors import geometry_matrix, mc_noise_floor
from models.validation import InputShapeError, choice, fail, integer, positive, real

from ._inputs import check_window, per_channel

__all__ = [
    "DecadeRatio",
    "asd_log",
    "asd_ratio_by_decade",
    "batch_average_floor",
    "load_speckit",
    "mc_noise_floor_asd",
    "shortest_record",
]

Window = Literal["hann", "kaiser"]
Detrend = Literal["none", "mean", "linear", "quadratic"]

_KAISER_PSLL: Final[float] = 200.0  # Kaiser peak side-lobe level [dB], speckit's default
_DETREND_ORDER: Final[dict[str, int]] = {"none": -1, "mean": 0, "linear": 1, "quadratic": 2}
_BLAS_THREADS: Final = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
_MAX_LAG: Final[int] = 12  # neighbours searched for correlated spectral estimates



@functools.cache
def load_speckit() -> ModuleType:
    """The LPSD library ``speckit``, imported once: its process-wide BLAS thread settings
    undone, its kernels compiled afresh (see :func:`_compile_afresh`). Call it to pay the
    import ahead of the first :func:`asd_log` (a sweep's workers do)."""
    saved = {key: os.environ.get(key) for key in _BLAS_THREADS}
    try:
        import speckit
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    _compile_afresh("speckit")
    return speckit


def _compile_afresh(package: str) -> int:
    """Keep ``package``'s Numba kernels out of Numba's on-disk cache; returns how many.

    speckit's kernels are compiled with ``fastmath`` and ``cache=True``, and a kernel loaded
    from the cache rounds otherwise than the same kernel compiled in the process, so the
    same LPSD would depend on whether the process found the cache (a sweep's table on which
    worker compiled first). Compiled in every process (once), the same input gives the same
    bits in each. A kernel already compiled in this process is left as it is.
    """
    try:
        from numba.core.caching import NullCache
        from numba.core.dispatcher import Dispatcher
    except ImportError:  # speckit without Numba runs its kernels as Python
        return 0
    count = 0
    for name, module in list(sys.modules.items()):
        if name == package or name.startswith(package + "."):
            for kernel in vars(module).values():
                if isinstance(kernel, Dispatcher) and not kernel.overloads:
                    kernel._cache = NullCache()
                    count += 1
    return count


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


def _bin_correlation(window: Window, offset: np.ndarray) -> np.ndarray:
    """``ρ(Δ) = |Σ w² e^{-2πiΔn/L}|²/(Σ w²)²``: correlation of two one-segment PSD
    estimates of white noise ``Δ`` bins apart (Hann: 4/9 at 1 bin, 1/36 at 2)."""
    w2 = _window_props(window).squared
    n = np.arange(w2.shape[0]) / w2.shape[0]
    return np.abs(np.exp(-2j * math.pi * np.multiply.outer(offset, n)) @ w2) ** 2


# -------------------------------------------------------------------------- spectra
def asd_log(x: npt.ArrayLike, sample_rate: float, *, f_min: float = 1e-4, f_max: float | None = None,
            n_frequencies: int = 500, target_averages: int = 100, window: Window = "hann",
            overlap: float | None = None, detrend: Detrend = "mean",
            min_bin: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        ``(J,)`` equivalent independent averages [1] (``ν/2``), the same for every channel:
        ``scipy.stats.chi2`` with ``ν = 2·n_averages``, or :func:`models.noise.psd_confidence_band`.

    Raises
    ------
    ValueError
        if ``x`` is not a finite 1-D or 2-D array, an option is out of range, or no
        scheduled frequency falls in ``[f_min, f_max]``.
    """
    data = _record(x)
    columns = data[:, None] if data.ndim == 1 else data
    plan = _lpsd_plan(columns.shape[0], sample_rate, f_min=f_min, f_max=f_max, n_frequencies=n_frequencies,
                      target_averages=target_averages, window=window, overlap=overlap, detrend=detrend,
                      min_bin=min_bin)
    freq, asd, nu = _lpsd(columns, plan)
    return freq, (asd[:, 0] if data.ndim == 1 else asd), 0.5 * nu


def _record(x: npt.ArrayLike) -> np.ndarray:
    """``x`` as a finite (N,) or (N, C) float array."""
    data = np.asarray(x, dtype=float)
    if data.ndim not in (1, 2) or 0 in data.shape:
        fail("x", "shape (N,) or (N, C)", f"shape {data.shape}", InputShapeError, shown=True)
    if not np.all(np.isfinite(data)):
        bad = int(np.argwhere(~np.isfinite(data))[0, 0])
        fail("x", "finite values", f"a non-finite value at sample {bad}", shown=True)
    return data


class _LpsdPlan(NamedTuple):
    """The checked settings of one :func:`asd_log` call."""

    n: int  # samples [1]
    fs: float  # [Hz]
    low: float  # f_min [Hz]
    high: float  # f_max [Hz]
    j_des: int  # target frequencies [1]
    k_des: int  # target averages [1]
    window: Window
    olap: float  # segment overlap [1]
    bmin: float  # smallest f/r [bins]
    order: int  # detrending polynomial order, −1 for none


def _lpsd_plan(n: int, sample_rate: float, *, f_min: float, f_max: float | None, n_frequencies: int,
               target_averages: int, window: Window, overlap: float | None, detrend: Detrend,
               min_bin: float | None) -> _LpsdPlan:
    """:func:`asd_log`'s options checked against a record of ``n`` samples."""
    fs = positive("sample_rate", sample_rate, "Hz")
    props = _window_props(check_window(window))
    low = real("f_min", f_min, "Hz")
    if low < 0.0:
        fail("f_min", "a number >= 0 [Hz]", f_min)
    high = 0.5 * fs if f_max is None else positive("f_max", f_max, "Hz")
    if not low < high <= 0.5 * fs:
        fail("f_max", f"a frequency in (f_min, fs/2] = ({low:g}, {0.5 * fs:g}] Hz", f_max)
    j_des = integer("n_frequencies", n_frequencies, minimum=2)
    k_des = integer("target_averages", target_averages, minimum=1)
    olap = props.overlap if overlap is None else real("overlap", overlap, "1")
    if not 0.0 <= olap < 1.0:
        fail("overlap", "a number in [0, 1)", overlap)
    choice("detrend", detrend, tuple(_DETREND_ORDER))
    bmin = props.half_width if min_bin is None else real("min_bin", min_bin, "bins")
    if bmin < 1.0:
        fail("min_bin", "a number >= 1 [bins]", min_bin)
    if high <= max(low, bmin * fs / n):
        fail("f_max", f"a frequency above max(f_min, min_bin*fs/N) = {max(low, bmin * fs / n):.6g} Hz "
             f"(N = {n} samples at {fs:g} Hz)", f"{high:.6g} Hz", shown=True)
    return _LpsdPlan(n, fs, low, high, j_des, k_des, window, olap, bmin, _DETREND_ORDER[detrend])


def _lpsd(columns: np.ndarray, plan: _LpsdPlan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """speckit's LPSD of each column (N, C): the frequencies (J,) [Hz], the ASD (J, C) and
    the equivalent degrees of freedom ν (J,) [1]."""
    speckit = load_speckit()
    psd = []
    for column in columns.T:
        try:
            result = speckit.compute_spectrum(
                np.ascontiguousarray(column), fs=plan.fs, Jdes=plan.j_des, Kdes=plan.k_des, win=plan.window,
                psll=_KAISER_PSLL, olap=plan.olap, bmin=plan.bmin, Lmin=1,
                order=plan.order, scheduler="ltf", band=(plan.low, plan.high))
        except ValueError as exc:
            raise ValueError(
                f"no LPSD frequency in [f_min, f_max] = [{plan.low:g}, {plan.high:g}] Hz for N = {plan.n} "
                f"samples at {plan.fs:g} Hz and n_frequencies = {plan.j_des}: widen the band or "
                f"raise n_frequencies ({exc})") from exc
        psd.append(np.asarray(result.psd, dtype=float))
    return np.array(result.f, dtype=float), np.sqrt(np.column_stack(psd)), np.array(result.nu, dtype=float)


# ---------------------------------------------------------------------------- floors
def shortest_record(sample_rate: float, f_max: float, *, window: Window = "hann") -> int:
    """The fewest samples at ``sample_rate`` [Hz] for which :func:`asd_log` (default
    ``min_bin``) reaches ``f_max`` [Hz]: its lowest frequency is ``min_bin·fs/N``, the
    window's half main-lobe width in bins (2 for Hann), and must lie below ``f_max``."""
    fs = positive("sample_rate", sample_rate, "Hz")
    high = positive("f_max", f_max, "Hz")
    return math.floor(_window_props(check_window(window)).half_width * fs / high) + 1


def mc_noise_floor_asd(sensor_direction: npt.ArrayLike, sensor_asd: float | npt.ArrayLike) -> np.ndarray:
    """Per-axis mass-centre floor ``asd·√diag((SᵀS)⁻¹)`` of ``p̂ = S† z₀`` (Eq. 25) [m/√Hz].

    Wraps :func:`models.sensors.mc_noise_floor` (raising as it does); isotropic layouts
    give ``asd·√(3/K)``: 3 pm/√Hz → 2.1, 1.5, 1.2 pm/√Hz for K = 6, 12, 18.

    Parameters
    ----------
    sensor_direction : array_like
        ``(K, 3)`` unit sensor directions [1].
    sensor_asd : float or array_like
        one-sided sensor noise ASD [m/√Hz], scalar or ``(K,)``, ≥ 0.

    Returns
    -------
    numpy.ndarray
        ``(3,)`` floor per axis [m/√Hz].
    """
    return mc_noise_floor(geometry_matrix(sensor_direction), sensor_asd)


def batch_average_floor(
    asd: float | npt.ArrayLike,
    sample_rate: float,
    block_duration: float,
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
    block_duration : float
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
        fail("asd", "finite values >= 0 [unit/sqrt(Hz)]", asd)
    samples = positive("sample_rate", sample_rate, "Hz") * positive("block_duration", block_duration, "s")
    m = round(samples)
    if m < 1 or abs(samples - m) > 1e-9 * m:
        fail("block_duration*sample_rate", "a whole number of samples", f"{samples:.12g}", shown=True)
    out = a * (1.0 if design is None else _design_factor(design, m))
    return float(out) if out.ndim == 0 else out


def _design_factor(design: npt.ArrayLike, m: int) -> float:
    """√(M·[(AᵀA)⁻¹]₀₀) of the design A (M, P) [1], checked for shape and rank."""
    matrix = np.asarray(design, dtype=float)
    if matrix.ndim != 2 or matrix.shape[0] != m or not 1 <= matrix.shape[1] <= m:
        fail("design", f"shape ({m}, P) with 1 <= P <= {m}", f"shape {matrix.shape}", InputShapeError, shown=True)
    if not np.all(np.isfinite(matrix)):
        fail("design", "finite values", "non-finite entries", shown=True)
    r = np.linalg.qr(matrix, mode="r")
    diag = np.abs(np.diag(r))
    if diag.min() <= 1e-12 * diag.max():
        fail("design", f"full column rank {matrix.shape[1]}", "a rank-deficient matrix", shown=True)
    # [(AᵀA)⁻¹]₀₀ = ‖row 0 of R⁻¹‖², the row solving Rᵀu = e₀.
    u = linalg.solve_triangular(r, np.eye(matrix.shape[1])[0], trans="T")
    return math.sqrt(m * float(u @ u))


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


def asd_ratio_by_decade(f: npt.ArrayLike, asd: npt.ArrayLike, floor: float | npt.ArrayLike,
                        n_averages: float | npt.ArrayLike, *, f_min: float, f_max: float,
                        window: Window = "hann") -> list[DecadeRatio]:
    """ASD over a floor, averaged in power over each decade, with its 1σ uncertainty.

    Bands are the decades ``[10^k, 10^(k+1))`` between ``f_min`` and ``f_max``, partial
    at the ends.  For the M estimates of a band ``ratio = √(mean_j asd_j²/floor_j²)``
    (LPSD points are near-uniform in log f).  Estimate ``j`` has relative variance
    ``1/n_j``; neighbours, about one resolution bin apart, correlate by
    ``ρ_ij = |Σ w² e^{-2πiΔn/L}|²/(Σ w²)²`` at ``Δ = (f_j − f_i)/√(r_i r_j)`` [bins],
    ``r_j = f_{j+1} − f_j`` (the LTF spacing; ρ = 4/9 at one Hann bin).  Hence
    ``ratio_std = ratio·√(Σ_ij ρ_ij/√(n_i n_j))/(2M)``, for a ratio flat within the band.
    Correlation through overlapping segments of different lengths is neglected (the
    documentation's notes on the estimators give its Monte Carlo check).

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
    freq, amp = _check_spectrum(f, asd)
    j = freq.shape[0]
    power = (amp / per_channel("floor", floor, j, "[unit/sqrt(Hz)]")) ** 2
    weight = 1.0 / np.sqrt(per_channel("n_averages", n_averages, j, "[1]"))
    low, high = positive("f_min", f_min, "Hz"), positive("f_max", f_max, "Hz")
    if high <= low:
        fail("f_max", f"a frequency > f_min = {low:g} Hz", f"{high:g} Hz", shown=True)
    win = check_window(window)
    spacing = np.diff(freq)
    resolution = np.append(spacing, spacing[-1]) if j > 1 else np.ones(1)
    edges = _decade_edges(low, high)
    bands: list[DecadeRatio] = []
    for k, (lo, hi) in enumerate(itertools.pairwise(edges)):
        top = freq <= hi if k == len(edges) - 2 else freq < hi
        idx = np.flatnonzero((freq >= lo) & top)
        bands.append(_band_ratio(lo, hi, idx, power, freq, resolution, weight, win))
    return bands


def _band_ratio(lo: float, hi: float, idx: np.ndarray, power: np.ndarray, freq: np.ndarray,
                resolution: np.ndarray, weight: np.ndarray, win: Window) -> DecadeRatio:
    """The ratio of the band [lo, hi) [Hz] over its estimates ``idx`` (NaN without any)."""
    m = idx.shape[0]
    if m == 0:
        return DecadeRatio(f_low=lo, f_high=hi, ratio=math.nan, ratio_std=math.nan, n_points=0)
    total = _correlated_weight(freq, resolution, weight, idx, win)
    ratio = math.sqrt(float(np.mean(power[idx])))
    return DecadeRatio(f_low=lo, f_high=hi, ratio=ratio, ratio_std=0.5 * ratio * math.sqrt(total) / m, n_points=m)


def _check_spectrum(f: npt.ArrayLike, asd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``f`` (J,) increasing > 0 [Hz] and ``asd`` (J,) finite >= 0, as float arrays."""
    freq = np.asarray(f, dtype=float)
    if freq.ndim != 1 or freq.shape[0] < 1:
        fail("f", "shape (J,) with J >= 1", f"shape {freq.shape}", InputShapeError, shown=True)
    j = freq.shape[0]
    if not np.all(np.isfinite(freq)) or freq[0] <= 0.0 or np.any(np.diff(freq) <= 0.0):
        fail("f", "finite values > 0 [Hz], strictly increasing", freq)
    amp = np.asarray(asd, dtype=float)
    if amp.shape != (j,):
        fail("asd", f"shape ({j},) like f", f"shape {amp.shape}", InputShapeError, shown=True)
    if not np.all(np.isfinite(amp)) or np.any(amp < 0.0):
        fail("asd", "finite values >= 0", amp)
    return freq, amp


def _correlated_weight(freq: np.ndarray, resolution: np.ndarray, weight: np.ndarray, idx: np.ndarray,
                       win: Window) -> float:
    """Σ_ij ρ_ij w_i w_j over the estimates ``idx`` of a band, w = 1/√n (the neighbours up
    to ``_MAX_LAG`` apart, while within the window's reach, beyond which ρ < 1e-4)."""
    reach = _window_props(win).half_width + 1.0
    m = idx.shape[0]
    w = weight[idx]
    total = float(np.sum(w**2))
    for lag in range(1, min(m, _MAX_LAG + 1)):
        a, b = idx[:-lag], idx[lag:]
        offset = (freq[b] - freq[a]) / np.sqrt(resolution[a] * resolution[b])
        if offset.min() > reach:
            break
        total += 2.0 * float(np.sum(_bin_correlation(win, offset) * w[:-lag] * w[lag:]))
    return total


# ------------------------------------------------------------------ Cramér-Rao bound
