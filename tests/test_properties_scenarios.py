"""Property-based tests (hypothesis) of the input handling: bad input gets a clear error
naming the item, good input is taken as it is.

- Scenarios (models.scenario): paper.toml with an unknown key anywhere or one value
  replaced by any TOML value is a valid Scenario holding that value or a ScenarioError
  naming the key (or the key of the constraint it broke); load_scenario on the same TOML
  text agrees.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import re
import string
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import pytest
from _properties import PAPER, SOME
from hypothesis import given
from hypothesis import strategies as st

from models.scenario import Scenario, ScenarioError, SignalLine, scenario_from_dict
from models.scenario_toml import load_scenario


# ============================================================================ scenarios
_PAPER_DATA = tomllib.loads(PAPER.read_text())
_FIELDS: dict[str, list[str]] = {name: list(section) for name, section in Scenario().to_dict().items()}
_SIGNAL_FIELDS = [field.name for field in dataclasses.fields(SignalLine)]

_RELATED: dict[str, set[str]] = {
    # The cross-field checks (Scenario.__post_init__, SensorConfig): a value may be
    # reported through the key of the constraint it broke.
    "sensors.sample_rate": {"spin.frequency", "antialias.cutoff", "attitude.jitter_corner", "motion.signal.frequency"},
    "sensors.layout": {"sensors.count", "sensors.sensor_direction"},
    "sensors.model": {"testmass.k3", "spin.polhode_angle", "spin.frequency_drift"},
    "testmass.k3": {"sensors.model"},
    "antialias.enabled": {"antialias.cutoff"},
}


def _dotted(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _nodes(value: Any, path: tuple = ()) -> list[tuple]:
    """Paths to every table entry and array item below ``value``."""
    out = []
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, child in items:
        out.append((*path, key))
        out.extend(_nodes(child, (*path, key)))
    return out


def _at(data: Any, path: tuple) -> Any:
    for part in path:
        data = data[part]
    return data


def _allowed_keys(path: tuple) -> set[str]:
    """Keys an error about the value at ``path`` may name: its own dotted key, an
    enclosing one, any inside it (a table put there), with or without array indices (the
    checks of a signal line say ``motion.signal.frequency``), and the related ones."""
    own = _dotted(path)
    keys = {own} | {_dotted(path[:i]) for i in range(1, len(path))}
    keys |= {re.sub(r"\[\d+\]", "", key) for key in keys}
    for key in list(keys):
        keys |= _RELATED.get(key, set())
    return keys


def _names_key(message: str, allowed: set[str], own: str) -> bool:
    key = message.split(": ", 1)[0]
    return key in allowed or key.startswith((own + ".", own + "["))


_TOML_KEYS = st.text(alphabet=string.ascii_letters + string.digits + "_-", min_size=1, max_size=10)
_TOML_SCALARS = st.one_of(
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.just(10**400),  # TOML integers have no bound in tomllib
    st.floats(),  # any, with nan, ±inf, subnormals, -0.0
    st.text(alphabet=string.ascii_letters + string.digits + " _-.'", max_size=12),
    st.sampled_from(["icosahedral", "octahedral", "even", "custom", "full", "direct", "simplified"]),
    st.datetimes(min_value=datetime.datetime(1900, 1, 1), max_value=datetime.datetime(2100, 1, 1))
    .map(lambda t: t.replace(fold=0)),  # TOML has no fold
    st.dates(min_value=datetime.date(1900, 1, 1), max_value=datetime.date(2100, 1, 1)),
)
_TOML_VALUES = st.recursive(_TOML_SCALARS, lambda inner: st.lists(inner, max_size=4)
                            | st.dictionaries(_TOML_KEYS, inner, max_size=3), max_leaves=6)


def _numbers_like(value: Any) -> st.SearchStrategy:
    """Out-of-range candidates of the same type as ``value``."""
    if isinstance(value, bool):
        return st.booleans()
    if isinstance(value, int):
        return st.one_of(st.integers(-(10**6), 10**6), st.integers(-(2**70), 2**70))
    if isinstance(value, float):
        return st.one_of(st.floats(), st.floats(-1e4, 1e4), st.integers(-(10**6), 10**6), st.just(10**400))
    return _TOML_VALUES


@st.composite
def scenario_changes(draw) -> tuple[dict, tuple, str, Any]:
    """paper.toml as data with one change: ``(data, path, kind, value)``."""
    data = json.loads(json.dumps(_PAPER_DATA))  # a deep copy (paper.toml is JSON-like)
    if draw(st.booleans()):
        table = draw(st.sampled_from([(), *[p for p in _nodes(data) if isinstance(_at(data, p), dict)]]))
        known = (list(_FIELDS) if table == () else _SIGNAL_FIELDS if table[:2] == ("motion", "signal")
                 else _FIELDS[table[0]])
        key = draw(_TOML_KEYS.filter(lambda s: s not in known))
        value = draw(_TOML_VALUES)
        _at(data, table)[key] = value
        return data, (*table, key), "unknown", value
    path = draw(st.sampled_from(_nodes(data)))
    value = draw(st.one_of(_numbers_like(_at(data, path)), _TOML_VALUES))
    _at(data, path[:-1])[path[-1]] = value
    return data, path, "replaced", value


def _toml(value: Any) -> str:
    """``value`` as TOML: tables inline, so one line per top-level key."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, datetime.date)):
        return value.isoformat() if isinstance(value, datetime.date) else repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string for this alphabet
    if isinstance(value, list):
        return "[" + ", ".join(map(_toml, value)) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"


@SOME
@given(scenario_changes())
def test_a_changed_scenario_is_valid_with_that_value_or_names_the_key(change):
    data, path, kind, value = change
    own = _dotted(path)
    try:
        sc = scenario_from_dict(data)
    except ScenarioError as error:
        message = str(error)
        if kind == "unknown":
            assert message.startswith(f"{own}: unknown key"), message
        else:
            assert _names_key(message, _allowed_keys(path), own), (own, message)
            assert "unknown key" in message or (": expected " in message and ", got " in message), message
        outcome: Any = message
    else:
        assert kind == "replaced", "an unknown key was accepted"
        if not isinstance(value, (dict, list)):
            held = _at(sc.to_dict(), path)
            assert held == value and type(held) in (type(value), float), (own, held, value)
        outcome = sc
    # The same text as a file: load_scenario agrees and names the file.
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "changed.toml"
        file.write_text("".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in data.items()))
        try:
            loaded: Any = load_scenario(file)
        except ScenarioError as error:
            loaded = str(error)
            assert loaded == f"{file}: {outcome}"
        else:
            assert loaded == outcome


@pytest.mark.parametrize(
    ("section", "values", "key"),
    [
        ("sensors", {"sample_rate": 0.0}, "sensors.sample_rate"),
        ("sensors", {"noise_asd": -1e-12}, "sensors.noise_asd"),
        ("sensors", {"layout": "even", "count": 9}, "sensors.count"),
        ("spin", {"frequency": 260.0}, "spin.frequency"),
        ("testmass", {"l_max": 0}, "testmass.l_max"),
        ("testmass", {"radius": 10**400}, "testmass.radius"),
        ("sensors", {"layout": "custom", "sensor_direction": [[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]},
         "sensors.sensor_direction"),
    ],
)
def test_the_listed_bad_scenarios_name_their_key(section, values, key):
    # The listed bad scenarios, each once: fs <= 0, negative noise, K odd where pairs are
    # needed, spin above Nyquist/2, l_max < 1, a number beyond float (OverflowError before),
    # directions not spanning 3-D (accepted at load before, failing later in the plant).
    data = json.loads(json.dumps(_PAPER_DATA))
    data[section].update(values)
    with pytest.raises(ScenarioError, match=rf"^{re.escape(key)}: expected "):
        scenario_from_dict(data)
