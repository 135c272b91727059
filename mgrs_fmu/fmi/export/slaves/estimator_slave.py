"""The estimator slave, ``MgrsEstimator``: p and the spin frequency from the K sensor
outputs, by either estimator of :func:`estimators.factory.make_estimator` (the factory of
``mgrs estimate`` and the drag-free loop too).

- **Parameters** (fixed): ``method`` (``ls`` or ``kf``), ``sample_rate`` [Hz],
  ``output_rate`` [Hz] (kf rows), ``delay`` [s] (readout delay taken off the times),
  ``block_duration`` [s] (kf block, ls batch), ``attenuation`` [dB] (kf output filter),
  ``dropouts`` ("start:length,…" [s]: the estimates of those times are not published).
  The layout (K, sensor directions) is the build's.
- **Inputs** ``z[1]`` … ``z[K]`` [m]; NaN is a missing sample.
- **Outputs**: ``p_hat.x/y/z`` and ``p_std.x/y/z`` [m], ``spin_frequency`` and
  ``spin_frequency_std`` [Hz], ``estimate_time`` [s] (the time the latest estimate refers
  to), ``estimates`` (how many so far; 0: none yet).
- The estimator is created at the first step: its first sample is the input held over that
  step, stamped with the step's end time (an engine such as libcosim has passed no output
  at initialisation). Samples go to it ten at a time.
"""

from __future__ import annotations

import numpy as np

from estimators.dropouts import DropoutSchedule
from estimators.factory import METHODS, make_estimator
from models.validation import choice, positive

from ..slave import Slave

__all__ = ["EstimatorSlave"]

CHUNK = 10  # samples handed to the estimator at once


class EstimatorSlave(Slave):
    """MGRS estimator: MC position and spin frequency from K sensor outputs (ls or kf)."""

    units = {"m": {"m": 1}, "Hz": {"s": -1}, "s": {"s": 1}, "dB": {}}
    description = "MGRS estimator: MC position and spin frequency from K sensor outputs (ls or kf)"

    def __init__(self, config, resources) -> None:
        super().__init__(config, resources)
        start = config["start"]
        self.sensor_direction = [list(map(float, row)) for row in config["directions"]]  # the build's layout
        self.method = str(start["method"])
        self.sample_rate = float(start["sample_rate"])
        self.output_rate = float(start["output_rate"])
        self.delay = float(start["delay"])
        self.block_duration = float(start["block_duration"])
        self.attenuation = float(start["attenuation"])
        self.dropouts = str(start.get("dropouts", ""))
        self.z = [0.0] * len(self.sensor_direction)
        self.p_hat = [0.0, 0.0, 0.0]
        self.p_std = [0.0, 0.0, 0.0]
        self.spin_frequency = 0.0
        self.spin_frequency_std = 0.0
        self.estimate_time = 0.0
        self.estimates = 0
        self._schedule = None
        self._estimator = None
        self._buffer: list[list[float]] = []
        fixed = ("parameter", "fixed")
        self.declare("method", "String", *fixed, "ls: batch least squares (Sec. VII); kf: Kalman filter")
        self.declare("sample_rate", "Real", *fixed, "sample rate of z; the communication step is its inverse", "Hz")
        self.declare("output_rate", "Real", *fixed, "row rate of the kf method", "Hz")
        self.declare("delay", "Real", *fixed, "readout delay of z (anti-alias group delay), taken off the times",
                     "s")
        self.declare("block_duration", "Real", *fixed, "kf: phase-measurement block; ls: batch length", "s")
        self.declare("attenuation", "Real", *fixed, "kf: stop-band attenuation of the output filter", "dB")
        self.declare("dropouts", "String", *fixed, "estimator dropouts 'start:length,...' [s]: the estimates of "
                     "those times are not published (outputs and estimates held)")
        for k in range(len(self.sensor_direction)):
            self.declare(f"z[{k + 1}]", "Real", "input", "continuous", f"output of sensor {k + 1}", "m",
                         attribute="z", index=k, allow_nan=True)
        self.declare_axes("p_hat", "output", "discrete", "estimated MC position", "m")
        self.declare_axes("p_std", "output", "discrete", "stated standard deviation of p_hat", "m")
        self.declare("spin_frequency", "Real", "output", "discrete", "estimated spin frequency", "Hz")
        self.declare("spin_frequency_std", "Real", "output", "discrete", "its stated standard deviation", "Hz")
        self.declare("estimate_time", "Real", "output", "discrete", "time the latest estimate refers to", "s")
        self.declare("estimates", "Integer", "output", "discrete", "number of estimates so far (0: none yet)")

    def initialise(self) -> None:
        choice("method", self.method, METHODS)
        positive("sample_rate", self.sample_rate, "Hz")
        self._schedule = DropoutSchedule.parse(self.dropouts)
        self.period = 1.0 / self.sample_rate
        self._estimator = None
        self._buffer = []

    def step(self, time: float, step: float) -> None:
        self.check_step(step, "estimator takes one sample per step")
        now = time + step
        if self._estimator is None:
            self._estimator = make_estimator(
                self.method, self.sample_rate, np.array(self.sensor_direction), delay=self.delay, start_time=now,
                block_duration=self.block_duration,
                output_rate=self.output_rate if self.method == "kf" else None,
                attenuation=self.attenuation if self.method == "kf" else None)
        self._buffer.append(list(self.z))
        if len(self._buffer) >= CHUNK:
            self._flush(now)

    def _flush(self, now: float) -> None:
        out = self._estimator.step(np.array(self._buffer))
        self._buffer = []
        if out.time.size and not self._schedule.covers(now):
            self.p_hat = [float(v) for v in out.p[-1]]
            self.p_std = [float(v) for v in out.p_std[-1]]
            self.spin_frequency = float(out.spin_frequency[-1])
            self.spin_frequency_std = float(out.spin_frequency_std[-1])
            self.estimate_time = float(out.time[-1])
            self.estimates += int(out.time.size)
