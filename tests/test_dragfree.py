"""models/spacecraft.py and models/dragfree.py: the drag-free plant and its controller design."""

import math

import control
import numpy as np
import pytest

from models.dragfree import _loop, design
from models.spacecraft import SpacecraftDisturbances, SpacecraftParameters, linear_plant, saturate, spacecraft_nlsys


def test_nlsys_linearises_to_the_transfer_function():
    prm = SpacecraftParameters()
    lin = control.linearize(spacecraft_nlsys(prm), np.zeros(6), np.zeros(9))
    w = 2 * np.pi * np.array([1e-3, 1e-2, 0.1])
    g = linear_plant(prm)
    for axis in range(3):
        siso = control.ss(lin.A, lin.B[:, axis:axis + 1], lin.C[axis:axis + 1, :], lin.D[axis:axis + 1, axis:axis + 1])
        np.testing.assert_allclose(siso(1j * w).ravel(), g(1j * w).ravel(), rtol=1e-9)
    # the force input acts like thrust, the TM acceleration with the opposite sign and 1/M
    assert lin.B[3, 3] == pytest.approx(-1 / prm.mass) and lin.B[3, 6] == pytest.approx(1.0)


def test_saturation_and_seeded_disturbances():
    clipped, hit = saturate(np.array([50e-6, -150e-6, 0.0]), 100e-6)
    assert hit and clipped.tolist() == [50e-6, -100e-6, 0.0]
    assert saturate(np.zeros(3), 1e-6)[1] is False
    prm = SpacecraftParameters()
    a = SpacecraftDisturbances(prm, 10.0, seed=4).draw(20000)
    b = SpacecraftDisturbances(prm, 10.0, seed=4).draw(20000)
    np.testing.assert_array_equal(a[0], b[0])
    force, a_tm = a
    assert force[:, 0].mean() == pytest.approx(prm.srp_force, rel=1e-3)
    # white noise of ASD A at fs has per-sample deviation A·√(fs/2)
    assert force[:, 1].std() == pytest.approx(prm.thruster_asd * math.sqrt(5.0), rel=0.03)
    assert a_tm[:, 2].std() == pytest.approx(prm.tm_acceleration_asd * math.sqrt(5.0), rel=0.03)
    with pytest.raises(ValueError, match="spacecraft.mass: expected a number > 0"):
        SpacecraftParameters(mass=0.0)


def test_design_meets_the_margins_with_the_delay():
    d = design(delay=1.0)
    nominal = d.margins["nominal"]
    assert nominal["stable"] and nominal["phase_margin_deg"] >= 35.0 and nominal["gain_margin_db"] >= 6.0
    assert nominal["gain_crossover_hz"] == pytest.approx(0.02, rel=0.05)
    # ±6 dB of loop gain either way stays stable (the loop is conditionally stable: the
    # lower margin counts too), checked on the closed-loop poles directly.
    plant = linear_plant()
    for factor in (0.5, 2.0):
        closed = control.feedback(factor * _loop(d.discrete, plant, d.dt, d.delay), 1)
        assert np.all(np.abs(control.poles(closed)) < 1.0), factor
    # ±50% spacecraft mass: still stable, margins reported
    for key in ("mass_x0.5", "mass_x1.5"):
        assert d.margins[key]["stable"]
        assert d.margins[key]["phase_margin_deg"] > 20.0


def test_three_axis_controller_is_the_siso_law_with_the_feedback_sign():
    d = design()
    ctrl = d.to_controller()
    siso = control.ss(d.discrete)
    rng = np.random.default_rng(1)
    u = 1e-9 * rng.normal(size=(50, 3))
    y = np.array([ctrl.step(row) for row in u])
    for axis in range(3):
        ref = control.forced_response(siso, T=np.arange(50) * d.dt, U=u[:, axis]).outputs
        np.testing.assert_allclose(y[:, axis], -ref, rtol=1e-9, atol=1e-20)


def test_design_rejects_a_crossover_too_close_to_the_rate():
    with pytest.raises(ValueError, match="crossover: expected below a tenth of the control rate"):
        design(crossover=2.0)


def test_relative_motion_is_the_zoh_double_integrator_and_chunk_invariant():
    from models.spacecraft import RelativeMotion

    prm = SpacecraftParameters(stiffness=0.0)
    a = np.full((1000, 3), 1e-9)
    p = RelativeMotion(prm, 1000.0).step(a)
    t = np.arange(1000) / 1000.0  # p(t_k) with a held over [t_k, t_k+1)
    np.testing.assert_allclose(p[:, 0], 0.5 * 1e-9 * t**2, rtol=1e-9, atol=1e-24)
    rng = np.random.default_rng(0)
    acc = 1e-10 * rng.normal(size=(999, 3))
    whole = RelativeMotion(SpacecraftParameters(), 1000.0).step(acc)
    parts = RelativeMotion(SpacecraftParameters(), 1000.0)
    pieces = np.concatenate([parts.step(acc[i:i + 111]) for i in range(0, 999, 111)])
    np.testing.assert_array_equal(whole, pieces)


def test_mgrs_dragfree_json_and_errors(tmp_path, capsys):
    import json
    from pathlib import Path

    from mgrs_fmu.cli import main

    root = Path(__file__).resolve().parents[1] / "scenarios"
    cfg = tmp_path / "df.toml"
    cfg.write_text((root / "dragfree.toml").read_text().replace('plant_scenario = "paper.toml"',
                                                                f'plant_scenario = "{root / "paper.toml"}"'))
    assert main(["-q", "dragfree", str(cfg), "--duration", "60", "-o", str(tmp_path / "out"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("residual_rms_m", "gain_margin_db", "phase_margin_deg", "measurement_error_rms_m", "thrust_saturated"):
        assert key in s
    assert (tmp_path / "out" / "bode.png").stat().st_size > 0 and (tmp_path / "out" / "residual_asd.png").exists()
    cfg.write_text(cfg.read_text().replace("mass = 480.0", "mas = 480.0"))
    assert main(["-q", "dragfree", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "spacecraft.mas: unknown key" in err
