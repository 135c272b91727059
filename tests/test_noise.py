"""Tests of models.noise: spectra against their models, seeding, chunk invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal, stats

from models.noise import AttitudeJitter, DragFreeResidual, ScienceSignal, SensorNoise
from models.noise_spectra import (
    drag_free_residual_psd,
    drag_free_residual_rms,
    psd_confidence_band,
    sensor_noise_psd,
    white_noise_sigma,
)
from models.validation import InputTypeError, InputValueError

FS = 1000.0  # [Hz], paper Sec. VII
ASD = 3e-12  # [m/sqrt(Hz)], paper Sec. IV
CONFIDENCE = 0.99  # per-bin level of the chi-squared band
N_AVERAGES = 128  # non-overlapping Welch segments: 2*128 degrees of freedom per bin
# A correct generator fails the outlier-count test with probability 2*TAIL (seeded, so
# the outcome is fixed; the level says how surprising a failure would be).
TAIL = 5e-4


def _welch(x: np.ndarray, nperseg: int) -> tuple[np.ndarray, np.ndarray, int]:
    """One-sided Welch PSD with Hann windows and non-overlapping segments.

    Non-overlapping segments (with the mean removed per segment) are independent, so
    each bin's estimate is S·χ²_{2M}/(2M) away from DC and Nyquist.
    """
    m = x.shape[0] // nperseg
    f, p = signal.welch(x, fs=FS, window="hann", nperseg=nperseg, noverlap=0,
                        detrend="constant", axis=0)
    return f, p, m


def _assert_in_band(p: np.ndarray, model: np.ndarray, m: int) -> None:
    """Every tested bin is compared to its 99% band; the number outside must be a
    plausible Binomial(n_bins, 1%) count (two-sided, total tail 2*TAIL).

    Callers pass every other bin: the periodic Hann window correlates the DFT of bins k
    and k+1 by 2/3 (periodogram correlation 4/9) but bins k and k+2 only by 1/6 (1/36),
    so the tested bins are close to independent and the binomial count applies.
    """
    lo, hi = psd_confidence_band(model, m, CONFIDENCE)
    outside = int(np.sum((p < lo) | (p > hi)))
    n = p.size
    q = 1.0 - CONFIDENCE
    low_count = stats.binom.ppf(TAIL, n, q)
    high_count = stats.binom.isf(TAIL, n, q)
    assert low_count <= outside <= high_count, (
        f"{outside} of {n} bins outside the {CONFIDENCE:.0%} band, expected "
        f"{low_count:.0f}..{high_count:.0f} (mean {n * q:.1f})"
    )
    # The mean ratio over all bins: relative standard error 1/sqrt(M * n_bins); 5 sigma.
    ratio = float(np.mean(p / model))
    assert abs(ratio - 1.0) < 5.0 / math.sqrt(m * n), ratio


# ----------------------------------------------------------------- spectra vs models
def test_white_sensor_noise_psd_in_chi2_band() -> None:
    nperseg = 512
    gen = SensorNoise(4, FS, ASD, rng=np.random.default_rng(20240101))
    x = gen.draw(nperseg * N_AVERAGES)
    f, p, m = _welch(x, nperseg)
    # Bins 0 and 1 are skipped: per-segment mean removal leaks into bin 1 of a Hann window.
    bins = slice(2, nperseg // 2, 2)
    model = gen.psd(f[bins])
    _assert_in_band(p[bins], model, m)
    assert np.allclose(model, ASD**2, rtol=0.0, atol=0.0)


def test_white_sensor_noise_sigma_is_67_pm() -> None:
    gen = SensorNoise(3, FS, ASD, rng=np.random.default_rng(1))
    # numbers.md: sigma = 3 pm/sqrt(Hz) * sqrt(500 Hz) = 67.08 pm.
    assert gen.sigma == pytest.approx(np.full(3, 3e-12 * math.sqrt(500.0)), rel=1e-15)
    assert white_noise_sigma(ASD, FS) == pytest.approx(67.08e-12, rel=1e-3)


def test_knee_sensor_noise_psd_in_chi2_band() -> None:
    nperseg = 1024
    knee = 20.0  # [Hz]: the 1/f region covers ~20 bins of 0.98 Hz
    gen = SensorNoise(4, FS, ASD, knee_frequency=knee, rng=np.random.default_rng(7))
    x = gen.draw(nperseg * N_AVERAGES)
    f, p, m = _welch(x, nperseg)
    # From bin 8 on: Hann leakage of the 1/f^2 walk biases the expected periodogram of a
    # mean-removed walk segment by +48% at bin 2, +1.6% at bin 8 and less above (exact
    # quadratic-form calculation), small against the +-30% width of the 99% band.
    bins = slice(8, nperseg // 2, 2)
    model = gen.psd(f[bins])
    _assert_in_band(p[bins], model, m)
    # The random walk really dominates below the knee: model at 2 Hz is ~100x white.
    assert sensor_noise_psd(2.0, ASD, knee, FS) > 90.0 * ASD**2


def test_sensor_noise_psd_continuum_limit() -> None:
    f = np.array([0.1, 1.0, 10.0])
    knee = 1.0
    s = sensor_noise_psd(f, ASD, knee, FS)
    approx = ASD**2 * (1.0 + (knee / f) ** 2)
    # sin(x) = x (1 - x^2/6): relative error of the walk term <= (pi f/fs)^2/3 = 3.3e-4 at 10 Hz.
    assert np.allclose(s, approx, rtol=(math.pi * 10.0 / FS) ** 2 / 3.0)
    assert np.all(sensor_noise_psd(f, ASD, 0.0, FS) == ASD**2)


def test_per_sensor_asd() -> None:
    asd = np.array([1e-12, 2e-12, 3e-12])
    gen = SensorNoise(3, FS, asd, rng=np.random.default_rng(3))
    x = gen.draw(200_000)
    # std of a sample std is sigma/sqrt(2N) = 0.16%; 1% is > 6 standard errors.
    assert np.allclose(x.std(axis=0), asd * math.sqrt(FS / 2.0), rtol=0.01)
    assert gen.psd([1.0, 2.0]).shape == (2, 3)


def test_drag_free_residual_psd_in_chi2_band() -> None:
    nperseg = 1024
    gen = DragFreeResidual(FS, 1e-9, 10.0, rng=np.random.default_rng(99))
    x = gen.draw(nperseg * N_AVERAGES)
    f, p, m = _welch(x, nperseg)
    bins = slice(2, nperseg // 2, 2)
    _assert_in_band(p[bins], gen.psd(f[bins]), m)


def test_drag_free_residual_psd_limits() -> None:
    asd, fc = 2e-9, 1.0
    # Far below the corner: asd^2 (w_c T/2) coth(w_c T/2) = asd^2 (1 + (w_c T)^2/12).
    wct = 2.0 * math.pi * fc / FS
    assert drag_free_residual_psd(1e-4, asd, fc, FS) == pytest.approx(
        asd**2 * (1.0 + wct**2 / 12.0), rel=1e-6)
    # Above the corner, well below Nyquist: asd^2 (fc/f)^2 to ~ (fc/f)^2 + (pi f/fs)^2.
    f = 30.0
    assert drag_free_residual_psd(f, asd, fc, FS) == pytest.approx(
        asd**2 * (fc / f) ** 2, rel=(fc / f) ** 2 + 2.0 * (math.pi * f / FS) ** 2)


def test_drag_free_residual_rms_and_stationary_start() -> None:
    asd, fc = 1e-9, 10.0
    rms = drag_free_residual_rms(asd, fc)
    assert rms == pytest.approx(asd * math.sqrt(math.pi * fc / 2.0), rel=1e-15)
    gen = DragFreeResidual(FS, asd, fc, rng=np.random.default_rng(5))
    assert np.allclose(gen.rms, rms, rtol=1e-15)
    x = gen.draw(131_072)
    # AR(1) with a = 0.939: var of the sample variance = 2 s^4 (1 + a^2)/(1 - a^2)/N,
    # relative std 1.6% per axis; 8% is 5 standard errors.
    assert np.allclose(x.var(axis=0), rms**2, rtol=0.08)
    # Stationary from the first sample: across 300 seeds x 3 axes the first samples have
    # variance rms^2; chi-squared with 900 dof, two-sided 99.9% band.
    first = np.array([DragFreeResidual(FS, asd, fc, rng=np.random.default_rng(s)).draw(1)[0]
                      for s in range(300)])
    dof = first.size
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], dof) / dof
    assert lo < np.mean(first**2) / rms**2 < hi


def test_attitude_jitter_psd_and_sigma() -> None:
    nperseg = 256
    asd = 30e-6  # [rad/sqrt(Hz)], paper Sec. V.B bound
    gen = AttitudeJitter(FS, asd, rng=np.random.default_rng(17))
    assert np.allclose(gen.sigma, asd * math.sqrt(FS / 2.0), rtol=1e-15)
    x = gen.draw(nperseg * N_AVERAGES)
    f, p, m = _welch(x, nperseg)
    bins = slice(2, nperseg // 2, 2)
    _assert_in_band(p[bins], gen.psd(f[bins]), m)


def test_attitude_jitter_with_a_corner_rolls_off_as_f_squared() -> None:
    nperseg = 256
    gen = AttitudeJitter(FS, 30e-6, corner_frequency=0.05 * FS, rng=np.random.default_rng(18))
    x = gen.draw(nperseg * N_AVERAGES)
    f, p, m = _welch(x, nperseg)
    bins = slice(2, nperseg // 2, 2)
    _assert_in_band(p[bins], gen.psd(f[bins]), m)
    # white below the corner, (corner/f)² above it in ASD
    slow = AttitudeJitter(FS, 30e-6, corner_frequency=0.005 * FS, rng=np.random.default_rng(0))
    psd = slow.psd(np.array([0.0001 * FS, 0.05 * FS]))[:, 0]
    assert math.sqrt(psd[0]) == pytest.approx(30e-6, rel=1e-3)
    assert math.sqrt(psd[1]) == pytest.approx(30e-6 * (0.005 / 0.05) ** 2, rel=0.05)
    with pytest.raises(InputValueError, match=r"^corner_frequency: expected a number in \[0, 500\) \[Hz\], got 600\.0$"):
        AttitudeJitter(FS, 1e-6, corner_frequency=0.6 * FS, rng=np.random.default_rng(0))


# --------------------------------------------------------- seeding, chunk invariance
def _factories():
    return {
        "white": lambda rng: SensorNoise(5, FS, ASD, rng=rng),
        "knee": lambda rng: SensorNoise(5, FS, ASD, knee_frequency=0.5, rng=rng),
        "drag_free": lambda rng: DragFreeResidual(FS, 1e-9, 0.1, rng=rng),
        "attitude": lambda rng: AttitudeJitter(FS, 1e-6, rng=rng),
        "attitude_corner": lambda rng: AttitudeJitter(FS, 1e-6, corner_frequency=0.02 * FS, rng=rng),
    }


@pytest.mark.parametrize("kind", sorted(_factories()))
def test_same_seed_identical_other_seed_different(kind: str) -> None:
    make = _factories()[kind]
    a = make(np.random.default_rng(42)).draw(300)
    b = make(np.random.default_rng(42)).draw(300)
    c = make(np.random.default_rng(43)).draw(300)
    assert np.array_equal(a, b)
    assert not np.any(a == c)


@pytest.mark.parametrize("kind", sorted(_factories()))
@settings(max_examples=15, deadline=None)
@given(sizes=st.lists(st.integers(min_value=0, max_value=400), min_size=1, max_size=8))
def test_chunk_invariance_bit_identical(kind: str, sizes: list[int]) -> None:
    make = _factories()[kind]
    whole = make(np.random.default_rng(8)).draw(sum(sizes))
    gen = make(np.random.default_rng(8))
    parts = [gen.draw(n) for n in sizes]
    assert np.array_equal(np.concatenate(parts, axis=0), whole)
    assert gen.samples_drawn == sum(sizes)
    assert all(p.shape == (n, gen.n_channels) for p, n in zip(parts, sizes))


def test_amplitude_does_not_change_realisation() -> None:
    a = SensorNoise(2, FS, 1.0, knee_frequency=1.0, rng=np.random.default_rng(4)).draw(50)
    b = SensorNoise(2, FS, 2.0, knee_frequency=1.0, rng=np.random.default_rng(4)).draw(50)
    assert np.allclose(b, 2.0 * a, rtol=1e-15, atol=0.0)


# -------------------------------------------------------------------- science signal
def test_science_signal_matches_formula() -> None:
    amp = np.array([[1e-12, 0.0, 2e-12], [0.0, 5e-12, 0.0]])
    freq = np.array([0.01, 0.3])
    phase = np.array([0.4, -1.0])
    sig = ScienceSignal(amp, freq, phase)
    t = np.linspace(0.0, 100.0, 1001)
    direct = np.sin(2 * np.pi * np.outer(t, freq) + phase) @ amp
    # Both sides round the phase differently: |dp| <= |A| * (few ulp of 2 pi f t ~ 2e-13 rad).
    assert np.allclose(sig.evaluate(t), direct, rtol=0.0, atol=1e-24)
    assert sig.evaluate(3.0).shape == (3,)
    assert sig.evaluate(t.reshape(7, 143)).shape == (7, 143, 3)
    assert np.all(ScienceSignal(np.zeros((0, 3)), []).evaluate(t) == 0.0)


def test_science_signal_phase_at_long_times() -> None:
    # f t = 0.25 Hz * (1e9 + 0.5) s = 250000000.125 cycles exactly in float64, so the exact
    # value is sin(pi/4); the naive sin(2 pi f t) loses ~1e-7 rad at this argument.
    sig = ScienceSignal([[1.0, 0.0, 0.0]], [0.25])
    value = sig.evaluate(np.array([1e9 + 0.5]))[0, 0]
    assert value == pytest.approx(math.sin(math.pi / 4.0), rel=0.0, abs=2e-16)
    naive = math.sin(2 * math.pi * 0.25 * (1e9 + 0.5))
    assert abs(naive - math.sin(math.pi / 4.0)) > 1e-12


def test_science_signal_is_frozen() -> None:
    sig = ScienceSignal([[1.0, 2.0, 3.0]], [1.0])
    with pytest.raises(ValueError):
        sig.amplitudes[0, 0] = 5.0
    with pytest.raises(AttributeError):
        sig.frequencies = np.array([2.0])  # type: ignore[misc]


# ---------------------------------------------------------------- confidence band
def test_confidence_band_single_average_is_exponential() -> None:
    # M = 1: the estimate is S * Exp(1), quantiles -ln(1 - q).
    lo, hi = psd_confidence_band(np.array([2.0]), 1, 0.9)
    assert lo[0] == pytest.approx(-2.0 * math.log(0.95), rel=1e-12)
    assert hi[0] == pytest.approx(-2.0 * math.log(0.05), rel=1e-12)


# ------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_sensors": 0}, r"^n_sensors: expected an integer >= 1, got 0$"),
        ({"n_sensors": 2.5}, r"^n_sensors: expected an integer, got 2\.5$"),
        ({"sample_rate": -5.0}, r"^sample_rate: expected a number > 0 \[Hz\], got -5\.0$"),
        ({"sample_rate": "1000"}, r"^sample_rate: expected a real number \[Hz\], got '1000'$"),
        ({"asd": -1e-12}, r"^asd: expected values >= 0 \[m/√Hz\], got -1e-12$"),
        ({"asd": [1e-12, 1e-12]}, r"^asd: expected a scalar or shape \(3,\), got shape \(2,\)$"),
        ({"knee_frequency": 500.0}, r"^knee_frequency: expected a number in \[0, 500\) \[Hz\], got 500\.0$"),
        ({"knee_frequency": -1.0}, r"^knee_frequency: expected a number in \[0, 500\) \[Hz\], got -1\.0$"),
    ],
)
def test_sensor_noise_rejects_bad_input(kwargs: dict, match: str) -> None:
    args = {"n_sensors": 3, "sample_rate": FS, "asd": ASD, "knee_frequency": 0.0,
            "rng": np.random.default_rng(0)}
    args.update(kwargs)
    # A string or a float where an integer or a number belongs is the type error; the rest values.
    kind = InputTypeError if kwargs in ({"n_sensors": 2.5}, {"sample_rate": "1000"}) else InputValueError
    with pytest.raises(kind, match=match):
        SensorNoise(args.pop("n_sensors"), args.pop("sample_rate"), args.pop("asd"), **args)


def test_rng_must_be_generator() -> None:
    with pytest.raises(InputTypeError, match=r"^rng: expected a numpy\.random\.Generator .*, got int$"):
        SensorNoise(3, FS, ASD, rng=42)  # type: ignore[arg-type]
    with pytest.raises(InputTypeError, match="got module$"):
        AttitudeJitter(FS, 1e-6, rng=np.random)  # type: ignore[arg-type]
    with pytest.raises(InputTypeError, match="got RandomState$"):
        DragFreeResidual(FS, 1e-9, 1.0, rng=np.random.RandomState(0))  # type: ignore[arg-type]


@pytest.mark.parametrize("n", [-1, 1.5, True, "3"])
def test_draw_rejects_bad_count(n: object) -> None:
    gen = AttitudeJitter(FS, 1e-6, rng=np.random.default_rng(0))
    kind = InputValueError if n == -1 else InputTypeError
    with pytest.raises(kind, match=r"^n: expected an integer( >= 0)?, got "):
        gen.draw(n)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("corner", "match"),
    [(0.0, r"^corner_frequency: expected a number in \(0, 500\) \[Hz\], got 0\.0$"),
     (600.0, r"^corner_frequency: expected a number in \(0, 500\) \[Hz\], got 600\.0$"),
     (math.nan, r"^corner_frequency: expected a finite number \[Hz\], got nan$")],
)
def test_drag_free_rejects_bad_corner(corner: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DragFreeResidual(FS, 1e-9, corner, rng=np.random.default_rng(0))


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([[1.0, 0.0]], [1.0]), r"^amplitudes: expected shape \(n, 3\), got shape \(1, 2\)$"),
        (([[1.0, 0.0, 0.0]], [1.0, 2.0]), r"^frequencies: expected shape \(1,\), got shape \(2,\)$"),
        (([[1.0, 0.0, 0.0]], [-1.0]), r"^frequencies: expected frequencies >= 0 \[Hz\], got \[-1\.\]$"),
        (([[np.inf, 0.0, 0.0]], [1.0]), r"^amplitudes: expected finite values \[m\], got amplitudes\[0, 0\] = inf$"),
        (([[1.0, 0.0, 0.0]], [1.0], [0.0, 1.0]), r"^phases: expected shape \(1,\), got shape \(2,\)$"),
    ],
)
def test_science_signal_rejects_bad_input(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ScienceSignal(*args)


@pytest.mark.parametrize(
    ("args", "match"),
    [((0, 0.99), r"^n_averages: expected an integer >= 1, got 0$"),
     ((4, 1.0), r"^confidence: expected a number in \(0, 1\), got 1\.0$")],
)
def test_confidence_band_rejects_bad_input(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        psd_confidence_band(np.ones(3), *args)
