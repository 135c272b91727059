"""Estimator speed benchmarks (``mgrs bench estimate``): real-time factors on one core.

Timed figures belong here, not in the test suite. The plant makes the data first (not
timed); each estimator is warmed up, then timed on the rest of the data.
"""

from __future__ import annotations

import time

from threadpoolctl import threadpool_limits

from models.plant import Plant
from models.scenario import scenario_from_dict

__all__ = ["bench_estimate"]


def bench_estimate(*, method: str = "ls", duration: float = 300.0, n_harmonics: int = 50) -> dict[str, object]:
    """Estimator speed: K = 12, 1 kHz; ``ls`` with 1 s batches and ``n_harmonics``
    harmonics, ``kf`` with its defaults (1 s blocks, all harmonics below Nyquist, 10 Hz
    output).

    The plant makes the data first (not timed); the estimator is warmed up on the first
    100 s (acquisition and the early refactorisations) and timed on the rest.
    """
    if method == "kf":
        return _bench_kalman(duration)
    if method != "ls":
        raise ValueError(f"method: expected 'ls' or 'kf', got {method!r}")
    from estimators.batch_ls import BatchLSConfig, BatchLSEstimator

    def make(fs, directions):
        return BatchLSEstimator(fs, directions, config=BatchLSConfig(n_harmonics=n_harmonics))

    est, out, wall, timed, plant, refits = _time_estimator(make, duration)
    return {
        "benchmark": "estimate",
        "method": "ls",
        "sensors": 12,
        "sample_rate_hz": plant.sample_rate,
        "block_duration_s": 1.0,
        "n_harmonics": n_harmonics,
        "real_time_factor": timed / wall,
        "timed_seconds_of_data": timed,
        "batches": int(out.time.size),
        "refactorisations_while_timed": est.refits - refits,
        "threads": 1,
    }


def _time_estimator(make, duration: float):
    """Data from the K = 12 plant (not timed); the estimator warmed up on the first 100 s
    and timed on the rest, on one thread."""
    sc = scenario_from_dict({"spin": {"frequency": 10.0037}, "sensors": {"layout": "icosahedral", "count": 12}})
    plant = Plant(sc)
    z = plant.step(int(round(duration * plant.sample_rate))).z
    warm = int(round(100.0 * plant.sample_rate))
    with threadpool_limits(limits=1):
        est = make(plant.sample_rate, plant.sensor_direction)
        est.step(z[:warm])
        refits = getattr(est, "refits", 0)
        t0 = time.perf_counter()
        out = est.step(z[warm:])
        wall = time.perf_counter() - t0
    timed = (z.shape[0] - warm) / plant.sample_rate
    return est, out, wall, timed, plant, refits


def _bench_kalman(duration: float) -> dict[str, object]:
    from estimators.kalman import KalmanEstimator

    est, out, wall, timed, plant, _ = _time_estimator(KalmanEstimator, duration)
    return {
        "benchmark": "estimate",
        "method": "kf",
        "sensors": 12,
        "sample_rate_hz": plant.sample_rate,
        "block_duration_s": est.block_samples / plant.sample_rate,
        "output_rate_hz": plant.sample_rate / est.decimation,
        "n_harmonics": est.n_harmonics,
        "real_time_factor": timed / wall,
        "timed_seconds_of_data": timed,
        "rows": int(out.time.size),
        "threads": 1,
    }
