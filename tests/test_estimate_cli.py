"""`mgrs estimate` on our files and on a foreign minimal file (mgrs_fmu.runs.estimate, cli)."""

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
    with h5py.File(out) as f:  # the extra datasets: z0 per sensor, science/calibration per pair
        assert f["z0"].shape == (12, 12) and f["science"].shape == (12, 6) and f["calibration"].shape == (12, 6)
        np.testing.assert_allclose(f["science"][:], 0.5 * (f["z0"][:, 0::2] - f["z0"][:, 1::2]))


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
        f["sensor_direction"] = plant.sensor_direction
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


def test_estimate_writer_extra_datasets_are_checked(tmp_path):
    from mgrs_fmu.io import EstimateWriter

    path = tmp_path / "e.h5"
    with pytest.raises(ValueError, match=r"extra\['z0'\]: expected 2 rows, got shape \(3, 4\)"):
        with EstimateWriter(path, method="ls") as w:
            w.append(np.arange(2.0), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), np.ones(2), np.ones(2),
                     extra={"z0": np.zeros((3, 4))})
    assert not path.exists()
    with pytest.raises(ValueError, match="expected names other than the format's datasets, got 'p'"):
        with EstimateWriter(path, method="ls") as w:
            w.append(np.arange(2.0), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), np.ones(2), np.ones(2),
                     extra={"p": np.zeros((2, 3))})


def test_estimate_kf_writes_rows_at_the_output_rate(data_file, tmp_path, capsys):
    out = tmp_path / "kf.h5"
    assert main(["-q", "estimate", str(data_file), "--method", "kf", "--output", str(out), "--json"]) == 0
    est = read_estimate(out)
    assert est.method == "kf"
    np.testing.assert_allclose(np.diff(est.time), 0.1, atol=1e-9)  # 10 Hz by default
    assert abs(est.spin_frequency[-1] - 9.87) < 1e-5
    assert np.all(np.isfinite(est.p_covariance))
    taps = np.asarray(est.attrs["output_filter"])
    assert taps.size % 2 == 1 and abs(taps.sum() - 1.0) < 1e-9
    with h5py.File(out) as f:
        for name in ("z0", "spin_drift", "drift_probability", "spin_phase", "science"):
            assert f[name].shape[0] == est.time.size


def test_estimate_kf_rate_option(data_file, tmp_path):
    out = tmp_path / "kf20.h5"
    assert main(["-q", "estimate", str(data_file), "--method", "kf", "--rate", "20", "--output", str(out)]) == 0
    np.testing.assert_allclose(np.diff(read_estimate(out).time), 0.05, atol=1e-9)


def test_estimate_kf_bad_rate_is_one_line(data_file, tmp_path, capsys):
    out = tmp_path / "bad.h5"
    assert main(["-q", "estimate", str(data_file), "--method", "kf", "--rate", "7", "--output", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mgrs: error: --rate: expected a rate dividing the sample rate 1000 Hz, got 7.0" in err
    assert not out.exists()


def test_compare_json_has_the_keys_per_method(data_file, tmp_path, capsys):
    import json

    assert main(["-q", "compare", str(data_file), "--methods", "ls,kf", "--output", str(tmp_path / "c"),
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result) == {"ls", "kf"}
    for row in result.values():
        for key in ("spin_rel_error_5s", "crlb_ratio_5s", "asd_ratio_to_floor_max", "real_time_factor"):
            assert key in row
    # 12 s of data: no 20 s checkpoint, said as null rather than made up
    assert result["kf"]["spin_rel_error_20s"] is None
    assert result["kf"]["crlb_ratio_5s"] < result["ls"]["crlb_ratio_5s"]
    assert (tmp_path / "c" / "spin_convergence.png").stat().st_size > 0
    assert (tmp_path / "c" / "mc_asd.png").stat().st_size > 0


def test_compare_needs_truth(tmp_path, capsys):
    path = tmp_path / "no_truth.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "mgrs-sensor-data"
        f.attrs["format_version"] = 1
        f.attrs["sample_rate"] = 1000.0
        f["time"] = np.arange(100) / 1000.0
        f["z"] = np.zeros((100, 6))
        f["sensor_direction"] = np.vstack([np.eye(3), -np.eye(3)])
    assert main(["-q", "compare", str(path), "--output", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "truth/p" in err


def test_compare_rejects_unknown_method(data_file, capsys):
    assert main(["compare", str(data_file), "--methods", "ls,ukf"]) == 2
    assert "expected comma-separated names from ls, kf" in capsys.readouterr().err
