"""The controller slave, ``MgrsController``: a discrete linear controller
(:class:`models.controller.DiscreteController`) with sample and hold
(:class:`models.controller.HeldController`).

- **Parameters**: ``period`` [s] (the controller's; fixed by the build),
  ``hold_without_new_input`` (hold the output and the state through a period whose
  ``input_count`` has not changed since the last update: an estimator dropout).
- **Inputs**: the build's (default ``p_hat.x/y/z`` [m]) and ``input_count`` (e.g. the
  estimator's ``estimates``). **Outputs**: the build's (default ``thrust.x/y/z`` [N]).
- A communication step may divide the period (1 ms in a 1 kHz system): the output changes
  only on the first step of each period (the step that starts at t_k = k·period, from the
  input held over it) and is held over the rest. The input at the start of a period is the
  same in a Gauss–Seidel master and in an engine with one step of delay per connection
  (libcosim), so both see an estimate that arrives on the period boundary.
- ``offset`` [s] (fixed, default 0, in [0, period), a whole number of steps) shifts the
  periods: they start at offset + k·period, and the output is 0 before the first. The
  staged drag-free loop (:mod:`mgrs_fmu.runs.loop_fmu`) puts the update in the last step of
  each period, after the estimator's step, so that the command is out at the period's end.
"""

from __future__ import annotations

from models.controller import DiscreteController, HeldController

from ..slave import Slave, StepRefused

__all__ = ["ControllerSlave"]


class ControllerSlave(Slave):
    """Discrete linear controller x' = A x + B u, y = C x + D u."""

    units = {"m": {"m": 1}, "N": {"kg": 1, "m": 1, "s": -2}, "s": {"s": 1}}
    description = "Drag-free controller: thrust commands from the estimated MC position (discrete state space)"

    def __init__(self, config, resources) -> None:
        super().__init__(config, resources)
        inputs, outputs = config["inputs"], config["outputs"]
        self.units = {**self.units, **{unit: {} for _, unit in inputs + outputs if unit not in self.units}}
        self.u = [0.0] * len(inputs)
        self.y = [0.0] * len(outputs)
        self.period = float(config["period"])
        self.hold_without_new_input = bool(config["hold"])
        self.offset = float(config.get("offset", 0.0))
        self.input_count = 0
        self._held = None
        self.declare("period", "Real", "parameter", "fixed", "controller period; the communication step divides it",
                     "s")
        self.declare("hold_without_new_input", "Boolean", "parameter", "fixed",
                     "hold the output and the state through a period whose input_count has not changed since "
                     "the last update (an estimator dropout)")
        self.declare("offset", "Real", "parameter", "fixed",
                     "start of the first period: the output updates on the steps that start at offset + k period "
                     "and is 0 before", "s")
        self.declare("input_count", "Integer", "input", "discrete",
                     "number of estimates produced so far by the source of the inputs")
        for i, (name, unit) in enumerate(inputs):
            self.declare(name, "Real", "input", "continuous", f"controller input {name}", unit, attribute="u",
                         index=i)
        for i, (name, unit) in enumerate(outputs):
            self.declare(name, "Real", "output", "discrete", f"controller output {name}", unit, attribute="y",
                         index=i)

    def initialise(self) -> None:
        controller = DiscreteController.load(self.resources / "controller.json")
        if abs(self.period - controller.dt) > 1e-12 * controller.dt:
            raise ValueError(f"period: expected the controller's {controller.dt!r} s, got {self.period!r}")
        if not (0.0 <= self.offset < self.period):
            raise ValueError(f"offset: expected 0 <= offset < period ({self.period!r} s), got {self.offset!r} s")
        self._held = HeldController(controller, hold_without_new_input=self.hold_without_new_input)
        self.y = [0.0] * len(self.y)  # no command before the first step

    def step(self, time: float, step: float) -> None:
        ratio = self.substeps(step, "controller runs at its design period")
        if self.offset:
            steps = self.offset / step
            if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                raise StepRefused(f"communication step {step!r} s refused: the offset {self.offset!r} s is not a "
                                  "whole number of steps")
            if time < self.offset - 0.5 * step:
                return  # before the first period: the output stays 0
        self.y = self._held.substep(self.u, self.input_count, ratio=ratio).tolist()
