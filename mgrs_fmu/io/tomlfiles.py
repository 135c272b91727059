"""Reading the project's TOML files (drag-free, budget, system): one error format for a file
that is not TOML, for unknown keys, and for the scenario a file names."""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["named_scenario", "read_toml", "refuse_unknown"]


def read_toml(path: Path) -> dict[str, Any]:
    """The table of ``path``; a file that is not TOML is a ValueError naming it."""
    try:
        return tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML: {error}") from None


def refuse_unknown(given: Iterable[str], allowed: Iterable[str], path: Path, section: str | None = None) -> None:
    """A ValueError naming the first key of ``given`` not in ``allowed`` (top level, or
    ``section.key``) and the keys expected."""
    allowed = set(allowed)
    bad = sorted(set(given) - allowed)
    if not bad:
        return
    expected = ", ".join(sorted(allowed))
    if section is None:
        raise ValueError(f"{path}: unknown key {bad[0]!r}; expected one of {expected}")
    raise ValueError(f"{path}: {section}.{bad[0]}: unknown key; expected one of {expected}")


def named_scenario(data: dict[str, Any], path: Path):
    """The scenario of the file's ``plant_scenario`` key, a path relative to the file."""
    from models.scenario_toml import load_scenario
    from models.validation import InputTypeError

    plant_file = data.get("plant_scenario")
    if not isinstance(plant_file, str):
        raise InputTypeError(f"{path}: plant_scenario", "the path of a scenario TOML", repr(plant_file))
    return load_scenario((Path(path).parent / plant_file).resolve())
