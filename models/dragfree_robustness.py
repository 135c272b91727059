"""The drag-free loop's margins over what is not known (``mgrs dragfree --robustness``).

A designed loop (:func:`models.dragfree.design`) is checked with the controller fixed and
the plant and the measurement delay off their design values, over a box:

- the spacecraft mass by a factor (the controller's M wrong by that much),
- the parasitic stiffness ω_s² [1/s²] over a range (it moves with the electrode voltages),
- the estimator's latency by a factor (it moves with the block length, the output filter and
  the co-simulation master), plus a latency a co-simulation master adds [s].

Each parameter takes ``points`` values spread evenly over its range, its ends and its design
value among them, and every combination is a point of the grid (so the box's corners and the
nominal plant are in it). At each point the margins are those of :func:`models.dragfree.margins`
of the discrete loop :func:`models.dragfree.loop_transfer`; the worst gain and phase margins,
and where they are, sum the box up.

:func:`draw_plants` draws points uniformly in the box, for a Monte Carlo of the closed loop
(``mgrs dragfree --robustness --monte-carlo``, :mod:`mgrs_fmu.runs.loop_robustness`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from .dragfree import DragFreeDesign, loop_transfer, margins
from .spacecraft import SpacecraftParameters, linear_plant

__all__ = ["RobustnessBox", "BoxMargins", "box_from_table", "draw_plants", "margins_over_box"]


@dataclass(frozen=True)
class RobustnessBox:
    """The ranges a loop must hold its margins over.

    Attributes
    ----------
    mass_factor : tuple of float
        (low, high) factors on the design mass [1].
    stiffness : tuple of float
        (low, high) parasitic stiffness ω_s² [1/s²] (negative: destabilising).
    latency_factor : tuple of float
        (low, high) factors on the designed measurement latency [1].
    added_latency : float
        Latency a co-simulation master adds on top [s].
    points : int
        Values per parameter, ends included (at least 2).
    """

    mass_factor: tuple[float, float] = (0.5, 1.5)
    stiffness: tuple[float, float] = (-4e-6, 1e-6)
    latency_factor: tuple[float, float] = (0.5, 1.5)
    added_latency: float = 0.0
    points: int = 5


_RANGES = {"mass_factor": "0 < low <= high", "stiffness": "low <= high", "latency_factor": "0 <= low <= high"}


def box_from_table(table: dict, where: str = "robustness") -> RobustnessBox:
    """A :class:`RobustnessBox` from a TOML table (missing keys keep the defaults); a bad key
    or value is a ValueError naming ``where.key`` and what is expected."""
    known = set(_RANGES) | {"added_latency", "points"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ValueError(f"{where}.{unknown[0]}: unknown key; expected one of {', '.join(sorted(known))}")
    values: dict[str, object] = {}
    for key, rule in _RANGES.items():
        if key in table:
            values[key] = _range(f"{where}.{key}", table[key], rule)
    if "added_latency" in table:
        value = table["added_latency"]
        if not _number(value) or value < 0:
            raise ValueError(f"{where}.added_latency: expected a number >= 0 s, got {value!r}")
        values["added_latency"] = float(value)
    if "points" in table:
        value = table["points"]
        if isinstance(value, bool) or not isinstance(value, int) or value < 2:
            raise ValueError(f"{where}.points: expected an integer >= 2, got {value!r}")
        values["points"] = value
    return RobustnessBox(**values)


def _number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _range(name: str, value: object, rule: str) -> tuple[float, float]:
    ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(_number(v) for v in value)
    if ok:
        low, high = float(value[0]), float(value[1])
        ok = low <= high and (not rule.startswith("0 <") or low > 0) and (not rule.startswith("0 <=") or low >= 0)
    if not ok:
        raise ValueError(f"{name}: expected [low, high] with {rule}, got {value!r}")
    return low, high


@dataclass(frozen=True)
class BoxMargins:
    """The margins of a loop over a :class:`RobustnessBox`.

    Attributes
    ----------
    rows : list of dict
        One per grid point: ``mass_factor``, ``stiffness`` [1/s²], ``latency`` [s] and the
        margins of :func:`models.dragfree.margins` there.
    nominal : dict
        The margins at the design point (with the master's added latency).
    worst_gain : dict
        The row of the smallest gain margin (an unstable point first).
    worst_phase : dict
        The row of the smallest phase margin (an unstable point first).
    """

    rows: list[dict]
    nominal: dict
    worst_gain: dict
    worst_phase: dict

    @property
    def unstable(self) -> list[dict]:
        """The grid points whose closed loop is unstable."""
        return [row for row in self.rows if not row["stable"]]


def _axis(low: float, high: float, nominal: float, points: int) -> list[float]:
    """``points`` values over [low, high], ends included, with ``nominal`` where it is inside."""
    values = set(np.linspace(low, high, points).tolist())
    if low <= nominal <= high:
        values.add(nominal)
    return sorted(values)


def margins_over_box(loop: DragFreeDesign, parameters: SpacecraftParameters, box: RobustnessBox) -> BoxMargins:
    """The margins of ``loop`` (designed for ``parameters`` and ``loop.delay``) at every point
    of ``box``'s grid, with the controller as designed."""
    masses = _axis(*box.mass_factor, 1.0, box.points)
    stiffnesses = _axis(*box.stiffness, parameters.stiffness, box.points)
    latencies = _axis(*box.latency_factor, 1.0, box.points)
    added = box.added_latency
    rows = [_row(loop, parameters, m, k, loop.delay * f + added)
            for m, k, f in itertools.product(masses, stiffnesses, latencies)]
    nominal = _row(loop, parameters, 1.0, parameters.stiffness, loop.delay + added)
    return BoxMargins(rows, nominal, min(rows, key=lambda r: (r["stable"], r["gain_margin_db"])),
                      min(rows, key=lambda r: (r["stable"], r["phase_margin_deg"])))


def _row(loop: DragFreeDesign, parameters: SpacecraftParameters, mass_factor: float, stiffness: float,
         latency: float) -> dict:
    """The margins of ``loop`` with the mass by ``mass_factor``, ``stiffness`` and ``latency``."""
    plant = linear_plant(replace(parameters, mass=parameters.mass * mass_factor, stiffness=stiffness))
    return {"mass_factor": mass_factor, "stiffness": stiffness, "latency": latency,
            **margins(loop_transfer(loop.discrete, plant, loop.dt, latency))}


def draw_plants(box: RobustnessBox, count: int, seed: int) -> list[dict[str, float]]:
    """``count`` points drawn uniformly and independently in ``box`` from ``seed``: each a dict
    of ``mass_factor`` [1], ``stiffness`` [1/s²] and ``latency_factor`` [1]."""
    rng = np.random.default_rng(seed)
    ranges = (box.mass_factor, box.stiffness, box.latency_factor)
    return [{"mass_factor": float(rng.uniform(*ranges[0])), "stiffness": float(rng.uniform(*ranges[1])),
             "latency_factor": float(rng.uniform(*ranges[2]))} for _ in range(count)]
