"""Run an estimator over a sensor-data file and write an estimate file (``mgrs estimate``).

Methods: ``ls``, the paper's batch least squares (:mod:`estimators.batch_ls`), and ``kf``,
the Kalman filter (:mod:`estimators.kalman`), built by :func:`estimators.factory.make_estimator`
(``--block-duration`` is its ``block_duration``).

Besides the format's datasets the file holds ``z0`` (M, K) [m] and, for paired layouts,
``science`` and ``calibration`` (M, K/2) [m] (Sec. V.A); ``ls`` adds ``fit_frequency``
(M,) [Hz] and ``first_harmonic`` (M, K) [m]; ``kf`` adds ``spin_drift`` and
``spin_drift_std`` (M,) [Hz/s], ``drift_probability`` (M,) [1] and ``spin_phase`` (M,)
[rad] (the estimates' ``extras``). The attributes are the estimates' ``attributes``: the method's
settings and ``output_filter``, the taps [1] of the filter through which the
estimate sees p (the batch's boxcar for ``ls``, the FIR low-pass for ``kf``), centred on
the estimate time: the reference against which ``mgrs compare`` measures p̂ − p.

Any file of the interchange format is accepted, whoever wrote it: everything the
estimator needs is read from the file (sample rate, sensor directions, and — when stated —
the anti-alias group delay, attribute ``antialias_group_delay`` [s], by which the estimate
times are moved back). The data are streamed in chunks, so memory stays bounded.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from estimators.base import Estimates
from estimators.factory import make_estimator

from ..io import EstimateWriter, iter_sensor_chunks, read_sensor_data

__all__ = ["estimate_file"]


def _append(writer: EstimateWriter, out: Estimates) -> int:
    """Write the rows of ``out`` with its extras; return how many."""
    if len(out):
        writer.append(out.time, out.p, out.p_covariance, out.spin_frequency, out.spin_frequency_std,
                      extra=out.extras)
    return len(out)


def _readout_delay(meta) -> float:
    """The file's anti-alias group delay [s] (0 when absent or not a finite delay)."""
    delay = float(meta.attrs.get("antialias_group_delay", 0.0) or 0.0)
    return delay if math.isfinite(delay) and delay >= 0 else 0.0


def estimate_file(
    data_path: str | Path,
    output: str | Path,
    *,
    method: str = "ls",
    block_duration: float | None = None,
    output_rate: float | None = None,
    chunk_samples: int = 100_000,
    on_progress: Callable[[int], None] | None = None,
    polhode: str = "auto",
    attitude: str = "auto",
) -> dict[str, Any]:
    """Estimate p and the spin frequency from ``data_path``; write ``output`` atomically.

    ``polhode`` and ``attitude``: the polhode and attitude stages (:mod:`estimators.polhode`,
    :mod:`estimators.attitude_stage`): ``"auto"`` (default: decided from the data, the estimates
    those of ``"off"`` bit for bit without a polhode or a tilt), ``"on"`` or ``"off"``.

    Returns a summary: batches, duration, wall time, real-time factor, method settings.
    """
    meta = read_sensor_data(data_path, load=False)
    delay = _readout_delay(meta)
    start = _time.perf_counter()
    estimator = None
    total = 0
    n_out = 0
    with EstimateWriter(output, method=method, attrs={"source": str(data_path)}) as writer:
        for chunk in iter_sensor_chunks(data_path, chunk_samples):
            if estimator is None:
                t0 = float(chunk.time[0]) if chunk.time.size else 0.0
                estimator = make_estimator(method, meta.sample_rate, meta.sensor_direction, delay=delay,
                                           start_time=t0, block_duration=block_duration,
                                           output_rate=output_rate, polhode=polhode, attitude=attitude)
            n_out += _append(writer, estimator.step(chunk.z))
            total += chunk.z.shape[0]
            if on_progress is not None:
                on_progress(chunk.z.shape[0])
        final = estimator.finish() if estimator is not None else None
        if final is not None:
            n_out += _append(writer, final)
        if n_out == 0:
            need = "?" if estimator is None else getattr(estimator, "record_samples_needed", estimator.samples_needed)
            raise ValueError(
                f"{data_path}: z: expected at least {need} samples for one estimate "
                f"with method {method!r}, got {total}"
            )
        writer.set_attrs(delay_applied=delay, **final.attributes)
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
