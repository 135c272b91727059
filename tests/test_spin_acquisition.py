"""Spin-frequency acquisition (estimators.spin_acquisition): 3-bin interpolators and the initial guess.

The requirement (paper Sec. VII.C) is an error below 1/(2T) for a record of length T; the
tighter bounds below come from the Cramér–Rao bound of the plant's lines, which for a 1 s
batch of the paper's shape is a few µHz (1e5 times below the requirement).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimators.spin_acquisition import (
    SpinFrequencyGuess,
    initial_spin_frequency,
    jacobsen,
    macleod,
    quinn_second,
)
from estimators.spin_acquisition import _INTERPOLATORS, _tau
from models.plant import Plant
from models.scenario import scenario_from_dict

FS = 1000.0
SIGMA = 3e-12 * math.sqrt(FS / 2)  # per-sample white noise of the paper's sensors, 67 pm
ESTIMATORS = {"quinn": quinn_second, "macleod": macleod, "jacobsen": jacobsen}


def _plant_z(n, *, frequency=10.0037, layout="octahedral", count=6, l_max=200, axis=None, seed=0, **sections):
    spin = {"frequency": frequency}
    if axis is not None:
        spin["axis"] = list(axis)
    data = {"testmass": {"l_max": l_max}, "spin": spin, "sensors": {"layout": layout, "count": count},
            "simulation": {"seed": seed}}
    for key, value in sections.items():
        data.setdefault(key, {}).update(value)
    plant = Plant(scenario_from_dict(data))
    return plant, plant.step(n).z


def _harmonic_record(n, f0, amplitudes, *, seed, sigma=SIGMA):
    """K sensors of Σ_h a_h cos(2π h f0 t + φ_hk) + white noise; amplitudes (H, K) [m]."""
    rng = np.random.default_rng(seed)
    amplitudes = np.asarray(amplitudes, dtype=float)
    t = np.arange(n)[:, None] / FS
    z = sigma * rng.standard_normal((n, amplitudes.shape[1]))
    for h, a in enumerate(amplitudes, start=1):
        z += a * np.cos(2 * np.pi * h * f0 * t + rng.uniform(0, 2 * np.pi, a.size))
    return z


# ------------------------------------------------------------------- 3-bin interpolators
@pytest.mark.parametrize("name", sorted(ESTIMATORS))
@pytest.mark.parametrize("delta", [-0.49, -0.3, -0.05, 0.0, 0.12, 0.37, 0.5])
def test_interpolators_recover_a_noise_free_complex_tone(name, delta):
    # A complex tone has DFT ratios X[k±1]/X[k] = δ/(δ∓1) up to O(1/N²): all three forms
    # invert them exactly in that limit. N = 1024: |error| ≤ (π²/3)·|δ|(1−δ²)/N² ≈ 1.2e-6.
    n, k = 1024, 200
    x = 2.5 * np.exp(2j * np.pi * (k + delta) * np.arange(n) / n + 0.7j)
    spectrum = np.fft.fft(x)
    assert ESTIMATORS[name](spectrum, k) == pytest.approx(delta, abs=2e-6)


def test_interpolators_reject_bad_input():
    spec = np.fft.fft(np.cos(2 * np.pi * 5.2 * np.arange(64) / 64))
    with pytest.raises(ValueError, match=r"k: expected an integer bin from 1 to 62 \(len\(spectrum\) - 2\), got 0"):
        quinn_second(spec, 0)
    with pytest.raises(ValueError, match="k: expected an integer bin"):
        macleod(spec, 2.0)
    with pytest.raises(ValueError, match=r"spectrum: expected a 1-D array of at least 3 DFT values, got shape \(2,\)"):
        jacobsen(spec[:2], 1)
    with pytest.raises(ValueError, match=r"spectrum\[3\]: expected a tone at the peak bin k=3, got 0"):
        quinn_second(np.array([1, 2, 3, 0, 1], complex), 3)


def test_quinn_and_macleod_are_nearer_the_cramer_rao_bound_than_jacobsen():
    # Real tone a = σ (on-bin SNR Na²/4σ² = 250) at bin 100 + δ, N = 1000, δ uniform.
    # Cramér–Rao for a real tone (Kay, η = a²/2σ²): var(δ) ≥ 24σ²/((2π)² N a²) [bin²].
    # Mean-square error / bound, 3000 trials of this seed: Quinn 1.28, Macleod 1.27,
    # Jacobsen 2.22 (20000 trials: 1.34, 1.34, 2.32). At δ = 0 three bins hold only 6/π² of
    # the Fisher information, so any 3-bin estimator has ≥ π²/6 = 1.64 × the bound there;
    # Quinn's and Macleod's fall to ≈ 1.1 near |δ| = 0.4, Jacobsen's rises to 4 at ½.
    rng = np.random.default_rng(11)
    trials, n, k = 3000, 1000, 100
    crb = 24 / (4 * math.pi**2 * n)

    def mse(delta):
        phase = rng.uniform(0, 2 * np.pi, trials)[:, None]
        x = np.cos(2 * np.pi * (k + delta)[:, None] * np.arange(n) / n + phase) + rng.standard_normal((trials, n))
        spec = np.fft.rfft(x, axis=1)
        kk = k - 1 + np.argmax(np.abs(spec[:, k - 1: k + 2]), axis=1)
        rows = np.arange(trials)
        three = [spec[rows, kk + i] for i in (-1, 0, 1)]
        out = {name: np.mean((kk + fn(*three) - k - delta) ** 2) / crb for name, fn in _INTERPOLATORS.items()}
        ap, am = (three[2] / three[1]).real, (three[0] / three[1]).real
        dp, dm = -ap / (1 - ap), am / (1 - am)
        swapped = (dp + dm) / 2 + _tau(dm * dm) - _tau(dp * dp)  # τ terms the other way round
        out["swapped"] = np.mean((kk + swapped - k - delta) ** 2) / crb
        return out

    uniform = mse(rng.uniform(-0.5, 0.5, trials))
    centred = mse(np.zeros(trials))
    print("MSE/CRB, δ uniform:", {k: round(v, 2) for k, v in uniform.items()},
          "δ = 0:", {k: round(v, 2) for k, v in centred.items()})
    assert 1.2 < uniform["quinn"] < 1.55
    assert abs(uniform["macleod"] - uniform["quinn"]) < 0.1
    assert uniform["jacobsen"] > 1.4 * uniform["quinn"]
    assert uniform["swapped"] > 5 * uniform["quinn"]  # so the τ orientation above is the right one
    assert centred["quinn"] == pytest.approx(math.pi**2 / 6, rel=0.1)  # ±2.6 % at 1σ


# ------------------------------------------------------------------- the initial guess
@pytest.mark.parametrize("layout,count", [("octahedral", 6), ("icosahedral", 12)])
@pytest.mark.parametrize("seconds", [1, 3])
def test_plant_batches_meet_the_half_bin_requirement_by_far(layout, count, seconds):
    # Paper-like shape to l = 200, 10.0037 Hz spin (non-integer cycles), default noise and
    # drag-free residual. The 3 s record is three 1 s batches concatenated.
    plant, _ = _plant_z(0, layout=layout, count=count)
    z = np.concatenate([plant.step(1000).z for _ in range(seconds)])
    g = initial_spin_frequency(z, FS)
    err = g.frequency - 10.0037
    print(f"K={count} T={seconds} s: error {err:+.2e} Hz, uncertainty {g.uncertainty:.1e} Hz, harmonic {g.harmonic}")
    assert isinstance(g, SpinFrequencyGuess)
    assert abs(err) < 1 / (2 * seconds)  # the requirement
    # Over 20 noise seeds |error| has median 3–4e-6 Hz, max 2e-5 Hz at 1 s, and median
    # 0.7–0.9e-6, max 4e-6 Hz at 3 s: the white-noise Cramér–Rao bound of harmonics ≤ 10 is
    # 2–3e-6 and 0.4–0.6e-6 Hz, the drag-free residual doubles the noise near 10 Hz, and the
    # bound falls as T^−3/2.
    assert abs(err) < 5e-5 / seconds**1.5
    assert abs(err) < 10 * g.uncertainty  # the error estimate tracks the error (Sec. VII.C: 10×)
    assert g.record_length == seconds and g.resolution == pytest.approx(1 / seconds)
    assert g.n_missing == 0 and len(g.sensor_frequency) == count


def test_leakage_subtraction_beats_plain_interpolation_on_plant_data():
    # Plain 3-bin interpolation of a real multi-harmonic record is biased by the leakage of
    # the other harmonics and of the negative-frequency images (~1/(π·distance) each);
    # subtracting it brings the error down to the noise. 1 s, three spin frequencies.
    plain, cleaned = [], []
    for f0 in (5.3, 10.0037, 37.9):
        _, z = _plant_z(1000, frequency=f0)
        plain.append(abs(initial_spin_frequency(z, FS, leakage_passes=0).frequency - f0))
        cleaned.append(abs(initial_spin_frequency(z, FS).frequency - f0))
    print("plain", plain, "cleaned", cleaned)
    assert np.mean(cleaned) * 5 < np.mean(plain)
    assert max(cleaned) < 5e-5


@pytest.mark.parametrize("strong", [2, 3])
def test_fundamental_found_when_a_higher_harmonic_dominates_every_sensor(strong):
    # Harmonic `strong` at 100 nm, the fundamental and the others at 1 nm: the strongest
    # line on every sensor is not the fundamental, and dividing it by `strong` must win.
    f0 = 10.0037
    amplitudes = np.full((6, 4), 1e-9)
    amplitudes[strong - 1] = 100e-9
    g = initial_spin_frequency(_harmonic_record(1000, f0, amplitudes, seed=strong), FS)
    assert abs(g.frequency - f0) < 1e-4
    assert g.harmonic == strong  # the strong line carries most of the refinement weight


def test_fundamental_found_from_its_harmonics_alone():
    # Lines at 2, 3 and 4 f0 only (no line at f0): f0 explains all three, 2f0 only two of
    # them, so the missing fundamental is still returned.
    f0 = 13.37
    amplitudes = np.array([[0.0] * 3, [50e-9] * 3, [20e-9] * 3, [30e-9] * 3])
    g = initial_spin_frequency(_harmonic_record(1500, f0, amplitudes, seed=5), FS)
    assert abs(g.frequency - f0) < 1e-4


@pytest.mark.parametrize("layout,count", [("octahedral", 6), ("icosahedral", 12)])
def test_sensor_on_the_spin_axis_sees_no_line_and_is_left_out(layout, count):
    # Y_ln vanishes at the pole for n ≠ 0 (Eq. 21): a sensor along the spin axis sees only
    # noise. Octahedral: sensors 5 and 6 lie on the default z axis; icosahedral: the axis
    # is turned onto sensor 1, so sensors 1 and 2 are on it.
    plant, _ = _plant_z(0, layout=layout, count=count)
    axis = (0.0, 0.0, 1.0) if count == 6 else tuple(plant.sensor_direction[0])
    on_axis = [4, 5] if count == 6 else [0, 1]
    plant, z = _plant_z(1000, layout=layout, count=count, axis=axis, motion={"residual_asd": 0.0})
    g = initial_spin_frequency(z, FS)
    assert abs(g.frequency - 10.0037) < 5e-5
    for k in on_axis:
        assert g.sensor_weight[k] == 0 and math.isnan(g.sensor_frequency[k])
    others = [k for k in range(count) if k not in on_axis]
    assert all(g.sensor_weight[k] > 0 for k in others)
    assert max(abs(g.sensor_frequency[k] - 10.0037) for k in others) < 2e-4
    # With the drag-free residual off an on-axis sensor sees its 67 pm white noise, here
    # averaged over 17 correlated bins (≈ 8.5 independent: ±17 % in σ at 1σ, ±35 % at 2σ).
    assert all(abs(g.noise_rms[k] / SIGMA - 1) < 0.35 for k in on_axis)


def test_no_signal_raises():
    # Shape and MC offset off: the sensors see white noise plus the red drag-free residual
    # (5 nm/√Hz, 1/f above 10 mHz: 4× the sensor noise at 4 Hz), which is not a line.
    _, z = _plant_z(3000, testmass={"shape_amplitude": 0.0, "mc_offset_rms": 0.0})
    with pytest.raises(ValueError, match="no spectral line stands above the noise"):
        initial_spin_frequency(z, FS)
    for seed in range(3):  # white noise; false alarm 1e-6 per call
        noise = SIGMA * np.random.default_rng(seed).standard_normal((1000, 12))
        with pytest.raises(ValueError, match="detection threshold"):
            initial_spin_frequency(noise, FS)
    with pytest.raises(ValueError, match="no spectral line"):
        initial_spin_frequency(np.zeros((1000, 6)), FS)


# This plant's estimates (fixed seeds), pinned below to round-off.
_PINNED_FREQUENCY = {
    (5.3, 1000): 5.299994118129666, (5.3, 1237): 5.299986032497302,
    (10.0037, 1000): 10.003695197392933, (10.0037, 1237): 10.003701435938934,
    (37.9, 1000): 37.900002570919064, (37.9, 1237): 37.900004233813746,
}


@pytest.mark.parametrize("f0", [5.3, 10.0037, 37.9])
@pytest.mark.parametrize("n", [1000, 1237])
def test_spin_frequencies_and_record_lengths(f0, n):
    # Non-integer cycles per record (5.3, 10.0037·1.237, …) and an odd length.
    _, z = _plant_z(n, frequency=f0)
    g = initial_spin_frequency(z, FS)
    assert abs(g.frequency - f0) < FS / (2 * n)  # the paper's requirement (Sec. VII.C)
    # The estimate itself: an FFT and a few least-squares steps whose round-off, across
    # FFT and BLAS kernels, is ~1e-15 of f; 1e-12 relative leaves room for other CPUs.
    assert g.frequency == pytest.approx(_PINNED_FREQUENCY[f0, n], rel=1e-12)


def test_missing_samples_are_filled_and_counted():
    _, z = _plant_z(1000)
    rng = np.random.default_rng(2)
    z[rng.random(z.shape) < 0.02] = np.nan
    z[:, 2] = np.nan  # a dead sensor
    g = initial_spin_frequency(z, FS)
    expected = tuple(int(c) for c in np.isnan(z).sum(axis=0))
    assert g.missing == expected and g.n_missing == sum(expected) and g.missing[2] == 1000
    assert g.sensor_weight[2] == 0 and math.isnan(g.noise_rms[2])
    # 2 % missing samples spread line power into the noise (a comb of gaps): still far
    # below the requirement.
    assert abs(g.frequency - 10.0037) < 1e-3


def test_invalid_arguments_are_named():
    z = _harmonic_record(1000, 10.0, [[1e-7]], seed=0)
    with pytest.raises(ValueError, match=r"sample_rate: expected a number > 0 \[Hz\], got -5"):
        initial_spin_frequency(z, -5)
    with pytest.raises(ValueError, match=r"z: expected shape \(N,\) or \(N, K\)"):
        initial_spin_frequency(z[:, :, None], FS)
    with pytest.raises(ValueError, match="z: expected at least 32 samples"):
        initial_spin_frequency(z[:10], FS)
    with pytest.raises(ValueError, match="z: expected a finite sample, got none"):
        initial_spin_frequency(np.full((100, 2), np.nan), FS)
    with pytest.raises(ValueError, match="f_min: expected a frequency >= 2 bins"):
        initial_spin_frequency(z, FS, f_min=1.0)
    with pytest.raises(ValueError, match="f_max: expected a frequency in"):
        initial_spin_frequency(z, FS, f_min=20.0, f_max=15.0)
    with pytest.raises(ValueError, match="interpolator: expected 'quinn', 'macleod' or 'jacobsen', got 'parabolic'"):
        initial_spin_frequency(z, FS, interpolator="parabolic")
    with pytest.raises(ValueError, match="max_harmonic: expected an integer >= 1, got 0"):
        initial_spin_frequency(z, FS, max_harmonic=0)


@settings(max_examples=40, deadline=None)
@given(
    where=st.floats(0.0, 1.0),
    phase=st.floats(0.0, 2 * math.pi),
    amplitude=st.floats(3e-9, 300e-9),
    n=st.integers(600, 3000),
    seed=st.integers(0, 2**32 - 1),
    name=st.sampled_from(sorted(_INTERPOLATORS)),
)
def test_random_tone_within_half_a_bin(where, phase, amplitude, n, seed, name):
    # One tone on two sensors (on-bin SNR ≥ 500 at 3 nm) anywhere from 6/T (lines are
    # sought from 5/T) to 240 Hz, any phase and length, and any of the three interpolators,
    # must land within 1/(2T) of the truth.
    f0 = 6 * FS / n + where * (240.0 - 6 * FS / n)
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / FS
    z = amplitude * np.cos(2 * np.pi * f0 * t + phase + np.array([0.0, 1.0])) + SIGMA * rng.standard_normal((n, 2))
    g = initial_spin_frequency(z, FS, interpolator=name)
    assert abs(g.frequency - f0) < FS / (2 * n)
