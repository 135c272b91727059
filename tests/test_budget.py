"""The MC error budget (models/budget.py, mgrs budget, scenarios/error_budget.py)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from models.budget import BudgetInputs, error_budget
from models.plant import Plant
from models.scenario_toml import load_scenario
from models.sensors import pseudo_inverse
from models.systematics import angular_rate_limit

ROOT = Path(__file__).resolve().parents[1]


def _lines(scenario, **inputs):
    f, contributions = error_budget(scenario, BudgetInputs(**inputs))
    return f, {c.name: c.asd for c in contributions}


def _attitude_line_from_the_plant(scenario, attitude_asd: float) -> np.ndarray:
    """MC error ASD per axis [m/√Hz] for white attitude jitter ``attitude_asd`` [rad/√Hz]
    on each axis, from static tilts of 1 µrad through the plant (its readout is linear in
    the attitude)."""
    fs, f_spin = scenario.sensors.sample_rate, scenario.spin.frequency
    n = round(round(20 * f_spin) / f_spin * fs)  # whole spin periods in about 20 s
    level = Plant(scenario, attitude_input=True).step(n)
    pinv = pseudo_inverse(Plant(scenario).sensor_direction)
    tilt = 1e-6
    transfer = np.empty((3, 3))
    for j in range(3):
        attitude = np.zeros((n, 3))
        attitude[:, j] = tilt
        tilted = Plant(scenario, attitude_input=True).step(n, attitude=attitude)
        transfer[:, j] = pinv @ (tilted.z - level.z).mean(axis=0) / tilt
    return np.sqrt((transfer**2) @ np.full(3, attitude_asd**2))


def test_each_line_is_its_model():
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    f, lines = _lines(sc, attitude_asd=30e-6, gradient_asd=2e-5, expansion_coefficient=3e-6)
    # sensor noise: white 3 pm/√Hz through S† (12 icosahedral sensors: √(3/12))
    # (a few operations in float64 on each side: 1e-12 relative covers their round-off)
    np.testing.assert_allclose(lines["sensor noise"], 3e-12 * math.sqrt(3 / 12), rtol=1e-12)
    # attitude: the expectation from the plant itself, not from the budget's formula: the
    # static MC error of a small tilt about each housing axis, p̂ = S† of the change of the
    # sensor outputs averaged over whole spin periods (the plant's attitude gradients are
    # central differences of the readout; models.budget takes the zonal slope of Eq. 16-17)
    expected = _attitude_line_from_the_plant(sc, 30e-6)
    assert np.all(expected[:2] > 1e-12)  # a real coupling compared (tilts about x, y move p_y, p_x)
    # the spinning lines average to ~1e-5 of the zonal slope over 200 periods: 1e-4 relative
    np.testing.assert_allclose(lines["attitude jitter"][:, :2], np.broadcast_to(expected[:2], (f.size, 2)),
                               rtol=1e-4)
    # a tilt about the spin axis only shifts the spin phase: no static p, within that residual
    assert np.all(lines["attitude jitter"][:, 2] < 1e-4 * expected[:2].min())
    assert expected[2] < 1e-4 * expected[:2].min()
    # temperature gradient: α R² S_G along the spin axis (z) only
    np.testing.assert_allclose(lines["temperature gradient"][:, 2], 3e-6 * 0.0375**2 * 2e-5, rtol=1e-12)
    assert np.all(lines["temperature gradient"][:, :2] == 0)
    total = np.sqrt(sum(lines[k] ** 2 for k in ("sensor noise", "attitude jitter", "angular rate",
                                                "temperature gradient")))
    np.testing.assert_allclose(lines["total"], total, rtol=1e-12)


def test_angular_rate_is_out_of_band_below_the_limit_only():
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    limit = angular_rate_limit(1000)
    assert limit == pytest.approx(0.63e-6, rel=0.01)
    _, below = _lines(sc, angular_rate=0.9 * limit)
    assert np.all(below["angular rate"] == 0)
    f, above = _lines(sc, angular_rate=2 * limit)
    swept = above["angular rate"][:, 0]
    # harmonics up to l_max = 1000 land below 2·limit·1000/2π = 2e-4 Hz; none above it
    assert np.all(swept[f > 2.01e-4] == 0) and np.any(swept[f < 2e-4] > 10e-12)
    # an attitude corner rolls the jitter off as f⁻² above it
    f, rolled = _lines(sc, attitude_corner=0.01)
    ratio = rolled["attitude jitter"][:, 0] / rolled["attitude jitter"][0, 0]
    assert ratio[-1] == pytest.approx((0.01 / f[-1]) ** 2, rel=0.01)


def test_mgrs_budget_json_plot_and_errors(tmp_path, capsys):
    from mgrs_fmu.cli import main

    cfg = tmp_path / "b.toml"
    cfg.write_text((ROOT / "scenarios" / "error_budget.toml").read_text()
                   .replace('plant_scenario = "paper.toml"', f'plant_scenario = "{ROOT / "scenarios" / "paper.toml"}"'))
    assert main(["-q", "budget", str(cfg), "-o", str(tmp_path / "out"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["meets_requirement"] is True and s["total_max_m_rthz"] < 10e-12
    assert set(s["contributions"]) >= {"sensor noise", "attitude jitter", "angular rate", "temperature gradient",
                                       "total"}
    assert (tmp_path / "out" / "error_budget.png").stat().st_size > 0
    # ten times the paper's attitude bound breaks the requirement
    cfg.write_text(cfg.read_text().replace("attitude_asd = 30e-6", "attitude_asd = 300e-6"))
    assert main(["-q", "budget", str(cfg), "-o", str(tmp_path / "out"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip())["meets_requirement"] is False
    cfg.write_text(cfg.read_text().replace("gradient_asd", "gradiant_asd"))
    assert main(["-q", "budget", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "budget.gradiant_asd: unknown key" in err and err.count("\n") == 1
    cfg.write_text(cfg.read_text().replace("gradiant_asd = 1e-5", "gradient_asd = -1.0"))
    assert main(["-q", "budget", str(cfg)]) == 2
    assert "budget.gradient_asd: expected a number >= 0 [K/m/√Hz], got -1.0" in capsys.readouterr().err


def test_error_budget_scenario_runs(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("error_budget", ROOT / "scenarios" / "error_budget.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s = mod.run(output=tmp_path, show=False)
    assert s["within_optical_path_budget"] and Path(s["plot"]).is_file()
    pinv = pseudo_inverse(Plant(load_scenario(ROOT / "scenarios" / "paper.toml")).sensor_direction)
    assert s["contributions"]["sensor noise"]["asd_max_m_rthz"][0] == pytest.approx(
        3e-12 * math.sqrt(np.sum(pinv[0] ** 2)), rel=1e-12)
    # a scenario file works too, with its own attitude jitter
    from mgrs_fmu.runs.budget_table import load_budget

    sc_file = tmp_path / "sc.toml"
    sc_file.write_text((ROOT / "scenarios" / "paper.toml").read_text()
                       + "\n[attitude]\njitter_asd = 5e-6\njitter_corner = 0.5\n")
    _, inputs = load_budget(sc_file)
    assert inputs.attitude_asd == 5e-6 and inputs.attitude_corner == 0.5


def test_what_the_attitude_stage_leaves_is_the_spin_axis_offset_and_the_tilt_noise():
    """The line after the attitude stage: the zonal response the stage cannot learn is the
    one with dz/d cos ξ equal at every sensor, the MC offset along the spin axis, whose MC
    transfer is c [ŝ]× (a shift across the spin axis, none along it; ŝ = z here, so
    [[0, −c, 0], [c, 0, 0], [0, 0, 0]] to round-off); with the tilt's noise at its bound it
    relaxes the attitude ASD that keeps the MC within 10% of the floor (3.06 → 28.4 µrad/√Hz
    measured on the paper's scenario), and the line sits beside the total, not in it."""
    from models.budget import AFTER_STAGE, attitude_after_stage, attitude_limits

    scenario = load_scenario(ROOT / "scenarios" / "paper.toml")
    residual, noise = attitude_after_stage(scenario)
    c = residual[1, 0]
    expected = np.array([[0.0, -c, 0.0], [c, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert np.abs(residual - expected).max() <= 1e-9 * np.abs(residual).max()
    assert np.all(noise[:2] > 0) and noise[2] < 1e-6 * noise[:2].min()
    limits = attitude_limits(scenario)
    assert limits["with_stage_rad_rthz"] > 3 * limits["without_stage_rad_rthz"] > 0
    _, lines = _lines(scenario, attitude_asd=limits["with_stage_rad_rthz"])
    floor = lines["sensor noise"][0]
    after = lines[AFTER_STAGE][0]
    assert np.max(np.sqrt(floor**2 + after**2) / floor) == pytest.approx(1.1, rel=1e-9)
    others = [name for name in lines if name not in ("total", "attitude (Eq. 18 RSS)", AFTER_STAGE)]
    assert np.allclose(lines["total"], np.sqrt(sum(lines[n] ** 2 for n in others)), rtol=1e-12)
