"""The attitude stage (estimators.attitude_stage): the layout's tilt geometry against the plant's
own attitude gradients, the spin axis from a template, "auto" on data without a tilt, and
the tilt read and its systematic taken out on data with attitude jitter."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from estimators.attitude_stage import TiltGeometry, spin_axis
from estimators.base import Estimates
from estimators.factory import estimator_config, make_estimator
from estimators.kalman import KalmanConfig
from models.plant import Plant
from models.scenario_toml import load_scenario
from models.validation import InputError

PAPER = "scenarios/paper.toml"


def _scenario(jitter: float, duration: float, l_max: int = 1000):
    sc = load_scenario(PAPER).replace("attitude", jitter_asd=jitter, jitter_corner=1.0)
    return sc.replace("simulation", duration=duration).replace("testmass", l_max=l_max)


def _gradients(plant: Plant):
    coef = plant.readout.series.coefficients[:, :, :, 0]  # (Q, K, N+1): L0 and d/dα along housing axes
    return coef[0], coef[1:]


def test_a_rotation_moves_each_sensors_harmonics_by_its_longitude_change():
    """The plant's attitude gradients (central differences, 1 µrad) against the layout's
    geometry: a rotation e moves harmonic n of sensor k by i n L0 δφ^k(e) plus a part along
    the latitude change δθ^k(e) alone. About the spin axis it is i n L0 exactly; across
    δθ^k (where the latitude does not move) it is the longitude part exactly. The central
    difference's error is ~(l ε)²/6 ≈ 2e-7 relative at l = 1000, ε = 1e-6: 1e-6 asked."""
    plant = Plant(_scenario(30e-6, 1.0, l_max=300), seed=1)
    l0, grad = _gradients(plant)
    n = np.arange(l0.shape[1])[None, :]
    geo = TiltGeometry.of(plant.readout.sensor_direction, np.array([0.0, 0.0, 1.0]))
    about_spin = np.einsum("h,hkn->kn", geo.axes[:, 2], grad)
    assert np.linalg.norm(about_spin - 1j * n * l0) <= 1e-6 * np.linalg.norm(about_spin)
    lat = geo.lat[:, :2]
    across = np.column_stack([-lat[:, 1], lat[:, 0]]) / np.linalg.norm(lat, axis=1)[:, None]
    along = np.einsum("ha,hkn,ka->kn", geo.axes[:, :2], grad, across)
    expected = 1j * n * l0 * np.einsum("ka,ka->k", geo.lon[:, :2], across)[:, None]
    scale = np.linalg.norm(grad[:2], axis=(0, 2))
    assert np.all(np.linalg.norm(along - expected, axis=1) <= 1e-6 * scale)


def test_the_spin_axis_comes_from_the_first_harmonic():
    """S†a × S†b of the first harmonic's cos and sin parts is the spin axis: its error is
    the shape's share of the first harmonic seen through S† (l >= 2, m = 1, ~30/l nm
    against the 300 nm offset). Measured 0.025 rad for this axis tilted 20° in the
    icosahedral layout (4e-5 rad along the housing's z, where the layout's symmetry cancels
    it): a limit of the stage's geometry, 0.05 rad asked."""
    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    plant = Plant(_scenario(0.0, 1.0, l_max=300).replace("spin", axis=axis.tolist()), seed=1)
    l0, _ = _gradients(plant)
    s = plant.readout.sensor_direction
    # the estimator's template: z ⊃ a cos φ + b sin φ for the line L e^{-iφ} + c.c.
    a, b = 2 * l0[:, 1].real, 2 * l0[:, 1].imag
    found = spin_axis(a, b, np.linalg.pinv(s))
    assert np.arccos(min(1.0, abs(found @ axis))) < 0.05
    assert found @ axis > 0  # right-handed with the phase


def _run(plant: Plant, attitude: str, seconds: float, method: str = "kf"):
    chunk = plant.step(int(seconds * plant.scenario.sensors.sample_rate))
    est = make_estimator(method, plant.scenario.sensors.sample_rate, plant.readout.sensor_direction,
                         delay=plant.readout_delay, attitude=attitude)
    out = Estimates.concatenate([est.step(chunk.z), est.finish()], est.step(np.zeros((0, chunk.z.shape[1]))))
    return out, chunk, est


@pytest.mark.parametrize("method", ["kf", "ls"])
def test_auto_without_a_tilt_gives_the_estimates_of_off_bit_for_bit(method):
    """No jitter: the stage gathers its statistics, never stands above the noise, and
    changes nothing; its tilt rows are NaN."""
    off, _, _ = _run(Plant(_scenario(0.0, 30.0), seed=3), "off", 30.0, method)
    auto, _, _ = _run(Plant(_scenario(0.0, 30.0), seed=3), "auto", 30.0, method)
    for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std"):
        assert np.array_equal(getattr(off, name), getattr(auto, name)), name
    assert np.all(np.isnan(auto.extras["attitude"]))
    assert "attitude" not in off.extras


@pytest.fixture(scope="module")
def jitter_run():
    plant = Plant(_scenario(30e-6, 90.0), seed=2)
    return plant, _run(plant, "auto", 90.0), _run(Plant(_scenario(30e-6, 90.0), seed=2), "off", 90.0)


def _filtered(series: np.ndarray, taps: np.ndarray, index: np.ndarray) -> np.ndarray:
    return np.stack([np.convolve(series[:, a], taps, mode="same") for a in range(series.shape[1])], 1)[index]


def test_the_tilt_is_read_to_scale_and_the_systematic_leaves_the_mc(jitter_run):
    """30 µrad/√Hz jitter (1 Hz corner), 90 s: once the latitude template stands (10 s of
    blocks), the tilt follows the plant's attitude (through the same output filter) with
    the scale of the truth within 5% per axis (measured 1.5% and 3% at 300 s) and an error
    far below the jitter; the MC error's variance across 0.01–1 Hz falls by more than half
    on both tilted axes against "off" (measured: ASD 3.4× → 1.4× the floor on x)."""
    plant, (est, chunk, kf), (off, _, kf_off) = jitter_run
    fs = plant.scenario.sensors.sample_rate
    taps = kf.output_filter
    index = np.rint((est.time + plant.readout_delay) * fs).astype(int)
    h = (taps.size - 1) // 2
    late = (est.time > 30.0) & (index >= h) & (index < chunk.z.shape[0] - h)
    tilt = est.extras["attitude"][late]
    assert np.all(np.isfinite(tilt))
    truth = _filtered(chunk.attitude, taps, index[late])
    for a in range(2):
        scale = tilt[:, a] @ truth[:, a] / (truth[:, a] @ truth[:, a])
        assert abs(scale - 1.0) < 0.05, (a, scale)
        assert np.std(tilt[:, a] - truth[:, a]) < 0.2 * np.std(truth[:, a])
    cov = est.extras["attitude_covariance"][late]
    assert np.all(np.isnan(cov[:, 2, 2])) and np.all(cov[:, 0, 0] > 0)
    err_on = est.p[late] - _filtered(chunk.p, taps, index[late])
    index_off = np.rint((off.time + plant.readout_delay) * fs).astype(int)
    late_off = (off.time > 30.0) & (index_off >= h) & (index_off < chunk.z.shape[0] - h)
    err_off = off.p[late_off] - _filtered(chunk.p, kf_off.output_filter, index_off[late_off])
    power_on, power_off = _band_power(err_on), _band_power(err_off)
    assert np.all(power_on[:2] < 0.5 * power_off[:2]), (power_on, power_off)


def _band_power(err: np.ndarray) -> np.ndarray:
    """Mean PSD (3,) [m²/Hz] of 10 Hz rows across 0.05–1 Hz (Welch, 20 s segments)."""
    f, psd = scipy.signal.welch(err - err.mean(axis=0), fs=10.0, nperseg=200, axis=0)
    return psd[(f >= 0.05) & (f <= 1.0)].mean(axis=0)


def test_the_batch_estimator_reads_the_tilt_batch_by_batch():
    """The batch estimator's stage (BatchAttitude), 90 s at 30 µrad/√Hz: after 30 s each
    batch's tilt follows the truth's batch mean with its scale within 15% per axis (the
    batch stage's scale converges slowly: measured 1.02 / 1.10 here, 0.96 / 1.01 at 300 s;
    the Kalman stage's is within 2–3%), and the MC error's power in 0.05–0.5 Hz falls below
    half of "off" on both tilted axes (measured ASD 3.4 → 1.6 × the floor on x at 300 s)."""
    plant = Plant(_scenario(30e-6, 90.0), seed=2)
    est, chunk, ls = _run(plant, "auto", 90.0, "ls")
    off, _, _ = _run(Plant(_scenario(30e-6, 90.0), seed=2), "off", 90.0, "ls")
    m = ls.batch_samples
    start = np.rint((est.time + plant.readout_delay) * 1000.0).astype(int) - m // 2
    late = (est.time > 30.0) & (start >= 0) & (start + m <= chunk.z.shape[0])
    mean = lambda x: np.array([x[i: i + m].mean(axis=0) for i in start[late]])  # noqa: E731
    tilt, truth = est.extras["attitude"][late], mean(chunk.attitude)
    for a in range(2):
        assert abs(tilt[:, a] @ truth[:, a] / (truth[:, a] @ truth[:, a]) - 1.0) < 0.15, a
    p_true = mean(chunk.p)
    on_power = scipy.signal.welch(est.p[late] - p_true, fs=1.0, nperseg=30, axis=0)[1][3:].mean(axis=0)
    off_power = scipy.signal.welch(off.p[late] - p_true, fs=1.0, nperseg=30, axis=0)[1][3:].mean(axis=0)
    assert np.all(on_power[:2] < 0.5 * off_power[:2]), (on_power, off_power)


def test_bad_attitude_modes_are_refused_by_name():
    with pytest.raises(InputError, match="attitude"):
        estimator_config("ls", attitude="sometimes")
    with pytest.raises(InputError, match="attitude"):
        KalmanConfig(attitude="sometimes")


def test_the_spin_bound_counts_the_rotation_about_the_spin_axis_as_phase_noise():
    """PhaseNoiseBound: with no rotation it is the harmonics' bound taken on 1 s block
    means (B blocks for N samples: within 2/B², measured 1.3e-3 at 20 s, 5e-5 at 100 s);
    with a white rotation of known variance per block it is ordinary least squares with
    that variance added (the slope's 12σ²/(T_b² B(B²−1))), to the scatter of the sample
    autocovariance at lags >= 1 (~1/√400 per lag for 400 blocks): measured 1.1%, 10% asked."""
    from estimators.crlb import HarmonicInformation, PhaseNoiseBound

    fs, info = 100.0, 1e6
    white = HarmonicInformation(np.zeros((1, 1)), np.zeros((1, 1)), info, fs)
    quiet = PhaseNoiseBound(white, np.zeros(int(400 * fs)))
    for t in (20.0, 100.0):
        assert quiet.bound(t) == pytest.approx(white.bound(t), rel=2.0 / (t * t))
    rng = np.random.default_rng(5)
    per_block = rng.standard_normal(400)
    per_block = (per_block - per_block.mean()) / per_block.std() * 1e-3  # variance exactly 1e-6 rad²
    noisy = PhaseNoiseBound(white, np.repeat(per_block, int(fs)))
    b = 20
    sigma2 = 1e-6 + 1.0 / (info * fs)
    expected = np.sqrt(12.0 * sigma2 / (b * (b * b - 1.0))) / (2.0 * np.pi)
    # the sample autocovariance at lags >= 1 of a finite white record is not 0: its scatter
    # ~1/sqrt(400) per lag moves the bound by a few percent
    assert noisy.bound(float(b)) == pytest.approx(expected, rel=0.1)


def test_compare_scores_the_spin_against_the_bound_with_the_rotation_and_writes_the_tilt(tmp_path):
    """A 40 s file with 30 µrad/√Hz jitter through `mgrs compare`'s library call: the bound
    counts the rotation about the spin axis (truth/attitude along the file's spin_axis), so
    the Kalman spin at 20 s is within 2× of it (measured 0.88 at 300 s, seed 1; without the
    rotation counted, 6.1×), and the estimate file carries the tilt rows."""
    import h5py

    from mgrs_fmu.runs.compare import compare_file
    from mgrs_fmu.runs.simulate import simulate_to_file

    data = tmp_path / "jitter.h5"
    simulate_to_file(_scenario(30e-6, 40.0), data, seed=1)
    result = compare_file(data, methods=["kf"], output_dir=tmp_path / "out", plots=False, polhode="off")["kf"]
    assert result["crlb_ratio_20s"] < 2.0, result["crlb_ratio_20s"]
    with h5py.File(result["estimate_file"]) as f:
        assert f["attitude"].shape == (f["p"].shape[0], 3)
        assert f["attitude_covariance"].shape == (f["p"].shape[0], 3, 3)


@pytest.mark.parametrize("jitter", [30e-6, 300e-6])
def test_attitude_jitter_does_not_switch_the_polhode_stage_on(jitter):
    """Jitter spreads every harmonic over its band, and the polhode search's statistic S(f)
    finds the continuum's tail far above noise (false-alarm probabilities down to 1e-137 on
    these seeds); its sidebands are no lines: fitted on each half of the 4 s their
    amplitudes agree to a coherence of 0.16–0.72 (a polhode's 0.997), under the 0.8 asked.
    Five seeds at each level here, the shape cut to l_max = 300 (without the coherence
    check 5 of these 10 are taken for a polhode; ten seeds at l_max = 1000, by hand: none
    detected)."""
    from estimators._polhode_search import search_polhode

    for seed in range(101, 106):
        plant = Plant(_scenario(jitter, 4.0, l_max=300), seed=seed)
        found = search_polhode(plant.step(4000).z, 1000.0, refine=None)
        assert not found.detected, (seed, found.false_alarm_probability)


def test_the_estimator_fmu_outputs_the_tilt_the_library_gives(tmp_path):
    """The estimator FMU built with attitude "on" (block mode, 0.1 s blocks as in the loop),
    fed 40 s of the plant's samples at 30 µrad/√Hz jitter through fmpy: its attitude.x/y/z
    and attitude_std.x/y/z are the last row of the library estimator run over the same
    blocks, to the bit (one machine, one build), with attitude_valid 1; an FMU built "off"
    reports zeros and attitude_valid 0 (FMU outputs are finite)."""
    from _fmus import open_fmu

    from mgrs_fmu.fmi.export.builder import build_estimator_fmu
    from models.scenario_toml import scenario_to_toml

    sc = _scenario(30e-6, 40.0)
    (tmp_path / "sc.toml").write_text(scenario_to_toml(sc))
    plant = Plant(sc, seed=1)
    z = plant.step(40000).z
    block = 100
    est = make_estimator("kf", 1000.0, plant.readout.sensor_direction, delay=plant.readout_delay,
                         block_duration=0.1, output_rate=10.0, attenuation=100.0, attitude="on")
    rows = Estimates.concatenate([est.step(z[i: i + block]) for i in range(0, z.shape[0], block)],
                                 est.step(np.zeros((0, 12))))
    for mode in ("on", "off"):
        path = build_estimator_fmu(tmp_path / mode, tmp_path / "sc.toml", method="kf", block_duration=0.1,
                                   block_samples=block, attitude=mode)
        md, fmu, vr = open_fmu(path, "estimator")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        inputs = [vr[f"z_block[{j + 1},{k + 1}]"] for j in range(block) for k in range(12)]
        for b in range(z.shape[0] // block):
            fmu.setReal(inputs, list(z[b * block: (b + 1) * block].ravel()))
            fmu.doStep(currentCommunicationPoint=b * 0.1, communicationStepSize=0.1)
        names = [f"attitude.{a}" for a in "xyz"] + [f"attitude_std.{a}" for a in "xyz"]
        got = np.array(fmu.getReal([vr[n] for n in names]))
        valid = fmu.getInteger([vr["attitude_valid"]])[0]
        fmu.terminate()
        fmu.freeInstance()
        if mode == "off":
            assert valid == 0 and np.all(got == 0.0)
            continue
        want = np.concatenate([rows.extras["attitude"][-1], rows.extras["attitude_std"][-1]])
        assert valid == 1 and np.array_equal(got, want) and np.all(got[3:5] > 0)
        # the file's covariance: the std's squares across the spin axis, NaN along it (z)
        cov = rows.extras["attitude_covariance"][-1]
        assert np.allclose(np.diagonal(cov)[:2], want[3:5] ** 2, rtol=1e-12) and np.isnan(cov[2, 2])


def test_with_blocks_shorter_than_the_smoothing_the_stream_stays_aligned():
    """The drag-free loop's 0.1 s blocks are shorter than the stage's smoothing (its half
    length ~0.2 s): the samples that precede the record come out over several blocks and
    are all dropped, so the MC path stays sample-aligned. 60 s at 30 µrad/√Hz: the MC
    error's power in 0.05–1 Hz falls below half of "off" on both tilted axes (a stream off
    by the smoothing's half length leaves ~20× the floor on every axis)."""
    runs = {}
    for mode in ("auto", "off"):
        plant = Plant(_scenario(30e-6, 60.0), seed=4)
        chunk = plant.step(60000)
        est = make_estimator("kf", 1000.0, plant.readout.sensor_direction, delay=plant.readout_delay,
                             block_duration=0.1, attenuation=60.0, attitude=mode)
        out = Estimates.concatenate([est.step(chunk.z[i: i + 100]) for i in range(0, 60000, 100)],
                                    est.step(np.zeros((0, 12))))
        taps = est.output_filter
        h = (taps.size - 1) // 2
        index = np.rint((out.time + plant.readout_delay) * 1000.0).astype(int)
        late = (out.time > 25.0) & (index >= h) & (index < 60000 - h)
        runs[mode] = _band_power(out.p[late] - _filtered(chunk.p, taps, index[late]))
    assert np.all(runs["auto"][:2] < 0.5 * runs["off"][:2]), runs


@pytest.mark.slow
def test_the_drag_free_loop_at_ten_times_the_attitude_bound_with_the_stage():
    """scenarios/dragfree_attitude.toml (300 µrad/√Hz jitter, loop.attitude = "auto"), 300 s
    with 150 s left out (the stage learns the zonal response over its first ~100 s): the stage takes the systematic out of the loop's p̂ − p on the two
    tilted axes to below half of the same loop without it (measured over 2000 s: 7.8 / 9.1
    pm RMS against 56 / 71), the design counts the stage's latency, and a bad mode is
    refused by its key."""
    from dataclasses import replace
    from pathlib import Path

    from mgrs_fmu.runs.loop import loop_design, run_dragfree
    from mgrs_fmu.runs.loop_config import load_dragfree

    cfg = replace(load_dragfree(Path(__file__).resolve().parents[1] / "scenarios" / "dragfree_attitude.toml"),
                  duration=300.0, settle=150.0)
    assert cfg.attitude == "auto"
    off = replace(cfg, attitude="off")
    from estimators.attitude_stage import smoothing_taps

    taps = smoothing_taps(1000.0, cfg.scenario.spin.frequency + 1.0)  # the Kalman band edge, 1 Hz
    assert loop_design(cfg)[0] == pytest.approx(loop_design(off)[0] + 0.5 * (taps.size - 1) / 1000.0, abs=1e-12)
    on_error = np.array(run_dragfree(cfg)["measurement_error_rms_m"])
    off_error = np.array(run_dragfree(off)["measurement_error_rms_m"])
    assert np.all(on_error[:2] < 0.5 * off_error[:2]), (on_error, off_error)
    with pytest.raises(ValueError, match="loop.attitude"):
        replace(cfg, attitude="sometimes")


@pytest.mark.parametrize("method", ["kf", "ls"])
def test_phasor_structure_that_is_no_tilt_does_not_switch_the_stage_on(method):
    """scenarios/sweep_sensors.toml cut to l_max = 200, six sensors, no jitter, 80 s: the
    phasors' leading pair stands above the noise (a template still settling), but its
    longitude condition misfits by 12–100 times the longitude part (a tilt's: 0.1–2), so
    "auto" stays "off", bit for bit."""
    sc = load_scenario("scenarios/sweep_sensors.toml").replace("testmass", l_max=200).replace("sensors", count=6)
    runs = {}
    for mode in ("off", "auto"):
        plant = Plant(sc, seed=sc.simulation.seed)
        runs[mode], _, _ = _run(plant, mode, 80.0, method)
    for name in ("p", "p_covariance", "spin_frequency"):
        assert np.array_equal(getattr(runs["off"], name), getattr(runs["auto"], name)), name
    assert np.all(np.isnan(runs["auto"].extras["attitude"]))
