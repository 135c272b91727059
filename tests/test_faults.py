"""Faults the estimators survive: a sensor without data for a while,
and a sensor that dies. Both estimators go on with the others, with no step in p̂ (the lost
sensor's static offset is taken off the rest), no loss of the spin phase, and a stated
covariance of p̂ that grows by what the remaining layout gives (S† of the others)."""

from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from estimators.base import Estimates
from estimators.batch_ls import BatchLSEstimator
from estimators.factory import make_estimator
from estimators.kalman import KalmanEstimator
from models.plant import Plant
from models.scenario_toml import load_scenario
from models.sensors import pseudo_inverse

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data():
    sc = (load_scenario(ROOT / "scenarios" / "paper.toml").replace("testmass", l_max=200)
          .replace("spin", frequency=9.9173).replace("simulation", seed=7))
    plant = Plant(sc)
    chunk = plant.step(int(50 * plant.sample_rate))
    return plant, chunk


def _run(kind, plant, z):
    fs = plant.sample_rate
    est = make_estimator(kind, fs, plant.sensor_direction, delay=plant.antialias.group_delay_at_dc())
    out = Estimates.concatenate([est.step(z[i:i + 4000]) for i in range(0, z.shape[0], 4000)], est.finish())
    return out.time, out.p, out.spin_frequency, out.spin_frequency_std


@pytest.mark.parametrize("kind", ["ls", "kf"])
@pytest.mark.parametrize("fault", ["gap_10s", "dead"])
def test_a_lost_sensor_neither_steps_p_nor_loses_the_spin(data, kind, fault):
    plant, chunk = data
    fs = plant.sample_rate
    z = chunk.z.copy()
    if fault == "gap_10s":
        z[int(20 * fs):int(30 * fs), 5] = np.nan
    else:
        z[int(25 * fs):, 7] = np.nan
    t, p, f, f_std = _run(kind, plant, z)
    t0, p0, f0, _ = _run(kind, plant, chunk.z)
    late = t > 10.0
    assert not np.isnan(p[late]).any() and not np.isnan(f[late]).any()
    # Without the offset correction the change of sensor set stepped p̂ by ~760 pm here;
    # what remains is the noise of one sensor fewer (the floor is 1.5 pm/√Hz per axis).
    assert np.max(np.abs(p[late] - p0[late])) < 15e-12
    # the spin frequency goes on as without the fault, within its stated uncertainty
    # (the batch estimator lost its fit frequency by 0.045 Hz before it carried the phase)
    assert np.all(np.abs(f[late] - f0[late]) < 3 * f_std[late] + 1e-12)
    assert np.all(np.abs(f[late] - 9.9173) < 1e-4)


def _rows(kind, plant, z):
    """time, p_covariance and z0 of every output row over ``z`` (4 s chunks)."""
    est = make_estimator(kind, plant.sample_rate, plant.sensor_direction, delay=plant.antialias.group_delay_at_dc())
    with threadpool_limits(limits=1):  # blocks of 1000 x 100: BLAS threads only contend
        out = Estimates.concatenate([est.step(z[i:i + 4000]) for i in range(0, z.shape[0], 4000)], est.finish())
    return {"time": out.time, "p_covariance": out.p_covariance, "z0": out.extras["z0"]}


@pytest.mark.parametrize("kind", ["ls", "kf"])
def test_a_lost_sensor_grows_the_stated_covariance_by_the_layout_factor(data, kind):
    # Sensor 5 without data from 15 to 25 s, sensor 7 dead from 35 s. For sensors of equal
    # noise Cov p̂ ∝ S†S†ᵀ = (SᵀS)⁻¹ (Eq. 25), so without sensor k its trace grows by
    # ‖S†_rest‖²/‖S†‖² (Frobenius): 10/9 for any one of the 12 icosahedral sensors.
    plant, chunk = data
    fs, s = plant.sample_rate, plant.sensor_direction
    z = chunk.z.copy()
    z[int(15 * fs):int(25 * fs), 5] = np.nan
    z[int(35 * fs):, 7] = np.nan
    fault, clean = _rows(kind, plant, z), _rows(kind, plant, chunk.z)
    factor = {k: np.sum(pseudo_inverse(np.delete(s, k, axis=0)) ** 2) / np.sum(pseudo_inverse(s) ** 2) for k in (5, 7)}
    assert factor[5] == pytest.approx(10 / 9) and factor[7] == pytest.approx(10 / 9)
    t = fault["time"]
    assert np.array_equal(t, clean["time"]) and np.isfinite(fault["p_covariance"]).all()
    trace = np.trace(fault["p_covariance"], axis1=1, axis2=2)
    growth = trace / np.trace(clean["p_covariance"], axis1=1, axis2=2)
    # The rows without a sensor (its z0 NaN) are those of the outages, give or take one
    # batch (ls) or the output filter's half length (kf, 0.4 s).
    gap, dead = np.isnan(fault["z0"][:, 5]), np.isnan(fault["z0"][:, 7])
    assert gap[(t > 16) & (t < 24)].all() and not gap[(t < 14) | (t > 26)].any()
    assert dead[t > 36].all() and not dead[t < 34].any() and not (gap & dead).any()
    full = ~gap & ~dead
    # Each row without a sensor states a larger covariance than the same row of the
    # clean run (by 8-18 % here).
    assert np.all(growth[gap | dead] > 1.05)
    if kind == "ls":
        # The batch estimator takes each sensor's variance of z0 from the batch's own
        # residuals, the same ones in both runs, times the in-band scale it learns from the
        # cross-sensor residual of every batch, through the sensors with data during an
        # outage. Before the gap the rows are the clean run's to the bit; a row without
        # sensor k grows by its factor, within the scatter of the estimated variances over
        # the sensors (single batches 3 % off here, the mean 1 %) and the two runs' scales,
        # which differ by the batches learnt without a sensor (1.0-1.7 % on the rows with all
        # sensors after the gap here; 4e-6 before the scale, the fit frequency's move).
        assert np.all(growth[full & (t < 15)] == 1.0)
        assert np.all(np.abs(growth[full & (t > 25)] - 1) < 0.03)
        for rows, k in ((gap, 5), (dead, 7)):
            assert np.all(np.abs(growth[rows] / factor[k] - 1) < 0.08)
            assert abs(np.mean(growth[rows]) / factor[k] - 1) < 0.04
    else:
        # The Kalman filter learns the scale of its in-band noise from the cross-sensor
        # residuals of every row, those without a sensor through the residual of the
        # sensors with data (their offsets taken off), so the scale goes on during an
        # outage and after a sensor died: each row without sensor k states its factor over
        # the clean run's (within 0.9 % here; 7 % off before, when the scale stood still),
        # and the rows with all sensors after the gap are the clean run's within 0.9 %.
        assert np.all(growth[full & (t < 15)] == 1.0)
        for rows, k in ((gap, 5), (dead, 7)):
            assert np.all(np.abs(growth[rows] / factor[k] - 1) < 0.02)
        assert np.all(np.abs(growth[full & (t > 25)] - 1) < 0.02)


def test_a_layout_that_no_longer_spans_3d_is_reported(data):
    plant, chunk = data
    z = chunk.z[: int(5 * plant.sample_rate)].copy()
    # keep only two opposing pairs: their directions span a plane
    d = plant.sensor_direction
    partner = int(np.argmin(d @ d[0]))
    keep = sorted({0, partner})
    z[int(2 * plant.sample_rate):, [k for k in range(d.shape[0]) if k not in keep]] = np.nan
    est = BatchLSEstimator(plant.sample_rate, d)
    with pytest.raises(ValueError, match="do not span 3-D"):
        est.step(z)


@pytest.mark.parametrize("kind", ["ls", "kf"])
def test_single_sample_glitches_of_1um_do_not_bias_p(data, kind):
    plant, chunk = data
    fs = plant.sample_rate
    z = chunk.z.copy()
    rng = np.random.default_rng(3)
    where = rng.choice(np.arange(int(12 * fs), int(48 * fs)), size=6, replace=False)
    for i, k in zip(where, rng.integers(0, z.shape[1], size=6)):
        z[i, k] += rng.choice([-1.0, 1.0]) * 1e-6
    t, p, f, f_std = _run(kind, plant, z)
    t0, p0, f0, _ = _run(kind, plant, chunk.z)
    late = t > 10.0
    assert not np.isnan(p[late]).any()
    # unhandled, one glitch moved p̂ by 0.2 nm (batch LS) and 2.1 nm (Kalman filter)
    assert np.max(np.abs(p[late] - p0[late])) < 15e-12
    assert np.all(np.abs(f[late] - f0[late]) < 3 * f_std[late] + 1e-12)


def test_no_glitch_is_found_in_clean_data(data):
    from estimators._robust import mark_spikes

    plant, chunk = data
    m = 1000
    previous = None
    for i in range(0, chunk.z.shape[0], m):
        block = chunk.z[i:i + m]
        assert np.isfinite(mark_spikes(block, previous)).all()
        previous = block[-1]
    # a step or a fast ramp is not a spike
    step = np.zeros((100, 2))
    step[50:, 0] = 1e-6
    step[:, 1] = np.linspace(0, 1e-6, 100)
    assert np.isfinite(mark_spikes(step + 1e-12 * np.random.default_rng(0).normal(size=step.shape))).all()


@pytest.mark.parametrize("first", ["none", "row"])
def test_blocks_screened_together_are_those_screened_one_at_a_time(data, first):
    # screen_blocks decides the usual blocks in groups of 64 and sends the others through
    # screen_spikes: the marked blocks and the good sensors must be the same arrays as one
    # screen_spikes call a block gives. 150 blocks of 200 samples (three groups, the last
    # partial) of plant data with spikes of 1 um, a NaN run across a block boundary, a
    # sensor dead in one block and a block whose largest |dz| sits at its threshold.
    from estimators._robust import GLITCH_FACTOR, screen_blocks, screen_spikes

    _, chunk = data
    m = 200
    z = chunk.z[: 150 * m + 77].copy()
    rng = np.random.default_rng(4)
    for i in rng.integers(1, z.shape[0] - 1, 12):
        z[i, rng.integers(12)] += 1e-6
    z[3 * m - 5 : 3 * m + 5, 2] = np.nan
    z[70 * m : 71 * m, 9] = np.nan
    b = 100 * m  # sensor 4 of block 100: |dz| of 1 at the threshold, the rest of unit median
    z[b : b + m, 4] = np.cumsum(np.where(np.arange(m) % 2, 1.0, -1.0))
    scale = np.median(np.abs(np.diff(z[b - 1 : b + m, 4])))
    z[b + m // 2, 4] += GLITCH_FACTOR * 1.4826 * scale - 1.0
    previous = None if first == "none" else chunk.z[-1]
    together = list(screen_blocks(z, m, previous))
    assert len(together) == 150
    for j, (marked, good) in enumerate(together):
        block = z[j * m : (j + 1) * m]
        alone, alone_good = screen_spikes(block, previous if j == 0 else z[j * m - 1])
        np.testing.assert_array_equal(marked, alone)
        np.testing.assert_array_equal(good, alone_good)
        assert np.shares_memory(marked, z) == np.shares_memory(alone, z)  # z itself when it has no spike
    found = sum(int(np.isnan(marked).sum()) for marked, _ in together)
    assert found >= 10 + 200 + 12 - 2  # the gaps and (nearly) every spike are missing samples


@pytest.mark.parametrize("kind", ["ls", "kf"])
@pytest.mark.parametrize("gap", [10.0, 100.0])
def test_a_data_gap_keeps_the_cycle_count(kind, gap):
    # All sensors without data for 10 s and 100 s: no estimate (batch LS) or NaN rows
    # (Kalman filter) in the gap; after it the spin frequency goes on at its accuracy:
    # a wrong cycle count would put it off by ~1/gap = 0.01-0.1 Hz.
    sc = (load_scenario(ROOT / "scenarios" / "paper.toml").replace("testmass", l_max=200)
          .replace("spin", frequency=9.9173).replace("simulation", seed=11))
    plant = Plant(sc)
    fs = plant.sample_rate
    n = int((80 + gap) * fs)
    z = plant.step(n).z
    z[int(40 * fs):int((40 + gap) * fs)] = np.nan
    t, p, f, f_std = _run(kind, plant, z)
    before, after = (t > 20) & (t < 39), t > 40 + gap + 2
    assert after.sum() > 10 and not np.isnan(f).any()
    assert np.isnan(p[(t > 41) & (t < 39 + gap)]).all() if kind == "kf" else not ((t > 41) & (t < 39 + gap)).any()
    err_before = np.abs(f[before] - 9.9173)
    err_after = np.abs(f[after] - 9.9173)
    assert err_after.max() < 3 * err_before.max() and err_after.max() < 1e-4
    assert np.abs(f[after][0] - 9.9173) < 5 * f_std[after][0]
    assert not np.isnan(p[after]).any()


@pytest.mark.parametrize("offset", [-0.4, 0.4])
def test_a_wrong_start_converges_or_is_reported(data, offset):
    # An initial spin frequency off by 0.4/T_batch (T = 1 s): both estimators converge;
    # the Kalman filter checks a guess against the acquisition's spectrum (before, it kept
    # the guess and stayed ~0.47 Hz off), the batch estimator's cycle count absorbs it.
    from estimators.batch_ls import BatchLSConfig
    from estimators.kalman import KalmanConfig

    plant, chunk = data
    fs, z = plant.sample_rate, chunk.z[: int(30 * plant.sample_rate)]
    f_true = 9.9173
    for est in (BatchLSEstimator(fs, plant.sensor_direction, config=BatchLSConfig(initial_frequency=f_true + offset)),
                KalmanEstimator(fs, plant.sensor_direction, config=KalmanConfig(initial_frequency=f_true + offset))):
        f = np.concatenate([est.step(z[i:i + 5000]).spin_frequency for i in range(0, z.shape[0], 5000)])
        assert abs(f[-1] - f_true) < 2e-5, type(est).__name__
    # 1.5 times farther the batch estimator cannot lock, and says why
    est = BatchLSEstimator(fs, plant.sensor_direction, config=BatchLSConfig(initial_frequency=f_true + 1.5 * offset))
    with pytest.raises(ValueError, match="the spin is not there"):
        est.step(z)
