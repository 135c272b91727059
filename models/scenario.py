"""Scenario files: validated, frozen parameter sets for the plant (TOML, SI units).

A scenario is a TOML file with the sections below; every key is optional and defaults to
the paper's configuration (Sec. III–IV, VII: 75 mm test mass, rough shape model to
l = 1000, 10 Hz spin, 12 sensors at 3 pm/√Hz sampled at 1 kHz). Unknown keys, wrong types
and out-of-range values raise :class:`ScenarioError` naming the key, the expected and the
received value::

    [testmass]   radius, l_max, mc_offset_rms, shape_amplitude, spectral_index, shape_seed,
                 shape_table, k1, k3
    [spin]       frequency, frequency_drift, initial_phase, axis, polhode_angle,
                 polhode_phase, polhode_damping_rate
    [sensors]    layout, count, directions, noise_asd, noise_knee_frequency, sample_rate,
                 model, line_tolerance
    [antialias]  enabled, order, cutoff
    [motion]     residual_asd, residual_corner, signal = [{amplitude, frequency, phase}, …]
    [attitude]   jitter_asd, jitter_corner
    [simulation] duration, seed, chunk_duration
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .sensors import MAX_CONDITION_NUMBER

__all__ = [
    "ScenarioError",
    "TestMassConfig",
    "SpinConfig",
    "SensorConfig",
    "AntiAliasConfig",
    "SignalLine",
    "MotionConfig",
    "AttitudeConfig",
    "SimulationConfig",
    "Scenario",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_toml",
]


class ScenarioError(ValueError):
    """An invalid scenario: the message names the key, the expected and the received value."""


def _fail(key: str, expected: str, got: Any) -> typing.NoReturn:
    raise ScenarioError(f"{key}: expected {expected}, got {got!r}")


def _require(cond: bool, key: str, expected: str, got: Any) -> None:
    if not cond:
        _fail(key, expected, got)


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


@dataclass(frozen=True)
class TestMassConfig:
    """The test mass (paper Sec. III).

    radius : nominal radius r_0 [m]; l_max : highest shape degree [1];
    mc_offset_rms : RMS of A_1m [m]; shape_amplitude : A_lm RMS times l for l >= 2 [m];
    spectral_index : exponent of the 1/l law [1]; shape_seed : seed of the shape draw;
    shape_table : optional CSV file of rows l, m, Re A_lm, Im A_lm [1, 1, m, m] replacing
    the rough model; k1, k3 : inertia difference ratios of Eq. 1 [1].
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
        _require(_finite(self.radius) and self.radius > 0, p + "radius", "a radius > 0 m", self.radius)
        _require(1 <= self.l_max <= 4000, p + "l_max", "an integer from 1 to 4000", self.l_max)
        _require(_finite(self.mc_offset_rms) and self.mc_offset_rms >= 0, p + "mc_offset_rms", "a value >= 0 m", self.mc_offset_rms)
        _require(_finite(self.shape_amplitude) and self.shape_amplitude >= 0, p + "shape_amplitude", "a value >= 0 m", self.shape_amplitude)
        _require(_finite(self.spectral_index), p + "spectral_index", "a finite number", self.spectral_index)
        _require(self.shape_seed >= 0, p + "shape_seed", "an integer >= 0", self.shape_seed)
        _require(_finite(self.k1) and 0 < self.k1 < 1, p + "k1", "0 < k1 < 1", self.k1)
        _require(_finite(self.k3) and 0 <= self.k3 < 1, p + "k3", "0 <= k3 < 1", self.k3)


@dataclass(frozen=True)
class SpinConfig:
    """The spin (paper Sec. II, VI).

    frequency : spin frequency seen by the sensors, −(ω_p+Ω_p)/2π [Hz];
    frequency_drift : its constant rate of change [Hz/s]; initial_phase : φ_s at t = 0 [rad];
    axis : spin (angular-momentum) direction in the housing frame [1];
    polhode_angle : θ_p at t = 0 [rad]; polhode_phase : φ_p at t = 0 [rad];
    polhode_damping_rate : θ_p decays as exp(−rate·t) [1/s].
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
        _require(_finite(self.frequency) and self.frequency > 0, p + "frequency", "a frequency > 0 Hz", self.frequency)
        _require(_finite(self.frequency_drift), p + "frequency_drift", "a finite rate [Hz/s]", self.frequency_drift)
        _require(_finite(self.initial_phase), p + "initial_phase", "a finite angle [rad]", self.initial_phase)
        _require(len(self.axis) == 3 and all(_finite(a) for a in self.axis) and any(a != 0 for a in self.axis),
                 p + "axis", "a non-zero 3-vector", list(self.axis))
        _require(_finite(self.polhode_angle) and 0 <= self.polhode_angle < math.pi / 2, p + "polhode_angle",
                 "an angle in [0, π/2) rad", self.polhode_angle)
        _require(_finite(self.polhode_phase), p + "polhode_phase", "a finite angle [rad]", self.polhode_phase)
        _require(_finite(self.polhode_damping_rate) and self.polhode_damping_rate >= 0, p + "polhode_damping_rate",
                 "a rate >= 0 1/s", self.polhode_damping_rate)


_LAYOUTS = ("octahedral", "icosahedral", "even", "custom")
_MODELS = ("simplified", "full", "direct")


@dataclass(frozen=True)
class SensorConfig:
    """The sensors (paper Sec. IV, V.A).

    layout : "octahedral" (K = 6), "icosahedral" (K = 12), "even" (any even K, 6…18) or
    "custom" (``directions``); count : K [1]; directions : custom unit vectors, housing
    frame [1]; noise_asd : white one-sided ASD of each sensor's sampled output [m/√Hz];
    noise_knee_frequency : below it the ASD rises as 1/f [Hz] (0: white);
    sample_rate : fs [Hz]; model : "simplified" (Eq. 20–21), "full" (Eq. 11–12) or
    "direct" (evaluation of Eq. 5 at each sample: slow, any body);
    line_tolerance : spin lines whose filtered amplitude is below this are dropped [m].
    """

    layout: str = "icosahedral"
    count: int = 12
    directions: tuple[tuple[float, ...], ...] = ()
    noise_asd: float = 3e-12
    noise_knee_frequency: float = 0.0
    sample_rate: float = 1000.0
    model: str = "simplified"
    line_tolerance: float = 1e-15

    def __post_init__(self) -> None:
        p = "sensors."
        _require(self.layout in _LAYOUTS, p + "layout", "one of " + ", ".join(_LAYOUTS), self.layout)
        _require(self.model in _MODELS, p + "model", "one of " + ", ".join(_MODELS), self.model)
        if self.layout == "custom":
            _require(len(self.directions) >= 3, p + "directions", "at least 3 unit vectors for layout 'custom'",
                     [list(d) for d in self.directions])
            for i, d in enumerate(self.directions):
                _require(len(d) == 3 and all(_finite(x) for x in d), f"{p}directions[{i}]", "a 3-vector", list(d))
                norm = math.sqrt(sum(x * x for x in d))
                _require(abs(norm - 1) <= 1e-9, f"{p}directions[{i}]", "a unit vector (norm 1 within 1e-9)",
                         f"norm {norm:.12g}")
            # As models.sensors.custom_layout checks them for the plant, but at load time.
            s = np.array(self.directions, dtype=float)
            rank = int(np.linalg.matrix_rank(s))
            _require(rank == 3, p + "directions", "directions spanning 3-D (rank 3)", f"rank {rank}")
            cond = float(np.linalg.cond(s))
            _require(cond <= MAX_CONDITION_NUMBER, p + "directions",
                     f"directions spanning 3-D (condition number of S <= {MAX_CONDITION_NUMBER:g})",
                     f"condition number {cond:.3g}")
        else:
            _require(not self.directions, p + "directions", "no directions unless layout = 'custom'",
                     [list(d) for d in self.directions])
            expected = {"octahedral": (6,), "icosahedral": (12,), "even": tuple(range(6, 19, 2))}[self.layout]
            _require(self.count in expected, p + "count",
                     f"{' or '.join(map(str, expected))} for layout '{self.layout}'" if len(expected) == 1
                     else f"an even integer from 6 to 18 for layout '{self.layout}'", self.count)
        _require(_finite(self.noise_asd) and self.noise_asd >= 0, p + "noise_asd", "an ASD >= 0 m/√Hz", self.noise_asd)
        _require(_finite(self.noise_knee_frequency) and self.noise_knee_frequency >= 0, p + "noise_knee_frequency",
                 "a frequency >= 0 Hz", self.noise_knee_frequency)
        _require(_finite(self.sample_rate) and self.sample_rate > 0, p + "sample_rate", "a rate > 0 Hz", self.sample_rate)
        _require(_finite(self.line_tolerance) and self.line_tolerance > 0, p + "line_tolerance", "a value > 0 m",
                 self.line_tolerance)

    @property
    def n_sensors(self) -> int:
        """K, the number of sensors [1]."""
        return len(self.directions) if self.layout == "custom" else self.count


@dataclass(frozen=True)
class AntiAliasConfig:
    """Analog Butterworth anti-alias filter before sampling: order [1], cutoff [Hz]."""

    enabled: bool = True
    order: int = 8
    cutoff: float = 300.0

    def __post_init__(self) -> None:
        p = "antialias."
        _require(1 <= self.order <= 24, p + "order", "an integer from 1 to 24", self.order)
        _require(_finite(self.cutoff) and self.cutoff > 0, p + "cutoff", "a frequency > 0 Hz", self.cutoff)


@dataclass(frozen=True)
class SignalLine:
    """An injected sinusoidal MC motion: amplitude (3-vector) [m], frequency [Hz], phase [rad]."""

    amplitude: tuple[float, ...] = (0.0, 0.0, 0.0)
    frequency: float = 1e-2
    phase: float = 0.0

    def __post_init__(self) -> None:
        p = "motion.signal."
        _require(len(self.amplitude) == 3 and all(_finite(a) for a in self.amplitude), p + "amplitude",
                 "a 3-vector [m]", list(self.amplitude))
        _require(_finite(self.frequency) and self.frequency >= 0, p + "frequency", "a frequency >= 0 Hz", self.frequency)
        _require(_finite(self.phase), p + "phase", "a finite angle [rad]", self.phase)


@dataclass(frozen=True)
class MotionConfig:
    """MC motion p(t): a drag-free residual (first-order low-pass of white noise, one-sided
    ASD ``residual_asd`` [m/√Hz] below ``residual_corner`` [Hz], falling as 1/f above) plus
    injected sinusoids ``signal``."""

    residual_asd: float = 5e-9
    residual_corner: float = 1e-2
    signal: tuple[SignalLine, ...] = ()

    def __post_init__(self) -> None:
        p = "motion."
        _require(_finite(self.residual_asd) and self.residual_asd >= 0, p + "residual_asd", "an ASD >= 0 m/√Hz",
                 self.residual_asd)
        _require(_finite(self.residual_corner) and self.residual_corner > 0, p + "residual_corner",
                 "a frequency > 0 Hz", self.residual_corner)


@dataclass(frozen=True)
class AttitudeConfig:
    """Spacecraft attitude jitter entering through ξ^k, η^k: one-sided ASD [rad/√Hz], white
    or, with ``jitter_corner`` > 0 [Hz], rolling off as f⁻² above it (models.noise.AttitudeJitter)."""

    jitter_asd: float = 0.0
    jitter_corner: float = 0.0

    def __post_init__(self) -> None:
        _require(_finite(self.jitter_asd) and self.jitter_asd >= 0, "attitude.jitter_asd", "an ASD >= 0 rad/√Hz",
                 self.jitter_asd)
        _require(_finite(self.jitter_corner) and self.jitter_corner >= 0, "attitude.jitter_corner",
                 "0 (white) or a frequency > 0 Hz", self.jitter_corner)


@dataclass(frozen=True)
class SimulationConfig:
    """Run length [s], seed of all random draws but the shape, chunk length [s]."""

    duration: float = 100.0
    seed: int = 0
    chunk_duration: float = 10.0

    def __post_init__(self) -> None:
        p = "simulation."
        _require(_finite(self.duration) and self.duration > 0, p + "duration", "a duration > 0 s", self.duration)
        _require(self.seed >= 0, p + "seed", "an integer >= 0", self.seed)
        _require(_finite(self.chunk_duration) and self.chunk_duration > 0, p + "chunk_duration",
                 "a duration > 0 s", self.chunk_duration)


@dataclass(frozen=True)
class Scenario:
    """A complete plant scenario; sections as in the module docstring."""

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
        _require(self.spin.frequency < fs / 4, "spin.frequency", f"a frequency below Nyquist/2 = {fs / 4:g} Hz",
                 self.spin.frequency)
        if self.antialias.enabled:
            _require(self.antialias.cutoff < fs / 2, "antialias.cutoff", f"a frequency below Nyquist = {fs / 2:g} Hz",
                     self.antialias.cutoff)
        _require(self.attitude.jitter_corner < fs / 2, "attitude.jitter_corner",
                 f"a frequency below Nyquist = {fs / 2:g} Hz", self.attitude.jitter_corner)
        if self.sensors.model == "full":
            _require(self.testmass.k3 == 0, "testmass.k3",
                     "0 with sensors.model = 'full' (a symmetric body; use model 'direct' for k3 > 0)", self.testmass.k3)
        if self.sensors.model == "simplified":
            _require(self.spin.polhode_angle == 0, "spin.polhode_angle",
                     "0 with sensors.model = 'simplified' (a damped polhode; use model 'full')", self.spin.polhode_angle)
        if self.sensors.model == "direct":
            _require(self.spin.frequency_drift == 0, "spin.frequency_drift",
                     "0 with sensors.model = 'direct' (torque-free motion)", self.spin.frequency_drift)
        if self.testmass.k3 > 0:
            _require(self.sensors.model == "direct", "sensors.model", "'direct' for an asymmetric body (k3 > 0)",
                     self.sensors.model)
        for line in self.motion.signal:
            _require(line.frequency < fs / 2, "motion.signal.frequency", f"a frequency below Nyquist = {fs / 2:g} Hz",
                     line.frequency)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form that :func:`scenario_from_dict` reads back."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "source":
                continue
            out[f.name] = _to_plain(getattr(self, f.name))
        return out

    def replace(self, section: str, **values: Any) -> "Scenario":
        """A copy with keys of one section replaced, validated again."""
        d = self.to_dict()
        if section not in d:
            _fail("section", "one of " + ", ".join(d), section)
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
            _fail(key, "true or false", value)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(key, "an integer", value)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(key, "a number", value)
        try:
            return float(value)
        except OverflowError:  # an integer beyond the float range (TOML integers are unbounded here)
            _fail(key, "a number within the float range (|x| < 1.8e308)", value)
    if hint is str:
        if not isinstance(value, str):
            _fail(key, "a string", value)
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            _fail(key, "an array", value)
        item = args[0]
        return tuple(_convert(v, item, f"{key}[{i}]") for i, v in enumerate(value))
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            _fail(key, "a table", value)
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
        _fail("scenario", "a table of sections", data)
    sections = {}
    for name, value in data.items():
        if name not in _SECTIONS:
            _unknown(name, "", list(_SECTIONS))
        if not isinstance(value, dict):
            _fail(name, "a table", value)
        sections[name] = _build(_SECTIONS[name], value, name + ".")
    return Scenario(**sections, source=source)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file; errors name the file and the offending key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"scenario file not found: {path}") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    try:
        return scenario_from_dict(data, source=str(path))
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")  # pragma: no cover


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as TOML text (read back by :func:`load_scenario` to the same values)."""
    lines: list[str] = []
    for section, values in scenario.to_dict().items():
        lines.append(f"[{section}]")
        tables = []
        for key, value in values.items():
            if isinstance(value, list) and value and isinstance(value[0], dict):
                tables.append((key, value))
            else:
                lines.append(f"{key} = {_toml_value(value)}")
        for key, items in tables:
            for item in items:
                lines.append(f"[[{section}.{key}]]")
                lines.extend(f"{k} = {_toml_value(v)}" for k, v in item.items())
        lines.append("")
    return "\n".join(lines)
