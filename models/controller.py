"""Discrete linear controllers: the drag-free loop's control law as the FMU runs it.

:class:`DiscreteController` is x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k at a fixed
period, inputs u = p̂ (m, 3 axes) and outputs y = thrust commands (N, 3 axes) by default.
With a ``start`` matrix X the first step after a reset begins from x = X u instead of 0: a
bumpless start, the state the law would hold had its input stood at that first u for ever
with its integral action empty (a controller that differentiates would otherwise answer the
first input, a step from 0, with its whole high-frequency gain).
The design (python-control, models.dragfree) produces the matrices; this class runs them in the
library and inside ``MgrsController.fmu`` (``mgrs fmu build controller``), with the same
operations in both.

:class:`HeldController` is the sample-and-hold around it that both run: called once per
communication step, with ``ratio`` communication steps per controller period, it updates
the output on the first step of a period and holds it over the rest; with
``hold_without_new_input`` it also holds (output and state) through a period whose input
count has not changed since the last update, e.g. an estimator dropout.

This module imports nothing else of the project: the controller FMU bundles it alone.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .validation import (
    InputShapeError,
    InputTypeError,
    fail,
    integer,
    positive,
    real_array,
)

__all__ = ["DiscreteController", "HeldController"]


@dataclass
class DiscreteController:
    """State-space controller x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k at period ``dt``.

    Attributes
    ----------
    a, b, c, d : ndarray, shapes (n, n), (n, m), (p, n), (p, m)
        The matrices [SI, from u = p̂ in m to y = thrust in N by default].
    dt : float
        Period [s].
    start : ndarray, shape (n, m), or None
        X of the bumpless start (see the module notes); None: the first step starts from 0.
    state : ndarray, shape (n,)
        x_k, zero at construction.
    started : bool
        Whether a step has run since construction or the last :meth:`reset`.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float
    start: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.a, self.b, self.c, self.d = (np.atleast_2d(real_array(name, m)) for name, m in
                                          (("a", self.a), ("b", self.b), ("c", self.c), ("d", self.d)))
        n = self.a.shape[0]
        if self.a.shape != (n, n):
            fail("a", "a square matrix", f"shape {self.a.shape}", InputShapeError, shown=True)
        if self.b.shape[0] != n or self.c.shape[1] != n or self.d.shape != (self.c.shape[0], self.b.shape[1]):
            fail("b, c, d", f"shapes ({n}, m), (p, {n}), (p, m)",
                 f"{self.b.shape}, {self.c.shape}, {self.d.shape}", InputShapeError, shown=True)
        positive("dt", self.dt, "s")
        if self.start is not None:
            self.start = np.atleast_2d(real_array("start", self.start))
            if self.start.shape != self.b.shape:
                fail("start", f"shape {self.b.shape} (that of b)", f"shape {self.start.shape}", InputShapeError,
                     shown=True)
        self.reset()

    @property
    def n_inputs(self) -> int:
        return self.b.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.c.shape[0]

    def reset(self) -> None:
        self.state = np.zeros(self.a.shape[0])
        self.started = False

    def step(self, u: np.ndarray) -> np.ndarray:
        """Output for input ``u`` (m,) at this period, then advance the state (the first
        step after a reset starts from ``start @ u`` when there is a ``start``)."""
        u = np.asarray(u, dtype=float).reshape(self.n_inputs)
        if not self.started and self.start is not None:
            self.state = self.start @ u
        self.started = True
        y = self.c @ self.state + self.d @ u
        self.state = self.a @ self.state + self.b @ u
        return y

    @classmethod
    def from_statespace(cls, sys) -> DiscreteController:
        """From a discrete python-control ``StateSpace`` (its ``dt`` must be a number)."""
        if isinstance(sys.dt, bool) or not isinstance(sys.dt, (int, float)):
            fail("dt", "a discrete system with a numeric period [s]", sys.dt, InputTypeError)
        positive("dt", sys.dt, "s")
        return cls(sys.A, sys.B, sys.C, sys.D, float(sys.dt))

    def to_json(self) -> str:
        data = {"a": self.a.tolist(), "b": self.b.tolist(), "c": self.c.tolist(), "d": self.d.tolist(), "dt": self.dt}
        if self.start is not None:
            data["start"] = self.start.tolist()
        return json.dumps(data)

    @classmethod
    def from_json(cls, text: str) -> DiscreteController:
        data = json.loads(text)
        missing = sorted({"a", "b", "c", "d", "dt"} - set(data))
        if missing:
            fail("controller", "keys a, b, c, d, dt", f"no {missing[0]!r} (missing {missing[0]!r})", shown=True)
        return cls(data["a"], data["b"], data["c"], data["d"], float(data["dt"]), data.get("start"))

    @classmethod
    def load(cls, path: str | Path) -> DiscreteController:
        return cls.from_json(Path(path).read_text())


class HeldController:
    """A :class:`DiscreteController` sampled and held at its period ``controller.dt``.

    Parameters
    ----------
    controller : DiscreteController
        The control law, stepped once per update (its state is owned from here on:
        :meth:`reset` resets it).
    hold_without_new_input : bool
        Also hold through a period whose ``input_count`` equals the one of the last update
        (keyword-only; default False: every period updates).

    Attributes
    ----------
    updated : bool
        Whether the latest :meth:`substep` computed a new output.

    Notes
    -----
    :meth:`substep` is called once per communication step, ``ratio`` steps per period. On
    the first step of a period (one in ``ratio``, starting with the first call after
    :meth:`reset`), unless ``hold_without_new_input`` and ``input_count`` is unchanged
    since the last update, the output becomes ``controller.step(u)`` and ``input_count``
    is remembered; otherwise the output is held. Before the first update the output is 0
    and the remembered count is 0, so with ``hold_without_new_input`` the first update
    waits for a count other than 0.
    """

    def __init__(self, controller: DiscreteController, *, hold_without_new_input: bool = False) -> None:
        if not isinstance(controller, DiscreteController):
            fail("controller", "a DiscreteController", type(controller).__name__, InputTypeError, shown=True)
        self.controller = controller
        self.hold_without_new_input = bool(hold_without_new_input)
        self.reset()

    def reset(self) -> None:
        """Back to the start: controller state 0, output 0, no update yet."""
        self.controller.reset()
        self._y = np.zeros(self.controller.n_outputs)
        self._count = 0  # communication steps since the start of the period
        self._last_input_count = 0
        self.updated = False

    @property
    def output(self) -> np.ndarray:
        """The held output (p,) in the controller's output units (a copy)."""
        return self._y.copy()

    @property
    def last_input_count(self) -> int:
        """``input_count`` of the last update (0 before the first) [1]."""
        return self._last_input_count

    def substep(self, u: np.ndarray, input_count: int = 0, *, ratio: int = 1) -> np.ndarray:
        """One communication step: the output held over it.

        Parameters
        ----------
        u : numpy.ndarray
            (m,) input held over this step, in the controller's input units (read only
            when the output updates).
        input_count : int
            Inputs produced so far by their source [1] (e.g. the estimator's estimate count).
        ratio : int
            Communication steps per controller period [1], >= 1 (keyword-only; the FMU's
            period / communication step).

        Returns
        -------
        numpy.ndarray
            (p,) the output over this step (a copy). :attr:`updated` says whether it is new.

        Raises
        ------
        ValueError
            ``ratio`` not an integer >= 1.
        """
        integer("ratio", ratio, minimum=1)
        self.updated = False
        if self._count == 0 and (not self.hold_without_new_input or input_count != self._last_input_count):
            self._y = self.controller.step(u)
            self._last_input_count = input_count
            self.updated = True
        self._count = (self._count + 1) % ratio
        return self._y.copy()
