"""`mgrs estimate` on our files and on a foreign minimal file (mgrs_fmu.estimate, cli)."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from mgrs_fmu.cli import main
from mgrs_fmu.io import read_estimate
from models.plant import Plant
from models.scenario import scenario_from_dict


@pytest.fixture(scope="module")
def data_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("est") / "data.h5"
    sc_path = path.parent / "sc.toml"
    sc_path.write_text('[testmass]\nl_max = 150\n[spin]\nfrequency = 9.87\n[simulation]\nduration = 12.0\nseed = 2\n')
    assert main(["-q", "simulate", str(sc_path), "--output", str(path)]) == 0
    return path


def test_estimate_writes_the_estimate_file(data_file, tmp_path, capsys):
    out = tmp_path / "est.h5"
    assert main(["estimate", str(data_file), "--method", "ls", "--output", str(out), "--json"]) == 0
    est = read_estimate(out)
    assert est.method == "ls" and est.time.size == 12
    # times are batch mid-times less the file's stated anti-alias delay
    delay = est.attrs["delay_applied"]
    assert delay > 0
    np.testing.assert_allclose(est.time, np.arange(12) + 0.4995 - delay)
    assert np.all(np.abs(est.spin_frequency[2:] - 9.87) < 1e-4)
    assert np.all(np.isfinite(est.p_covariance))


def test_estimate_reads_a_foreign_minimal_file(tmp_path):
    # A file with only the required items (no truth, no attributes of ours), written by h5py.
    sc = scenario_from_dict({"testmass": {"l_max": 100}, "spin": {"frequency": 7.3, "axis": [1.0, 2.0, 3.0]},
                             "sensors": {"layout": "octahedral", "count": 6}})
    plant = Plant(sc)
    chunk = plant.step(6000)
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "mgrs-sensor-data"
        f.attrs["format_version"] = 1
        f.attrs["sample_rate"] = 1000.0
        f["time"] = 100.0 + np.arange(6000) / 1000.0
        f["z"] = chunk.z
        f["sensor_direction"] = plant.sensor_directions
    out = tmp_path / "est.h5"
    assert main(["-q", "estimate", str(path), "--output", str(out)]) == 0
    est = read_estimate(out)
    assert est.attrs["delay_applied"] == 0.0
    np.testing.assert_allclose(est.time[0], 100.4995)
    assert abs(est.spin_frequency[-1] - 7.3) < 1e-4


def test_estimate_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    r = subprocess.run([sys.executable, "-m", "mgrs_fmu.cli", "estimate", str(bad), "--output", str(tmp_path / "e.h5")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stderr.startswith("mgrs: error:")
    assert not (tmp_path / "e.h5").exists()
