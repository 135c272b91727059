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
