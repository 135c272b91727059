"""The undamped full model by sub-blocks (``models.damped_polhode`` at order 0) against the
two-dimensional non-uniform FFT of ``models.synthesis.LineSeries`` at the same phases.

The sub-block synthesis promises each sample within 2 × ``line_tolerance`` of the kept lines
(models.damped_polhode, "Error bound"), the two-dimensional FFT within its own 1e-14 of the
coefficients' sum, ~3e-21 m here; the bound tested is 2 × line_tolerance.
"""

import math

import numpy as np
import pytest

from models.phase import wrapped_phase
from models.plant import Plant
from models.scenario import scenario_from_dict


def _plant(**spin):
    return Plant(scenario_from_dict({
        "testmass": {"l_max": 60, "k1": 0.1},
        "spin": {"frequency": 10.0, "polhode_angle": 0.01, "polhode_phase": 0.4, "initial_phase": 1.1, **spin},
        "sensors": {"layout": "icosahedral", "count": 12, "model": "full"},
        "attitude": {"jitter_asd": 30e-6},
    }))


@pytest.fixture(scope="module")
def plant():
    return _plant()


def _two_dimensional(plant, start, count, attitude):
    sp = plant.scenario.spin
    index = np.arange(start, start + count)
    spin = wrapped_phase(index, plant.motion.spin_cycles, offset=sp.initial_phase / (2 * math.pi))
    polhode = wrapped_phase(index, plant.motion.polhode_cycles, offset=sp.polhode_phase / (2 * math.pi))
    weights = np.concatenate([np.ones((count, 1)), attitude], axis=1)
    return plant.readout.series.evaluate(spin, polhode, weights)


@pytest.mark.parametrize("start", [0, 40_000_000])  # the first sub-block, and 11 hours on
def test_the_sub_blocks_give_the_two_dimensional_series_within_the_line_tolerance(plant, start):
    assert plant.readout.body_lines is not None and plant.readout.body_lines.order == 0
    attitude = np.random.default_rng(3).normal(0.0, 1e-4, (40_000, 3))
    lines = plant.readout.body_lines.values(start, 40_000, attitude)
    ref = _two_dimensional(plant, start, 40_000, attitude)
    tol = plant.scenario.sensors.line_tolerance
    assert np.max(np.abs(lines - ref)) <= 2 * tol
    assert np.max(np.abs(ref)) > 1e-8  # lines of the test mass's size, not zeros


def test_the_phases_are_the_linear_ones_of_the_undamped_motion(plant):
    sp = plant.scenario.spin
    index = np.arange(0, 10**9, 10**6)
    spin, polhode = plant.phases(index)
    spin_lin = wrapped_phase(index, plant.motion.spin_cycles, offset=sp.initial_phase / (2 * math.pi))
    pol_lin = wrapped_phase(index, plant.motion.polhode_cycles, offset=sp.polhode_phase / (2 * math.pi))
    # the two round the rates differently: ~1e-16 cycles/sample over 1e9 samples
    assert np.max(np.abs(np.angle(np.exp(1j * (spin - spin_lin))))) < 1e-6
    assert np.max(np.abs(np.angle(np.exp(1j * (polhode - pol_lin))))) < 1e-6


def test_the_samples_do_not_depend_on_the_chunking():
    one, other = _plant(), _plant()  # fresh: the samples advance the plant
    att = np.random.default_rng(5).normal(0.0, 1e-5, (3000, 3))
    whole = one.step(3000, attitude=att).z
    parts = np.concatenate([other.step(n, attitude=att[a: a + n]).z for a, n in ((0, 1), (1, 1700), (1701, 1299))])
    assert np.array_equal(whole, parts)


def test_a_spin_drift_keeps_the_two_dimensional_series():
    plant = _plant(frequency_drift=1e-9)
    assert plant.readout.body_lines is None and plant.readout.series.coefficients.shape[3] > 1
