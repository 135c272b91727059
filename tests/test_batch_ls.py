"""The paper's batch least-squares estimator (estimators.batch_ls)."""

import numpy as np
import pytest
from scipy import stats

from estimators.batch_ls import BatchLSConfig, BatchLSEstimator, HarmonicFit
from estimators.equations import harmonic_design
from models.plant import Plant
from models.readout import simplified_harmonics
from models.scenario import scenario_from_dict


def _scenario(**sections):
    base = {"testmass": {"l_max": 200}, "spin": {"frequency": 10.0037}, "simulation": {"seed": 5}}
    for k, v in sections.items():
        base.setdefault(k, {}).update(v)
    return scenario_from_dict(base)


def _run(sc, seconds, **config):
    plant = Plant(sc)
    chunk = plant.step(int(seconds * plant.sample_rate))
    delay = plant.readout_delay
    est = BatchLSEstimator(plant.sample_rate, plant.sensor_direction, config=BatchLSConfig(**config), delay=delay)
    return plant, chunk, est, est.step(chunk.z)


def test_stated_spin_error_is_consistent():
    """The stated σ of Eq. 27's f̂ (module notes) against the truth on 12 sensors, 300 s:
    the NEES of rows 50–300. The cross-sensor statement alone gave 7.5 on the paper's
    configuration. Successive errors correlate at about −0.45 (two batch phases each), so
    the χ² band is taken for half the rows."""
    from estimators.scores import nees, nees_band

    plant, chunk, _, out = _run(_scenario(), 300.0)
    assert plant.sensor_direction.shape[0] == 12
    late = out.time >= 50.0
    err = out.spin_frequency[late] - np.interp(out.time[late], chunk.time, chunk.spin_frequency)
    value = float(np.mean(nees(err, out.spin_frequency_std[late] ** 2)))
    low, high = nees_band(1, int(late.sum()) // 2)
    assert low < value < high, (value, low, high)


def test_stated_spin_error_holds_from_the_first_rows_on_six_sensors():
    """The stated σ of f̂ over rows 5–30 s of eight 30 s runs (six sensors, seeds not used
    in development): the statement that took the spin-down step d̄ with each batch's own
    difference, and the batch phases for independent, gave NEES 1.5 over 5–20 s (16 runs
    of paper_six_sensors.toml, README). Successive errors correlate at about −0.45, so the
    χ² band is taken for half the rows."""
    from estimators.scores import nees, nees_band

    sc = _scenario(sensors={"layout": "octahedral", "count": 6}, spin={"axis": [1.0, 1.0, 1.0]})
    values, rows = [], 0
    for seed in range(31, 39):
        _, chunk, _, out = _run(sc.replace("simulation", seed=seed), 30.0)
        early = out.time >= 5.0
        err = out.spin_frequency[early] - np.interp(out.time[early], chunk.time, chunk.spin_frequency)
        values.append(nees(err, out.spin_frequency_std[early] ** 2))
        rows += int(early.sum())
    value = float(np.mean(np.concatenate(values)))
    low, high = nees_band(1, rows // 2)
    assert low < value < high, (value, low, high)


def test_harmonic_fit_is_exact_on_noise_free_harmonics():
    # Eq. 22 with the right frequency reproduces a sum of harmonics to rounding.
    fs, f, n = 1000.0, 10.0037, 12
    fit = HarmonicFit.build(1000, fs, f, n, 0.4995)
    rng = np.random.default_rng(0)
    truth = rng.standard_normal((2 * n + 1, 3)) * 1e-8
    z = harmonic_design(1000, fs, f, n, 0.4995) @ truth
    coef, resid = fit.solve(z)
    np.testing.assert_allclose(coef, truth, rtol=0, atol=1e-19)
    # residual variance from ‖Z‖² − ‖QᵀZ‖²: zero up to cancellation at ~1e-16 of ‖Z‖²
    assert np.all(resid < 1e-14 * np.mean(z**2, axis=0))


def test_spin_frequency_converges_like_fig4_with_six_sensors():
    sc = _scenario(sensors={"layout": "octahedral", "count": 6}, spin={"axis": [1.0, 1.0, 1.0]})
    _, _, _, out = _run(sc, 20.0)
    rel = (out.spin_frequency - 10.0037) / 10.0037
    late = slice(5, None)
    ratio = np.sqrt(np.mean(rel[late] ** 2)) / np.sqrt(np.mean((out.spin_frequency_std[late] / 10.0037) ** 2))
    fit_rel = (out.extras["fit_frequency"][-1] - 10.0037) / 10.0037
    # The paper's figures with its own tolerances (Sec. VII.C, Fig. 4): six sensors reach a
    # relative error of ~1e-6 within 20 s, and the stated error tracks the actual one
    # within an order of magnitude (RMS over 5-20 s).
    assert abs(rel[-1]) <= 1e-6
    assert 0.1 <= ratio <= 10.0
    assert abs(fit_rel) < 1e-7  # the long-baseline fit frequency, 10× closer
    # This seed's values, pinned to round-off. f̂ carries ~1e3 eps relative across BLAS
    # kernels (the QR of the 1000 × (2N+1) design, N ~ 50), ~2e-13 of f̂/f: so an absolute
    # 1e-12 on the relative errors, and on the ratio of RMS values of ~4e-7 a relative 1e-5.
    assert rel[-1] == pytest.approx(-1.8575956517837797e-07, rel=0, abs=1e-12)
    assert ratio == pytest.approx(0.9935397825546018, rel=1e-5)
    assert fit_rel == pytest.approx(-1.5491104816348626e-08, rel=0, abs=1e-12)


def test_mc_estimate_and_its_covariance_are_consistent():
    # Constant p, no residual motion. z_0 = p·ŝ + c^k (Eq. 23) with c^k = −H_0^k, the spin-
    # symmetric shape; removing S† c, p̂ − p over 150 batches has NEES (3 dof) whose mean lies
    # in the 99% χ² band of 150 × 3 dof — the residual-based covariance means what it says.
    # Shape to l = 40 and no filter, so that no spin line lies above Nyquist and the residual
    # statement holds as it is (the learnt in-band scale stays near 1; the next test has lines).
    sc = _scenario(motion={"residual_asd": 0.0}, testmass={"l_max": 40}, antialias={"enabled": False})
    plant = Plant(sc)
    n = 150_000
    p = np.tile([2e-9, -1e-9, 0.5e-9], (n, 1))
    chunk = plant.step(n, p=p)
    est = BatchLSEstimator(plant.sample_rate, plant.sensor_direction)
    out = est.step(chunk.z)
    h0 = simplified_harmonics(plant.shape, plant.sensor_direction @ plant.frame.T, 0)[:, 0].real
    bias = est.s_pinv @ (-h0)
    err = out.p[5:] - p[0] - bias
    nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(out.p_covariance[5:]), err)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 3 * nees.size) / nees.size
    assert lo <= nees.mean() <= hi
    # and the stated σ is the sensor-noise floor of a 1 s batch: 3 pm/√Hz·√(3/K)/√2 per axis
    sigma = np.sqrt(np.diagonal(out.p_covariance[5:], axis1=1, axis2=2)).mean(axis=0)
    np.testing.assert_allclose(sigma, 3e-12 * np.sqrt(3 / 12) / np.sqrt(2.0), rtol=0.05)


def test_the_mc_covariance_holds_with_spin_lines_aliased_into_the_residual():
    # The default plant: a shape to l = 1000 behind the anti-alias filter puts spin lines above
    # Nyquist, aliased between the fitted harmonics, into the residual variance s_k² but not
    # into z_0. The residual statement alone is then 1.3-1.6x the variance of p̂ (12 sensors;
    # NEES 2.2 over rows 100-300 before the in-band scale, below the band; 1.8-2.2 with 6 or
    # 18 sensors, measured). The scale learnt from the cross-sensor residual brings the NEES
    # (3 dof, rows after the first 20 s, when the scale has 20 batches) into its 99% χ² band.
    sc = _scenario(motion={"residual_asd": 0.0}, testmass={"l_max": 1000})
    plant = Plant(sc)
    n = 300_000
    p = np.tile([2e-9, -1e-9, 0.5e-9], (n, 1))
    chunk = plant.step(n, p=p)
    delay = plant.antialias.group_delay_at_dc()
    est = BatchLSEstimator(plant.sample_rate, plant.sensor_direction, delay=delay)
    out = est.step(chunk.z)
    h0 = simplified_harmonics(plant.shape, plant.sensor_direction @ plant.frame.T, 0)[:, 0].real
    err = out.p[20:] - p[0] - est.s_pinv @ (-h0)
    nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(out.p_covariance[20:]), err)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 3 * nees.size) / nees.size
    assert lo <= nees.mean() <= hi
    # The scale changes the statement only: with another memory the estimates are the same to
    # the bit and the covariance is not.
    other = BatchLSEstimator(plant.sample_rate, plant.sensor_direction, delay=delay,
                             config=BatchLSConfig(noise_memory=5.0)).step(chunk.z)
    assert out.p.tobytes() == other.p.tobytes()
    assert out.spin_frequency.tobytes() == other.spin_frequency.tobytes()
    assert not np.array_equal(out.p_covariance, other.p_covariance)


def test_chunking_does_not_change_the_estimates():
    sc = _scenario()
    plant = Plant(sc)
    z = plant.step(5500).z
    a = BatchLSEstimator(1000.0, plant.sensor_direction).step(z)
    b_est = BatchLSEstimator(1000.0, plant.sensor_direction)
    parts = [b_est.step(z[i:j]) for i, j in ((0, 1), (1, 1700), (1700, 3001), (3001, 5500))]
    for name in ("time", "p", "spin_frequency", "spin_frequency_std"):
        assert np.array_equal(np.concatenate([getattr(q, name) for q in parts]), getattr(a, name)), name
    assert a.time.size == 5


def test_sensors_on_the_spin_axis_give_no_phase_but_still_measure_p():
    # Octahedral layout with the spin along z: sensors 5 and 6 see no spin harmonics.
    sc = _scenario(sensors={"layout": "octahedral", "count": 6}, spin={"axis": [0.0, 0.0, 1.0]})
    plant, chunk, est, out = _run(sc, 10.0)
    assert np.all(out.extras["first_harmonic"][:, 4:] < 1e-10)
    assert np.all(np.isfinite(out.p))
    assert abs(out.spin_frequency[-1] - 10.0037) / 10.0037 < 2e-6


def test_a_sensor_with_missing_samples_is_left_out_of_that_batch():
    sc = _scenario()
    plant = Plant(sc)
    clean = plant.step(4000).z
    z = clean.copy()
    z[2100:2200, 3] = np.nan
    out = BatchLSEstimator(1000.0, plant.sensor_direction).step(z)
    assert np.all(np.isfinite(out.p)) and np.all(np.isfinite(out.spin_frequency))
    assert np.isnan(out.extras["z0"][2, 3]) and np.isfinite(out.extras["z0"][1, 3])
    # the covariance of that batch grows over the same batch with every sensor (11 sensors
    # instead of 12; the in-band scale it is stated with is learnt from the batches before)
    ref = BatchLSEstimator(1000.0, plant.sensor_direction).step(clean)
    assert np.array_equal(out.p_covariance[:2], ref.p_covariance[:2])
    assert np.trace(out.p_covariance[2]) > np.trace(ref.p_covariance[2])


def test_science_and_calibration_modes():
    # Opposing pairs: science ½(z0_a − z0_b) carries p·ŝ_a, calibration ½(z0_a + z0_b) does not.
    sc = _scenario(motion={"residual_asd": 0.0}, sensors={"noise_asd": 0.0})
    plant = Plant(sc)
    p = np.tile([3e-9, 0.0, 0.0], (4000, 1))
    # The first second holds the readout filter's response to the p step at t = 0; it
    # would move the acquisition and the fit of both runs apart at the 1e-14 m level.
    out = BatchLSEstimator(1000.0, plant.sensor_direction, delay=0.0).step(plant.step(4000, p=p).z[1000:])
    pairs = BatchLSEstimator(1000.0, plant.sensor_direction).pairs
    pa = plant.sensor_direction[pairs[:, 0]] @ p[0]
    shape_odd = out.extras["science"][-1] - pa
    shape_even = out.extras["calibration"][-1]
    # Without p the same quantities are the odd and even static shape parts: compare runs.
    out0 = BatchLSEstimator(1000.0, plant.sensor_direction, delay=0.0).step(Plant(sc).step(4000, p=0 * p).z[1000:])
    np.testing.assert_allclose(shape_odd, out0.extras["science"][-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(shape_even, out0.extras["calibration"][-1], rtol=0, atol=1e-14)


def test_bad_configuration_is_reported():
    with pytest.raises(ValueError, match="phase_reference: expected 'middle' or 'start', got 'end'"):
        BatchLSConfig(phase_reference="end")
    with pytest.raises(ValueError, match=r"block_duration: expected a number > 0 \[s\], got 0.0"):
        BatchLSConfig(block_duration=0.0)
    with pytest.raises(ValueError, match=r"noise_memory: expected a number > 0 \[s\], got -1.0"):
        BatchLSConfig(noise_memory=-1.0)
    est = BatchLSEstimator(1000.0, np.eye(3))
    with pytest.raises(ValueError, match=r"z: expected shape \(n, 3\), got shape \(10, 4\)"):
        est.step(np.zeros((10, 4)))
