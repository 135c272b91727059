"""Scenario files (models.scenario)."""

import tomllib
from pathlib import Path

import pytest

from models.scenario import Scenario, ScenarioError, ScenarioTypeError, scenario_from_dict
from models.scenario_toml import load_scenario, scenario_to_toml
from models.validation import InputError

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["paper.toml", "paper_six_sensors.toml"])
def test_shipped_scenarios_load_and_round_trip(name):
    sc = load_scenario(ROOT / "scenarios" / name)
    again = scenario_from_dict(tomllib.loads(scenario_to_toml(sc)))
    assert again == sc


def test_paper_scenario_is_the_papers_configuration():
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert sc.testmass.radius == 0.0375 and sc.testmass.l_max == 1000
    assert sc.testmass.mc_offset_rms == 300e-9 and sc.testmass.shape_amplitude == 30e-9
    assert sc.spin.frequency == 10.0 and sc.sensors.sample_rate == 1000.0
    assert sc.sensors.noise_asd == 3e-12
    six = load_scenario(ROOT / "scenarios" / "paper_six_sensors.toml")
    assert six.sensors.n_sensors == 6


@pytest.mark.parametrize(
    "data,kind,match",
    [
        ({"sensors": {"nosie_asd": 1e-12}}, ScenarioError,
         r"^sensors\.nosie_asd: unknown key \(did you mean 'noise_asd'\?\)"),
        ({"sensor": {}}, ScenarioError, r"^sensor: unknown key \(did you mean 'sensors'\?\)"),
        ({"sensors": {"count": 7, "layout": "even"}}, ScenarioError,
         r"^sensors\.count: expected an even integer from 6 to 18 for layout 'even', got 7$"),
        ({"sensors": {"sample_rate": 0.0}}, ScenarioError, r"^sensors\.sample_rate: expected a number > 0 \[Hz\], got 0\.0$"),
        ({"sensors": {"sample_rate": "fast"}}, ScenarioTypeError, r"^sensors\.sample_rate: expected a number, got 'fast'$"),
        ({"sensors": {"noise_asd": -1e-12}}, ScenarioError,
         r"^sensors\.noise_asd: expected a number >= 0 \[m/√Hz\], got -1e-12$"),
        ({"testmass": {"l_max": 0}}, ScenarioError, r"^testmass\.l_max: expected an integer in \[1, 4000\], got 0$"),
        ({"testmass": {"l_max": 10.5}}, ScenarioTypeError, r"^testmass\.l_max: expected an integer, got 10\.5$"),
        ({"spin": {"frequency": 300.0}}, ScenarioError,
         r"^spin\.frequency: expected a frequency below Nyquist/2 = 250 Hz, got 300\.0$"),
        ({"sensors": {"layout": "custom", "sensor_direction": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}}, ScenarioError,
         r"^sensors\.sensor_direction: expected unit vectors \(\|norm - 1\| <= 1e-09\), got norm 2 in row 2$"),
        ({"spin": {"polhode_angle": 0.1}}, ScenarioError,
         r"^spin\.polhode_angle: expected 0 with sensors\.model = 'simplified'"),
        ({"antialias": {"enabled": "yes"}}, ScenarioTypeError, r"^antialias\.enabled: expected true or false, got 'yes'$"),
        ({"motion": {"signal": [{"amplitude": [1e-12, 0], "frequency": 0.1}]}}, ScenarioError,
         r"^motion\.signal\.amplitude: expected shape \(3,\), got shape \(2,\)$"),
    ],
)
def test_invalid_scenarios_name_the_key(data, kind, match):
    with pytest.raises(kind, match=match) as caught:
        scenario_from_dict(data)
    # One family of errors: a ScenarioError is an InputError; a wrong kind is also a TypeError.
    assert isinstance(caught.value, InputError)
    assert isinstance(caught.value, TypeError) == (kind is ScenarioTypeError)


def test_the_old_spelling_of_sensor_direction_is_an_unknown_key(tmp_path):
    """``sensors.directions`` is refused like any unknown key, in a file and in replace, with
    the key it resembles and the keys expected."""
    rows = "[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]"
    old = tmp_path / "old.toml"
    old.write_text(f"[sensors]\nlayout = 'custom'\ndirections = {rows}\n")
    expected = (r"sensors\.directions: unknown key \(did you mean 'sensor_direction'\?\); expected one of: "
                r"layout, count, sensor_direction, noise_asd, noise_knee_frequency, sample_rate, model, line_tolerance$")
    with pytest.raises(ScenarioError, match=r"^.*old\.toml: " + expected):
        load_scenario(old)
    with pytest.raises(ScenarioError, match="^" + expected):
        Scenario().replace("sensors", layout="custom", directions=[[1.0, 0.0, 0.0]])
    assert not hasattr(Scenario().sensors, "directions")


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors]\ncount = \n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML: "):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match=r"^scenario file not found: .*missing\.toml$"):
        load_scenario(tmp_path / "missing.toml")
    bad.write_text("[sensors]\ncount = 5\nlayout = 'even'\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: sensors\.count: expected an even integer from 6 to 18 for layout 'even', got 5$"):
        load_scenario(bad)


def test_replace_validates():
    sc = Scenario()
    assert sc.replace("simulation", duration=5.0).simulation.duration == 5.0
    with pytest.raises(ScenarioError, match=r"^simulation\.duration: expected a number > 0 \[s\], got -1\.0$"):
        sc.replace("simulation", duration=-1.0)
