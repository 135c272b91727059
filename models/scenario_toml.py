"""Scenario files in TOML: reading one, with the kinds checked key by key, and writing one back.

:func:`load_scenario` reads a file into a :class:`~models.scenario.Scenario` (the keys and
their meaning are in :mod:`models.scenario`, which builds and checks it from the parsed
tables with :func:`~models.scenario.scenario_from_dict`); :func:`scenario_to_toml` writes
one that reads back to the same values.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from .scenario import Scenario, ScenarioError, scenario_from_dict

__all__ = ["load_scenario", "scenario_to_toml"]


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
