"""The spacecraft slave, ``MgrsSpacecraft``: TM–housing relative motion under thrust and
disturbances, and the housing attitude (:class:`models.spacecraft.SpacecraftStepper`).

- **Parameters** (fixed): the :class:`~models.spacecraft.SpacecraftParameters` fields,
  ``srp_direction.x/y/z``, ``seed`` and ``sample_rate`` [Hz].
- **Input** ``thrust.x/y/z`` [N], clipped to ±thrust_max (``saturated_steps`` counts the
  steps that clipped). **Outputs** ``p.x/y/z`` [m], the TM mass centre relative to the
  housing (at rest at 0 at the start), and ``attitude.x/y/z`` [rad].
- The step that ends at t_{i+1} applies the command held over it with disturbance sample i
  (exact ZOH) and outputs p(t_{i+1}) and attitude sample i + 1: the library's numbers for
  the same seed.
- **Block mode** (built with ``block_samples`` = N > 1): the communication step is N/fs and
  moves N samples with the command held over it (``SpacecraftStepper.step_chunk``, as the
  library drag-free loop steps a control period); besides the outputs above (at the step's
  end) it outputs the block, ``p_block.x[j]`` … (p at the end of sample j, j = 1 … N) and
  ``attitude_block.x[j]`` … (attitude sample j − 1 of the block, at its start: the pairs the
  library loop hands the plant), and ``samples``, the samples stepped so far (a plant in
  block mode takes it as ``input_samples`` to tell a new block from a repeated one). A
  communication step may divide the block's period N/fs (the staged loop of
  :mod:`mgrs_fmu.runs.loop_fmu`): the block moves in the first step of each period, under
  the command held over that step, and the outputs are held over the others.
"""

from __future__ import annotations

from models.spacecraft import SpacecraftParameters, SpacecraftStepper

from ..slave import Slave

__all__ = ["SpacecraftSlave", "REAL_PARAMETERS"]

#: (name, unit, description) of the Real parameters, the SpacecraftParameters fields
REAL_PARAMETERS = [("mass", "kg", "spacecraft mass"),
                   ("stiffness", "1/s2", "parasitic TM-housing stiffness per unit TM mass"),
                   ("thrust_max", "N", "thrust limit per axis"), ("srp_force", "N", "mean solar radiation pressure force"),
                   ("srp_relative_asd", "1/sqrt(Hz)", "relative ASD of its fluctuation"),
                   ("thruster_asd", "N/sqrt(Hz)", "thruster noise ASD per axis"),
                   ("tm_acceleration_asd", "m/(s2.sqrt(Hz))", "TM acceleration noise ASD"),
                   ("attitude_asd", "rad/sqrt(Hz)", "attitude jitter ASD per axis"),
                   ("attitude_corner", "Hz", "attitude jitter roll-off frequency (0: white)")]


class SpacecraftSlave(Slave):
    """Spacecraft: MC position p relative to the housing and the housing attitude."""

    units = {"m": {"m": 1}, "N": {"kg": 1, "m": 1, "s": -2}, "kg": {"kg": 1}, "1/s2": {"s": -2},
             "rad": {"rad": 1}, "Hz": {"s": -1}, "1/sqrt(Hz)": {}, "N/sqrt(Hz)": {}, "m/(s2.sqrt(Hz))": {},
             "rad/sqrt(Hz)": {}}
    description = "Drag-free spacecraft: TM-housing relative motion under thrust and disturbances, attitude jitter"

    def __init__(self, config, resources) -> None:
        super().__init__(config, resources)
        start = config["start"]
        for name, _, _ in REAL_PARAMETERS:
            setattr(self, name, float(start[name]))
        self.srp_direction = [float(v) for v in start["srp_direction"]]
        self.seed = int(start["seed"])
        self.sample_rate = float(start["sample_rate"])
        self.thrust = [0.0, 0.0, 0.0]
        self.p = [0.0, 0.0, 0.0]
        self.attitude = [0.0, 0.0, 0.0]
        self.saturated_steps = 0
        self._stepper = None
        n = self._block = int(config.get("block_samples", 1))
        if n > 1:
            self.block_samples = n
            self.samples = 0
            self.p_block = [0.0] * (3 * n)
            self.attitude_block = [0.0] * (3 * n)
        for name, unit, text in REAL_PARAMETERS:
            self.declare(name, "Real", "parameter", "fixed", text, unit)
        self.declare_axes("srp_direction", "parameter", "fixed", "direction of the solar pressure force")
        self.declare("seed", "Integer", "parameter", "fixed", "seed of the disturbance and attitude draws")
        self.declare("sample_rate", "Real", "parameter", "fixed", "sample rate; the communication step is its inverse",
                     "Hz")
        self.declare_axes("thrust", "input", "continuous", "thrust command (limited to +-thrust_max)", "N")
        self.declare_axes("p", "output", "discrete", "TM mass centre relative to the housing", "m")
        self.declare_axes("attitude", "output", "discrete", "housing rotation vector", "rad")
        self.declare("saturated_steps", "Integer", "output", "discrete", "steps in which a thrust command was clipped")
        if n > 1:
            self.declare_block_samples(n)
            self.declare_block_axes("p_block", n, "output", "discrete",
                                    "TM mass centre relative to the housing at the end of the sample", "m")
            self.declare_block_axes("attitude_block", n, "output", "discrete",
                                    "housing rotation vector at the start of the sample", "rad")
            self.declare("samples", "Integer", "output", "discrete", "samples stepped so far")

    def initialise(self) -> None:
        values = {name: getattr(self, name) for name, _, _ in REAL_PARAMETERS}
        parameters = SpacecraftParameters(srp_direction=tuple(self.srp_direction), **values)
        if not (self.sample_rate > 0):
            raise ValueError(f"sample_rate: expected > 0 Hz, got {self.sample_rate!r}")
        if self._block > 1:
            self.check_block_samples(self._block)
        self.period = self._block / self.sample_rate
        self._stepper = SpacecraftStepper(parameters, self.sample_rate, seed=self.seed)
        self._publish()

    def _publish(self) -> None:
        s = self._stepper
        self.p = [float(v) for v in s.p]
        self.attitude = [float(v) for v in s.attitude]
        self.saturated_steps = int(s.saturated_steps)

    def step(self, time: float, step: float) -> None:
        if self._block == 1:
            self.check_step(step, "spacecraft steps one sample")
            self._stepper.step(self.thrust)
        else:
            if not self.starts_period(step, f"spacecraft steps a block of {self._block} samples (block_samples) "
                                      "a period"):
                return  # a later step of the block's period: the block is out, the outputs held
            moved = self._stepper.step_chunk(self.thrust, self._block)
            self.p_block = moved.p.T.ravel().tolist()
            self.attitude_block = moved.attitude.T.ravel().tolist()
            self.samples = int(self._stepper.index)
        self._publish()
