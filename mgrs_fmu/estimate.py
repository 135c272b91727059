"""Run an estimator over a sensor-data file and write an estimate file (``mgrs estimate``).

Besides the format's datasets the file holds ``z0`` (M, K) [m], ``fit_frequency`` (M,)
[Hz], ``first_harmonic`` (M, K) [m] and, for paired layouts, ``science`` and
``calibration`` (M, K/2) [m] (Sec. V.A).

Any file of the interchange format is accepted, whoever wrote it: everything the
estimator needs is read from the file (sample rate, sensor directions, and — when stated —
the anti-alias group delay, attribute ``antialias_group_delay`` [s], by which the estimate
times are moved back). The data are streamed in chunks, so memory stays bounded.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from estimators.batch_ls import BatchLSConfig, BatchLSEstimator

from .io import EstimateWriter, iter_sensor_chunks, read_sensor_data

__all__ = ["METHODS", "estimate_file", "make_estimator"]

METHODS = ("ls",)


def make_estimator(method: str, sample_rate: float, directions: np.ndarray, *, delay: float = 0.0,
                   start_time: float = 0.0, batch_duration: float | None = None) -> BatchLSEstimator:
    """The estimator called ``method`` for data of this rate and layout."""
    if method == "ls":
        config = BatchLSConfig() if batch_duration is None else BatchLSConfig(batch_duration=batch_duration)
        return BatchLSEstimator(sample_rate, directions, config=config, delay=delay, start_time=start_time)
    raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")


def _extras(out) -> dict[str, np.ndarray]:
    """Per-estimate datasets beyond the format's: z0 (m, K), the fit frequency, and the
    science and calibration modes (m, K/2) when the layout has opposing pairs."""
    extra = {"z0": out.z0, "fit_frequency": out.fit_frequency, "first_harmonic": out.first_harmonic}
    if out.science.shape[1]:
        extra.update(science=out.science, calibration=out.calibration)
    return extra


def estimate_file(
    data_path: str | Path,
    output: str | Path,
    *,
    method: str = "ls",
    batch_duration: float | None = None,
    chunk_samples: int = 100_000,
    on_progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Estimate p and the spin frequency from ``data_path``; write ``output`` atomically.

    Returns a summary: batches, duration, wall time, real-time factor, method settings.
    """
    meta = read_sensor_data(data_path, load=False)
    delay = float(meta.attrs.get("antialias_group_delay", 0.0) or 0.0)
    if not math.isfinite(delay) or delay < 0:
        delay = 0.0
    start = _time.perf_counter()
    estimator = None
    total = 0
    n_out = 0
    with EstimateWriter(output, method=method, attrs={"source": str(data_path)}) as writer:
        for chunk in iter_sensor_chunks(data_path, chunk_samples):
            if estimator is None:
                t0 = float(chunk.time[0]) if chunk.time.size else 0.0
                estimator = make_estimator(method, meta.sample_rate, meta.sensor_direction, delay=delay,
                                           start_time=t0, batch_duration=batch_duration)
            out = estimator.step(chunk.z)
            if out.time.size:
                writer.append(out.time, out.p, out.p_covariance, out.spin_frequency, out.spin_frequency_std,
                              extra=_extras(out))
                n_out += out.time.size
            total += chunk.z.shape[0]
            if on_progress is not None:
                on_progress(chunk.z.shape[0])
        if n_out == 0:
            raise ValueError(
                f"{data_path}: z: expected at least one batch of "
                f"{estimator.batch_samples if estimator else '?'} samples, got {total}"
            )
        writer.set_attrs(
            delay_applied=delay,
            batch_duration=estimator.batch_duration,
            phase_reference=estimator.config.phase_reference,
            n_harmonics=estimator._fit.n_harmonics if estimator._fit else 0,
            config=str(asdict(estimator.config)),
        )
    wall = _time.perf_counter() - start
    duration = total / meta.sample_rate
    return {
        "input": str(data_path),
        "output": str(output),
        "method": method,
        "batches": n_out,
        "duration": duration,
        "wall_time": wall,
        "real_time_factor": duration / wall if wall > 0 else math.inf,
        "delay_applied": delay,
    }
