"""The plant slave, ``MgrsPlant``: sensor outputs z^k of a spinning test mass
(:class:`models.plant.Plant`).

- **Parameters** (fixed): ``spin_frequency`` [Hz], ``shape_seed``, ``noise_asd`` [m/√Hz],
  ``seed``, ``sample_rate`` [Hz]; start values from the build's scenario. K, the layout and
  the rest come from that scenario (``resources/scenario.toml``): the number of outputs is
  fixed by the model description.
- **Inputs**: ``p.x/y/z`` [m], the MC motion seen by the sensors (it replaces the scenario's
  drag-free residual and signal), and ``attitude.x/y/z`` [rad], the housing rotation vector.
- **Outputs**: ``z[1]`` … ``z[K]`` [m], the true ``spin_phase`` [rad] and
  ``spin_frequency_true`` [Hz].
- The communication step is the sample period 1/``sample_rate``. Sample i (time i/fs) is
  computed in the step that ends at i/fs from the inputs held over that step (sample 0 at
  initialisation from the initial inputs), so with the same inputs the outputs equal the
  library's ``Plant.step`` bit for bit.
- **Block mode** (built with ``block_samples`` = N > 1): the communication step is N/fs and
  computes N samples with one ``Plant.step(N, p=..., attitude=...)`` call, as the library
  drag-free loop does per control period. Inputs ``p_block.x[j]`` … and
  ``attitude_block.x[j]`` … (sample j = 1 … N of the block; the spacecraft's block outputs)
  and ``input_samples``, the source's sample count (−1, the start value: every step brings
  the next block; otherwise a step whose count has not advanced by N since the last block
  computes nothing, as under an engine with one step of delay per connection). Outputs
  ``z_block[j,k]`` (sample j, sensor k), ``z[k]``, ``spin_phase`` and
  ``spin_frequency_true`` of the block's last sample, and ``samples``, the samples computed
  so far. Nothing is computed at initialisation: block 1 is samples 0 … N − 1. A
  communication step may divide N/fs (the staged loop of :mod:`mgrs_fmu.runs.loop_fmu`):
  the block is computed in the step in which its ``input_samples`` has advanced by N (not
  connected: the first step of each period), whichever step of the period that is.
"""

from __future__ import annotations

import numpy as np

from models.plant import Plant
from models.scenario_toml import load_scenario

from ..slave import Slave

__all__ = ["PlantSlave"]


class PlantSlave(Slave):
    """MGRS plant: K displacement sensors reading a spinning spherical test mass."""

    # SI base-unit exponents; m/sqrt(Hz) = m·s^(1/2) has no integer ones, so it is named only.
    units = {"m": {"m": 1}, "rad": {"rad": 1}, "Hz": {"s": -1}, "m/sqrt(Hz)": {}, "s": {"s": 1}}
    description = "MGRS plant: K displacement sensors reading a spinning spherical test mass"

    def __init__(self, config, resources) -> None:
        super().__init__(config, resources)
        start = config["start"]
        n = int(config["n_sensors"])
        self.spin_frequency = float(start["spin_frequency"])
        self.shape_seed = int(start["shape_seed"])
        self.noise_asd = float(start["noise_asd"])
        self.seed = int(start["seed"])
        self.sample_rate = float(start["sample_rate"])
        self.p = [0.0, 0.0, 0.0]
        self.attitude = [0.0, 0.0, 0.0]
        self.z = [0.0] * n
        self.spin_phase = 0.0
        self.spin_frequency_true = 0.0
        self._stepper = None
        self._plant = None
        b = self._block = int(config.get("block_samples", 1))
        # one sample a step: sample 0 is computed at initialisation from the initial inputs;
        # in block mode nothing is computed there
        self.initial_outputs_from_inputs = b == 1
        fixed = ("parameter", "fixed")
        self.declare("spin_frequency", "Real", *fixed, "spin frequency seen by the sensors", "Hz")
        self.declare("shape_seed", "Integer", *fixed, "seed of the rough shape realisation")
        self.declare("noise_asd", "Real", *fixed, "sensor noise ASD", "m/sqrt(Hz)")
        self.declare("seed", "Integer", *fixed, "seed of the sensor noise and jitter draws")
        self.declare("sample_rate", "Real", *fixed, "sample rate; the communication step is its inverse", "Hz")
        if b == 1:
            self.declare_axes("p", "input", "continuous", "MC position relative to the housing", "m")
            self.declare_axes("attitude", "input", "continuous", "housing rotation vector", "rad")
        else:
            self.block_samples = b
            self.input_samples = -1
            self.samples = 0
            self.p_block = [0.0] * (3 * b)
            self.attitude_block = [0.0] * (3 * b)
            self.z_block = [0.0] * (b * n)
            self.declare_block_samples(b)
            self.declare_block_axes("p_block", b, "input", "continuous", "MC position relative to the housing", "m")
            self.declare_block_axes("attitude_block", b, "input", "continuous", "housing rotation vector", "rad")
            self.declare("input_samples", "Integer", "input", "discrete",
                         "samples the source of the block has stepped (-1: every step brings the next block)")
        for k in range(n):
            self.declare(f"z[{k + 1}]", "Real", "output", "discrete", f"output of sensor {k + 1}", "m",
                         attribute="z", index=k)
        self.declare("spin_phase", "Real", "output", "discrete", "true spin phase, wrapped to [-pi, pi)", "rad")
        self.declare("spin_frequency_true", "Real", "output", "discrete", "true spin frequency", "Hz")
        if b > 1:
            for j in range(b):
                for k in range(n):
                    self.declare(f"z_block[{j + 1},{k + 1}]", "Real", "output", "discrete",
                                 f"output of sensor {k + 1}, sample {j + 1} of the block", "m", attribute="z_block",
                                 index=j * n + k)
            self.declare("samples", "Integer", "output", "discrete", "samples computed so far")

    def initialise(self) -> None:
        scenario = load_scenario(self.resources / "scenario.toml")
        scenario = scenario.replace("spin", frequency=self.spin_frequency)
        scenario = scenario.replace("testmass", shape_seed=self.shape_seed)
        scenario = scenario.replace("sensors", noise_asd=self.noise_asd, sample_rate=self.sample_rate)
        scenario = scenario.replace("simulation", seed=self.seed)
        plant = Plant(scenario, attitude_input=True)
        if plant.n_sensors != len(self.z):
            raise ValueError(f"scenario: expected {len(self.z)} sensors (the FMU's outputs), got {plant.n_sensors}")
        if self._block > 1:
            self.check_block_samples(self._block)
            self.period = self._block / self.sample_rate
            self._plant = plant
            return
        self.period = 1.0 / self.sample_rate
        self._stepper = plant.sample_stepper()
        self._sample()

    def _sample(self) -> None:
        z, self.spin_phase, self.spin_frequency_true = self._stepper.step(self.p, self.attitude)
        self.z = z.tolist()

    def step(self, time: float, step: float) -> None:
        if self._block == 1:
            self.check_step(step, "plant steps one sample")
            self._sample()
            return
        b = self._block
        first = self.starts_period(step, f"plant steps a block of {b} samples (block_samples) a period")
        if not self.next_block(self.input_samples, self.samples, b, first):
            return
        p = np.ascontiguousarray(np.array(self.p_block).reshape(3, b).T)
        attitude = np.ascontiguousarray(np.array(self.attitude_block).reshape(3, b).T)
        chunk = self._plant.step(b, p=p, attitude=attitude)
        self.z_block = chunk.z.ravel().tolist()
        self.z = chunk.z[-1].tolist()
        self.spin_phase, self.spin_frequency_true = float(chunk.spin_phase[-1]), float(chunk.spin_frequency[-1])
        self.samples += b
