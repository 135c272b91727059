"""The estimator slave, ``MgrsEstimator``: p and the spin frequency from the K sensor
outputs, by either estimator of :func:`estimators.factory.make_estimator` (the factory of
``mgrs estimate`` and the drag-free loop too).

- **Parameters** (fixed): ``method`` (``ls`` or ``kf``), ``sample_rate`` [Hz],
  ``output_rate`` [Hz] (kf rows), ``delay`` [s] (readout delay taken off the times),
  ``block_duration`` [s] (kf block, ls batch), ``attenuation`` [dB] (kf output filter),
  ``dropouts`` ("start:length,…" [s]: the estimates of those times are not published),
  ``attitude`` (``off``, ``on`` or ``auto``: the attitude stage, :mod:`estimators.attitude_stage`).
  The layout (K, sensor directions) is the build's.
- **Inputs** ``z[1]`` … ``z[K]`` [m]; NaN is a missing sample.
- **Outputs**: ``p_hat.x/y/z`` and ``p_std.x/y/z`` [m], ``spin_frequency`` and
  ``spin_frequency_std`` [Hz], ``estimate_time`` [s] (the time the latest estimate refers
  to), ``estimates`` (how many so far; 0: none yet); ``attitude.x/y/z`` and
  ``attitude_std.x/y/z`` [rad]: the housing's tilt read from the spin harmonics (the
  rotation vector across the spin axis, housing axes: the rotation about the axis is not
  in the data, nor in the vector) and the stated standard deviations of its components,
  with ``attitude_valid`` 1 once the stage reports a tilt (0 and zeros before, or ``off``:
  an FMU's outputs are finite numbers).
- The estimator is created at the first step: its first sample is the input held over that
  step, stamped with the step's end time (an engine such as libcosim has passed no output
  at initialisation). Samples go to it ten at a time.
- **Block mode** (built with ``block_samples`` = N > 1): the communication step is N/fs;
  inputs ``z_block[j,k]`` (sample j = 1 … N, sensor k; the plant's block outputs) and
  ``input_samples``, the plant's sample count (−1, the start value: every step brings the
  next block; otherwise a step whose count has not advanced by N since the last block takes
  nothing). Each block goes to the estimator in one call, as the library drag-free loop
  hands it a control period. Sample 0 is at the time of the first step (the estimator's
  start time), sample i at i/fs after it, whichever step brought it. A communication step
  may divide N/fs (the staged loop of :mod:`mgrs_fmu.runs.loop_fmu`): the block is taken in
  the step in which ``input_samples`` has advanced by N (not connected: the first step of
  each period).
"""

from __future__ import annotations

import numpy as np

from estimators.choices import ATTITUDE_MODES, METHODS
from estimators.dropouts import DropoutSchedule
from estimators.factory import make_estimator
from models.validation import choice, positive

from ..slave import Slave

__all__ = ["EstimatorSlave"]

CHUNK = 10  # samples handed to the estimator at once


class EstimatorSlave(Slave):
    """MGRS estimator: MC position and spin frequency from K sensor outputs (ls or kf)."""

    units = {"m": {"m": 1}, "Hz": {"s": -1}, "s": {"s": 1}, "dB": {}, "rad": {"rad": 1}}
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
        self.attitude_mode = str(start.get("attitude", "off"))
        self.z = [0.0] * len(self.sensor_direction)
        self.p_hat = [0.0, 0.0, 0.0]
        self.p_std = [0.0, 0.0, 0.0]
        self.spin_frequency = 0.0
        self.spin_frequency_std = 0.0
        self.estimate_time = 0.0
        self.estimates = 0
        self.attitude = [0.0] * 3
        self.attitude_std = [0.0] * 3
        self.attitude_valid = 0
        self._schedule = None
        self._estimator = None
        self._buffer: list[list[float]] = []
        b = self._block = int(config.get("block_samples", 1))
        self._t0 = None  # the time of the first step [s]: sample 0's (block mode)
        self._taken = 0  # samples taken (block mode)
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
        self.declare("attitude", "String", *fixed, "attitude stage: off, on, or auto (on when the data show a tilt)",
                     attribute="attitude_mode")
        n = len(self.sensor_direction)
        if b == 1:
            for k in range(n):
                self.declare(f"z[{k + 1}]", "Real", "input", "continuous", f"output of sensor {k + 1}", "m",
                             attribute="z", index=k, allow_nan=True)
        else:
            self.block_samples = b
            self.input_samples = -1
            self.z_block = [0.0] * (b * n)
            self.declare_block_samples(b)
            for j in range(b):
                for k in range(n):
                    self.declare(f"z_block[{j + 1},{k + 1}]", "Real", "input", "continuous",
                                 f"output of sensor {k + 1}, sample {j + 1} of the block", "m", attribute="z_block",
                                 index=j * n + k, allow_nan=True)
            self.declare("input_samples", "Integer", "input", "discrete",
                         "samples the source of the block has computed (-1: every step brings the next block)")
        self._declare_outputs()

    def _declare_outputs(self) -> None:
        """The outputs (module notes)."""
        self.declare_axes("p_hat", "output", "discrete", "estimated MC position", "m")
        self.declare_axes("p_std", "output", "discrete", "stated standard deviation of p_hat", "m")
        self.declare("spin_frequency", "Real", "output", "discrete", "estimated spin frequency", "Hz")
        self.declare("spin_frequency_std", "Real", "output", "discrete", "its stated standard deviation", "Hz")
        self.declare("estimate_time", "Real", "output", "discrete", "time the latest estimate refers to", "s")
        self.declare("estimates", "Integer", "output", "discrete", "number of estimates so far (0: none yet)")
        self.declare_axes("attitude", "output", "discrete", "housing tilt read from the spin harmonics (rotation "
                          "vector across the spin axis; 0 until attitude_valid)", "rad")
        self.declare_axes("attitude_std", "output", "discrete", "stated standard deviation of its components",
                          "rad")
        self.declare("attitude_valid", "Integer", "output", "discrete",
                     "1 once the attitude stage reports a tilt, else 0 (off, or not yet acting)")

    def initialise(self) -> None:
        choice("method", self.method, METHODS)
        choice("attitude", self.attitude_mode, ATTITUDE_MODES)
        positive("sample_rate", self.sample_rate, "Hz")
        self._schedule = DropoutSchedule.parse(self.dropouts)
        if self._block > 1:
            self.check_block_samples(self._block)
        self.period = self._block / self.sample_rate
        self._estimator = None
        self._buffer = []

    def _make(self, start_time: float) -> None:
        self._estimator = make_estimator(
            self.method, self.sample_rate, np.array(self.sensor_direction), delay=self.delay, start_time=start_time,
            block_duration=self.block_duration,
            output_rate=self.output_rate if self.method == "kf" else None,
            attenuation=self.attenuation if self.method == "kf" else None, attitude=self.attitude_mode)

    def step(self, time: float, step: float) -> None:
        if self._block > 1:
            self._step_block(time, step)
            return
        self.check_step(step, "estimator takes one sample per step")
        now = time + step
        if self._estimator is None:
            self._make(now)
        self._buffer.append(list(self.z))
        if len(self._buffer) >= CHUNK:
            self._flush(np.array(self._buffer), now)
            self._buffer = []

    def _step_block(self, time: float, step: float) -> None:
        b = self._block
        first = self.starts_period(step, f"estimator takes a block of {b} samples (block_samples) a period")
        if self._t0 is None:
            self._t0 = time
            self._make(time)
        if not self.next_block(self.input_samples, self._taken, b, first):
            return
        self._taken += b
        self._flush(np.array(self.z_block).reshape(b, len(self.sensor_direction)),
                    self._t0 + self._taken / self.sample_rate)

    def _flush(self, z: np.ndarray, now: float) -> None:
        out = self._estimator.step(z)
        if out.time.size and not self._schedule.covers(now):
            self.p_hat = [float(v) for v in out.p[-1]]
            self.p_std = [float(v) for v in out.p_std[-1]]
            self.spin_frequency = float(out.spin_frequency[-1])
            self.spin_frequency_std = float(out.spin_frequency_std[-1])
            self.estimate_time = float(out.time[-1])
            self.estimates += int(out.time.size)
            tilt = out.extras.get("attitude")
            if tilt is not None and np.all(np.isfinite(tilt[-1])):
                self.attitude = [float(v) for v in tilt[-1]]
                self.attitude_std = [float(v) for v in out.extras["attitude_std"][-1]]
                self.attitude_valid = 1
