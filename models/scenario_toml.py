"""Scenario files in TOML: reading with the kinds checked key by key, and writing back.

:func:`load_scenario` and :func:`scenario_from_dict` build a :class:`~models.scenario.Scenario`
(the keys and their meaning are in :mod:`models.scenario`, which re-exports these functions);
:func:`scenario_to_toml` writes one that reads back to the same values. Unknown keys name the
closest known one; old spellings of a key (``DEPRECATED_KEYS``) are read with a
DeprecationWarning.
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
import typing
import warnings
from pathlib import Path
from typing import Any

from .scenario import (
    DEPRECATED_KEYS,
    AntiAliasConfig,
    AttitudeConfig,
    MotionConfig,
    Scenario,
    ScenarioError,
    ScenarioTypeError,
    SensorConfig,
    SimulationConfig,
    SpinConfig,
    TestMassConfig,
)
from .validation import fail

__all__ = ["load_scenario", "scenario_from_dict", "scenario_to_toml"]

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
        new = DEPRECATED_KEYS.get((where.rstrip("."), key))
        if new is not None:
            warnings.warn(f"{where}{key} is deprecated and will be refused in the next release; use {where}{new}",
                          DeprecationWarning, stacklevel=2)
            if new in data:
                fail(where + key, f"no {where}{key} beside {where}{new} (the same key, spelled twice)", value,
                     ScenarioError)
            key = new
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
        if not exc.name:
            raise ScenarioError(f"{path}: {exc}") from None
        raise type(exc)(f"{path}: {exc.name}", exc.expected, exc.got) from None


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
