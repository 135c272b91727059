"""Scenario files (models.scenario)."""

import tomllib
from pathlib import Path

import pytest

from models.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict, scenario_to_toml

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
    "data,match",
    [
        ({"sensors": {"nosie_asd": 1e-12}}, r"sensors\.nosie_asd: unknown key \(did you mean 'noise_asd'\?\)"),
        ({"sensor": {}}, r"sensor: unknown key \(did you mean 'sensors'\?\)"),
        ({"sensors": {"count": 7, "layout": "even"}}, r"sensors\.count: expected an even integer from 6 to 18.*got 7"),
        ({"sensors": {"sample_rate": 0.0}}, r"sensors\.sample_rate: expected a rate > 0 Hz, got 0\.0"),
        ({"sensors": {"sample_rate": "fast"}}, r"sensors\.sample_rate: expected a number, got 'fast'"),
        ({"sensors": {"noise_asd": -1e-12}}, r"sensors\.noise_asd: expected an ASD >= 0"),
        ({"testmass": {"l_max": 0}}, r"testmass\.l_max: expected an integer from 1 to 4000, got 0"),
        ({"testmass": {"l_max": 10.5}}, r"testmass\.l_max: expected an integer, got 10\.5"),
        ({"spin": {"frequency": 300.0}}, r"spin\.frequency: expected a frequency below Nyquist/2 = 250 Hz, got 300\.0"),
        ({"sensors": {"layout": "custom", "directions": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}},
         r"sensors\.directions\[2\]: expected a unit vector"),
        ({"spin": {"polhode_angle": 0.1}}, r"spin\.polhode_angle: expected 0 with sensors\.model = 'simplified'"),
        ({"antialias": {"enabled": "yes"}}, r"antialias\.enabled: expected true or false, got 'yes'"),
        ({"motion": {"signal": [{"amplitude": [1e-12, 0], "frequency": 0.1}]}},
         r"motion\.signal\.amplitude: expected a 3-vector"),
    ],
)
def test_invalid_scenarios_name_the_key(data, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors]\ncount = \n")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "missing.toml")
    bad.write_text("[sensors]\ncount = 5\nlayout = 'even'\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: sensors\.count"):
        load_scenario(bad)


def test_replace_validates():
    sc = Scenario()
    assert sc.replace("simulation", duration=5.0).simulation.duration == 5.0
    with pytest.raises(ScenarioError, match="simulation.duration"):
        sc.replace("simulation", duration=-1.0)
