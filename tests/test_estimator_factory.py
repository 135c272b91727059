"""estimators/factory.py: one estimator factory for mgrs estimate, the drag-free loop and the FMU."""

import numpy as np
import pytest

from estimators import METHODS, BatchLSConfig, BatchLSEstimator, make_estimator
from estimators.factory import estimator_config
from estimators.kalman import KalmanConfig, KalmanEstimator

FS = 1000.0
SENSOR_DIRECTION = np.vstack([np.eye(3), -np.eye(3)])  # ±x, ±y, ±z: unit vectors spanning 3-D


def test_kalman_config_alone_refuses_a_block_longer_than_its_acquisition():
    # Why the factory has an acquisition rule: KalmanConfig keeps 3 s of acquisition by
    # default and refuses blocks longer than that (the estimator FMU and the drag-free
    # loop built it so before, and failed where `mgrs estimate --batch 5` worked).
    with pytest.raises(ValueError, match=r"acquisition_duration: expected a duration >= block_duration \(5 s\), got 3\.0"):
        KalmanConfig(block_duration=5.0)


def test_kf_with_a_five_second_block_is_built():
    est = make_estimator("kf", FS, SENSOR_DIRECTION, block_duration=5.0)
    assert isinstance(est, KalmanEstimator)
    assert est.config.block_duration == 5.0 and est.config.acquisition_duration == 5.0
    assert est.block_samples == 5000 and est.acquisition_samples >= 5000


def test_short_blocks_keep_the_default_acquisition():
    # the drag-free loop's 0.1 s block gets exactly the configuration it had before
    # (KalmanConfig(block_duration, acquisition_duration=3.0, attenuation, output_rate))
    before = KalmanConfig(block_duration=0.1, acquisition_duration=3.0, attenuation=60.0, output_rate=10.0)
    assert estimator_config("kf", block_duration=0.1, output_rate=10.0, attenuation=60.0) == before
    assert estimator_config("kf") == KalmanConfig()  # nothing given: the defaults
    assert estimator_config("kf", block_duration=3.0).acquisition_duration == 3.0


def test_ls_takes_the_block_as_its_batch_and_refuses_kalman_options():
    est = make_estimator("ls", FS, SENSOR_DIRECTION, block_duration=2.0, delay=0.01, start_time=5.0)
    assert isinstance(est, BatchLSEstimator) and est.config == BatchLSConfig(block_duration=2.0)
    assert est.batch_samples == 2000
    assert make_estimator("ls", FS, SENSOR_DIRECTION).config == BatchLSConfig()
    with pytest.raises(ValueError, match=r"^output_rate: expected None for method 'ls' \(one estimate per batch\), "
                                         r"got 10\.0"):
        make_estimator("ls", FS, SENSOR_DIRECTION, output_rate=10.0)
    with pytest.raises(ValueError, match=r"^attenuation: expected None for method 'ls' \(it has no output filter\), "
                                         r"got 60\.0"):
        make_estimator("ls", FS, SENSOR_DIRECTION, attenuation=60.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="ekf"), r"^method: expected 'ls' or 'kf', got 'ekf'"),
    (dict(block_duration=-1.0), r"^block_duration: expected a number > 0 \[s\] or None, got -1\.0"),
    (dict(output_rate=float("nan")), r"^output_rate: expected a finite number \[Hz\] or None, got nan"),
    (dict(attenuation=True), r"^attenuation: expected a real number \[dB\] or None, got True"),
])
def test_bad_arguments_are_named(kwargs, match):
    args = dict(method="kf", sample_rate=FS, sensor_direction=SENSOR_DIRECTION) | kwargs
    with pytest.raises(ValueError, match=match):
        make_estimator(args.pop("method"), args.pop("sample_rate"), args.pop("sensor_direction"), **args)


def test_the_callers_use_this_factory():
    import mgrs_fmu.runs.loop as dragfree
    from mgrs_fmu.runs import estimate

    assert METHODS == ("ls", "kf")
    assert estimate.make_estimator is make_estimator
    assert dragfree.make_estimator is make_estimator
