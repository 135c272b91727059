"""The drag-free file and its configuration (``mgrs dragfree``, :mod:`.loop`).

A drag-free file (TOML)::

    plant_scenario = "paper.toml"   # the plant's scenario, relative to this file
    duration = 10000.0              # s
    seed = 1                        # plant noise; the spacecraft disturbances use seed + 1000
    spin_frequency = 10.0           # Hz, instead of the plant scenario's (optional)

    [spacecraft]                    # models.spacecraft.SpacecraftParameters fields
    mass = 480.0
    attitude_asd = 30e-6            # rad/√Hz, the attitude jitter fed to the plant
    attitude_corner = 1.0           # Hz

    [loop]
    estimator = "kf"                # or "ls" (the paper's Sec. VII batch LS, one row a batch)
    crossover = 0.1                 # Hz
    block_duration = 0.1            # s: Kalman phase-measurement block, or the LS batch
    attenuation = 60.0              # dB, the Kalman output filter
    output_rate = 10.0              # Hz, the Kalman rows = the control rate (LS: 1/block)
    dropouts = [[3000.0, 60.0]]     # [start, length] s: estimator rows lost, command held
    settle = 200.0                  # s left out of the figures (at most half the run)

    [robustness]                    # the box of ``mgrs dragfree --robustness`` (these are the defaults)
    mass_factor = [0.5, 1.5]        # factors on the mass
    stiffness = [-4e-6, 1e-6]       # 1/s^2
    latency_factor = [0.5, 1.5]     # factors on the estimator's latency
    added_latency = 0.0             # s, a co-simulation master's own
    points = 5                      # values per parameter, ends included

The estimator names are those of ``mgrs estimate`` and the estimate files' ``method``
(:data:`estimators.METHODS`): ``kf`` and ``ls``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from estimators import METHODS
from estimators.choices import ATTITUDE_MODES
from estimators.dropouts import DropoutSchedule
from models.dragfree_robustness import RobustnessBox, box_from_table
from models.scenario import Scenario
from models.spacecraft import SpacecraftParameters

from ..io.tomlfiles import named_scenario, read_toml, refuse_unknown

__all__ = ["DragFreeConfig", "load_dragfree"]

_LOOP_KEYS = {"estimator", "crossover", "block_duration", "attenuation", "output_rate", "dropouts", "settle", "attitude"}


@dataclass
class DragFreeConfig:
    """What :func:`run_dragfree` runs (see the module notes).

    Attributes
    ----------
    scenario : models.scenario.Scenario
        The plant's scenario (its attitude jitter must be 0: the spacecraft's is used).
    duration : float
        Simulated time [s].
    spacecraft : models.spacecraft.SpacecraftParameters
        The spacecraft: mass, disturbances, thrust limit, attitude jitter.
    estimator : str
        ``"kf"`` (Kalman filter) or ``"ls"`` (batch least squares).
    crossover : float
        Unity-gain frequency of the loop [Hz].
    block_duration : float
        Kalman phase-measurement block, or the LS batch [s].
    attenuation : float
        Stop-band attenuation of the Kalman output filter [dB].
    output_rate : float
        Kalman rows per second = control rate [Hz] (LS: 1/block_duration).
    dropouts : estimators.dropouts.DropoutSchedule
        Stretches in which the estimator's rows are lost and the command is held; given as
        [start, length] pairs [s] or a schedule.
    settle : float
        Time left out of the figures [s] (at most half the run).
    robustness : models.dragfree_robustness.RobustnessBox
        The box ``mgrs dragfree --robustness`` checks the margins over.
    attitude : str
        The estimator's attitude stage (:mod:`estimators.attitude_stage`): ``"off"``
        (default), ``"on"`` or ``"auto"``; the controller is designed for the latency the
        stage adds when it acts.
    """

    scenario: Scenario
    duration: float = 10000.0
    spacecraft: SpacecraftParameters = field(default_factory=SpacecraftParameters)
    estimator: str = "kf"
    crossover: float = 0.1
    block_duration: float = 0.1
    attenuation: float = 60.0
    output_rate: float = 10.0
    dropouts: DropoutSchedule = field(default_factory=DropoutSchedule)
    settle: float = 200.0
    robustness: RobustnessBox = field(default_factory=RobustnessBox)
    attitude: str = "off"

    def __post_init__(self) -> None:
        if self.estimator not in METHODS:
            raise ValueError(f"loop.estimator: expected one of {', '.join(sorted(METHODS))}, got {self.estimator!r}")
        if self.attitude not in ATTITUDE_MODES:
            raise ValueError(f"loop.attitude: expected one of {', '.join(ATTITUDE_MODES)}, got {self.attitude!r}")
        for name in ("crossover", "block_duration", "attenuation", "output_rate", "settle"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"loop.{name}: expected a number > 0, got {value!r}")
        try:
            self.dropouts = DropoutSchedule(self.dropouts)  # a list of pairs, or a schedule
        except ValueError as error:
            raise ValueError(f"loop.{error}") from None
        for i, (start, length) in enumerate(self.dropouts):
            if start < 0:
                raise ValueError(f"loop.dropouts: expected a list of (start >= 0, length > 0) pairs in seconds, "
                                 f"got {[start, length]!r} in item {i}")
        if self.scenario.attitude.jitter_asd > 0:
            raise ValueError("attitude.jitter_asd: expected 0 in the plant scenario of a drag-free run; the "
                             "spacecraft's attitude jitter is set by spacecraft.attitude_asd")

    @property
    def control_rate(self) -> float:
        """Rows per second of the estimator = controller steps per second [Hz]."""
        return self.output_rate if self.estimator == "kf" else 1.0 / self.block_duration


def load_dragfree(path: str | Path) -> DragFreeConfig:
    """Read a drag-free file; unknown keys and bad values name the key and what is expected."""
    path = Path(path)
    data = read_toml(path)
    refuse_unknown(data, {"plant_scenario", "duration", "seed", "spin_frequency", "spacecraft", "loop", "robustness"},
                   path)
    scenario = named_scenario(data, path)
    if "seed" in data:
        scenario = scenario.replace("simulation", seed=int(data["seed"]))
    if "spin_frequency" in data:
        scenario = scenario.replace("spin", frequency=float(data["spin_frequency"]))
    sc = dict(data.get("spacecraft", {}))
    refuse_unknown(sc, (f.name for f in fields(SpacecraftParameters)), path, "spacecraft")
    loop = dict(data.get("loop", {}))
    refuse_unknown(loop, _LOOP_KEYS, path, "loop")
    duration = data.get("duration", 10000.0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not duration > 0:
        raise ValueError(f"{path}: duration: expected a number > 0 s, got {duration!r}")
    if "srp_direction" in sc:
        sc["srp_direction"] = tuple(sc["srp_direction"])
    try:
        box = box_from_table(dict(data.get("robustness", {})))
        return DragFreeConfig(scenario, float(duration), SpacecraftParameters(**sc), robustness=box, **loop)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: {error}") from None
