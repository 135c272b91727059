"""The MGRS plant: test mass, spin, sensors and noise, streamed sample by sample or in chunks.

:class:`Plant` turns a :class:`~models.scenario.Scenario` into sensor samples

    z^k(t_i) = F[p](t_i)·ŝ^k − F[shape lines](t_i) + n^k_i,

composed of three parts built once:

* the test mass's rotation, :class:`~models.spin_motion.SpinMotion` (Eq. 3–4: the spin and
  polhode phases and rates, or the body's own motion where the readout follows it);
* the sensors' readout, :class:`~models.sensor_readout.SensorReadout`: the shape lines of
  the full (Eq. 11–12) or simplified (Eq. 20–21) model, or the surface evaluated directly,
  seen through the analog anti-alias filter F, and the MC motion p through the filter's
  low-frequency digital equivalent (so p is delayed by :attr:`Plant.readout_delay`);
* the random streams (:class:`PlantStreams`): the sensor noise n^k (white at ``noise_asd``,
  optionally with a 1/f knee), the drag-free residual and the attitude jitter.

Spacecraft attitude angles α (the housing's small rotation vector [rad]) move the sensor
directions and enter to first order through the gradients of the line coefficients with
respect to α (valid for |α| ≪ 1/l_max).

Every random draw comes from ``numpy.random.SeedSequence(seed)``: children 0, 1, 2 (SFC64
bit generators) drive the sensor noise, the drag-free residual and the attitude jitter; the
shape has its own ``testmass.shape_seed``. Outputs depend only on the sample index, so any
chunking of :meth:`Plant.step` gives bit-identical samples.
"""

from __future__ import annotations

import copy
import csv
import math
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .antialias import AntiAliasFilter, NoFilter
from .layouts import custom_layout, layout
from .noise import AttitudeJitter, DragFreeResidual, ScienceSignal, SensorNoise
from .readout import inertial_frame, simplified_output
from .scenario import Scenario, ScenarioError
from .scenario_toml import scenario_to_toml
from .sensor_readout import SensorReadout
from .spin_motion import SpinMotion
from .testmass import TestMassShape, rough_shape, shape_from_table
from .validation import InputError, fail, integer, real_array

__all__ = ["Plant", "PlantChunk", "PlantStreams", "SampleStepper", "build_shape", "readout_delay",
           "readout_filter", "sensor_direction"]


@dataclass(frozen=True)
class PlantChunk:
    """Samples of one call to :meth:`Plant.step` (SI units).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s].
    z : ndarray, shape (n, K)
        Sensor outputs [m].
    p : ndarray, shape (n, 3)
        True MC motion [m].
    attitude : ndarray, shape (n, 3)
        Housing rotation vector [rad].
    spin_frequency : ndarray, shape (n,)
        True spin frequency [Hz].
    spin_phase : ndarray, shape (n,)
        True spin phase φ_s wrapped to [−π, π) [rad].
    polhode_phase, polhode_frequency : ndarray, shape (n,), or None
        True polhode phase φ_p wrapped to [−π, π) [rad] and Ω_p/2π [Hz] of a symmetric
        body with θ_p > 0; None otherwise.
    """

    time: np.ndarray
    z: np.ndarray
    p: np.ndarray
    attitude: np.ndarray
    spin_frequency: np.ndarray
    spin_phase: np.ndarray
    polhode_phase: np.ndarray | None = None
    polhode_frequency: np.ndarray | None = None


class PlantStreams(NamedTuple):
    """The random streams of a plant, each advanced by the samples it draws.

    Attributes
    ----------
    noise : SensorNoise
        Sensor noise n^k (K channels) [m].
    residual : DragFreeResidual or None
        Drag-free residual of the MC motion [m]; None when ``motion.residual_asd`` is 0.
    jitter : AttitudeJitter or None
        Housing attitude jitter [rad]; None when ``attitude.jitter_asd`` is 0.
    """

    noise: SensorNoise
    residual: DragFreeResidual | None
    jitter: AttitudeJitter | None


def build_shape(scenario: Scenario) -> TestMassShape:
    """The test-mass shape of a scenario: a table file or the seeded rough model."""
    tm = scenario.testmass
    if tm.shape_table:
        path = Path(tm.shape_table)
        if not path.is_absolute() and scenario.source:
            path = Path(scenario.source).parent / path
        try:
            with path.open(newline="") as fh:
                rows = [
                    tuple(float(x) for x in row)
                    for row in csv.reader(fh)
                    if row and not row[0].lstrip().startswith("#")
                ]
        except FileNotFoundError:
            fail("testmass.shape_table", "an existing CSV file", f"{path} (not found)", ScenarioError, shown=True)
        except ValueError as exc:
            fail("testmass.shape_table", "rows of numbers l, m, re, im", str(exc), ScenarioError, shown=True)
        try:
            return shape_from_table(rows, radius=tm.radius)
        except ValueError as exc:
            fail("testmass.shape_table", "a valid shape table", str(exc), ScenarioError, shown=True)
    # One shape per set of its parameters while any plant holds it: plants that differ only
    # in what does not change the shape (noise seeds and levels, layout, spin) share its
    # A_lm. A TestMassShape is immutable.
    key = (tm.radius, tm.l_max, tm.mc_offset_rms, tm.shape_amplitude, tm.spectral_index, tm.shape_seed)
    shape = _SHAPES.get(key)
    if shape is None:
        shape = _SHAPES[key] = rough_shape(
            radius=tm.radius,
            l_max=tm.l_max,
            mc_offset_rms=tm.mc_offset_rms,
            shape_amplitude=tm.shape_amplitude,
            spectral_index=tm.spectral_index,
            rng=np.random.default_rng(tm.shape_seed),
        )
    return shape


#: the seeded rough shapes in use, by their parameters (see build_shape)
_SHAPES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


def sensor_direction(scenario: Scenario) -> np.ndarray:
    """Sensor unit vectors ŝ^k of a scenario in the housing frame, shape (K, 3) [1]."""
    s = scenario.sensors
    try:
        if s.layout == "custom":
            return custom_layout(np.array(s.sensor_direction, dtype=float))
        return layout(s.layout, s.count)
    except InputError as exc:
        raise ScenarioError("sensors.sensor_direction", exc.expected, exc.got) from None


def readout_filter(scenario: Scenario) -> AntiAliasFilter | NoFilter:
    """The anti-alias filter of a scenario's sensors; :class:`~models.antialias.NoFilter` when off."""
    aa = scenario.antialias
    return AntiAliasFilter(aa.order, aa.cutoff, scenario.sensors.sample_rate) if aa.enabled else NoFilter()


def readout_delay(scenario: Scenario) -> float:
    """Delay of the MC motion p in a scenario's sensor output [s]: the anti-alias filter's DC
    group delay, 0 without a filter (the ``delay`` an estimator corrects for). Builds no plant."""
    return readout_filter(scenario).group_delay_at_dc()


def _streams(scenario: Scenario, n_sensors: int, seed: int) -> PlantStreams:
    """The streams of ``Plant(scenario, seed=seed)``: children 0, 1, 2 of the seed's sequence."""
    s = scenario.sensors
    children = np.random.SeedSequence(seed).spawn(3)
    rng_noise, rng_motion, rng_attitude = (np.random.Generator(np.random.SFC64(c)) for c in children)
    m = scenario.motion
    att = scenario.attitude
    return PlantStreams(
        SensorNoise(n_sensors, s.sample_rate, s.noise_asd, knee_frequency=s.noise_knee_frequency, rng=rng_noise),
        DragFreeResidual(s.sample_rate, m.residual_asd, m.residual_corner, rng=rng_motion)
        if m.residual_asd > 0 else None,
        AttitudeJitter(s.sample_rate, att.jitter_asd, corner_frequency=att.jitter_corner, rng=rng_attitude)
        if att.jitter_asd > 0 else None)


class Plant:
    """Streaming MGRS plant for one scenario and seed.

    Parameters
    ----------
    scenario : Scenario
    seed : int, optional
        Seed of the noise, residual and jitter draws; default ``scenario.simulation.seed``.
    attitude_input : bool
        Prepare the attitude gradient terms even when the scenario has no jitter, so that
        attitude angles can be passed to :meth:`step` (an FMU input does this).

    Attributes
    ----------
    sample_rate : float
        Sample rate fs [Hz].
    n_sensors : int
        Number of sensors K [1].
    sensor_direction : ndarray, shape (K, 3)
        Sensor unit vectors ŝ^k in the housing frame [1].
    shape : TestMassShape
        The test-mass shape A_lm [m].
    frame : ndarray, shape (3, 3)
        Housing-to-inertial rotation (inertial Z along the spin axis) [1].
    antialias : AntiAliasFilter or NoFilter
        The sensors' anti-alias filter (:class:`~models.antialias.NoFilter` when off).
    motion : SpinMotion
        The test mass's spin and polhode.
    readout : SensorReadout
        The sensor output model with its line tables.
    n_harmonics : int
        Highest spin harmonic kept [1].
    n_sidebands : int
        Polhode sidebands B kept on each side of a spin harmonic [1].
    moments : tuple of float
        Principal moments (I1, I2, I3) [I1 = 1].
    precession_rate, polhode_rate : float
        ω_p and Ω_p of Eq. 3–4 [rad/s].
    """

    def __init__(self, scenario: Scenario, *, seed: int | None = None, attitude_input: bool = False) -> None:
        self.scenario = scenario
        self.seed = scenario.simulation.seed if seed is None else integer("seed", seed, minimum=0)
        self.sample_rate = scenario.sensors.sample_rate
        self.sensor_direction = sensor_direction(scenario)
        self.n_sensors = self.sensor_direction.shape[0]
        self.shape = build_shape(scenario)
        self.frame = inertial_frame(np.array(scenario.spin.axis))
        self.antialias = readout_filter(scenario)
        self.motion = SpinMotion(scenario)
        self.moments = self.motion.moments
        self.precession_rate = self.motion.precession_rate
        self.polhode_rate = self.motion.polhode_rate
        self.readout = SensorReadout(scenario, self.shape, self.sensor_direction, self.frame, self.antialias,
                                     self.motion, attitude_terms=attitude_input or scenario.attitude.jitter_asd > 0)
        self.n_harmonics = self.readout.n_harmonics
        self.n_sidebands = self.readout.n_sidebands
        self._streams = _streams(scenario, self.n_sensors, self.seed)
        m = scenario.motion
        self._signal = (ScienceSignal(np.array([l.amplitude for l in m.signal]),
                                      np.array([l.frequency for l in m.signal]),
                                      np.array([l.phase for l in m.signal]))
                        if m.signal else None)
        self._index = 0

    # ------------------------------------------------------------------ what the plant is
    @property
    def readout_delay(self) -> float:
        """Delay of p in the sensor output: the anti-alias filter's DC group delay [s] (0 without)."""
        return self.antialias.group_delay_at_dc()

    @property
    def attitude_terms(self) -> bool:
        """Whether the output carries the attitude terms (jitter, or ``attitude_input``)."""
        return self.readout.attitude_terms

    @property
    def streams(self) -> PlantStreams:
        """The plant's random streams (they advance as the plant steps)."""
        return self._streams

    @property
    def polhode_truth(self) -> bool:
        """Whether :meth:`step` gives the polhode phase and frequency: θ_p > 0, symmetric body."""
        return self.scenario.spin.polhode_angle > 0 and self.scenario.testmass.k3 == 0

    def reseeded(self, seed: int) -> Plant:
        """This unstepped plant drawing its noise, residual and jitter as ``Plant(scenario,
        seed=seed)`` does, bit for bit; its line tables are shared, not built again."""
        return self._copy(self.scenario, integer("seed", seed, minimum=0))

    def without_noise(self) -> Plant:
        """This unstepped plant without sensor noise (its residual and jitter draws the same):
        the samples of the plant of ``sensors.noise_asd = 0``, its line tables shared."""
        return self._copy(self.scenario.replace("sensors", noise_asd=0.0), self.seed)

    def _copy(self, scenario: Scenario, seed: int) -> Plant:
        if self._index:
            raise ValueError(f"plant: expected an unstepped plant, got {self._index} samples done")
        plant = copy.deepcopy(self)
        plant.scenario, plant.seed = scenario, seed
        plant._streams = _streams(scenario, self.n_sensors, seed)
        return plant

    # ------------------------------------------------------------------ streaming
    @property
    def samples_done(self) -> int:
        """Number of samples produced so far [1]."""
        return self._index

    @property
    def time(self) -> float:
        """Time of the next sample [s]."""
        return self._index / self.sample_rate

    def phases(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spin phase φ_s and polhode phase φ_p at sample indices, wrapped [rad]."""
        return self.readout.phases(index)

    def step(self, n_samples: int, *, p: np.ndarray | None = None,
             attitude: np.ndarray | None = None) -> PlantChunk:
        """The next ``n_samples`` samples.

        Parameters
        ----------
        n_samples : int
        p : ndarray of shape (n, 3), or callable, optional
            MC motion to use instead of the scenario's residual and signal [m]; a callable
            is called with the sample times (n,) [s] and returns (n, 3).
        attitude : ndarray, shape (n, 3), optional
            Housing rotation vector to use instead of the scenario's jitter [rad]; needs
            ``attitude_input=True`` or a scenario with jitter.

        Returns
        -------
        PlantChunk
        """
        n = integer("n_samples", n_samples, minimum=0)
        index = np.arange(self._index, self._index + n, dtype=np.int64)
        t = index / self.sample_rate
        motion = self._mc_motion(t, p)
        att = self._attitude(n, attitude)
        z, spin, polhode = self.readout.output(motion, self._index, att)
        z += self._streams.noise.draw(n)
        self._index += n
        polhode_freq = None
        if self.polhode_truth:
            polhode = self.motion.polhode_phase(index) if polhode is None else polhode
            polhode_freq = self.motion.polhode_frequency(t, index)
        else:
            polhode = None
        return PlantChunk(time=t, z=z, p=motion, attitude=att, spin_frequency=self.motion.spin_frequency(t),
                          spin_phase=spin, polhode_phase=polhode, polhode_frequency=polhode_freq)

    def _mc_motion(self, t: np.ndarray, p) -> np.ndarray:
        """The MC motion of the samples at ``t``: given, or the residual's draws and the signal [m]."""
        n = t.size
        if p is not None:
            return real_array("p", p(t) if callable(p) else p, (n, 3), "m")
        residual = self._streams.residual
        motion = residual.draw(n) if residual is not None else np.zeros((n, 3))
        if self._signal is not None:
            motion += self._signal.evaluate(t)
        return motion

    def _attitude(self, n: int, attitude) -> np.ndarray:
        """The housing rotation of the next n samples: given, or the jitter's draws [rad]."""
        if attitude is None:
            jitter = self._streams.jitter
            return jitter.draw(n) if jitter is not None else np.zeros((n, 3))
        att = real_array("attitude", attitude, (n, 3), "rad")
        if not self.attitude_terms and np.any(att != 0):
            fail("attitude", "zeros unless Plant(..., attitude_input=True)", att)
        return att

    def sample_stepper(self, block: int = 1000) -> SampleStepper:
        """A one-sample-at-a-time view of :meth:`step` with p and attitude given per sample
        (see :class:`SampleStepper`)."""
        return SampleStepper(self, block)

    @property
    def metadata(self) -> dict[str, object]:
        """Scalar facts worth recording with the data [SI]."""
        sc = self.scenario
        meta: dict[str, object] = {
            "seed": self.seed,
            "shape_seed": sc.testmass.shape_seed,
            "sensor_model": sc.sensors.model,
            "noise_asd": sc.sensors.noise_asd,
            "spin_frequency_nominal": sc.spin.frequency,
            "spin_axis": np.asarray(sc.spin.axis, dtype=float),
            "polhode_angle": sc.spin.polhode_angle,
            "precession_rate": self.precession_rate,
            "polhode_rate": self.polhode_rate,
            "l_max": self.shape.l_max,
            "n_harmonics": self.n_harmonics,
            "n_sidebands": self.n_sidebands,
            "antialias_filter": "butterworth" if self.antialias.enabled else "none",
            "scenario": scenario_to_toml(sc),
        }
        if self.antialias.enabled:
            meta.update(antialias_order=self.antialias.order, antialias_cutoff=self.antialias.cutoff,
                        antialias_group_delay=self.readout_delay)
        return meta


class SampleStepper:
    """:meth:`Plant.step` one sample at a time, with given p and attitude, faster.

    For the simplified model with constant spin (the :class:`~models.synthesis.UniformSpinSynth`
    path) everything that does not depend on the inputs — the spin lines and their attitude
    gradients, the sensor noise, the spin phase and frequency — is computed ahead for
    ``block`` samples at once; each call then only filters its p sample and combines, with
    the same operations as :meth:`Plant.step`, so the samples are bit-identical to it. Other
    models fall back to ``Plant.step(1, ...)``.
    """

    def __init__(self, plant: Plant, block: int = 1000) -> None:
        self.plant = plant
        self.block = max(1, int(block))
        self._fast = plant.readout.uniform_lines is not None and plant.attitude_terms
        self._pos = 0
        self._n = 0

    def _ahead(self) -> None:
        plant = self.plant
        n = self.block
        i0 = plant._index
        self._spin = plant.motion.spin_phase(np.arange(i0, i0 + n, dtype=np.int64))
        self._lines = plant.readout.uniform_lines.values(i0, n)  # (Q, K, n)
        self._noise = plant.streams.noise.draw(n)
        self._freq = float(plant.scenario.spin.frequency)
        self._pos = 0
        self._n = n

    def step(self, p: np.ndarray, attitude: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Next sample: (z (K,), true spin phase [rad], true spin frequency [Hz])."""
        plant = self.plant
        if not self._fast:
            chunk = plant.step(1, p=np.asarray(p, dtype=float).reshape(1, 3),
                               attitude=np.asarray(attitude, dtype=float).reshape(1, 3))
            return chunk.z[0], float(chunk.spin_phase[0]), float(chunk.spin_frequency[0])
        px, py, pz = (float(v) for v in p)
        ax, ay, az = (float(v) for v in attitude)
        if not all(math.isfinite(v) for v in (px, py, pz, ax, ay, az)):
            fail("p, attitude", "finite values [m, rad]", [px, py, pz, ax, ay, az])
        if self._pos == self._n:
            self._ahead()
        j = self._pos
        state = plant.readout.p_filter
        seen = np.array([[px, py, pz] if state is None else state.apply_sample((px, py, pz))])
        # Eq. 20 for one sample: the function and the shapes of Plant.step, so the same bits.
        z = simplified_output(seen, plant.sensor_direction, self._lines[:, :, j: j + 1], np.array([[ax, ay, az]]))
        z[0] += self._noise[j]
        self._pos += 1
        plant._index += 1
        return z[0], float(self._spin[j]), self._freq
