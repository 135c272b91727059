"""Scenarios: validated, frozen parameter sets for the plant (SI units).

A scenario is a set of sections, read from a TOML file by :mod:`models.scenario_toml` or
built from the parsed tables by :func:`scenario_from_dict`; every key is optional and
defaults to the paper's configuration (Sec. III–IV, VII: 75 mm test mass, rough shape
model to l = 1000, 10 Hz spin, 12 sensors at 3 pm/√Hz sampled at 1 kHz). Unknown keys,
wrong types and out-of-range values raise :class:`ScenarioError` naming the key, the
expected and the received value::

    [testmass]   radius, l_max, mc_offset_rms, shape_amplitude, spectral_index, shape_seed,
                 shape_table, k1, k3
    [spin]       frequency, frequency_drift, initial_phase, axis, polhode_angle,
                 polhode_phase, polhode_damping_rate
    [sensors]    layout, count, sensor_direction, noise_asd, noise_knee_frequency, sample_rate,
                 model, line_tolerance
    [antialias]  enabled, order, cutoff
    [motion]     residual_asd, residual_corner, signal = [{amplitude, frequency, phase}, …]
    [attitude]   jitter_asd, jitter_corner
    [simulation] duration, seed, chunk_duration
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import math
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .layouts import MAX_CONDITION_NUMBER
from .validation import (
    InputError,
    InputTypeError,
    choice,
    fail,
    in_range,
    integer,
    non_negative,
    positive,
    real,
    real_array,
    unit_vectors,
)

__all__ = [
    "AntiAliasConfig",
    "AttitudeConfig",
    "MotionConfig",
    "Scenario",
    "ScenarioError",
    "ScenarioTypeError",
    "SensorConfig",
    "SignalLine",
    "SimulationConfig",
    "SpinConfig",
    "TestMassConfig",
    "scenario_from_dict",
]


class ScenarioError(InputError):
    """An invalid scenario: ``key: expected …, got …``, the key with its section (``sensors.count``).

    Errors of :func:`load_scenario` put the file's path in front (``paper.toml: sensors.count:
    expected …``). A file that cannot be read or parsed has no key: the message is then the
    problem in plain words (``scenario file not found: …``, ``…: not valid TOML: …``), given as
    the only argument.
    """

    def __init__(self, name: str, expected: str | None = None, got: str | None = None) -> None:
        if expected is None:
            ValueError.__init__(self, name)
            self.name, self.expected, self.got = "", "", ""
        else:
            super().__init__(name, expected, "" if got is None else got)


class ScenarioTypeError(ScenarioError, InputTypeError):
    """A scenario value of the wrong kind (a string where a number belongs): also a TypeError."""


@contextlib.contextmanager
def _keys() -> Iterator[None]:
    """Raise the input errors of models.validation as ScenarioError (the same name, expected, got)."""
    try:
        yield
    except ScenarioError:
        raise
    except InputTypeError as exc:
        raise ScenarioTypeError(exc.name, exc.expected, exc.got) from None
    except InputError as exc:
        raise ScenarioError(exc.name, exc.expected, exc.got) from None


def _check(condition: bool, key: str, expected: str, got: Any) -> None:
    """A cross-field rule of the scenario: ScenarioError ``key: expected …, got …`` unless ``condition``."""
    if not condition:
        fail(key, expected, got, ScenarioError)


@dataclass(frozen=True)
class TestMassConfig:
    """The test mass (paper Sec. III).

    Attributes
    ----------
    radius : float
        Nominal radius r_0 [m].
    l_max : int
        Highest shape degree, 1 to 4000 [1].
    mc_offset_rms : float
        RMS of the MC-offset coefficients A_1m [m].
    shape_amplitude : float
        A_lm RMS times l for l >= 2 [m].
    spectral_index : float
        Exponent of the 1/l law [1].
    shape_seed : int
        Seed of the shape draw [1].
    shape_table : str
        Optional CSV file of rows l, m, Re A_lm, Im A_lm [1, 1, m, m] replacing the rough
        model; relative to the scenario file.
    k1, k3 : float
        Inertia difference ratios of Eq. 1, (I3 − I2)/I1 in (0, 1) and (I2 − I1)/I3 in [0, 1) [1].
    """

    __test__ = False

    radius: float = 0.0375
    l_max: int = 1000
    mc_offset_rms: float = 300e-9
    shape_amplitude: float = 30e-9
    spectral_index: float = 1.0
    shape_seed: int = 1
    shape_table: str = ""
    k1: float = 0.1
    k3: float = 0.0

    def __post_init__(self) -> None:
        p = "testmass."
        with _keys():
            positive(p + "radius", self.radius, "m")
            integer(p + "l_max", self.l_max, minimum=1, maximum=4000)
            non_negative(p + "mc_offset_rms", self.mc_offset_rms, "m")
            non_negative(p + "shape_amplitude", self.shape_amplitude, "m")
            real(p + "spectral_index", self.spectral_index, "1")
            integer(p + "shape_seed", self.shape_seed, minimum=0)
            in_range(p + "k1", self.k1, 0.0, 1.0, "1", low_open=True, high_open=True)
            in_range(p + "k3", self.k3, 0.0, 1.0, "1", high_open=True)


@dataclass(frozen=True)
class SpinConfig:
    """The spin (paper Sec. II, VI).

    Attributes
    ----------
    frequency : float
        Spin frequency seen by the sensors, −(ω_p + Ω_p)/2π [Hz].
    frequency_drift : float
        Its constant rate of change [Hz/s].
    initial_phase : float
        Spin phase φ_s at t = 0 [rad].
    axis : tuple of 3 float
        Spin (angular-momentum) direction in the housing frame, any non-zero length [1].
    polhode_angle : float
        θ_p at t = 0, in [0, π/2) [rad].
    polhode_phase : float
        φ_p at t = 0 [rad].
    polhode_damping_rate : float
        θ_p decays as exp(−rate·t) [1/s].
    """

    frequency: float = 10.0
    frequency_drift: float = 0.0
    initial_phase: float = 0.0
    axis: tuple[float, ...] = (0.0, 0.0, 1.0)
    polhode_angle: float = 0.0
    polhode_phase: float = 0.0
    polhode_damping_rate: float = 0.0

    def __post_init__(self) -> None:
        p = "spin."
        with _keys():
            positive(p + "frequency", self.frequency, "Hz")
            real(p + "frequency_drift", self.frequency_drift, "Hz/s")
            real(p + "initial_phase", self.initial_phase, "rad")
            axis = real_array(p + "axis", self.axis, (3,))
            _check(bool(np.any(axis != 0)), p + "axis", "a non-zero 3-vector", list(self.axis))
            in_range(p + "polhode_angle", self.polhode_angle, 0.0, math.pi / 2, "rad", high_open=True)
            real(p + "polhode_phase", self.polhode_phase, "rad")
            non_negative(p + "polhode_damping_rate", self.polhode_damping_rate, "1/s")


_LAYOUTS = ("octahedral", "icosahedral", "even", "custom")
_MODELS = ("simplified", "full", "direct")
_EVEN_COUNTS = tuple(range(6, 19, 2))


@dataclass(frozen=True)
class SensorConfig:
    """The sensors (paper Sec. IV, V.A).

    Attributes
    ----------
    layout : str
        "octahedral" (K = 6), "icosahedral" (K = 12), "even" (any even K, 6…18) or "custom"
        (``sensor_direction``).
    count : int
        K for the named layouts [1].
    sensor_direction : tuple of 3-tuples of float
        The custom layout's unit vectors ŝ^k in the housing frame [1] (the data format's
        ``sensor_direction``).
    noise_asd : float
        White one-sided ASD of each sensor's sampled output [m/√Hz].
    noise_knee_frequency : float
        Below it the ASD rises as 1/f; 0: white [Hz].
    sample_rate : float
        fs [Hz].
    model : str
        "simplified" (Eq. 20–21), "full" (Eq. 11–12) or "direct" (evaluation of Eq. 5 at
        each sample: slow, any body).
    line_tolerance : float
        Spin lines whose filtered amplitude is below this are dropped [m].
    """

    layout: str = "icosahedral"
    count: int = 12
    sensor_direction: tuple[tuple[float, ...], ...] = ()
    noise_asd: float = 3e-12
    noise_knee_frequency: float = 0.0
    sample_rate: float = 1000.0
    model: str = "simplified"
    line_tolerance: float = 1e-15

    def __post_init__(self) -> None:
        p = "sensors."
        with _keys():
            choice(p + "layout", self.layout, _LAYOUTS)
            choice(p + "model", self.model, _MODELS)
            key = p + "sensor_direction"
            if self.layout == "custom":
                s = unit_vectors(key, [list(d) for d in self.sensor_direction], 1e-9, minimum_rows=3)
                # As models.sensors.custom_layout checks them for the plant, but at load time.
                rank = int(np.linalg.matrix_rank(s))
                _check(rank == 3, key, "directions spanning 3-D (rank 3)", f"rank {rank}")
                cond = float(np.linalg.cond(s))
                _check(cond <= MAX_CONDITION_NUMBER, key,
                       f"directions spanning 3-D (condition number of S <= {MAX_CONDITION_NUMBER:g})",
                       f"condition number {cond:.3g}")
            else:
                _check(not self.sensor_direction, key, "no directions unless layout = 'custom'",
                       [list(d) for d in self.sensor_direction])
                if self.layout == "even":
                    integer(p + "count", self.count)
                    _check(self.count in _EVEN_COUNTS, p + "count",
                           "an even integer from 6 to 18 for layout 'even'", self.count)
                else:
                    wanted = {"octahedral": 6, "icosahedral": 12}[self.layout]
                    _check(self.count == wanted, p + "count", f"{wanted} for layout '{self.layout}'", self.count)
            non_negative(p + "noise_asd", self.noise_asd, "m/√Hz")
            non_negative(p + "noise_knee_frequency", self.noise_knee_frequency, "Hz")
            positive(p + "sample_rate", self.sample_rate, "Hz")
            positive(p + "line_tolerance", self.line_tolerance, "m")

    @property
    def n_sensors(self) -> int:
        """K, the number of sensors [1]."""
        return len(self.sensor_direction) if self.layout == "custom" else self.count


@dataclass(frozen=True)
class AntiAliasConfig:
    """Analog Butterworth anti-alias filter before sampling.

    Attributes
    ----------
    enabled : bool
        Filter the sensor outputs before sampling.
    order : int
        Filter order, 1 to 24 [1].
    cutoff : float
        −3 dB frequency, below Nyquist [Hz].
    """

    enabled: bool = True
    order: int = 8
    cutoff: float = 300.0

    def __post_init__(self) -> None:
        p = "antialias."
        with _keys():
            integer(p + "order", self.order, minimum=1, maximum=24)
            positive(p + "cutoff", self.cutoff, "Hz")


@dataclass(frozen=True)
class SignalLine:
    """An injected sinusoidal MC motion.

    Attributes
    ----------
    amplitude : tuple of 3 float
        Amplitude along the housing axes [m].
    frequency : float
        Frequency, below Nyquist [Hz].
    phase : float
        Phase at t = 0 [rad].
    """

    amplitude: tuple[float, ...] = (0.0, 0.0, 0.0)
    frequency: float = 1e-2
    phase: float = 0.0

    def __post_init__(self) -> None:
        p = "motion.signal."
        with _keys():
            real_array(p + "amplitude", self.amplitude, (3,), "m")
            non_negative(p + "frequency", self.frequency, "Hz")
            real(p + "phase", self.phase, "rad")


@dataclass(frozen=True)
class MotionConfig:
    """MC motion p(t): a drag-free residual plus injected sinusoids.

    Attributes
    ----------
    residual_asd : float
        One-sided ASD of the drag-free residual below its corner (a first-order low-pass of
        white noise, falling as 1/f above) [m/√Hz].
    residual_corner : float
        Corner frequency of the residual [Hz].
    signal : tuple of SignalLine
        Injected sinusoids.
    """

    residual_asd: float = 5e-9
    residual_corner: float = 1e-2
    signal: tuple[SignalLine, ...] = ()

    def __post_init__(self) -> None:
        p = "motion."
        with _keys():
            non_negative(p + "residual_asd", self.residual_asd, "m/√Hz")
            positive(p + "residual_corner", self.residual_corner, "Hz")


@dataclass(frozen=True)
class AttitudeConfig:
    """Spacecraft attitude jitter entering through ξ^k, η^k (models.noise.AttitudeJitter).

    Attributes
    ----------
    jitter_asd : float
        One-sided ASD of each housing rotation angle [rad/√Hz].
    jitter_corner : float
        0: white; > 0: the ASD rolls off as f⁻² above it, below Nyquist [Hz].
    """

    jitter_asd: float = 0.0
    jitter_corner: float = 0.0

    def __post_init__(self) -> None:
        with _keys():
            non_negative("attitude.jitter_asd", self.jitter_asd, "rad/√Hz")
            non_negative("attitude.jitter_corner", self.jitter_corner, "Hz")


@dataclass(frozen=True)
class SimulationConfig:
    """The run.

    Attributes
    ----------
    duration : float
        Run length [s].
    seed : int
        Seed of all random draws but the shape [1].
    chunk_duration : float
        Samples per call of the plant, as a duration [s].
    """

    duration: float = 100.0
    seed: int = 0
    chunk_duration: float = 10.0

    def __post_init__(self) -> None:
        p = "simulation."
        with _keys():
            positive(p + "duration", self.duration, "s")
            integer(p + "seed", self.seed, minimum=0)
            positive(p + "chunk_duration", self.chunk_duration, "s")


@dataclass(frozen=True)
class Scenario:
    """A complete plant scenario; sections as in the module docstring.

    Attributes
    ----------
    testmass, spin, sensors, antialias, motion, attitude, simulation
        The sections (:class:`TestMassConfig` …).
    source : str
        The file it was read from, or "" (not compared).
    """

    testmass: TestMassConfig = field(default_factory=TestMassConfig)
    spin: SpinConfig = field(default_factory=SpinConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    antialias: AntiAliasConfig = field(default_factory=AntiAliasConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    attitude: AttitudeConfig = field(default_factory=AttitudeConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        fs = self.sensors.sample_rate
        _check(self.spin.frequency < fs / 4, "spin.frequency", f"a frequency below Nyquist/2 = {fs / 4:g} Hz",
               self.spin.frequency)
        if self.antialias.enabled:
            _check(self.antialias.cutoff < fs / 2, "antialias.cutoff", f"a frequency below Nyquist = {fs / 2:g} Hz",
                   self.antialias.cutoff)
        _check(self.attitude.jitter_corner < fs / 2, "attitude.jitter_corner",
               f"a frequency below Nyquist = {fs / 2:g} Hz", self.attitude.jitter_corner)
        if self.sensors.model == "full":
            _check(self.testmass.k3 == 0, "testmass.k3",
                   "0 with sensors.model = 'full' (a symmetric body; use model 'direct' for k3 > 0)", self.testmass.k3)
        if self.sensors.model == "simplified":
            _check(self.spin.polhode_angle == 0, "spin.polhode_angle",
                   "0 with sensors.model = 'simplified' (a damped polhode; use model 'full')", self.spin.polhode_angle)
        if self.sensors.model == "direct":
            _check(self.spin.frequency_drift == 0, "spin.frequency_drift",
                   "0 with sensors.model = 'direct' (torque-free motion)", self.spin.frequency_drift)
        if self.testmass.k3 > 0:
            _check(self.sensors.model == "direct", "sensors.model", "'direct' for an asymmetric body (k3 > 0)",
                   self.sensors.model)
        for line in self.motion.signal:
            _check(line.frequency < fs / 2, "motion.signal.frequency", f"a frequency below Nyquist = {fs / 2:g} Hz",
                   line.frequency)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form that :func:`scenario_from_dict` reads back."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "source":
                continue
            out[f.name] = _to_plain(getattr(self, f.name))
        return out

    def replace(self, section: str, **values: Any) -> Scenario:
        """A copy with keys of one section replaced, validated again."""
        d = self.to_dict()
        if section not in d:
            fail("section", "one of " + ", ".join(d), section, ScenarioError)
        d[section].update(values)
        return scenario_from_dict(d, source=self.source)


def _to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_to_plain(v) for v in value]
    return value


_SECTIONS: dict[str, type] = {
    "testmass": TestMassConfig,
    "spin": SpinConfig,
    "sensors": SensorConfig,
    "antialias": AntiAliasConfig,
    "motion": MotionConfig,
    "attitude": AttitudeConfig,
    "simulation": SimulationConfig,
}


def _unknown(key: str, where: str, allowed: list[str]) -> typing.NoReturn:
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise ScenarioError(f"{where}{key}: unknown key{hint}; expected one of: {', '.join(allowed)}")


def _convert(value: Any, hint: Any, key: str) -> Any:
    """Check and convert a TOML value against a dataclass field's annotation."""
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            fail(key, "true or false", value, ScenarioTypeError)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(key, "an integer", value, ScenarioTypeError)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(key, "a number", value, ScenarioTypeError)
        try:
            return float(value)
        except OverflowError:  # an integer beyond the float range (TOML integers are unbounded here)
            fail(key, "a number within the float range (|x| < 1.8e308)", value, ScenarioError)
    if hint is str:
        if not isinstance(value, str):
            fail(key, "a string", value, ScenarioTypeError)
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            fail(key, "an array", value, ScenarioTypeError)
        item = args[0]
        return tuple(_convert(v, item, f"{key}[{i}]") for i, v in enumerate(value))
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            fail(key, "a table", value, ScenarioTypeError)
        return _build(hint, value, key + ".")
    raise TypeError(f"unsupported annotation {hint!r}")  # pragma: no cover


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            _unknown(key, where, names)
        kwargs[key] = _convert(value, hints[key], where + key)
    return cls(**kwargs)


def scenario_from_dict(data: dict[str, Any], *, source: str = "") -> Scenario:
    """Build and validate a :class:`Scenario` from nested plain data (as parsed from TOML)."""
    if not isinstance(data, dict):
        fail("scenario", "a table of sections", data, ScenarioTypeError)
    sections = {}
    for name, value in data.items():
        if name not in _SECTIONS:
            _unknown(name, "", list(_SECTIONS))
        if not isinstance(value, dict):
            fail(name, "a table", value, ScenarioTypeError)
        sections[name] = _build(_SECTIONS[name], value, name + ".")
    return Scenario(**sections, source=source)
