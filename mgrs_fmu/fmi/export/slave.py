"""What every FMU slave of the project is: its variables, its model's life cycle.

A slave is a thin adapter over an object of ``models/`` or ``estimators/``: it declares its
FMI variables over its own attributes (:meth:`Slave.declare`), builds the model from the
parameters in :meth:`Slave.initialise` and advances it in :meth:`Slave.step`. It knows
nothing of FMI versions, modes or status codes — :mod:`.runtime` does, for every slave and
both versions — so a slave can be created and stepped in a plain Python process, as the
tests do, and the same declaration writes the FMI 2.0 and the FMI 3.0 model description
(:mod:`.description`).

Only the standard library is imported here: the module runs inside every FMU, from the
FMU's own resources, before anything checks that the project's packages can be imported.

Notes:

- Getters and setters look the attribute up by name at each call, so an FMU state restored
  by replacing the slave's attributes (:meth:`Slave.get_state`) is seen by all of them.
- Value references are numbered in declaration order from 1 across all types (unique in
  both versions; 0 is FMI 3.0's ``time``).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from typing import Any

__all__ = ["Slave", "StepRefused", "Variable"]

#: relative tolerance of a communication step against the slave's period: rounding only
STEP_RTOL = 1e-9

_TYPES = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


class StepRefused(Exception):
    """A communication step the slave does not take; the message says why."""


@dataclass(frozen=True)
class Variable:
    """One FMI variable over the slave attribute ``attribute`` (element ``index`` of it when
    that is a list).

    ``type``: Real, Integer, Boolean or String (FMI 3.0: Float64, Int32, Boolean, String);
    ``causality``: parameter, input or output; ``variability``: fixed, tunable, discrete or
    continuous; ``unit``: a name from the slave's :attr:`Slave.units`; ``allow_nan``: an
    input that takes NaN (a missing sample).
    """

    name: str
    type: str
    causality: str
    variability: str
    description: str
    attribute: str
    index: int | None = None
    unit: str | None = None
    allow_nan: bool = False
    value_reference: int = 0

    @property
    def initial(self) -> str | None:
        """FMI ``initial``: outputs are calculated (no start value), the rest exact."""
        return "calculated" if self.causality == "output" else "exact"


class Slave:
    """Base of the project's FMU slaves.

    Parameters
    ----------
    config : dict
        The build's settings (start values, layout…), JSON data stored in the FMU.
    resources : Path
        The FMU's resource directory (files the build put there, e.g. a scenario).
    """

    #: unit name → SI base-unit exponents (empty: named only, e.g. m/sqrt(Hz))
    units: dict[str, dict[str, int]] = {}
    description: str = ""
    author: str = "mgrs-fmu"
    #: the communication step the slave takes [s], or None to take any (see :meth:`check_step`)
    period: float | None = None
    #: whether the outputs at initialisation are computed from the inputs (the plant's sample
    #: 0); False: they are start values or the model's initial state, which the model
    #: description says (``dependencies=""``), so a master sees no algebraic loop through them
    initial_outputs_from_inputs: bool = False

    def __init__(self, config: dict[str, Any], resources: str | Path) -> None:
        self.config = config
        self.resources = Path(resources)
        self.variables: list[Variable] = []
        self._substep = 0  # communication steps since the start of the period (:meth:`starts_period`)

    # ---- declaration ----
    def declare(self, name: str, type: str, causality: str, variability: str, description: str,
                unit: str | None = None, *, attribute: str | None = None, index: int | None = None,
                allow_nan: bool = False) -> None:
        """Declare the variable ``name`` over ``attribute`` (default: ``name``)."""
        if type not in _TYPES:
            raise ValueError(f"type: expected one of {', '.join(_TYPES)}, got {type!r}")
        if unit is not None and unit not in self.units:
            raise ValueError(f"unit: expected one of {', '.join(self.units)} (the slave's units), got {unit!r}")
        self.variables.append(Variable(name, type, causality, variability, description, attribute or name, index,
                                       unit, allow_nan, len(self.variables) + 1))

    def declare_axes(self, stem: str, causality: str, variability: str, description: str,
                     unit: str | None = None) -> None:
        """Declare Real ``stem.x``, ``stem.y``, ``stem.z`` over the 3-list attribute ``stem``."""
        for i, axis in enumerate("xyz"):
            self.declare(f"{stem}.{axis}", "Real", causality, variability, f"{description}, {axis}", unit,
                         attribute=stem, index=i)

    def declare_block_axes(self, stem: str, samples: int, causality: str, variability: str, description: str,
                           unit: str | None = None) -> None:
        """Declare Real ``stem.x[j]``, ``stem.y[j]``, ``stem.z[j]`` (j = 1 … ``samples``: sample j of
        a block) over the flat list attribute ``stem``, axis by axis (x's samples, then y's, then
        z's: the (3, samples) array in row order)."""
        for a, axis in enumerate("xyz"):
            for j in range(samples):
                self.declare(f"{stem}.{axis}[{j + 1}]", "Real", causality, variability,
                             f"{description}, {axis}, sample {j + 1} of the block", unit, attribute=stem,
                             index=a * samples + j)

    def declare_block_samples(self, samples: int) -> None:
        """Declare the fixed Integer parameter ``block_samples`` (over the attribute of that name):
        the samples one communication step moves, fixed by the build (its block variables)."""
        self.declare("block_samples", "Integer", "parameter", "fixed",
                     f"samples per communication step; the build's {samples} (the block variables are declared "
                     "for it)")

    def check_block_samples(self, samples: int) -> None:
        """Refuse a ``block_samples`` parameter other than the build's ``samples`` (ValueError)."""
        if self.block_samples != samples:
            raise ValueError(f"block_samples: expected the build's {samples} (the FMU's block variables are "
                             f"declared for it), got {self.block_samples!r}")

    @staticmethod
    def next_block(input_samples: int, done: int, samples: int, period_start: bool = True) -> bool:
        """Whether the input block held over this step is new: the source has stepped ``done`` +
        ``samples`` samples (True) or still ``done`` (False: an engine with a step of delay per
        connection has not passed the source's first block yet, or the step is one of several
        in the block's period and the block has not come yet or was taken); ``input_samples``
        < 0 (not connected): every period brings the next block, on the step that starts it
        (``period_start``, :meth:`starts_period`). Any other count raises ValueError."""
        if input_samples < 0:
            return period_start
        if input_samples == done + samples:
            return True
        if input_samples == done:
            return False
        raise ValueError(f"input_samples: expected {done} (no new block) or {done + samples} (the next block of "
                         f"{samples} samples), got {input_samples!r}: a block was skipped or sent twice")

    def getter(self, variable: Variable) -> Callable[[], Any]:
        """A function that returns ``variable``'s value (as its FMI type)."""
        convert, attribute, index = _TYPES[variable.type], variable.attribute, variable.index
        if index is None:
            return lambda: convert(getattr(self, attribute))
        return lambda: convert(getattr(self, attribute)[index])

    def setter(self, variable: Variable) -> Callable[[Any], None]:
        """A function that sets ``variable``; a non-finite Real (NaN allowed where
        ``allow_nan``) raises ValueError naming it, and the value is not taken."""
        convert, attribute, index, name = _TYPES[variable.type], variable.attribute, variable.index, variable.name
        real, allow_nan = variable.type == "Real", variable.allow_nan

        def put(value: Any) -> None:
            value = convert(value)
            if real and not (math.isfinite(value) or (allow_nan and math.isnan(value))):
                raise ValueError(f"{name}: expected a finite value, got {value!r}")
            if index is None:
                setattr(self, attribute, value)
            else:
                getattr(self, attribute)[index] = value
        return put

    def get(self, variable: Variable) -> Any:
        return self.getter(variable)()

    def set(self, variable: Variable, value: Any) -> None:
        self.setter(variable)(value)

    # ---- life cycle: what a slave implements ----
    def initialise(self) -> None:
        """Build the model from the parameters (at exitInitializationMode); raise
        ValueError naming a parameter that is out of range."""

    def step(self, time: float, step: float) -> None:
        """Advance one communication step from ``time`` [s]; raise :class:`StepRefused`."""

    def reset(self) -> None:
        """Back to the state after instantiation, parameters at their start values too (as
        fmi2Reset and fmi3Reset say)."""
        self.__dict__.update(type(self)(self.config, self.resources).__dict__)

    # ---- helpers ----
    def check_step(self, step: float, what: str) -> None:
        """Refuse ``step`` unless it is :attr:`period` up to rounding (relative 1e-9)."""
        if self.period is not None and not math.isclose(step, self.period, rel_tol=STEP_RTOL, abs_tol=0.0):
            raise StepRefused(f"communication step {step!r} s refused: this {what}, "
                              f"period {self.period!r} s (a step equal to it within a relative {STEP_RTOL:g})")

    def starts_period(self, step: float, what: str) -> bool:
        """Whether this step is the first of one of the slave's periods, with :meth:`substeps`
        steps a period (the first step after initialisation starts the first); counts the step.
        A step that does not divide :attr:`period` raises :class:`StepRefused`."""
        ratio = self.substeps(step, what)
        first = self._substep == 0
        self._substep = (self._substep + 1) % ratio
        return first

    def substeps(self, step: float, what: str) -> int:
        """period/step when it is a whole number >= 1 (a step that divides the period, up to
        rounding); otherwise :class:`StepRefused`."""
        ratio = self.period / step if step > 0 else 0.0
        whole = round(ratio)
        if whole >= 1 and math.isclose(ratio, whole, rel_tol=STEP_RTOL, abs_tol=0.0):
            return int(whole)
        raise StepRefused(f"communication step {step!r} s refused: this {what}, period = {self.period!r} s, "
                          "and a step must divide it")

    # ---- FMU state: everything the slave holds but its declaration ----
    _NOT_STATE = ("config", "resources", "variables")

    def get_state(self) -> dict[str, Any]:
        return copy.deepcopy({k: v for k, v in self.__dict__.items() if k not in self._NOT_STATE})

    def set_state(self, state: dict[str, Any]) -> None:
        self.__dict__.update(copy.deepcopy(state))
