"""The Kalman-filter estimator (estimators/kalman.py) on plant data it was not tuned on.

Shape realisations and spin rates here (shape seeds 23 and 31, 10.4411 and 9.6180 Hz) were
not used while the filter was developed. Bounds come from the data themselves
(:func:`estimators.metrics.harmonic_information` with the true phase), so the drag-free
motion at the low harmonics counts as the noise it is.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from estimators.base import Estimates
from estimators.batch_ls import BatchLSEstimator
from estimators.kalman import KalmanConfig, KalmanEstimator
from estimators.metrics import (
    asd_log,
    asd_ratio_by_decade,
    filtered_truth,
    harmonic_information,
    mc_noise_floor_asd,
    nees,
    nees_band,
)
from models.plant import Plant
from models.scenario_toml import load_scenario

ROOT = Path(__file__).resolve().parents[1]

SIX = ROOT / "scenarios" / "paper_six_sensors.toml"
TWELVE = ROOT / "scenarios" / "paper.toml"


def _six(seed: int, duration: float, **spin):
    sc = load_scenario(SIX).replace("testmass", shape_seed=23).replace("spin", frequency=10.4411, **spin)
    return sc.replace("simulation", seed=seed, duration=duration)


def _twelve(seed: int, duration: float, **spin):
    sc = load_scenario(TWELVE).replace("testmass", shape_seed=31).replace("spin", frequency=9.6180, **spin)
    return sc.replace("simulation", seed=seed, duration=duration)


def _run(scenario, config: KalmanConfig | None = None, *, chunk: float = 50.0, p=None):
    plant = Plant(scenario)
    fs = plant.sample_rate
    n = int(round(scenario.simulation.duration * fs))
    est = KalmanEstimator(fs, plant.sensor_direction, config=config, delay=plant.antialias.group_delay_at_dc())
    outs, zs, truth_p, truth_f, phases = [], [], [], [], []
    step = int(chunk * fs)
    for i in range(0, n, step):
        ch = plant.step(min(step, n - i), p=p)
        outs.append(est.step(ch.z))
        zs.append(ch.z)
        truth_p.append(ch.p)
        truth_f.append(ch.spin_frequency)
        phases.append(ch.spin_phase)
    out = Estimates.concatenate(outs, est.finish())
    return plant, est, out, np.concatenate(zs), np.concatenate(truth_p), np.concatenate(truth_f), np.concatenate(phases)


def _bound(z, phase, f, fs, duration):
    info = harmonic_information(z[: int(20 * fs)], np.unwrap(phase[: int(20 * fs)]), fs, f)
    return float(info.bound(duration))


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="block_duration"):
        KalmanConfig(block_duration=0.0)
    with pytest.raises(ValueError, match="spin_model"):
        KalmanConfig(spin_model="quadratic")
    with pytest.raises(ValueError, match="KalmanConfig: expected settings among .*, got 'blok'"):
        KalmanConfig.from_dict({"blok": 1.0})
    with pytest.raises(ValueError, match="output_rate: expected a rate dividing the sample rate 1000 Hz, got 7.0"):
        KalmanEstimator(1000.0, np.eye(3), config=KalmanConfig(output_rate=7.0))


def test_spin_frequency_at_the_bound_at_20s_and_consistent() -> None:
    """Six sensors, 20 s, 12 noise seeds: RMS error within 2× the bound (numbers.md: the
    batch estimator sits ~1000× above it), stated σ consistent (NEES in its χ² band)."""
    errors, stds, ls_errors = [], [], []
    bound = None
    for seed in range(12):
        plant, est, out, z, _, f, phase = _run(_six(300 + seed, 21.0))
        i = int(np.argmin(np.abs(out.time - 20.0)))
        errors.append(out.spin_frequency[i] - f[0])
        stds.append(out.spin_frequency_std[i])
        if bound is None:
            bound = _bound(z, phase, f[0], plant.sample_rate, 20.0)
        if seed < 3:
            ls = BatchLSEstimator(plant.sample_rate, plant.sensor_direction).step(z[:20000])
            ls_errors.append(ls.spin_frequency[-1] - f[0])
    errors, stds = np.array(errors), np.array(stds)
    rms = math.sqrt(np.mean(errors**2))
    # An efficient estimator's 12 errors have 12·rms²/bound² ~ χ²₁₂: rms > 2·bound has
    # probability P(χ²₁₂ > 48) = 3e-6; a filter 2× above the bound fails it half the time.
    assert rms < 2.0 * bound, (rms, bound)
    assert math.sqrt(np.mean(np.square(ls_errors))) > 10.0 * bound
    lo, hi = nees_band(1, errors.size)
    assert lo < np.mean((errors / stds) ** 2) < hi


def test_spin_frequency_keeps_to_the_bound_over_300s() -> None:
    """The template keeps learning: at 300 s the error still falls as T^-3/2 with the bound."""
    errors, bound = [], None
    for seed in range(4):
        plant, est, out, z, _, f, phase = _run(_six(400 + seed, 301.0))
        i = int(np.argmin(np.abs(out.time - 300.0)))
        errors.append(out.spin_frequency[i] - f[0])
        if bound is None:
            bound = _bound(z, phase, f[0], plant.sample_rate, 300.0)
        assert out.extras["drift_probability"][i] < 0.5  # constant spin: the constant model is chosen
    # 4 errors at the bound: rms > 2·bound has probability P(χ²₄ > 16) = 0.3%.
    assert len(errors) == 4
    assert math.sqrt(np.mean(np.square(errors))) < 2.0 * bound


def test_mc_error_at_the_noise_floor_with_consistent_covariance() -> None:
    """K = 12 with the drag-free motion and a science signal: the MC error ASD sits on the
    floor in 0.1-1 Hz and 0.01-0.1 Hz, and the NEES of p is in its band."""
    plant, est, out, z, p, _, _ = _run(_twelve(7, 600.0))
    fs = plant.sample_rate
    ref = filtered_truth(lambda a, b: p[a:b], p.shape[0], fs, est.output_filter, out.time)
    use = np.all(np.isfinite(ref), axis=1) & (out.time > 10.0)
    err = out.p[use] - ref[use]
    err -= err.mean(axis=0)
    f, asd, n_avg = asd_log(err, 10.0, f_min=1e-2, f_max=5.0)
    floor = mc_noise_floor_asd(plant.sensor_direction, plant.scenario.sensors.noise_asd)
    for axis in range(3):
        bands = asd_ratio_by_decade(f, asd[:, axis], floor[axis], n_avg, f_min=f[0], f_max=1.0)
        assert len(bands) == 2  # 0.01-0.1 Hz and 0.1-1 Hz
        for band in bands:
            assert abs(band["ratio"] - 1.0) < 0.05 + 3.0 * band["ratio_std"], (axis, band)
    rows = np.flatnonzero(use)[:: int(math.ceil(est.output_filter.size / fs * 10.0))]
    e = nees(out.p[rows] - ref[rows] - (out.p[use] - ref[use]).mean(axis=0), out.p_covariance[rows])
    lo, hi = nees_band(3, e.size)
    assert lo < e.mean() < hi, (e.mean(), lo, hi)


def test_signal_transfer_flat_to_1hz() -> None:
    """Injected sinusoids (0.1, 0.5, 1 Hz, one per axis) come out with |p̂/p| within 1%."""
    freqs = np.array([0.1, 0.5, 1.0])
    amp = 200e-12

    def motion(t: np.ndarray) -> np.ndarray:
        return amp * np.sin(2 * np.pi * np.outer(t, freqs))

    plant, est, out, *_ = _run(_twelve(9, 200.0), p=motion)
    use = out.time > 10.0
    t = out.time[use]
    for axis, f0 in enumerate(freqs):
        x = np.column_stack([np.sin(2 * np.pi * f0 * t), np.cos(2 * np.pi * f0 * t), np.ones_like(t)])
        coef, *_ = np.linalg.lstsq(x, out.p[use, axis], rcond=None)
        gain = math.hypot(coef[0], coef[1]) / amp
        assert abs(gain - 1.0) < 0.01, (f0, gain)
        assert abs(coef[1]) < 0.01 * amp  # no phase lag: the times carry the filter delay


def test_spin_down_tracked_without_bias() -> None:
    """A 1e-10 Hz/s spin-down: the drift model takes over and the end-point frequency and
    the rate are unbiased within their stated errors."""
    plant, est, out, z, _, f, _ = _run(_twelve(11, 800.0, frequency_drift=-1e-10))
    fs = plant.sample_rate
    idx = np.clip(np.round((out.time + est.delay) * fs).astype(int), 0, f.size - 1)
    late = out.time > 600.0
    assert np.all(out.extras["drift_probability"][late] > 0.99)
    err = out.spin_frequency[late] - f[idx[late]]
    assert np.all(np.abs(err) < 4.0 * out.spin_frequency_std[late])
    drift, drift_std = out.extras["spin_drift"], out.extras["spin_drift_std"]
    assert abs(drift[-1] + 1e-10) < 5.0 * drift_std[-1]
    assert drift_std[-1] < 1e-11


def test_chunking_does_not_change_the_numbers() -> None:
    plant = Plant(_six(5, 12.0))
    z = plant.step(12000).z
    one = KalmanEstimator(1000.0, plant.sensor_direction).step(z)
    est = KalmanEstimator(1000.0, plant.sensor_direction)
    parts = [est.step(z[i : i + 777]) for i in range(0, 12000, 777)]
    many = Estimates.concatenate(parts, est.finish())
    for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std"):
        np.testing.assert_array_equal(getattr(one, name), getattr(many, name))
    assert one.extras.keys() == many.extras.keys()
    for name in one.extras:
        np.testing.assert_array_equal(one.extras[name], many.extras[name])
    half = (est.output_filter.size - 1) // 2  # 10 Hz rows whose FIR window lies in the 12 s
    assert one.time.size == (12000 - 1 - half) // 100 - math.ceil(half / 100) + 1


def test_missing_samples_of_one_sensor() -> None:
    """NaN in one sensor for 2 s: the filter keeps tracking with the others, p comes from
    the remaining sensors, and the frequency is unhurt."""
    plant = Plant(_six(6, 30.0))
    ch = plant.step(30000)
    z = ch.z.copy()
    z[10000:12000, 2] = np.nan
    out = KalmanEstimator(1000.0, plant.sensor_direction).step(z)
    assert np.all(np.isfinite(out.spin_frequency))
    gap = (out.time > 9.0) & (out.time < 13.0)
    assert np.all(np.isfinite(out.p[gap]))
    assert np.all(np.isnan(out.extras["z0"][gap & (out.time > 10.5) & (out.time < 11.5), 2]))
    assert abs(out.spin_frequency[-1] - ch.spin_frequency[0]) < 5.0 * out.spin_frequency_std[-1]


@pytest.mark.parametrize("frequency", [10.0, 9.6180])
def test_short_blocks_reach_the_floor_at_a_whole_number_of_periods(frequency) -> None:
    # 0.1 s blocks (the drag-free loop's) hold one spin period at 10 Hz: a slope or a taper
    # in the low-frequency subspace would lie almost inside the span of the harmonics and
    # leave the template singular there (nm errors that never settled at exactly 10 Hz).
    # The MC error must be that of 1 s blocks with the same output filter from the start.
    sc = _twelve(5, 40.0).replace("spin", frequency=frequency)
    errors = {}
    for block in (0.1, 1.0):
        cfg = KalmanConfig(block_duration=block, attenuation=60.0)
        plant, est, out, _, p, _, _ = _run(sc, cfg, chunk=10.0)
        t = np.arange(p.shape[0]) / plant.sample_rate - plant.antialias.group_delay_at_dc()
        ref = np.stack([np.interp(out.time, t, p[:, a]) for a in range(3)], axis=1)
        late = out.time > 10.0
        errors[block] = np.std(out.p[late] - ref[late], axis=0)
    assert np.all(errors[0.1] < 1.3 * errors[1.0]), errors


def test_the_spin_models_arithmetic_is_filterpys_bit_for_bit() -> None:
    """The bank's predict and update (``estimators._spin_models``) form filterpy's products
    without its argument handling: over states and covariances spanning 1e-8 … 1e2 in scale,
    every x and P equals filterpy's ``predict``/``update``'s to the bit (sign of zero too)."""
    from filterpy.kalman import predict, update

    from estimators._spin_models import kf_predict, kf_update, process_noise, transition

    rng = np.random.default_rng(7)
    for trial in range(4000):
        dim = 2 + trial % 2
        a = rng.standard_normal((dim, dim)) * 10.0 ** rng.uniform(-6, 2, (dim, 1))
        p = a @ a.T
        x = rng.standard_normal((dim, 1)) * 10.0 ** rng.uniform(-8, 1)
        z = float(rng.standard_normal()) * 10.0 ** rng.uniform(-8, 1)
        r = 10.0 ** rng.uniform(-12, 0)
        h = np.eye(1, dim)
        dt = rng.uniform(0.1, 2.0)
        f, q = transition(dim, dt), process_noise(dim, dt, 10.0 ** rng.uniform(-14, -8))
        pairs = [(update(x, p, np.array([[z]]), np.array([[r]]), h), kf_update(x, p, z, r)),
                 (predict(x, p, F=f, Q=q), kf_predict(x, p, f, q))]
        for theirs, ours in pairs:
            for u, v in zip(theirs, ours, strict=True):
                assert u.shape == v.shape and u.tobytes() == v.tobytes(), trial
