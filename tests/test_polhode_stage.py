"""The undamped-polhode stage of both estimators (estimators.polhode, Eq. 13–14).

Data: the full sensor model (Eq. 11–12) of a symmetric test mass meeting the paper's design
rule (k1 = 0.127, f_s = 10.9 Hz, so f_p ≈ 1.384 Hz), 12 sensors, 3 pm/√Hz, with
l_max = 300 to keep the plant's set-up short; shape and noise seeds other than those the
stage was developed on.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from estimators._polhode_search import search_polhode
from estimators.base import Estimates, Estimator
from estimators.factory import make_estimator
from estimators.metrics import filtered_truth
from estimators.polhode import InnovationScale, PolhodeConfig, PolhodeEstimator
from mgrs_fmu.runs.estimate import estimate_file
from mgrs_fmu.runs.simulate import simulate_to_file
from models.plant import Plant
from models.scenario_toml import load_scenario
from models.validation import InputError

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
DURATION = 40.0


def _scenario(theta: float, duration: float = DURATION):
    sc = load_scenario(SCENARIO).replace("sensors", model="full").replace("testmass", l_max=300, shape_seed=11,
                                                                          k1=0.127, k3=0.0)
    return sc.replace("spin", frequency=10.9, polhode_angle=theta).replace("simulation", duration=duration,
                                                                           seed=23)


def _run(theta: float):
    plant = Plant(_scenario(theta))
    chunk = plant.step(round(DURATION * plant.sample_rate))
    delay = plant.antialias.group_delay_at_dc()
    return plant, chunk, delay


@pytest.fixture(scope="module")
def polhode():
    return _run(1e-3)


@pytest.fixture(scope="module")
def damped():
    return _run(0.0)


@pytest.fixture(scope="module")
def kf_on(polhode):
    """The KF with the stage over the polhode record (estimator, rows), shared by the tests
    that only read it."""
    return _estimate(polhode, "kf", "auto")


@pytest.fixture(scope="module")
def kf_ref(damped):
    """The KF alone over the damped record (same seeds)."""
    return _estimate(damped, "kf", "off")


def _estimate(data, method: str, mode: str, chunks=None):
    plant, chunk, delay = data
    est = make_estimator(method, plant.sample_rate, plant.sensor_direction, delay=delay, polhode=mode)
    if chunks is None:
        parts = [est.step(chunk.z)]
    else:
        edges = np.cumsum([0, *chunks])
        parts = [est.step(chunk.z[a:b]) for a, b in itertools.pairwise(edges)] + [est.step(chunk.z[edges[-1]:])]
    parts.append(est.finish())
    rows = [p for p in parts if len(p)]
    return est, Estimates.concatenate(rows, parts[-1])


def _mc_rms(data, est, out, settle: float = 10.0) -> np.ndarray:
    """RMS per axis of p̂ − p (p through the estimator's output filter) after ``settle`` [m]."""
    plant, chunk, _ = data
    ref = filtered_truth(lambda a, b: chunk.p[a:b], chunk.p.shape[0], plant.sample_rate, est.output_filter,
                         out.time)
    use = np.all(np.isfinite(ref), axis=1) & (out.time > settle)
    err = out.p[use] - ref[use]
    return np.sqrt(np.mean((err - err.mean(axis=0)) ** 2, axis=0))


@pytest.mark.parametrize("method", ["ls", "kf"])
def test_without_a_polhode_auto_gives_the_estimates_of_off_bit_for_bit(damped, method):
    est_auto, auto = _estimate(damped, method, "auto")
    _, off = _estimate(damped, method, "off")
    assert est_auto.detected is False
    assert auto.attributes["polhode_detected"] is False
    assert len(auto) == len(off) > 0
    for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std"):
        np.testing.assert_array_equal(getattr(auto, name), getattr(off, name))
    assert set(auto.extras) == set(off.extras)  # no polhode columns without a polhode
    for name in off.extras:
        np.testing.assert_array_equal(auto.extras[name], off.extras[name])


def test_the_search_finds_no_polhode_in_a_damped_record_with_aliased_harmonics(damped):
    # The harmonics between Nyquist and fs alias into the band (anti-alias filter of order 8
    # at 300 Hz); unmodelled they looked like a polhode at f_s − (fs mod f_s) = 2.797 Hz.
    plant, chunk, _ = damped
    found = search_polhode(chunk.z[:4000], plant.sample_rate, refine=False)
    assert not found.detected
    assert found.false_alarm_probability > 1e-3  # noise alone: a p-value, not a near miss


def test_the_stage_finds_the_polhode_and_states_its_frequency(polhode, kf_on):
    plant, _chunk, _ = polhode
    est, out = kf_on
    assert est.detected is True
    assert out.attributes["polhode_detected"] is True
    f_true = plant.polhode_rate / (2.0 * math.pi)
    f_hat, f_std = out.extras["polhode_frequency"][-1], out.extras["polhode_frequency_std"][-1]
    # The stated error is a 1σ: the truth within 5σ, and the error small (a few µHz after 40 s).
    assert 0 < f_std < 1e-4
    assert abs(f_hat - f_true) < 5.0 * f_std
    assert np.all(np.abs(out.extras["polhode_phase"]) <= math.pi)


def test_the_phase_tracker_is_the_fit_of_its_measurements_with_the_prior_at_the_acquisition_centre(kf_on):
    # The tracker's Kalman filter has no process noise, so its state is the weighted
    # least-squares fit of its phase measurements (each block's (ε_s, ε_p) with its 2 × 2
    # covariance) with the acquisition's prior on [ε, δω, ω̇] of either phase, which holds
    # at the acquisition's centre t = 0, where the phases are zero. Held at the first
    # block's time instead (t = −1.5 s), the prior forced that block's phase to within
    # 1 mrad of zero, where an f_p error of the acquisition of a few mHz puts it 0.03 rad
    # away, and biased f̂_p over the whole run (by 1.9–2.4σ at 1100 s in three of four
    # runs of scenarios/polhode_sweep.py at θ_p = 1e-4). The fit is solved here from the
    # information form; the two agree to round-off: 1e-9 of the fit's σ of f_p (measured
    # here 1e-14 of it; holding the prior at the first block instead moves the fit's f̂_p
    # by 0.26σ and its σ by 0.6%).
    est, _ = kf_on
    can = est.canceller
    rows = np.array(can.phase_measurements)  # (t, ε_s, ε_p, R_ss, R_sp, R_pp)
    assert rows.shape[0] == len(can.history) > 30

    def transition(t):
        f = np.zeros((6, 6))
        f[:3, :3] = f[3:, 3:] = [[1.0, t, 0.5 * t * t], [0.0, 1.0, t], [0.0, 0.0, 1.0]]
        return f

    h = np.zeros((2, 6))
    h[0, 0] = h[1, 3] = 1.0
    info = np.linalg.inv(can.prior_covariance)  # the prior x = 0 at t = 0
    vector = np.zeros(6)
    for t, e_s, e_p, r_ss, r_sp, r_pp in rows:
        a = h @ transition(t)
        r_inv = np.linalg.inv([[r_ss, r_sp], [r_sp, r_pp]])
        info += a.T @ r_inv @ a
        vector += a.T @ r_inv @ np.array([e_s, e_p])
    x_end = transition(rows[-1, 0]) @ np.linalg.solve(info, vector)
    cov_end = transition(rows[-1, 0]) @ np.linalg.inv(info) @ transition(rows[-1, 0]).T
    sigma = math.sqrt(cov_end[4, 4])  # of δω_p [rad/s]
    f_p = can.reference.polhode_frequency + x_end[4] / (2.0 * math.pi)
    assert abs(f_p - can.history[-1][1]) < 1e-9 * sigma / (2.0 * math.pi)
    assert abs(math.sqrt(can.track.P[4, 4]) / sigma - 1.0) < 1e-9


@pytest.mark.parametrize("power", [0.0, 0.5, 2.0, 10.0, 100.0])
def test_the_stated_template_error_is_the_shrinkage_risk(power):
    # The template subtracts k·ĉ, k = max(0, 1 − v/|ĉ|²), and states its error from
    # shrinkage_risk(|ĉ|²/v)·v. For ĉ complex normal about a line c of |c|² = power·v,
    # the risk's mean must be the Monte Carlo mean square error of k·ĉ (2e5 seeded draws;
    # bound: 4 standard errors of the difference). keep × v, the statement it replaced, is
    # 1.5-2.2x too low for such weak lines: checked too, so the test fails on it.
    from estimators.polhode import shrinkage_risk

    rng = np.random.default_rng(17)
    n, v = 200_000, 1.0
    c = math.sqrt(power * v)
    c_hat = c + math.sqrt(v / 2) * (rng.standard_normal(n) + 1j * rng.standard_normal(n))
    keep = np.clip(1.0 - v / np.abs(c_hat) ** 2, 0.0, 1.0)
    error = np.abs(keep * c_hat - c) ** 2
    risk = shrinkage_risk(np.abs(c_hat) ** 2 / v) * v
    diff = risk - error
    assert abs(diff.mean()) < 4 * diff.std() / math.sqrt(n)
    if power <= 10.0:
        assert error.mean() > 1.2 * keep.mean() * v


@pytest.mark.parametrize("groups", [3, 10, 25, "memory"])
def test_the_template_error_is_stated_with_the_predictive_variance_of_a_learnt_variance(groups):
    # The stage learns each line's variance v as a mean of complex-normal group moments |q|²
    # (running mean over the first 25 groups, then an exponential memory of 25) and states
    # the template error with it: a normal error e of variance v over v̂ has E[e²/v̂] =
    # ν/(ν − 2), ν = 2/Σw² (1.5 at 3 groups). Times predictive_factor(Σw²), the mean of
    # e²/(factor·v̂) must be 1: 4e5 seeded draws, bound 4 standard errors of the mean;
    # without the factor the mean is checked to exceed 1 by more than that bound (it did
    # without the factor: NEES of p 3.10 / 3.12 at θ_p = 1e-4 / 1e-3, README).
    from estimators.polhode import predictive_factor

    rng = np.random.default_rng(29)
    n, v = 400_000, 2.0
    count = 200 if groups == "memory" else groups
    weights = np.array([1.0 / min(g, 25) for g in range(1, count + 1)])  # the gain of each group
    w = weights * np.append(np.cumprod((1.0 - weights)[::-1])[::-1][1:], 1.0)  # its final weight
    assert abs(w.sum() - 1.0) < 1e-12
    moments = v * 0.5 * (rng.standard_normal((n, count)) ** 2 + rng.standard_normal((n, count)) ** 2)
    v_hat = moments @ w
    e = math.sqrt(v) * rng.standard_normal(n)
    ratio = e * e / (predictive_factor(float(w @ w)) * v_hat)
    bound = 4.0 * ratio.std() / math.sqrt(n)
    assert abs(ratio.mean() - 1.0) < bound
    if groups != "memory":
        assert np.mean(e * e / v_hat) - 1.0 > bound


def test_the_innovation_scale_is_the_long_run_variance():
    """InnovationScale on seeded sequences of 10 000 (batches of 100, 100 batches: the
    estimate's relative σ is about √(2/100) = 0.14, 0.04 with the bias below, so each
    check is at 3σ or more, 0.42): white noise of variance 4 gives 4; an AR(1) of unit marginal variance and ρ = 0.8 gives its long-run
    variance (1 + ρ)/(1 − ρ) = 9 (less the batch-means bias 2ρ/((1 − ρ)² b) = 0.4); a
    constant bias of 0.5 on unit white noise gives 1 + 0.5²·b = 26; unit white noise
    gives no less than 1; no innovation gives 1."""
    rng = np.random.default_rng(7)
    n = 10_000

    def scale(u):
        s = InnovationScale()
        for v in u:
            s.add(float(v))
        return s.factor()

    assert InnovationScale().factor() == 1.0
    assert abs(scale(2.0 * rng.standard_normal(n)) / 4.0 - 1.0) < 0.42
    rho = 0.8
    e = rng.standard_normal(n) * math.sqrt(1.0 - rho * rho)
    ar = np.empty(n)
    ar[0] = rng.standard_normal()
    for i in range(1, n):
        ar[i] = rho * ar[i - 1] + e[i]
    assert abs(scale(ar) / (9.0 - 0.4) - 1.0) < 0.42
    assert abs(scale(0.5 + rng.standard_normal(n)) / 26.0 - 1.0) < 0.42
    assert scale(rng.standard_normal(n)) >= 1.0


def test_the_stage_takes_the_polhode_leak_out_of_the_batch_estimator(polhode, damped):
    """The LS estimate's MC error with a polhode, without and with the stage, over the
    damped record's (same seeds, same noise), RMS per axis over 10–40 s.

    Measured here: without the stage [2.0, 3.1, 31], with it [2.2, 3.0, 2.0]. The leak
    (z) is cut 15x; what is left is the stage's own error in its first 40 s, from the n = 0
    lines j f_p learnt through the MC motion at 1.4 Hz (the README's limits).
    """
    est_off, off = _estimate(polhode, "ls", "off")
    est_on, on = _estimate(polhode, "ls", "auto")
    est_ref, ref = _estimate(damped, "ls", "off")
    leak_off = _mc_rms(polhode, est_off, off) / _mc_rms(damped, est_ref, ref)
    leak_on = _mc_rms(polhode, est_on, on) / _mc_rms(damped, est_ref, ref)
    worst = int(np.argmax(leak_off))
    assert leak_off[worst] > 10.0  # the leak is there without the stage
    assert leak_on[worst] < 0.2 * leak_off[worst]  # the stage takes most of it out
    assert np.max(leak_on) < 0.3 * np.max(leak_off)


def test_with_the_stage_the_kalman_spin_frequency_is_that_of_the_damped_record(polhode, kf_on, kf_ref):
    """The KF's spin frequency on the polhode record with the stage against the same
    estimator on the damped record (same seeds): within 2 stated σ at 20 s and at the end
    (measured: 3.0e-8 vs 3.3e-8 Hz at 20 s, −6.2e-8 vs −6.6e-8 Hz at 40 s)."""
    _, on = kf_on
    _, ref = kf_ref
    f0 = polhode[1].spin_frequency[0]
    for i in (int(np.searchsorted(on.time, 20.0)), len(on) - 1):
        assert on.time[i] == ref.time[i]
        assert abs(on.spin_frequency[i] - ref.spin_frequency[i]) < 2.0 * on.spin_frequency_std[i]
        assert abs(on.spin_frequency[i] - f0) < 1e-8 * f0


def test_the_stage_gives_the_same_rows_whatever_the_chunking(polhode, kf_on):
    _, one = kf_on
    _, many = _estimate(polhode, "kf", "auto", chunks=[777, 3001, 5000, 999])
    for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std"):
        np.testing.assert_array_equal(getattr(one, name), getattr(many, name))
    np.testing.assert_array_equal(one.extras["polhode_frequency"], many.extras["polhode_frequency"])


def test_the_stated_mc_covariance_carries_the_templates_learning_error(kf_on, kf_ref):
    """The stage's own error in p̂ (the KF with the stage on the polhode record minus the KF
    alone on the damped record: same seeds, same noise) against what the stage adds to the
    stated covariance, over 20–40 s.

    The error is a few coherent lines (the (0, j) lines at j f_p learnt through the MC
    motion there): about 3 axes × 2 lines, six complex Gaussian draws, so the ratio of its
    power to the stated is χ²₁₂/12, in [0.37, 1.94] at 95%; over the first 40 s the stated
    is optimistic by up to 2× (the transient after the acquisition, README), hence [0.25, 4].
    Measured: 1.30 (without the added term the ratio is that over zero).
    """
    est, on = kf_on
    _, ref = kf_ref
    added = est.canceller.template_covariance()
    assert added.shape == (len(est.canceller.history), 3, 3)
    assert np.all(np.isfinite(added))
    np.testing.assert_array_equal(added, np.swapaxes(added, 1, 2))
    assert np.all(np.linalg.eigvalsh(added) >= -1e-12 * np.trace(added, axis1=1, axis2=2)[:, None])
    assert on.time.tolist() == ref.time.tolist()
    rows = (on.time > 20.0) & np.all(np.isfinite(on.p), axis=1)
    stated_added = np.trace(on.p_covariance[rows] - ref.p_covariance[rows], axis1=1, axis2=2)
    assert np.all(stated_added > 0)
    diff = on.p[rows] - ref.p[rows]
    ratio = np.sum(np.var(diff, axis=0)) / np.mean(stated_added)
    assert 0.25 < ratio < 4.0, ratio


def test_the_stage_is_an_estimator(polhode):
    plant, _, _ = polhode
    est = make_estimator("ls", plant.sample_rate, plant.sensor_direction, polhode="auto")
    assert isinstance(est, PolhodeEstimator)
    assert isinstance(est, Estimator)
    assert est.samples_needed == round(PolhodeConfig().acquisition_duration * plant.sample_rate)
    assert not isinstance(make_estimator("ls", plant.sample_rate, plant.sensor_direction), PolhodeEstimator)


@pytest.mark.parametrize(("kwargs", "field"), [({"mode": "sometimes"}, "mode"), ({"memory": -1.0}, "memory"),
                                               ({"acquisition_duration": 0.5}, "acquisition_duration"),
                                               ({"max_sidebands": 0}, "max_sidebands")])
def test_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(InputError, match=field):
        PolhodeConfig(**kwargs)


def test_make_estimator_refuses_an_unknown_polhode_mode(damped):
    plant, _, _ = damped
    with pytest.raises(InputError, match="polhode: expected 'auto', 'on' or 'off', got 'sometimes'"):
        make_estimator("kf", plant.sample_rate, plant.sensor_direction, polhode="sometimes")


def test_the_estimate_file_carries_the_polhode_frequency(tmp_path):
    data = tmp_path / "polhode.h5"
    simulate_to_file(_scenario(1e-3, duration=12.0), data)
    out = tmp_path / "est.h5"
    estimate_file(data, out, method="ls")
    with h5py.File(out, "r") as f:
        assert bool(f.attrs["polhode_detected"])
        f_p = f["polhode_frequency"][...]
        f_std = f["polhode_frequency_std"][...]
    with h5py.File(data, "r") as f:
        f_true = f["truth"]["polhode_frequency"][-1]
    assert f_p.shape == f_std.shape and f_p.size > 0
    # After 12 s the tracked frequency is within a tenth of the acquisition's resolution
    # 1/(4 s) (measured: 1.7e-4 Hz). Its stated σ is optimistic over the first ~20 s
    # (8σ here; 1.3σ at 40 s, test above), as the README says.
    assert abs(f_p[-1] - f_true) < 0.1 / PolhodeConfig().acquisition_duration
    assert np.all(f_std > 0)
