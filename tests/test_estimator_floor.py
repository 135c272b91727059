"""The floor beside the estimator benchmarks (mgrs_fmu/runs/bench_estimators.py): the operation
counts against hand counts of small cases and against the estimators' own matrices, and the
ratio's definition. No timing is asserted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimators.batch_ls import BatchLSConfig, BatchLSEstimator
from estimators.kalman import KalmanEstimator
from mgrs_fmu.runs.bench_estimators import (
    batch_ls_flops,
    blas_rate,
    floor_figures,
    kalman_flops,
)
from models.plant import Plant
from models.scenario import scenario_from_dict


def test_batch_ls_count_by_hand():
    # M = 4 samples, K = 2 sensors, N = 1 harmonic: P = 3 coefficients.
    # c = (R⁻¹Qᵀ) Z: 3 x 2 outputs of 4 multiply-adds = 24 multiply-adds = 48.
    # ‖Z‖²: 8 squares and 8 sums = 16; R c with R 3 x 3 upper triangular: 3 + 2 + 1 = 6
    # multiply-adds per sensor = 12 per sensor = 24; ‖R c‖²: 3 squares and 3 sums per sensor = 12.
    # Glitch screen: 8 differences, 8 comparisons for the median, 8 against the threshold = 24.
    count = batch_ls_flops(4, 2, 1)
    assert count == {"coefficients": 48, "residual": 16 + 24 + 12, "glitch_screen": 24}


def test_kalman_count_by_hand():
    # M = 10, K = 2, N = 1 (2 coefficients), b = 1 basis column, L = 3 taps, D = 5, S = 2.
    count = kalman_flops(10, 2, 1, 1, 3, 5, 2)
    assert count["glitch_screen"] == 3 * 10 * 2
    # z̃ = z − Q(Qᵀz): Qᵀz 2 x 10 multiply-adds = 40, Q(.) 40, the difference 20.
    assert count["projection"] == 40 + 40 + 20
    # Xᵀz̃: 2 x 2 outputs of 10 multiply-adds = 80; the rotation: 6 per harmonic and sensor = 12.
    assert count["phasors"] == 80 + 12
    # RᵀG̃R (2 x 2, symmetric): 12 for one triangle of two rotations; the sum into the normal
    # equations, one triangle: 2.
    assert count["gram"] == 12 + 2
    # ρ = Xᵀz̃ − G̃c: (2 x 2)(2 x 2) = 16 and the difference 4; G̃c_D 16; the two weighted sums
    # of 4 terms of two products each and their sums = 24; the weights 1/σ²: 2.
    assert count["measurement"] == 16 + 4 + 16 + 24 + 2
    assert count["noise"] == 16 * 2
    # X[c, c_D] (10 x 2)(2 x 4) = 160, the rotation 24, u = z − T − D(a + bτ) 60 + 20.
    assert count["template_free"] == 160 + 24 + 60 + 20
    # Two outputs a block of 2 sensors x 3 taps multiply-adds = 24; their noise 2 x 49 x 2.
    assert count["output_fir"] == 24
    assert count["output_noise"] == 2 * 49 * 2
    # Every second block: LU of 2 x 2 (2/3)·8, solves 2·4·2 = 16, the frozen rotation 16.
    assert count["template_solve"] == round((16 / 3 + 16 + 16) / 2)


@pytest.fixture(scope="module")
def data():
    sc = scenario_from_dict({"spin": {"frequency": 10.0037}, "sensors": {"layout": "icosahedral", "count": 12},
                             "simulation": {"seed": 3}})
    plant = Plant(sc)
    return plant.sample_rate, plant.sensor_direction, plant.step(5000).z


def test_counts_are_those_of_the_estimators_matrices(data):
    fs, directions, z = data
    ls = BatchLSEstimator(fs, directions, config=BatchLSConfig(n_harmonics=20))
    ls.step(z)
    fit = ls._fit
    assert batch_ls_flops(ls.batch_samples, 12, ls.n_harmonics)["coefficients"] == 2 * fit.pinv.size * 12
    kf = KalmanEstimator(fs, directions)
    kf.step(z)
    x, _ = kf._base
    m, n, b = kf.block_samples, kf.n_harmonics, kf.low_frequency_columns
    count = kalman_flops(m, 12, n, b, kf.output_filter.size, kf.decimation, kf.template_interval_blocks)
    assert count["phasors"] - 6 * n * 12 == 2 * x.size * 12  # Xᵀz̃
    assert count["template_free"] - 12 * n * 12 - 3 * m * 12 - 2 * m == 2 * x.size * 24  # X[c, c_D]
    assert count["projection"] - m * 12 == 4 * kf._basis.size * 12
    assert count["output_fir"] == 2 * kf.output_filter.size * 12 * (m // kf.decimation)


def test_floor_ratio_is_measured_time_over_floor_time():
    # 200 s of data in 0.8 s of wall time (250x); 2.61e6 operations per second of data at
    # 10 Gflop/s take 200 x 2.61e6 / 1e10 = 0.0522 s: the floor is 3831x, the ratio 15.3.
    figures = floor_figures(2.61e6, 1e10, 200.0 / 0.8)
    assert figures["flops_per_second_of_data"] == 2.61e6
    assert figures["blas_gflops"] == 10.0
    assert math.isclose(figures["floor_real_time_factor"], 200.0 / 0.0522)
    assert math.isclose(figures["floor_ratio"], 0.8 / 0.0522)
    at_floor = floor_figures(2.61e6, 1e10, 200.0 / 0.0522)
    assert math.isclose(at_floor["floor_ratio"], 1.0)


def test_blas_rate_of_given_shapes():
    rate = blas_rate([((7, 30), "C", (30, 3)), ((5, 30), "T", (30, 4))], repeats=1, seconds=1e-4)
    assert np.isfinite(rate) and rate > 0
    with pytest.raises(ValueError, match="inner dimensions"):
        blas_rate([((7, 30), "C", (31, 3))], repeats=1, seconds=1e-4)


@pytest.mark.parametrize("method", ["ls", "kf"])
def test_the_figure_is_the_shortest_of_repeats_from_one_warmed_state(method):
    # 4 s timed after the 100 s warm-up, five times from copies of the warmed estimator
    # (the bench raises if their estimates differ in any bit): the figure is the shortest
    # run's, so no slower than the median's, and the ratio is of that figure.
    from mgrs_fmu.runs.bench_estimators import bench_estimate

    r = bench_estimate(method=method, duration=104.0)
    assert r["timed_repeats"] == 5 and r["timed_seconds_of_data"] == pytest.approx(4.0)
    assert r["real_time_factor"] >= r["real_time_factor_median"] > 0
    assert r["floor_ratio"] == pytest.approx(r["floor_real_time_factor"] / r["real_time_factor"], rel=1e-14)
