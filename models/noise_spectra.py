"""Model spectra of the plant's noise: the one-sided PSDs the generators of :mod:`models.noise`
draw from, the white-noise σ rule and the χ² band a Welch estimate falls in.

Spectral densities are one-sided [unit²/Hz], ASDs their square roots.  A white sequence
of per-sample standard deviation σ sampled at ``fs`` has one-sided PSD ``2σ²/fs``, hence
``σ = asd·√(fs/2)`` (3 pm/√Hz at 1 kHz → 67 pm).
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
import numpy.typing as npt
from scipy import stats

from .validation import in_range, integer, positive

__all__ = [
    "drag_free_residual_psd",
    "drag_free_residual_rms",
    "psd_confidence_band",
    "sensor_noise_psd",
    "white_noise_sigma",
]

_TWO_PI: Final[float] = 2.0 * math.pi




def _below_nyquist(name: str, value: object, sample_rate: float, *, allow_zero: bool) -> float:
    """A frequency in [0 or (0, sample_rate/2) [Hz]."""
    return in_range(name, value, 0.0, 0.5 * sample_rate, "Hz", low_open=not allow_zero, high_open=True)


def white_noise_sigma(asd: float | npt.ArrayLike, sample_rate: float) -> np.ndarray | float:
    """Per-sample standard deviation of white noise of one-sided ASD ``asd``.

    Parameters
    ----------
    asd : float or array_like
        one-sided amplitude spectral density [unit/√Hz].
    sample_rate : float
        samples per second [Hz].

    Returns
    -------
    float or numpy.ndarray
        ``asd·√(sample_rate/2)`` [unit].
    """
    fs = positive("sample_rate", sample_rate, "Hz")
    out = np.asarray(asd, dtype=float) * math.sqrt(0.5 * fs)
    return float(out) if out.ndim == 0 else out


# -------------------------------------------------------------------- model spectra
def sensor_noise_psd(
    f: npt.ArrayLike, asd: float, knee_frequency: float, sample_rate: float
) -> np.ndarray:
    """Exact one-sided PSD of :class:`SensorNoise` (white plus random walk).

    ``S(f) = asd² + (2π·asd·f_k/fs)² / (4 sin²(πf/fs))``: the white part plus a random
    walk whose increments are white.  For ``f ≪ fs`` it is ``asd²·(1 + (f_k/f)²)``, so the
    ASD rises as ``1/f`` below the knee ``f_k``.

    Parameters
    ----------
    f : array_like
        frequencies [Hz], ``0 ≤ f ≤ fs/2`` (``S(0) = inf`` if ``f_k > 0``).
    asd : float
        white one-sided ASD [m/√Hz].
    knee_frequency : float
        ``f_k`` [Hz], where the random walk equals the white level; 0 for white noise.
    sample_rate : float
        ``fs`` [Hz].

    Returns
    -------
    numpy.ndarray
        one-sided PSD [m²/Hz], shape of ``f``.
    """
    fs = positive("sample_rate", sample_rate, "Hz")
    _below_nyquist("knee_frequency", knee_frequency, fs, allow_zero=True)
    freq = np.asarray(f, dtype=float)
    white = float(asd) ** 2
    if knee_frequency == 0.0:
        return np.full(freq.shape, white)
    with np.errstate(divide="ignore"):
        walk = (_TWO_PI * float(asd) * float(knee_frequency) / fs) ** 2 / (
            4.0 * np.sin(math.pi * freq / fs) ** 2
        )
    return white + walk


def drag_free_residual_psd(
    f: npt.ArrayLike, asd: float, corner_frequency: float, sample_rate: float
) -> np.ndarray:
    """Exact one-sided PSD of the sampled Ornstein-Uhlenbeck residual, per axis.

    The sampled process is AR(1), ``x_j = a x_{j-1} + e_j`` with ``a = exp(-2π f_c/fs)``
    and ``var(e) = σ²(1 - a²)``, ``σ²`` the stationary variance; hence
    ``S(f) = (2 var(e)/fs) / (1 - 2a cos(2πf/fs) + a²)``, which tends to the continuous
    ``asd² / (1 + (f/f_c)²)`` for ``f, f_c ≪ fs``.

    Parameters
    ----------
    f : array_like
        frequencies [Hz].
    asd : float
        low-frequency one-sided ASD of the continuous process [m/√Hz].
    corner_frequency : float
        ``f_c`` [Hz].
    sample_rate : float
        ``fs`` [Hz].

    Returns
    -------
    numpy.ndarray
        one-sided PSD [m²/Hz], shape of ``f``.
    """
    fs = positive("sample_rate", sample_rate, "Hz")
    fc = positive("corner_frequency", corner_frequency, "Hz")
    a = math.exp(-_TWO_PI * fc / fs)
    var_e = drag_free_residual_rms(asd, fc) ** 2 * -math.expm1(-2.0 * _TWO_PI * fc / fs)
    freq = np.asarray(f, dtype=float)
    return (2.0 * var_e / fs) / (1.0 - 2.0 * a * np.cos(_TWO_PI * freq / fs) + a * a)


def drag_free_residual_rms(asd: float, corner_frequency: float) -> float:
    """Stationary RMS per axis of the drag-free residual [m].

    ``σ = asd·√(π f_c / 2)``: the integral of ``asd²/(1 + (f/f_c)²)`` over ``f > 0``.  The
    exact discretisation keeps this variance, so it is also the RMS of the samples.

    Parameters
    ----------
    asd : float
        low-frequency one-sided ASD [m/√Hz].
    corner_frequency : float
        ``f_c`` [Hz].
    """
    return float(asd) * math.sqrt(0.5 * math.pi * float(corner_frequency))


def psd_confidence_band(
    psd_model: npt.ArrayLike, n_averages: int, confidence: float = 0.99
) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided χ² confidence band of an averaged periodogram (Welch) around a model.

    For a Gaussian process each windowed periodogram bin (not DC, not Nyquist) is
    ``S·χ²₂/2``; the mean of ``M`` independent (non-overlapping) segments is
    ``S·χ²_{2M}/(2M)``.  The band holds the estimate with probability ``confidence``.

    Parameters
    ----------
    psd_model : array_like
        model PSD ``S`` [unit²/Hz].
    n_averages : int
        number ``M`` of independent averaged segments [1], ≥ 1.
    confidence : float, optional
        per-bin probability of falling inside the band [1], in (0, 1).

    Returns
    -------
    lower, upper : numpy.ndarray
        band limits [unit²/Hz], shape of ``psd_model``.

    Raises
    ------
    ValueError
        if ``n_averages`` < 1 or ``confidence`` is outside (0, 1).
    """
    integer("n_averages", n_averages, minimum=1)
    in_range("confidence", confidence, 0.0, 1.0, low_open=True, high_open=True)
    dof = 2 * int(n_averages)
    model = np.asarray(psd_model, dtype=float)
    lo = stats.chi2.ppf(0.5 * (1.0 - confidence), dof) / dof
    hi = stats.chi2.ppf(0.5 * (1.0 + confidence), dof) / dof
    return model * lo, model * hi

