"""The pass-through slave, ``MgrsPassThrough``: an FMU whose step does nothing but hand its
inputs to its outputs, built by the same exporter, native library and runtime as the
project's other FMUs. Timing a system of them measures what the FMI machinery of a host
costs per step (the floor of ``mgrs_fmu.runs.bench_loop``), without a model.

- **Parameters**: ``period`` [s] (fixed; the communication step, the build's).
- **Inputs** ``u[1]`` … ``u[n]``; **outputs** ``y[1]`` … ``y[n]``: after a step, y = the u
  held over it (n from the build, default 1).
"""

from __future__ import annotations

from ..slave import Slave

__all__ = ["PassThroughSlave"]


class PassThroughSlave(Slave):
    """A slave whose step copies its inputs to its outputs."""

    units = {"s": {"s": 1}}
    description = "Pass-through: a step copies the inputs to the outputs (the FMI machinery's floor)"

    def __init__(self, config, resources) -> None:
        super().__init__(config, resources)
        n = int(config.get("width", 1))
        self.period = float(config["period"])
        self.u = [0.0] * n
        self.y = [0.0] * n
        self.declare("period", "Real", "parameter", "fixed", "communication step", "s")
        for k in range(n):
            self.declare(f"u[{k + 1}]", "Real", "input", "continuous", f"input {k + 1}", attribute="u", index=k)
        for k in range(n):
            self.declare(f"y[{k + 1}]", "Real", "output", "discrete", f"input {k + 1} held over the last step",
                         attribute="y", index=k)

    def step(self, time: float, step: float) -> None:
        self.check_step(step, "pass-through steps its period")
        self.y = list(self.u)
