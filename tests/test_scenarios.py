"""Every scenario script runs on a short horizon and reports its figures."""

import importlib.util
import json
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scenarios" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_paper_plant_short(tmp_path):
    s = _load("paper_plant").run(output=tmp_path, duration=5.0)
    assert s["sensors"] == 12 and (tmp_path / "sensor_data.h5").exists()
    assert abs(s["measured_noise_asd_m_rthz"] / 3e-12 - 1) < 0.1  # 5 s, 1-100 Hz: many averages
    for png in ("shape_spectrum.png", "sensor_output.png", "sensor_asd.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    json.dumps(s)


def test_paper_fig4_short(tmp_path):
    s = _load("paper_fig4").run(duration=21.0, output=tmp_path)
    assert s["spin_rel_error_20s"] <= 1e-6 * 3  # one noisy batch; the scenario's 30 s run is in the README
    assert 0.1 <= s["error_tracking_ratio"] <= 10
    assert (tmp_path / "fig4.png").exists()
    json.dumps(s)


def test_mc_floor_short(tmp_path):
    s = _load("mc_floor").run(duration=400.0, output=tmp_path)
    top = s["decades"][0][-1]  # 0.1-0.5 Hz, x axis: ~80 points
    assert abs(top["ratio"] - 1) < 4 * top["ratio_std"] + 0.05
    assert (tmp_path / "mc_floor.png").exists()
    json.dumps(s)


def test_cli_main_in_scenarios(capsys, tmp_path):
    # The scripts' command lines print a JSON summary last.
    mod = _load("paper_fig4")
    assert mod.main(["--duration", "8", "--output", str(tmp_path)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert "spin_rel_error_20s" in json.loads(last)


def test_compare_estimators_short(tmp_path):
    results = _load("compare_estimators").run(duration=25.0, output=tmp_path)
    assert set(results) == {"ls", "kf"}
    assert results["kf"]["crlb_ratio_20s"] < 3.0  # one seed: a χ₁ draw
    assert results["ls"]["crlb_ratio_20s"] > 10.0
    assert (tmp_path / "data.h5").exists() and (tmp_path / "spin_convergence.png").exists()
    json.dumps(results)


def test_kalman_spin_short(tmp_path):
    s = _load("kalman_spin").run(seeds=3, checkpoints=(5.0, 20.0), output=tmp_path)
    assert s["crlb_ratio_20s"] < 2.5 and s["ls_crlb_ratio_20s"] > 10.0
    assert (tmp_path / "kalman_spin.png").exists()
    json.dumps(s)


def test_kalman_mc_short(tmp_path):
    s = _load("kalman_mc").run(duration=300.0, output=tmp_path)
    top = s["decades"][0][-1]  # 0.1-1 Hz, x axis
    assert abs(top["ratio"] - 1) < 4 * top["ratio_std"] + 0.05
    assert (tmp_path / "kalman_mc.png").exists()
    json.dumps(s)


@pytest.mark.slow
def test_fmu_hosts_short(tmp_path):
    s = _load("fmu_hosts").run(runs=1, fmpy_runs=0, steps=50, output=tmp_path)
    assert s["failed_runs"] == 0 and s["total_runs"] == 8  # four kinds, two versions, one C-host run each
    assert {(r["kind"], r["version"]) for r in s["rows"] if r["runs"]} == {
        (k, v) for k in ("plant", "estimator", "controller", "spacecraft") for v in (2, 3)}
    assert (tmp_path / "fmu_hosts.json").exists()


def test_cosim_fmu_short(tmp_path):
    s = _load("cosim_fmu").run(duration=8.0, output=tmp_path)
    assert s["bit_identical"] and s["fmu_estimates"] == s["library_estimates"] > 0
    assert s["spin_rel_error_fmu"] < 1e-7
    json.dumps(s)


@pytest.mark.slow
def test_dragfree_loop_short(tmp_path):
    """The loop closed through the Kalman filter holds the spacecraft within nanometres."""
    s = _load("dragfree_loop").run(duration=300.0, output=tmp_path)
    assert s["gain_margin_db"] >= 6.0 and s["phase_margin_deg"] >= 35.0
    assert s["margins_mass_x0.5"]["stable"] and s["margins_mass_x1.5"]["stable"]
    assert max(s["residual_rms_m"]) < 3e-9
    assert max(s["measurement_error_rms_m"]) < 10e-12
    assert not s["thrust_saturated"]
    json.dumps(s)


@pytest.mark.slow
def test_sweep_sensors_short(tmp_path):
    """The K sweep on its shortest horizon, one seed, the local pool."""
    r = _load("sweep_sensors").run(seeds=1, duration=30.0, counts=(6, 12), where="pool", output=tmp_path)
    assert r["pool"]["points"] == 2 and set(r["summary"]) == {"K=6 ls", "K=6 kf", "K=12 ls", "K=12 kf"}
    assert r["summary"]["K=12 kf"]["crlb_ratio_rms"] < r["summary"]["K=12 ls"]["crlb_ratio_rms"]
    assert (tmp_path / "pool" / "summary.png").is_file()
    json.dumps(r)


@pytest.mark.slow
def test_polhode_leak_short(tmp_path, capsys):
    """The undamped-polhode scenario on a short horizon, with its printed report."""
    s = _load("polhode_leak").run(duration=60.0, output=tmp_path, show=True)
    out = capsys.readouterr().out
    assert "polhode frequency" in out and "largest MC ASD/floor" in out
    assert s["polhode_frequency_hz"] > 0 and s["in_band_lines"]
    json.dumps(s)


@pytest.mark.slow
def test_polhode_short(tmp_path):
    """The undamped/damped-polhode scenario on a small shape (l_max = 60), short runs."""
    import numpy as np

    from estimators.metrics import harmonic_information, spin_frequency_crlb
    from models.plant import Plant
    from models.scenario_toml import load_scenario

    mod = _load("polhode_sweep")
    base = load_scenario(mod.SCENARIO)
    sc = mod.case_scenario(base, k1=0.127, theta=1e-3, shape_seed=2, noise_seed=101, duration=5.0, l_max=60)
    template = Plant(sc)
    # The harmonics-only line bound is the white-noise bound of the fitted harmonic amplitudes.
    chunk = Plant(sc).step(20000)
    fitted = harmonic_information(chunk.z, np.unwrap(chunk.spin_phase), 1000.0, 10.9).amplitudes
    white = spin_frequency_crlb(fitted, 3e-12 * np.sqrt(500.0), 20000, 1000.0)
    assert abs(mod.line_bound(template, [20.0], harmonics_only=True)[0] / white - 1) < 0.01
    assert mod.line_bound(template, [20.0])[0] <= mod.line_bound(template, [20.0], harmonics_only=True)[0]
    s = mod.run(quick=True, polhode="off", l_max=60, thetas=(1e-4,), duration=150.0, damped_durations=(400.0,),
                damped_window=100.0, output=tmp_path)
    case = s["cases"][0]
    assert case["runs"] == 2 and case["kf"]["asd_ratio_max"] < 1.3  # lines of ~1e-11 m: no visible leak
    assert 0.1 < case["kf"]["spin"][0]["crlb_ratio_rms"] < 3.0
    assert case["ls"]["spin_rel_error_20s_max"] < 3e-6
    damped = s["damped"][0]
    assert damped["kf"]["windows"] == 4 and damped["line_over_noise"][0] > 10  # the lines visible at first
    assert damped["kf"]["largest_step_sigma"] < 5.0
    assert (tmp_path / "mc_asd_theta_1e-04.png").exists() and (tmp_path / "damped.png").exists()
    json.dumps(s)
