"""Tests of estimators.crlb and estimators.scores (through estimators.metrics): the
spin-frequency Cramér-Rao bound by Monte Carlo and its scalings, the harmonic information
with a polhode, truth batch means and the truth through an output filter, NEES and its band.
The spectra and floors are in test_spectra.py.

Statistical tests are seeded, so their outcome is fixed; each tolerance is a stated
false-alarm level of the test for a correct implementation (what a failure would mean).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, stats

from estimators.metrics import (
    crlb_from_asd,
    nees,
    nees_band,
    spin_frequency_crlb,
    truth_batch_average,
)

ASD = 3e-12  # [m/sqrt(Hz)], paper Sec. IV
# False-alarm level of each statistical test below (the χ² band of a variance, the binomial
# band of a coverage count), two-sided.
ALPHA = 1e-3


# ------------------------------------------------------------------------------ CRLB
def _harmonic_fit(x: np.ndarray, t: np.ndarray, guess: float, harmonics: int, width: float) -> float:
    """Least-squares frequency: unknown amplitudes and phases of `harmonics` harmonics
    eliminated (concentrated cost = residual after projection), a grid over
    guess ± width, then bounded Brent on the best grid cell."""

    def cost(f: float) -> float:
        arg = 2 * np.pi * f * np.outer(t, np.arange(1, harmonics + 1))
        a = np.hstack([np.cos(arg), np.sin(arg)])
        coef = np.linalg.lstsq(a, x, rcond=None)[0]
        r = x - a @ coef
        return float(r @ r)

    grid = np.linspace(guess - width, guess + width, 41)
    best = grid[int(np.argmin([cost(g) for g in grid]))]
    step = grid[1] - grid[0]
    res = optimize.minimize_scalar(cost, bounds=(best - step, best + step), method="bounded",
                                   options={"xatol": 1e-9 * step})
    return float(res.x)


def _chi2_variance_band(trials: int) -> tuple[float, float]:
    """Band of sample variance / true variance for `trials` draws, two-sided at ALPHA."""
    dof = trials - 1
    return stats.chi2.ppf(0.5 * ALPHA, dof) / dof, stats.chi2.isf(0.5 * ALPHA, dof) / dof


def test_crlb_single_tone_monte_carlo() -> None:
    """A plain LS fit of a tone (amplitude, phase, frequency unknown) at per-sample SNR
    a²/(2σ²) = 2, N = 256 (N·SNR = 512, far above the threshold) is efficient: its
    variance over 400 trials is the bound within the χ²_399 band (0.78-1.26 at 1e-3)."""
    rng = np.random.default_rng(2024)
    n, fs, f0, a, sigma, trials = 256, 100.0, 12.34, 1.0, 0.5, 400
    t = np.arange(n) / fs
    bound = spin_frequency_crlb([a], sigma, n, fs)
    estimates = np.empty(trials)
    for i in range(trials):
        x = a * np.cos(2 * np.pi * f0 * t + rng.uniform(0, 2 * np.pi)) + sigma * rng.standard_normal(n)
        estimates[i] = _harmonic_fit(x, t, f0, 1, 0.5 * fs / n)
    ratio = float(np.var(estimates - f0, ddof=1)) / bound**2
    lo, hi = _chi2_variance_band(trials)
    assert lo <= ratio <= hi, ratio
    # numbers.md's form (a²/σ² for a²/(2σ²)) is half this variance: the fit cannot reach it.
    assert ratio / 2.0 < lo
    # Unbiased: mean error within 4 standard errors.
    assert abs(np.mean(estimates - f0)) < 4 * bound / math.sqrt(trials)


def test_crlb_two_harmonics_weight_n_squared() -> None:
    """Fundamental and 2nd harmonic of equal amplitude: information ∝ 1² + 2² = 5, not
    2 (unweighted); the joint LS fit's variance matches the n²-weighted bound."""
    rng = np.random.default_rng(77)
    n, fs, f0, sigma, trials = 256, 100.0, 7.89, 0.5, 300
    amp = np.array([1.0, 1.0])
    t = np.arange(n) / fs
    bound = spin_frequency_crlb(amp, sigma, n, fs)
    single = spin_frequency_crlb(amp[:1], sigma, n, fs)
    assert bound == pytest.approx(single / math.sqrt(5.0), rel=1e-12)  # analytic
    estimates = np.empty(trials)
    for i in range(trials):
        phases = rng.uniform(0, 2 * np.pi, 2)
        x = (amp[0] * np.cos(2 * np.pi * f0 * t + phases[0])
             + amp[1] * np.cos(4 * np.pi * f0 * t + phases[1]) + sigma * rng.standard_normal(n))
        estimates[i] = _harmonic_fit(x, t, f0, 2, 0.25 * fs / n)
    ratio = float(np.var(estimates - f0, ddof=1)) / bound**2
    lo, hi = _chi2_variance_band(trials)
    assert lo <= ratio <= hi, ratio
    unweighted = single**2 / 2.0  # Σ a² = 2 without the n² weight
    assert float(np.var(estimates - f0, ddof=1)) / unweighted < lo


def test_crlb_analytic_scalings() -> None:
    amp = np.array([[300e-9, 30e-9], [200e-9, 15e-9]])
    fs, n = 1000.0, 20_000
    one = spin_frequency_crlb(amp[:1], 67e-12, n, fs)
    # K identical sensors: variance / K (rounding only).
    assert spin_frequency_crlb(np.repeat(amp[:1], 4, axis=0), 67e-12, n, fs) == pytest.approx(one / 2.0, rel=1e-12)
    # Per-sensor σ: a sensor with infinite-like noise adds nothing.
    two = spin_frequency_crlb(amp, [67e-12, 1e3], n, fs)
    assert two == pytest.approx(one, rel=1e-12)
    # T^(-3/2): N(N²−1) → 8× for doubled N, up to the −1 (relative 1e-8 here).
    assert spin_frequency_crlb(amp, 67e-12, 2 * n, fs) == pytest.approx(
        spin_frequency_crlb(amp, 67e-12, n, fs) / 2**1.5, rel=1e-8)
    # From the ASD: σ = asd·√(fs/2) and N = T·fs.
    assert crlb_from_asd(amp, ASD, 20.0, fs) == pytest.approx(
        spin_frequency_crlb(amp, ASD * math.sqrt(fs / 2), n, fs), rel=1e-14)
    assert spin_frequency_crlb(np.zeros(3), 1.0, 10, 1.0) == math.inf
    with pytest.raises(ValueError, match="sigma: expected finite values > 0"):
        spin_frequency_crlb(amp, 0.0, n, fs)
    with pytest.raises(ValueError, match=r"sigma: expected a scalar or shape \(2,\)"):
        spin_frequency_crlb(amp, [1.0, 2.0, 3.0], n, fs)
    with pytest.raises(ValueError, match="n_samples: expected an integer >= 2"):
        spin_frequency_crlb(amp, 1.0, 1, fs)
    with pytest.raises(ValueError, match="duration: expected at least 2 samples"):
        crlb_from_asd(amp, ASD, 1e-3, fs)


# ------------------------------------------------------------------- truth averages
def test_truth_batch_average_linear_signal_exact() -> None:
    fs = 1000.0
    t = 100.0 + np.arange(10_000) / fs
    v = np.column_stack([3.0 * t - 1.0, -2.0 * t])
    starts = 100.0 + np.arange(1, 9, dtype=float)
    delay = 0.37e-3  # a fractional number of samples
    out = truth_batch_average(t, v, starts, 1.0, delay=delay)
    # Linear interpolation of a linear signal is exact: the mean of the batch's
    # shifted sample times, start + (M−1)/(2fs) − delay, mapped through the line.
    centre = starts + 0.5 * 999 / fs - delay
    np.testing.assert_allclose(out, np.column_stack([3.0 * centre - 1.0, -2.0 * centre]),
                               rtol=1e-13)  # a few ulp of values ~300 after cumsum


def test_truth_batch_average_integer_delay_and_sine() -> None:
    fs, omega = 1000.0, 2 * np.pi * 3.0
    t = np.arange(5000) / fs
    v = np.sin(omega * t)
    starts = np.array([1.0, 2.0, 3.2])
    # Whole-sample delay: exactly the means of the shifted samples.
    out = truth_batch_average(t, v, starts, 0.5, delay=7 / fs)
    expected = [v[int(round(s * fs)) - 7: int(round(s * fs)) - 7 + 500].mean() for s in starts]
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-14)
    # Fractional delay against the exact sine: the linear-interpolation error is at most
    # (ω/fs)²/8 of the amplitude per sample (3.6e-5 here).
    d = 0.4 / fs
    out = truth_batch_average(t, v, starts, 0.5, delay=d)
    ti = starts[:, None] + np.arange(500) / fs - d
    np.testing.assert_allclose(out, np.sin(omega * ti).mean(axis=1), rtol=0,
                               atol=(omega / fs) ** 2 / 8)
    # Start times with rounding error (3·0.1 s) still take the sample at 0.3 s.
    a = truth_batch_average(t, v, [3 * 0.1], 0.1)
    np.testing.assert_allclose(a, [v[300:400].mean()], rtol=0, atol=1e-15)


def test_truth_batch_average_rejects_bad_windows() -> None:
    t = np.arange(1000) / 1000.0
    v = np.zeros(1000)
    with pytest.raises(ValueError, match="delay: expected a delay that keeps every batch inside the truth series"):
        truth_batch_average(t, v, [0.0], 0.5, delay=1e-3)
    with pytest.raises(ValueError, match=r"starts\[0\]: expected a batch \[start, start \+ length\) that holds a sample of time"):
        truth_batch_average(t, v, [2.0], 0.5)
    with pytest.raises(ValueError, match="strictly increasing"):
        truth_batch_average(t[::-1], v, [0.1], 0.5)
    with pytest.raises(ValueError, match="values: expected finite values of shape"):
        truth_batch_average(t, np.zeros(999), [0.1], 0.5)
    with pytest.raises(ValueError, match="length: expected a number > 0"):
        truth_batch_average(t, v, [0.1], 0.0)


# ------------------------------------------------------------------------------ NEES
def test_nees_analytic_and_shapes() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((5, 3, 3))
    p = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)
    z = rng.standard_normal((5, 3))
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(p), z)
    np.testing.assert_allclose(nees(e, p), np.sum(z**2, axis=1), rtol=1e-9)  # cond(P) ≲ 1e3
    np.testing.assert_allclose(nees(z, np.eye(3)), np.sum(z**2, axis=1), rtol=1e-14)
    np.testing.assert_allclose(nees(np.array([1.0, 2.0]), np.array([4.0, 1.0])), [0.25, 4.0],
                               rtol=1e-14)
    np.testing.assert_allclose(nees(np.array([2.0, 2.0]), 4.0), [1.0, 1.0], rtol=1e-14)
    with pytest.raises(ValueError, match="covariances: expected positive definite matrices, got .* in sample 1"):
        nees(np.ones((2, 2)), np.array([np.eye(2), -np.eye(2)]))
    with pytest.raises(ValueError, match="covariances: expected shape"):
        nees(np.ones((2, 2)), np.eye(3))


def test_nees_band_coverage_monte_carlo() -> None:
    """Consistent errors: the mean NEES of n = 20 samples lies in the 95% band in 95% of
    4000 replicates; the count is Binomial(4000, 0.95), tested two-sided at ALPHA."""
    rng = np.random.default_rng(10)
    reps, n, d = 4000, 20, 3
    a = rng.standard_normal((reps * n, d, d))
    p = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(d)
    e = np.einsum("kij,kj->ki", np.linalg.cholesky(p), rng.standard_normal((reps * n, d)))
    mean = nees(e, p).reshape(reps, n).mean(axis=1)
    lo, hi = nees_band(d, n, 0.95)
    inside = int(np.sum((mean >= lo) & (mean <= hi)))
    assert stats.binom.ppf(0.5 * ALPHA, reps, 0.95) <= inside <= stats.binom.isf(0.5 * ALPHA, reps, 0.95)
    # Overconfident covariance (P/2): the NEES doubles (to 2d = 6) and leaves the band.
    assert np.mean(nees(e, 0.5 * p)) == pytest.approx(2 * np.mean(nees(e, p)), rel=1e-9)
    assert np.mean(nees(e, 0.5 * p)) > hi


def test_nees_band_values() -> None:
    lo, hi = nees_band(1, 1, 0.95)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 1)) and hi == pytest.approx(stats.chi2.ppf(0.975, 1))
    lo, hi = nees_band(3, 1000, 0.99)
    assert lo < 3.0 < hi and hi - lo < 0.5  # ±2.58·√(2·3/1000) ≈ ±0.2 around 3
    with pytest.raises(ValueError, match=r"confidence: expected a number in \(0, 1\)"):
        nees_band(3, 10, 1.0)
    with pytest.raises(ValueError, match="dof: expected an integer >= 1"):
        nees_band(0, 10)


def test_harmonic_information_matches_the_white_noise_bound() -> None:
    from estimators.metrics import harmonic_information

    rng = np.random.default_rng(4)
    fs, f0, n = 1000.0, 9.3, 40000
    t = np.arange(n) / fs
    phase = 2 * np.pi * f0 * t + 0.3
    amp = np.array([[3e-10, 1e-10, 5e-11], [2e-10, 0.0, 1e-10]])  # (K, 3 harmonics)
    z = sum(amp[:, j][None, :] * np.cos((j + 1) * phase)[:, None] for j in range(3))
    sigma = np.array([67e-12, 90e-12])
    z = z + rng.normal(size=(n, 2)) * sigma
    info = harmonic_information(z, phase, fs, f0, n_harmonics=3)
    np.testing.assert_allclose(info.amplitudes, amp, atol=3e-12)
    np.testing.assert_allclose(info.noise, np.broadcast_to(sigma[:, None], (2, 3)), rtol=0.08)
    white = spin_frequency_crlb(amp, sigma, n, fs)
    assert float(info.bound(n / fs)) == pytest.approx(white, rel=0.12)


def test_harmonic_information_with_a_polhode_fits_its_lines_instead_of_counting_them_as_noise() -> None:
    """Harmonics of f with polhode sidebands at n f ± f_p and a line at f_p (Eq. 11–14),
    white noise: with the polhode phase the noise at the harmonics is the white σ (within
    the Welch estimate's 8%, as above) and the information is that of every line with f_p
    unknown, J_ff − J_fp²/J_pp (within 12%, as above); without it the sidebands within
    ±1 Hz of the harmonics 1 and 2 are counted as noise (σ several times too large)."""
    from estimators.metrics import harmonic_information

    rng = np.random.default_rng(6)
    fs, f0, fp, n = 1000.0, 9.3, 1.21, 40000
    t = np.arange(n) / fs
    phase, pphase = 2 * np.pi * f0 * t + 0.3, 2 * np.pi * fp * t - 1.1
    lines = {(1, 0): [3e-10, 2e-10], (2, 0): [1e-10, 0.0], (3, 0): [5e-11, 1e-10],
             (1, 1): [4e-10, 1e-10], (1, -1): [2e-10, 3e-10], (2, 1): [1e-10, 2e-10], (0, 1): [5e-10, 1e-10]}
    z = sum(np.asarray(a)[None, :] * np.cos(nn * phase + jj * pphase)[:, None] for (nn, jj), a in lines.items())
    sigma = np.array([67e-12, 90e-12])
    z = z + rng.normal(size=(n, 2)) * sigma
    wrapped = np.mod(pphase + np.pi, 2 * np.pi) - np.pi  # as truth/polhode_phase is stored
    info = harmonic_information(z, phase, fs, f0, n_harmonics=3, polhode_phase=wrapped)
    np.testing.assert_allclose(info.noise, np.broadcast_to(sigma[:, None], (2, 3)), rtol=0.08)
    snr = {k: float(np.sum(np.square(a) / (2 * sigma**2))) for k, a in lines.items()}
    j_ff = sum(nn * nn * v for (nn, _), v in snr.items())
    j_fp = sum(nn * jj * v for (nn, jj), v in snr.items())
    j_pp = sum(jj * jj * v for (_, jj), v in snr.items())
    assert info.information == pytest.approx(j_ff - j_fp**2 / j_pp, rel=0.12)
    blind = harmonic_information(z, phase, fs, f0, n_harmonics=3)
    assert np.min(blind.noise[:, :2] / sigma[:, None]) > 2.0  # the harmonics with sidebands


def test_filtered_truth_agrees_with_the_streaming_delayed_filter() -> None:
    from estimators.fir import DelayedDecimator, kaiser_lowpass
    from estimators.metrics import filtered_truth

    rng = np.random.default_rng(5)
    x = np.cumsum(rng.normal(size=(20000, 2)), axis=0)
    taps = kaiser_lowpass(1000.0, 1.0, 9.0, 80.0)
    delay = 2.7  # samples
    stream = DelayedDecimator(taps, 100, 2, delay)
    centres, out = [], []
    for i in range(0, x.shape[0], 3333):
        c, y = stream.push(x[i : i + 3333])
        centres.append(c)
        out.append(y)
    centres, out = np.concatenate(centres), np.concatenate(out)
    times = (centres - delay) / 1000.0  # the instant the delayed output refers to
    ref = filtered_truth(lambda a, b: x[a:b], x.shape[0], 1000.0, taps, times)
    ok = np.all(np.isfinite(ref), axis=1) & (times > 0.5)
    np.testing.assert_allclose(out[ok], ref[ok], rtol=0, atol=1e-9 * np.abs(x).max())
