"""Simulate a scenario into a sensor-data file (``mgrs simulate``, the sweeps, the scenarios).

The one path from a scenario to a file: the plant (:class:`models.plant.Plant`) is stepped
in chunks of ``simulation.chunk_duration`` and each chunk is appended to a
:class:`mgrs_fmu.io.SensorDataWriter` with its ``truth/`` rows, so a run of any length never
sits in memory and the file appears at its path only when the run completes. The plant
gives the same samples whatever the chunking, so a seed fixes the file's data.

Root attributes besides the format's own: the plant's metadata (scenario as TOML, seed,
noise ASD, harmonic counts, anti-alias filter, ...) and ``software`` (this package's name
and version).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["SimulationSummary", "simulate_to_file", "software_version"]

_FORMAT_ATTRS = frozenset({"format", "format_version", "sample_rate"})
"""Root attributes the sensor-data writer sets itself."""

log = logging.getLogger(__name__)


def software_version() -> str:
    """``"mgrs-fmu <version>"`` of the installed package (``unknown`` when not installed)."""
    try:
        return f"mgrs-fmu {metadata.version('mgrs-fmu')}"
    except metadata.PackageNotFoundError:
        return "mgrs-fmu unknown"


@dataclass(frozen=True)
class SimulationSummary:
    """What :func:`simulate_to_file` wrote; usable as the file's path (``os.PathLike``).

    Attributes
    ----------
    output : pathlib.Path
        The sensor-data file written.
    samples : int
        Samples per sensor N [1].
    sensors : int
        Sensors K [1].
    sample_rate : float
        Samples per second [Hz].
    duration : float
        Simulated time N / sample_rate [s].
    seed : int
        The scenario's ``simulation.seed`` used.
    setup_time : float
        Wall time to set the plant up [s].
    wall_time : float
        Wall time of the whole call [s].
    """

    output: Path
    samples: int
    sensors: int
    sample_rate: float
    duration: float
    seed: int
    setup_time: float
    wall_time: float

    @property
    def real_time_factor(self) -> float:
        """Simulated time over wall time [1]."""
        return self.duration / self.wall_time

    def __fspath__(self) -> str:
        return os.fspath(self.output)

    def to_dict(self) -> dict[str, Any]:
        """The fields and ``real_time_factor`` as a JSON-ready dict (``output`` as str)."""
        out = asdict(self)
        out.update(output=str(self.output), real_time_factor=self.real_time_factor)
        return out


def _scenario(scenario: Any, **overrides: Any):
    """The scenario (read from its TOML file when given a path) with the ``simulation``
    fields given (not None) replaced."""
    from models.scenario_toml import load_scenario

    if isinstance(scenario, (str, os.PathLike)):
        scenario = load_scenario(scenario)
    overrides = {key: value for key, value in overrides.items() if value is not None}
    if overrides:
        scenario = scenario.replace("simulation", **overrides)
    return scenario


def _write(plant, output: str | os.PathLike[str], n_total: int, n_chunk: int, seed: int,
           on_progress: Callable[[int], None] | None) -> None:
    """Step ``plant`` ``n_chunk`` samples at a time and write its ``n_total`` samples, with
    truth (and the polhode's where it has one, the attitude where there is jitter), to the
    sensor-data file ``output``."""
    from ..io import SensorDataWriter

    attrs = {key: value for key, value in plant.metadata.items() if key not in _FORMAT_ATTRS}
    attrs.update(seed=seed, software=software_version())
    polhode = plant.polhode_truth
    attitude = plant.scenario.attitude.jitter_asd > 0
    with SensorDataWriter(output, sample_rate=plant.sample_rate, sensor_direction=plant.sensor_direction,
                          truth=True, polhode=polhode, attitude=attitude, attrs=attrs) as out:
        done = 0
        while done < n_total:
            n = min(n_chunk, n_total - done)
            chunk = plant.step(n)
            if chunk.time.shape[0] != n:
                raise RuntimeError(f"Plant.step({n}) returned {chunk.time.shape[0]} samples")
            extra = {"polhode_phase": chunk.polhode_phase, "polhode_frequency": chunk.polhode_frequency} if polhode else {}
            if attitude:
                extra["attitude"] = chunk.attitude
            out.append(chunk.time, chunk.z, p=chunk.p, spin_frequency=chunk.spin_frequency,
                       spin_phase=chunk.spin_phase, **extra)
            done += n
            if on_progress is not None:
                on_progress(n)


def simulate_to_file(
    scenario: Any,
    output: str | os.PathLike[str],
    *,
    duration: float | None = None,
    seed: int | None = None,
    chunk_duration: float | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> SimulationSummary:
    """Run the plant over ``scenario`` and write the sensor-data file ``output`` with truth.

    Parameters
    ----------
    scenario : models.scenario.Scenario or path-like
        The scenario, or the path of its TOML file.
    output : str or path-like
        The sensor-data file to write; replaced only when the run completes (an error or an
        interruption leaves whatever was there untouched).
    duration : float, optional
        Simulated time [s] instead of the scenario's ``simulation.duration``.
    seed : int, optional
        Random seed instead of the scenario's ``simulation.seed``.
    chunk_duration : float, optional
        Samples stepped and written at a time [s] instead of ``simulation.chunk_duration``;
        it changes memory use and speed, not the numbers.
    on_progress : callable, optional
        Called as ``on_progress(n)`` after each chunk of ``n`` samples is written.

    Returns
    -------
    SimulationSummary
        The file, sample counts, seed and timings.

    Raises
    ------
    models.validation.InputError
        A bad override (through the scenario's own checks), or a duration shorter than one
        sample period.
    OSError
        ``output``'s directory is missing, or ``output`` is a directory.
    """
    from models.plant import Plant
    from models.validation import fail

    start = time.perf_counter()
    scenario = _scenario(scenario, duration=duration, seed=seed, chunk_duration=chunk_duration)
    sim = scenario.simulation
    plant = Plant(scenario)
    rate = plant.sample_rate
    n_total = round(sim.duration * rate)
    if n_total < 1:
        fail("simulation.duration", f"at least one sample period 1/sample_rate = {1 / rate:g} s",
             f"{sim.duration!r} s", shown=True)
    n_chunk = max(1, round(sim.chunk_duration * rate))
    log.info("simulating %d samples x %d sensors in chunks of %d", n_total, plant.n_sensors, n_chunk)
    setup = time.perf_counter() - start
    _write(plant, output, n_total, n_chunk, sim.seed, on_progress)
    return SimulationSummary(Path(output), n_total, plant.n_sensors, rate, n_total / rate, sim.seed, setup,
                             time.perf_counter() - start)
