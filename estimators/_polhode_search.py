"""Acquisition of an undamped polhode from the sensor data (Sec. IV–V, Eq. 11–14).

With the polhode not damped, every harmonic n of the spin is modulated at harmonics j of
the polhode frequency: the sensor output has lines at n f_s + j f_p (``models.plant``'s
e^{−inφ_s + ijφ_p}), the strongest sidebands j = ±1 next to each spin harmonic and the
n = 0 lines j f_p of Eq. 13. This module decides from a stretch of data whether such
sidebands are there, and gives f_p:

1. the spin harmonics are fitted (with a cubic for the MC motion) at the spin frequency
   and taken off;
2. the residual's periodogram (Hann window, zero-padded ×4), divided by its running median
   (the local noise: coloured noise and the anti-alias roll-off are normalised away), is
   summed over the sensors and over the candidate sideband frequencies f, n f_s ± f
   (n = 1 … N below Nyquist), for every candidate f on the grid (0, f_s/2): S(f);
3. without a polhode, S(f) is a sum of ``count`` unit-mean exponentials (Gamma(count));
   the polhode is detected when the chance that noise alone reaches max S anywhere on the
   grid is below ``false_alarm`` and its sidebands are lines: fitted at the best candidate
   on each half of the stretch, their amplitudes agree (coherence of the two halves'
   coefficients over all lines and sensors at least ``_COHERENCE``). Attitude jitter, which
   spreads every harmonic over the jitter's band, raises S too, but as a continuum whose
   amplitudes at any f change from one half to the other;
4. f_p is refined with the spin frequency by Gauss–Newton on the joint fit of the spin
   harmonics and the sidebands j = ±1, ±2 (all n), whose coefficients start the template.

f_p and f_s − f_p give the same set of lines (n f_s + j f_p = (n + j) f_s − j (f_s − f_p)):
the data cannot tell them apart, and the one below f_s/2 is reported (k1 < 1/2 for any
test mass meeting the paper's design, f_p ≈ k1 f_s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.ndimage import median_filter
from scipy.special import gammaincc

from ._template import acquisition_frequency, refine_frequency

__all__ = ["PolhodeSearch", "aliased_harmonics", "distinct_lines", "line_priority", "search_polhode", "spin_harmonics"]

_TWO_PI = 2.0 * math.pi
_PAD = 4  # zero-padding of the periodogram
_MEDIAN_HZ = 1.0  # half-width of the running median (local noise) [Hz]
_COHERENCE = 0.8  # of the sidebands' amplitudes between the stretch's halves, for a polhode [1]


@dataclass(frozen=True)
class PolhodeSearch:
    """What the acquisition found.

    Attributes
    ----------
    detected : bool
        Whether the sidebands stand above the noise (see ``false_alarm``).
    spin_frequency, spin_frequency_std : float
        f_s and its standard deviation [Hz].
    polhode_frequency, polhode_frequency_std : float
        f_p (the best candidate, also when not detected) and its standard deviation [Hz].
    statistic : float
        max S(f) [1].
    count : int
        Terms summed in S(f) at the best candidate (its mean without a polhode) [1].
    false_alarm_probability : float
        Chance that noise alone gives ``statistic`` anywhere on the grid [1].
    lines : numpy.ndarray
        ``(L, 2)`` int (n, j) of the fitted lines.
    coefficients : numpy.ndarray
        ``(L, K)`` complex c of each line, z ∋ 2 Re(c e^{i(nφ_s + jφ_p)}) with both phases
        zero at the acquisition centre [m]; zero for a sensor with missing samples.
    noise_variance : numpy.ndarray
        ``(K,)`` per-sample variance of the fit residual [m²].
    """

    detected: bool
    spin_frequency: float
    spin_frequency_std: float
    polhode_frequency: float
    polhode_frequency_std: float
    statistic: float
    count: int
    false_alarm_probability: float
    lines: np.ndarray
    coefficients: np.ndarray
    noise_variance: np.ndarray


def spin_harmonics(f_s: float, fs: float, duration: float) -> int:
    """Highest spin harmonic below Nyquist, 1/``duration`` clear of it [1]."""
    return max(1, math.floor((0.5 * fs - 1.0 / duration) / f_s))


def aliased_harmonics(f_s: float, fs: float, duration: float) -> int:
    """Highest spin harmonic below fs (those above Nyquist alias into the band) [1]."""
    return max(1, math.floor((fs - 1.0 / duration) / f_s))


def line_priority(lines: np.ndarray, f_s: float, fs: float) -> np.ndarray:
    """Rank of each line (n, j) when two fall together: the harmonics below Nyquist, then
    the sidebands by |j|, then the harmonics above Nyquist (aliases, weakened by the
    readout's anti-alias filter) [1]."""
    below = lines[:, 0] * f_s < 0.5 * fs
    return np.where(below, np.abs(lines[:, 1]), 10_000 + lines[:, 0])


def distinct_lines(lines: np.ndarray, f_s: float, f_p: float, fs: float, duration: float) -> np.ndarray:
    """The lines (n, j) of ``lines`` (in order of preference: :func:`line_priority`) whose
    sampled frequency n f_s + j f_p, folded into [0, fs/2], is at least 1/(2·``duration``)
    from DC, from fs/2 and from every line kept before it: lines closer than that are one
    line over ``duration`` (a commensurate polhode, or an alias on a sideband). Returned in
    their order in ``lines``."""
    f = np.abs(lines[:, 0] * f_s + lines[:, 1] * f_p)
    f = np.mod(f, fs)
    f = np.minimum(f, fs - f)
    tol = 0.5 / duration
    keep: list[int] = []
    taken = np.zeros(0)
    for i in np.argsort(line_priority(lines, f_s, fs), kind="stable"):
        if f[i] < tol or f[i] > 0.5 * fs - tol or (taken.size and np.min(np.abs(taken - f[i])) < tol):
            continue
        keep.append(int(i))
        taken = np.append(taken, f[i])
    return lines[np.sort(keep)]


def _line_design(t: np.ndarray, lines: np.ndarray, f_s: float, f_p: float) -> np.ndarray:
    """[cubic | cos 2πf_l t | sin 2πf_l t] for the lines (n, j), f_l = n f_s + j f_p."""
    poly = np.vander(t / max(abs(t[0]), 1e-300), 4, increasing=True)
    arg = _TWO_PI * np.outer(t, lines[:, 0] * f_s + lines[:, 1] * f_p)
    return np.hstack([poly, np.cos(arg), np.sin(arg)])


def _candidate_lines(f: np.ndarray, f_s: float, n: int, top: float) -> np.ndarray:
    """Sideband frequencies (G, 2n+1) of each candidate f: f, n f_s − f, n f_s + f (NaN above ``top``)."""
    h = np.arange(1, n + 1) * f_s
    out = np.concatenate([f[:, None], h[None, :] - f[:, None], h[None, :] + f[:, None]], axis=1)
    return np.where(out < top, out, np.nan)


def _statistic(resid: np.ndarray, fs: float, f_s: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(f) over the candidate grid: the grid (G,), S (G,) and the terms summed (G,)."""
    m, k = resid.shape
    nfft = _PAD * m
    window = np.hanning(m + 1)[:m]
    power = np.abs(np.fft.rfft(resid * window[:, None], n=nfft, axis=0)) ** 2
    half = max(8, round(_MEDIAN_HZ * nfft / fs))
    noise = median_filter(power, size=(2 * half + 1, 1), mode="nearest") / math.log(2.0)
    norm = (power / np.maximum(noise, 1e-300)).sum(axis=1)  # summed over the sensors
    df = fs / nfft
    duration = m / fs
    lo, hi = 4.0 / duration, 0.5 * f_s - 2.0 / duration
    top = 0.5 * fs - 2.0 / duration
    grid = np.arange(math.ceil(lo / df), math.floor(hi / df) + 1) * df
    stat, count = _summed(norm, grid, f_s, n, top, df, k)
    return grid, stat, count


def _summed(norm: np.ndarray, grid: np.ndarray, f_s: float, n: int, top: float, df: float, k: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """S at the candidates ``grid`` and the terms summed (G,)."""
    lines = _candidate_lines(grid, f_s, n, top)
    live = np.isfinite(lines)
    bins = np.where(live, np.rint(np.where(live, lines, 0.0) / df), 0).astype(int)
    return np.where(live, norm[bins], 0.0).sum(axis=1), live.sum(axis=1) * k


def _refine(z: np.ndarray, t: np.ndarray, lines: np.ndarray, f_s: float, f_p: float, std: tuple[float, float],
            iterations: int = 3) -> tuple[float, float, float, float, np.ndarray, np.ndarray]:
    """Gauss–Newton on (f_s, f_p) of the joint line fit; the fitted (a, b) and residual variances."""
    m = z.shape[0]
    nl = lines.shape[0]
    step_limit = (5.0 * std[0] + 0.5 / (t[-1] - t[0]), 5.0 * std[1] + 0.5 / (t[-1] - t[0]))
    s_std, p_std = std
    slope = _TWO_PI * t[:, None]
    for it in range(iterations + 1):
        x = _line_design(t, lines, f_s, f_p)
        q, r = np.linalg.qr(x)
        qz = q.T @ z
        coef = scipy.linalg.solve_triangular(r, qz)
        resid = z - q @ qz
        sigma2 = np.maximum(np.einsum("ij,ij->j", resid, resid) / (m - x.shape[1]), 1e-300)
        if it == iterations:
            break
        a, b = coef[4 : 4 + nl], coef[4 + nl :]
        cos, sin = x[:, 4 : 4 + nl], x[:, 4 + nl :]
        g = [slope * ((-sin * lines[:, i]) @ a + (cos * lines[:, i]) @ b) for i in (0, 1)]
        g = [gi - q @ (q.T @ gi) for gi in g]
        info = np.array([[np.sum(np.einsum("ij,ij->j", gi, gj) / sigma2) for gj in g] for gi in g])
        grad = np.array([np.sum(np.einsum("ij,ij->j", gi, resid) / sigma2) for gi in g])
        try:
            step = np.linalg.solve(info, grad)
            cov = np.linalg.solve(info, np.eye(2))
        except np.linalg.LinAlgError:
            break
        s_std, p_std = math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[1, 1], 0.0))
        if abs(step[0]) > step_limit[0] or abs(step[1]) > step_limit[1]:
            break  # not converging: keep the last estimate
        f_s, f_p = f_s + float(step[0]), f_p + float(step[1])
    return f_s, s_std, f_p, p_std, coef[4:], sigma2


def search_polhode(z: np.ndarray, fs: float, *, false_alarm: float = 1e-6, sidebands: int = 2,
                   block_duration: float = 1.0, refine: bool | None = True) -> PolhodeSearch:
    """Look for polhode sidebands in ``z`` (M, K) [m] sampled at ``fs`` [Hz] (module notes).

    Parameters
    ----------
    false_alarm : float
        Chance of detecting a polhode in noise alone [1].
    sidebands : int
        |j| of the sidebands fitted for the refinement and the first template [1].
    block_duration : float
        The estimator's block [s]: a spin guess must be within ±0.4 of its resolution.
    refine : bool or None
        Refine the frequencies and fit the sidebands (step 4); None: only when detected.
        Without it ``lines`` and ``coefficients`` are empty.

    Raises
    ------
    ValueError
        No sensor without missing samples, or no spin line (as
        :func:`estimators.spin_acquisition.initial_spin_frequency`).
    """
    m, k = z.shape
    good = np.all(np.isfinite(z), axis=0)
    if not good.any():
        raise ValueError("polhode acquisition: no sensor without missing samples")
    zg = z[:, good]
    duration = m / fs
    t = (np.arange(m) - 0.5 * (m - 1)) / fs
    f_s, f_s_std, n, main, resid = _spin_fit(zg, fs, block_duration)
    grid, stat, count = _statistic(resid, fs, f_s, n)
    if not grid.size:
        raise ValueError(f"polhode acquisition: {duration:g} s of data leave no candidate polhode frequency "
                         f"below f_s/2 = {0.5 * f_s:g} Hz; expected at least {16.0 / f_s:g} s")
    best, f_p, p_any = _best_candidate(grid, stat, count, duration)
    detected = bool(p_any < false_alarm) and _coherent(zg, fs, f_s, f_p, n, main)
    found = {"detected": detected, "statistic": float(stat[best]), "count": int(count[best]),
             "false_alarm_probability": p_any}
    if not (refine or (refine is None and detected)):
        return PolhodeSearch(spin_frequency=float(f_s), spin_frequency_std=float(f_s_std), polhode_frequency=f_p,
                             polhode_frequency_std=float(grid[1] - grid[0]), lines=np.zeros((0, 2), int),
                             coefficients=np.zeros((0, k), complex), noise_variance=np.full(k, np.nan), **found)
    # Joint refinement with the sidebands |j| <= sidebands of the harmonics below Nyquist.
    cand = [(nn, jj) for nn in range(n + 1) for jj in range(-sidebands, sidebands + 1) if jj and (nn or jj > 0)]
    lines = distinct_lines(np.vstack([main, np.array(cand, dtype=int)]), f_s, f_p, fs, duration)
    f_s, f_s_std, f_p, f_p_std, ab, sigma2 = _refine(zg, t, lines, f_s, f_p,
                                                     (f_s_std, (grid[1] - grid[0]) / math.sqrt(12.0)))
    nl = lines.shape[0]
    c = np.zeros((nl, k), complex)
    c[:, good] = 0.5 * (ab[:nl] - 1j * ab[nl:])
    noise = np.full(k, np.nan)
    noise[good] = sigma2
    return PolhodeSearch(spin_frequency=float(f_s), spin_frequency_std=float(f_s_std), polhode_frequency=float(f_p),
                         polhode_frequency_std=float(f_p_std), lines=lines, coefficients=c, noise_variance=noise,
                         **found)


def _coherent(zg: np.ndarray, fs: float, f_s: float, f_p: float, n: int, main: np.ndarray) -> bool:
    """Whether the sidebands j = ±1 at ``f_p`` are lines (step 3): their coefficients, fitted
    with the spin harmonics ``main`` and a cubic on each half of ``zg`` (M, K) on one time
    origin, agree to a coherence |Σ c₁ c₂*| / √(Σ|c₁|² Σ|c₂|²) of at least ``_COHERENCE``."""
    m = zg.shape[0]
    half = m // 2
    t = (np.arange(m) - 0.5 * (m - 1)) / fs
    side = np.array([(nn, jj) for nn in range(n + 1) for jj in (-1, 1) if nn or jj > 0], dtype=int)
    lines = distinct_lines(np.vstack([main, side]), f_s, f_p, fs, half / fs)
    sidebands = lines[:, 1] != 0
    parts = []
    for rows in (slice(0, half), slice(half, 2 * half)):
        x = _line_design(t[rows], lines, f_s, f_p)
        coef, *_ = np.linalg.lstsq(x, zg[rows], rcond=None)
        nl = lines.shape[0]
        parts.append((coef[4: 4 + nl] + 1j * coef[4 + nl:])[sidebands])
    a, b = parts
    den = math.sqrt(float(np.sum(np.abs(a) ** 2) * np.sum(np.abs(b) ** 2)))
    return den > 0 and abs(complex(np.sum(a * np.conj(b)))) / den >= _COHERENCE


def _spin_fit(zg: np.ndarray, fs: float, block_duration: float
              ) -> tuple[float, float, int, np.ndarray, np.ndarray]:
    """Step 1: the spin frequency and its σ [Hz], the harmonics below Nyquist, the lines
    (n, 0) up to fs and the residual (M, K) [m] of their fit with a cubic.

    The spin frequency comes from the first block, refined over the whole stretch: over
    several blocks the sidebands of a nearly commensurate polhode (f_s ≈ q f_p) make the
    comb of f_s/q explain more lines than f_s itself, and a longer guess can take it.
    Harmonics between Nyquist and fs alias into the band (through the readout's anti-alias
    filter they are weak, not nil): on a grid of their own they would look like sidebands
    of a polhode at f_s − (fs mod f_s). They are fitted with the others.
    """
    m = zg.shape[0]
    duration = m / fs
    t = (np.arange(m) - 0.5 * (m - 1)) / fs
    first = zg[: max(32, min(m, round(block_duration * fs)))]
    f_s, f_s_std = acquisition_frequency(first, fs, None, block_duration)
    n = spin_harmonics(f_s, fs, block_duration)
    f_s, f_s_std = refine_frequency(zg, fs, f_s, f_s_std, n)
    n_alias = aliased_harmonics(f_s, fs, duration)
    main = distinct_lines(np.column_stack([np.arange(1, n_alias + 1), np.zeros(n_alias, int)]), f_s, 0.0, fs,
                          duration)
    x = _line_design(t, main, f_s, 0.0)
    coef, *_ = np.linalg.lstsq(x, zg, rcond=None)
    return f_s, f_s_std, n, main, zg - x @ coef


def _best_candidate(grid: np.ndarray, stat: np.ndarray, count: np.ndarray, duration: float
                    ) -> tuple[int, float, float]:
    """Step 3: the grid index of max S, the peak's frequency (a parabola through it) [Hz] and
    the chance that noise alone reaches it anywhere on the grid [1]."""
    best = int(np.argmax(stat))
    f_p = float(grid[best])
    if 0 < best < grid.size - 1:  # parabola through the peak
        y0, y1, y2 = stat[best - 1 : best + 2]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            f_p += 0.5 * (y0 - y2) / den * (grid[1] - grid[0])
    trials = max(1.0, (grid[-1] - grid[0]) * duration)  # independent candidates
    p_one = float(gammaincc(count[best], stat[best])) if count[best] > 0 else 1.0
    return best, f_p, min(1.0, p_one * trials)
