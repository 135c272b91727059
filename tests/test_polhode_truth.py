"""The optional polhode truth of sensor-data files: truth/polhode_phase and truth/polhode_frequency."""

import numpy as np
import pytest

from mgrs_fmu.io import SensorDataWriter, read_sensor_data
from mgrs_fmu.runs.simulate import simulate_to_file
from models.plant import Plant
from models.scenario import scenario_from_dict
from models.validation import InputError


def _scenario(**spin):
    return scenario_from_dict({"testmass": {"l_max": 20}, "spin": spin,
                               "sensors": {"model": "full" if spin else "simplified"},
                               "simulation": {"duration": 0.5, "chunk_duration": 0.2, "seed": 5}})


@pytest.mark.parametrize("spin", [{"polhode_angle": 0.05, "polhode_phase": 0.4},
                                  {"polhode_angle": 0.05, "polhode_damping_rate": 0.1}])
def test_a_polhode_file_carries_the_plants_polhode_truth(tmp_path, spin):
    # The file's items are the plant's own arrays (written as float64): equal bit for bit.
    sc = _scenario(**spin)
    simulate_to_file(sc, tmp_path / "data.h5")
    data = read_sensor_data(tmp_path / "data.h5")
    chunk = Plant(sc).step(500)
    assert np.array_equal(data.truth["polhode_phase"], chunk.polhode_phase)
    assert np.array_equal(data.truth["polhode_frequency"], chunk.polhode_frequency)
    assert np.all(np.abs(data.truth["polhode_phase"]) <= np.pi)
    assert np.all(data.truth["polhode_frequency"] > 0.5)  # Ω_p/2π ≈ k1 f/(1 + k1) ≈ 0.9 Hz
    assert np.ptp(data.truth["polhode_phase"]) > 1.0  # a moving phase was compared


def test_a_file_without_polhode_has_neither_item(tmp_path):
    simulate_to_file(_scenario(), tmp_path / "data.h5")
    truth = read_sensor_data(tmp_path / "data.h5").truth
    assert set(truth) == {"p", "spin_frequency", "spin_phase"}


def test_the_writer_takes_polhode_truth_only_when_asked(tmp_path):
    dirs = np.eye(3)
    rows = {"time": np.arange(3) / 1e3, "z": np.zeros((3, 3)), "p": np.zeros((3, 3)),
            "spin_frequency": np.full(3, 10.0), "spin_phase": np.zeros(3)}
    with SensorDataWriter(tmp_path / "a.h5", sample_rate=1e3, sensor_direction=dirs) as out:
        with pytest.raises(InputError, match=r"^polhode=False: expected no polhode truth, got polhode_phase$"):
            out.append(**rows, polhode_phase=np.zeros(3))
        out.append(**rows)
    with SensorDataWriter(tmp_path / "b.h5", sample_rate=1e3, sensor_direction=dirs, polhode=True) as out:
        with pytest.raises(InputError, match=r"^truth=True, polhode=True: expected p, spin_frequency, spin_phase, "
                                              r"polhode_phase and polhode_frequency, got no polhode_frequency$"):
            out.append(**rows, polhode_phase=np.zeros(3))
        out.append(**rows, polhode_phase=np.zeros(3), polhode_frequency=np.ones(3))
    assert np.array_equal(read_sensor_data(tmp_path / "b.h5").truth["polhode_frequency"], np.ones(3))
