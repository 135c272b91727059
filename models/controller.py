"""Discrete linear controllers: the drag-free loop's control law as the FMU runs it.

:class:`DiscreteController` is x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k at a fixed
period, inputs u = p̂ (m, 3 axes) and outputs y = thrust commands (N, 3 axes) by default.
The design (python-control, issue 6) produces the matrices; this class runs them in the
library and inside ``MgrsController.fmu`` (``mgrs fmu build controller``), with the same
operations in both.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DiscreteController"]


@dataclass
class DiscreteController:
    """State-space controller at period ``dt`` [s]: A (n, n), B (n, m), C (p, n), D (p, m)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float

    def __post_init__(self) -> None:
        self.a, self.b, self.c, self.d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (self.a, self.b, self.c, self.d))
        n = self.a.shape[0]
        if self.a.shape != (n, n):
            raise ValueError(f"a: expected a square matrix, got shape {self.a.shape}")
        if self.b.shape[0] != n or self.c.shape[1] != n or self.d.shape != (self.c.shape[0], self.b.shape[1]):
            raise ValueError(f"b, c, d: expected shapes ({n}, m), (p, {n}), (p, m), got {self.b.shape}, "
                             f"{self.c.shape}, {self.d.shape}")
        if not all(np.all(np.isfinite(m)) for m in (self.a, self.b, self.c, self.d)):
            raise ValueError("a, b, c, d: expected finite entries")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt: expected a period > 0 s, got {self.dt!r}")
        self.state = np.zeros(n)

    @property
    def n_inputs(self) -> int:
        return self.b.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.c.shape[0]

    def reset(self) -> None:
        self.state = np.zeros(self.a.shape[0])

    def step(self, u: np.ndarray) -> np.ndarray:
        """Output for input ``u`` (m,) at this period, then advance the state."""
        u = np.asarray(u, dtype=float).reshape(self.n_inputs)
        y = self.c @ self.state + self.d @ u
        self.state = self.a @ self.state + self.b @ u
        return y

    @classmethod
    def from_statespace(cls, sys) -> "DiscreteController":
        """From a discrete python-control ``StateSpace`` (its ``dt`` must be a number)."""
        if not (isinstance(sys.dt, (int, float)) and not isinstance(sys.dt, bool) and sys.dt > 0):
            raise ValueError(f"dt: expected a discrete system with a numeric period, got {sys.dt!r}")
        return cls(sys.A, sys.B, sys.C, sys.D, float(sys.dt))

    def to_json(self) -> str:
        return json.dumps({"a": self.a.tolist(), "b": self.b.tolist(), "c": self.c.tolist(), "d": self.d.tolist(),
                           "dt": self.dt})

    @classmethod
    def from_json(cls, text: str) -> "DiscreteController":
        data = json.loads(text)
        missing = sorted({"a", "b", "c", "d", "dt"} - set(data))
        if missing:
            raise ValueError(f"controller: expected keys a, b, c, d, dt, missing {missing[0]!r}")
        return cls(data["a"], data["b"], data["c"], data["d"], float(data["dt"]))

    @classmethod
    def load(cls, path: str | Path) -> "DiscreteController":
        return cls.from_json(Path(path).read_text())
