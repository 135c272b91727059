"""Tests of estimators.metrics: LPSD spectra against models and Welch, floors, band
ratios, the spin-frequency Cramér-Rao bound by Monte Carlo, truth batch means, NEES.

Statistical tests are seeded, so their outcome is fixed; each tolerance is a stated
false-alarm level of the test for a correct implementation (what a failure would mean).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, signal, stats

from estimators.metrics import (
    asd_log,
    asd_ratio_by_decade,
    batch_average_floor,
    crlb_from_asd,
    mc_noise_floor_asd,
    nees,
    nees_band,
    spin_frequency_crlb,
    truth_batch_average,
)
from models.layouts import layout
from models.noise import DragFreeResidual, SensorNoise
from models.noise_spectra import drag_free_residual_psd, sensor_noise_psd
from models.sensors import geometry_matrix, mc_noise_floor, pseudo_inverse

ROOT = Path(__file__).resolve().parents[1]

ASD = 3e-12  # [m/sqrt(Hz)], paper Sec. IV
FS = 1.0  # [Hz] spectra tests: the 1 s batch rate (Sec. VII); 1e5 samples reach 2e-5 Hz
# Family-wise false-alarm level of each statistical test below, split over its checks
# by Bonferroni (valid whatever the correlation between the checks).
ALPHA = 1e-3


def _two_sided_z(n_checks: int) -> float:
    """Normal quantile for n_checks two-sided checks at family-wise level ALPHA."""
    return float(stats.norm.isf(0.5 * ALPHA / n_checks))


def _white(n: int, channels: int, seed: int) -> np.ndarray:
    return SensorNoise(channels, FS, ASD, rng=np.random.default_rng(seed)).draw(n)


def _low_pass(n: int, seed: int) -> np.ndarray:
    """White noise through a first-order low-pass (Ornstein-Uhlenbeck), corner 0.05 Hz."""
    return DragFreeResidual(FS, ASD, 0.05, rng=np.random.default_rng(seed)).draw(n)[:, 0]


def _walk(n: int, seed: int) -> np.ndarray:
    """White noise plus a random walk equal to it at 0.01 Hz."""
    return SensorNoise(1, FS, ASD, knee_frequency=0.01, rng=np.random.default_rng(seed)).draw(n)[:, 0]


MODELS = {
    "white": (lambda n, seed: _white(n, 1, seed)[:, 0],
              lambda f: np.full(np.shape(f), ASD**2)),
    "low_pass": (_low_pass, lambda f: drag_free_residual_psd(f, ASD, 0.05, FS)),
    "random_walk": (_walk, lambda f: sensor_noise_psd(f, ASD, 0.01, FS)),
}


def _assert_points_in_chi2_band(psd: np.ndarray, model: np.ndarray, n_avg: np.ndarray,
                                n_checks: int) -> None:
    """Each estimate is S·χ²_ν/ν with ν = 2·n_averages (equivalent degrees of freedom);
    the two-sided band at level ALPHA/n_checks per point holds all of them with
    probability ≥ 1 − ALPHA (Bonferroni)."""
    nu = 2.0 * n_avg
    lo = stats.chi2.ppf(0.5 * ALPHA / n_checks, nu) / nu
    hi = stats.chi2.isf(0.5 * ALPHA / n_checks, nu) / nu
    ratio = psd / model
    bad = np.flatnonzero((ratio < lo) | (ratio > hi))
    assert bad.size == 0, f"{bad.size} estimates outside their band, first {ratio[bad[:3]]}"


def _assert_decades_near_one(bands: list, n_checks: int) -> None:
    """Per-decade ASD ratio to the exact model within z·ratio_std of 1 (ratio_std is
    validated against the scatter over records in test_ratio_std_matches_scatter)."""
    z = _two_sided_z(n_checks)
    assert bands, "no decade to check"
    for band in bands:
        assert band["n_points"] > 0
        assert abs(band["ratio"] - 1.0) <= z * band["ratio_std"], band


# ---------------------------------------------------------------------------- asd_log
@pytest.mark.parametrize("name", list(MODELS))
def test_asd_log_matches_exact_model(name: str) -> None:
    make, model = MODELS[name]
    x = make(100_000, 11)
    f, asd, n_avg = asd_log(x, FS, f_min=1e-4)
    assert f[0] >= 1e-4 and f[-1] < FS / 2 and np.all(np.diff(f) > 0)
    # The first scheduled frequency at or above 0.1 mHz: the LTF spacing there is one
    # resolution bin, ~3e-5 Hz for 1e5 samples.
    assert f[0] < 1.5e-4
    psd_model = model(f)
    _assert_points_in_chi2_band(asd**2, psd_model, n_avg, n_checks=f.size)
    bands = asd_ratio_by_decade(f, asd, np.sqrt(psd_model), n_avg, f_min=1e-4, f_max=FS / 2)
    assert [b["f_low"] for b in bands] == [1e-4, 1e-3, 1e-2, 1e-1]
    _assert_decades_near_one(bands, n_checks=len(bands))


def test_asd_log_channels_match_single_channel_calls() -> None:
    x = _white(20_000, 3, 5)
    f, asd, n_avg = asd_log(x, FS)
    assert asd.shape == (f.size, 3) and n_avg.shape == f.shape
    for c in range(3):
        f1, asd1, n1 = asd_log(x[:, c], FS)
        np.testing.assert_array_equal(f1, f)
        np.testing.assert_array_equal(n1, n_avg)
        # Same kernels on the same numbers: equal up to summation order (parallel
        # reduction over segments).
        np.testing.assert_allclose(asd1, asd[:, c], rtol=1e-12)


@pytest.mark.parametrize("name", ["white", "low_pass"])
def test_asd_log_agrees_with_welch(name: str) -> None:
    """LPSD and scipy.signal.welch (Hann, 50% overlap) estimate the same PSD.

    Compared where both average enough: LPSD points with ≥ 10 averages, at or above 8
    Welch bins (no DC leakage) and below 0.9·Nyquist; Welch is interpolated linearly to
    the LPSD frequencies (for the 0.05 Hz corner and 0.01 Hz bins the curvature bias of
    the interpolation and of Welch's own smoothing is < 1% above the 8-bin cut).  Per decade and
    record, D = mean over points of (P_lpsd − P_welch)/S_model has expectation 0 for
    two unbiased estimators whatever their correlation; over R independent records
    mean(D)/(sd(D)/√R) is Student-t with R − 1 degrees of freedom, tested two-sided at
    ALPHA split over the decades.  The standard error of mean(D) is ~0.2%, so a
    normalisation difference above ~1% would fail.
    """
    make, model = MODELS[name]
    n_records, n, nperseg = 10, 50_000, 1024
    per_record = []
    for seed in range(n_records):
        x = make(n, 100 + seed)
        f, asd, n_avg = asd_log(x, FS)
        fw, pw = signal.welch(x, fs=FS, window="hann", nperseg=nperseg, noverlap=nperseg // 2)
        keep = (n_avg >= 10) & (f >= 8 * FS / nperseg) & (f <= 0.45 * FS)
        d = (asd[keep] ** 2 - np.interp(f[keep], fw, pw)) / model(f[keep])
        decade = np.floor(np.log10(f[keep]))
        per_record.append([np.mean(d[decade == k]) for k in (-2.0, -1.0)])
    d = np.array(per_record)
    t = d.mean(axis=0) / (d.std(axis=0, ddof=1) / math.sqrt(n_records))
    limit = stats.t.isf(0.5 * ALPHA / d.shape[1], n_records - 1)
    assert np.all(np.abs(t) <= limit), (t, d.mean(axis=0))
    # The comparison has power: the mean difference is known to well under 3%.
    assert np.all(d.std(axis=0, ddof=1) / math.sqrt(n_records) < 0.005)


def _independent_std(f: np.ndarray, n_avg: np.ndarray, band: dict) -> float:
    """ratio_std if the estimates in the band were independent: ratio·√(Σ 1/n_j)/(2M)."""
    inside = (f >= band["f_low"]) & (f <= band["f_high"])
    return 0.5 * band["ratio"] * math.sqrt(np.sum(1.0 / n_avg[inside])) / band["n_points"]


def test_ratio_std_matches_scatter() -> None:
    """ratio_std (from n_averages and the Hann neighbour correlation) against the
    scatter of the per-decade ratio over 40 independent white records.

    Under a correct ratio_std, Σ_b (R−1)·s_b²/σ_b² over the B decades is χ² with
    B(R−1) degrees of freedom (the decades share no estimate, so they are close to
    independent); tested two-sided at ALPHA.  Treating the estimates as independent
    (no neighbour correlation) would understate the variance ~1.9× and fail here.
    """
    n_records, n = 40, 20_000
    ratios, sds, naive = [], [], []
    for seed in range(n_records):
        x = _white(n, 1, 300 + seed)[:, 0]
        f, asd, n_avg = asd_log(x, 1.0)
        bands = asd_ratio_by_decade(f, asd, ASD, n_avg,
                                    f_min=1e-4, f_max=0.5)
        ratios.append([b["ratio"] for b in bands])
        sds.append([b["ratio_std"] for b in bands])
        naive.append([_independent_std(f, n_avg, b) for b in bands])
    ratios, sds = np.array(ratios), np.array(sds)
    dof = ratios.shape[1] * (n_records - 1)
    statistic = float(np.sum((n_records - 1) * ratios.var(axis=0, ddof=1) / np.mean(sds, axis=0) ** 2))
    assert stats.chi2.ppf(0.5 * ALPHA, dof) <= statistic <= stats.chi2.isf(0.5 * ALPHA, dof)
    naive_statistic = float(np.sum((n_records - 1) * ratios.var(axis=0, ddof=1)
                                   / np.mean(np.array(naive), axis=0) ** 2))
    assert naive_statistic > stats.chi2.isf(0.5 * ALPHA, dof)
    # White noise at the model level: every decade's mean ratio within 4σ/√R of 1.
    assert np.all(np.abs(ratios.mean(axis=0) - 1.0) <= 4.0 * np.mean(sds, axis=0) / math.sqrt(n_records))


_LPSD_BYTES = """
import sys
import numpy as np
{call}
out = []
for seed in range(4):
    x = np.random.default_rng(seed).standard_normal(145 + 40 * seed)
    out.append(np.asarray(spectrum(x)).tobytes())
sys.stdout.write(b"".join(out).hex())
"""
_SPECKIT_ITSELF = """
import speckit
def spectrum(x):
    return speckit.compute_spectrum(x, fs=10.0, Jdes=500, Kdes=100, win="hann", olap=0.5, bmin=2.0, Lmin=1,
                                    order=0, scheduler="ltf", band=(1e-4, 5.0)).psd
"""
_OURS = """
from estimators.spectra import asd_log
def spectrum(x):
    return asd_log(x, 10.0, f_min=1e-4, detrend="mean")[1]
"""


def _lpsd_hex(call: str, cache: Path) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    done = subprocess.run([sys.executable, "-c", _LPSD_BYTES.format(call=call)], env=env, cwd=ROOT,
                          capture_output=True, text=True, check=True)
    return done.stdout


def test_asd_log_gives_the_same_bits_with_numba_s_disk_cache_and_without(tmp_path) -> None:
    """speckit's fastmath kernels round otherwise when Numba loads them from its disk cache
    than when it compiles them (10–31 of 69–129 values, ~1e-16 relative, on the machine
    this was found on), so a process that found the cache and one that did not gave
    different ASDs; asd_log compiles them in every process. Bit for bit: same machine,
    same input."""
    cache, empty = tmp_path / "numba", tmp_path / "empty"
    _lpsd_hex(_SPECKIT_ITSELF, cache)  # speckit as it is: compiles and writes the cache
    assert any(cache.rglob("*.nbc"))
    with_cache, without = _lpsd_hex(_OURS, cache), _lpsd_hex(_OURS, empty)
    assert with_cache and with_cache == without
    assert not any(empty.rglob("*.nbc"))  # and it writes none


def test_asd_log_is_fast_enough_for_long_records() -> None:
    x = _white(200_000, 1, 9)[:, 0]
    asd_log(x[:1000], FS, f_min=0.0)  # JIT compilation happens once per process
    start = time.perf_counter()
    f, _, _ = asd_log(x, FS)
    elapsed = time.perf_counter() - start
    # Measured 0.4 s on 2 shared cores; 10 s leaves room for a loaded machine while
    # still catching an accidental O(J·N) Python loop (~100 s).
    assert elapsed < 10.0 and f.size > 100


def test_kaiser_window_and_detrend_options() -> None:
    x = _walk(100_000, 21)
    f, asd, n_avg = asd_log(x, FS, window="kaiser", detrend="linear")
    # Kaiser (200 dB) discards bins below its 8.1-bin half main-lobe width.
    assert f[0] >= 8.0 * FS / x.size
    model = sensor_noise_psd(f, ASD, 0.01, FS)
    _assert_points_in_chi2_band(asd**2, model, n_avg, f.size)
    bands = asd_ratio_by_decade(f, asd, np.sqrt(model), n_avg, f_min=1e-3, f_max=0.5,
                                window="kaiser")
    _assert_decades_near_one(bands, len(bands))


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((np.zeros((4, 2, 2)), FS), {}, "x: expected shape"),
        ((np.array([0.0, np.nan] * 50), FS), {}, "x: expected finite values"),
        ((np.zeros(100), -1.0), {}, "sample_rate: expected a number > 0"),
        ((np.zeros(100), FS), {"f_max": 6.0}, "f_max: expected a frequency in"),
        ((np.zeros(100), FS), {"f_min": -1.0}, "f_min: expected a number >= 0"),
        ((np.zeros(100), FS), {"window": "flattop"}, "window: expected 'hann' or 'kaiser'"),
        ((np.zeros(100), FS), {"detrend": "cubic"}, "detrend: expected 'none', 'mean', 'linear' or 'quadratic'"),
        ((np.zeros(100), FS), {"overlap": 1.0}, r"overlap: expected a number in \[0, 1\)"),
        ((np.zeros(100), FS), {"min_bin": 0.5}, "min_bin: expected a number >= 1"),
        ((np.zeros(100), FS), {"n_frequencies": 1}, "n_frequencies: expected an integer >= 2"),
        ((np.zeros(100), FS), {"f_min": 0.4, "f_max": 0.4001}, "no LPSD frequency"),
        ((np.zeros(100), FS), {"f_max": 0.01}, "f_max: expected a frequency above"),
    ],
)
def test_asd_log_rejects_bad_input(args: tuple, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        asd_log(*args, **kwargs)


# ---------------------------------------------------------------------------- floors
def test_mc_noise_floor_asd_isotropic_layouts() -> None:
    # Analytic: isotropic layouts give asd·√(3/K) (numbers.md: 2.1, 1.5, 1.2 pm/√Hz).
    for name, k in (("octahedral", 6), ("icosahedral", 12)):
        floor = mc_noise_floor_asd(layout(name), ASD)
        np.testing.assert_allclose(floor, ASD * math.sqrt(3 / k), rtol=1e-12)  # rounding
    # The 18-sensor even layout is nearly isotropic: trace((SᵀS)⁻¹) ≥ 9/K with equality
    # only for isotropy, so the mean square floor is ≥ asd²·3/K, here within 1%.
    floor = mc_noise_floor_asd(layout("even", 18), ASD)
    assert np.mean(floor**2) >= ASD**2 * 3 / 18 * (1 - 1e-12)
    assert np.mean(floor**2) <= ASD**2 * 3 / 18 * 1.01
    dirs = layout("octahedral")
    np.testing.assert_array_equal(mc_noise_floor_asd(dirs, ASD),
                                  mc_noise_floor(geometry_matrix(dirs), ASD))


def test_mc_estimate_asd_reaches_floor_per_decade() -> None:
    """p̂ = S†z from white sensor noise (12 sensors) has the floor's ASD in every decade:
    the use "ASD of p̂ − p within x% of the floor" (paper Sec. VII.C, < 3 pm/√Hz)."""
    dirs = layout("icosahedral")
    z = SensorNoise(12, 1.0, ASD, rng=np.random.default_rng(4)).draw(50_000)
    p_hat = z @ pseudo_inverse(geometry_matrix(dirs)).T
    floor = mc_noise_floor_asd(dirs, ASD)
    f, asd, n_avg = asd_log(p_hat, 1.0)
    n_checks = 3 * 4
    for axis in range(3):
        bands = asd_ratio_by_decade(f, asd[:, axis], floor[axis], n_avg, f_min=1e-4, f_max=0.5)
        _assert_decades_near_one(bands, n_checks)
        # Statistical resolution of the statement: better than 5% above 1 mHz.
        assert all(b["ratio_std"] < 0.05 for b in bands if b["f_low"] >= 1e-3)


def test_batch_mean_of_white_noise_keeps_the_asd() -> None:
    """1 s means of white noise sampled at 50 Hz, taken at 1 Hz, have the input's ASD up
    to 0.5 Hz (the sinc of the mean is undone exactly by aliasing for white input)."""
    fs, seconds = 50.0, 16_384
    x = SensorNoise(1, fs, ASD, rng=np.random.default_rng(8)).draw(int(fs) * seconds)[:, 0]
    means = x.reshape(seconds, int(fs)).mean(axis=1)
    floor = batch_average_floor(ASD, fs, 1.0)
    assert floor == ASD  # analytic: σ²/M sampled at 1/T is 2T·σ²/M = asd²
    f, asd, n_avg = asd_log(means, 1.0, f_min=1e-3)
    assert f[-1] > 0.45  # up to the batch Nyquist frequency
    _assert_points_in_chi2_band(asd**2, np.full(f.shape, floor**2), n_avg, f.size)
    bands = asd_ratio_by_decade(f, asd, floor, n_avg, f_min=1e-3, f_max=0.5)
    _assert_decades_near_one(bands, len(bands))


def test_batch_average_floor_with_a_fit_design() -> None:
    m, fs = 100, 100.0
    t = np.arange(m) / fs
    # Whole cycles: the harmonics are orthogonal to the constant, the floor is unchanged.
    whole = np.column_stack([np.ones(m), np.cos(2 * np.pi * 10 * t), np.sin(2 * np.pi * 10 * t)])
    assert batch_average_floor(ASD, fs, 1.0, design=whole) == pytest.approx(ASD, rel=1e-12)
    # 0.3 cycles per batch: the sine is confused with the constant.
    slow = np.column_stack([np.ones(m), np.cos(2 * np.pi * 0.3 * t), np.sin(2 * np.pi * 0.3 * t)])
    floor = batch_average_floor(ASD, fs, 1.0, design=slow)
    reference = ASD * math.sqrt(m * np.linalg.inv(slow.T @ slow)[0, 0])  # test-only inverse
    assert floor == pytest.approx(reference, rel=1e-9)  # QR and inverse agree to rounding
    assert floor > 1.5 * ASD
    # Monte Carlo: the fitted constant of 4000 white batches has variance floor²/(2T);
    # (n−1)s²/σ² is χ²_{n−1}, two-sided at ALPHA.
    noise = SensorNoise(1, fs, ASD, rng=np.random.default_rng(12)).draw(4000 * m)[:, 0]
    coef = np.linalg.lstsq(slow, noise.reshape(4000, m).T, rcond=None)[0][0]
    q = 3999 * coef.var(ddof=1) / (floor**2 / 2.0)
    assert stats.chi2.ppf(0.5 * ALPHA, 3999) <= q <= stats.chi2.isf(0.5 * ALPHA, 3999)
    with pytest.raises(ValueError, match="block_duration\\*sample_rate: expected a whole number of samples"):
        batch_average_floor(ASD, 1000.0, 0.0015)
    with pytest.raises(ValueError, match="design: expected shape"):
        batch_average_floor(ASD, fs, 1.0, design=np.ones((99, 2)))
    with pytest.raises(ValueError, match="design: expected full column rank"):
        batch_average_floor(ASD, fs, 1.0, design=np.ones((100, 2)))


# ------------------------------------------------------------------------ band ratio
def test_asd_ratio_by_decade_edges_and_values() -> None:
    f = np.logspace(-4, math.log10(0.5), 200)
    bands = asd_ratio_by_decade(f, 2.0 * np.ones(200), 1.0, 50.0, f_min=2e-4, f_max=0.5)
    assert [(b["f_low"], b["f_high"]) for b in bands] == [
        (2e-4, 1e-3), (1e-3, 1e-2), (1e-2, 1e-1), (1e-1, 0.5)]
    assert sum(b["n_points"] for b in bands) == np.count_nonzero(f >= 2e-4)
    for b in bands:
        assert b["ratio"] == pytest.approx(2.0, rel=1e-14)  # flat input: exact
        assert 0.0 < b["ratio_std"] < b["ratio"]
    # Power average, not amplitude average: ASDs 1 and 7 average to √25 = 5.
    two = asd_ratio_by_decade(np.array([1.0, 2.0]), np.array([1.0, 7.0]), 1.0, 1e6,
                              f_min=1.0, f_max=3.0)
    assert two[0]["ratio"] == pytest.approx(5.0, rel=1e-14)
    empty = asd_ratio_by_decade(np.array([5.0, 6.0]), np.ones(2), 1.0, 10.0, f_min=0.1, f_max=8.0)
    assert empty[0]["n_points"] == 0 and math.isnan(empty[0]["ratio"])
    with pytest.raises(ValueError, match="f_max: expected a frequency > f_min"):
        asd_ratio_by_decade(f, np.ones(200), 1.0, 1.0, f_min=1.0, f_max=0.5)
    with pytest.raises(ValueError, match="asd: expected shape"):
        asd_ratio_by_decade(f, np.ones(3), 1.0, 1.0, f_min=1e-4, f_max=0.5)
    with pytest.raises(ValueError, match="floor: expected finite values > 0"):
        asd_ratio_by_decade(f, np.ones(200), 0.0, 1.0, f_min=1e-4, f_max=0.5)
    with pytest.raises(ValueError, match="strictly increasing"):
        asd_ratio_by_decade(f[::-1], np.ones(200), 1.0, 1.0, f_min=1e-4, f_max=0.5)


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
