"""models/spacecraft.py and models/dragfree.py: the drag-free plant and its controller design."""

import math
from pathlib import Path

import control
import numpy as np
import pytest

from models.dragfree import design, loop_transfer
from models.spacecraft import (
    SpacecraftDisturbances,
    SpacecraftParameters,
    linear_plant,
    saturate,
    spacecraft_nlsys,
)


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
        closed = control.feedback(factor * loop_transfer(d.discrete, plant, d.dt, d.delay), 1)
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
    n = siso.nstates
    for axis in range(3):
        # from the bumpless start: the state x = X u of the first input
        x0 = ctrl.start[axis * n:(axis + 1) * n, axis] * u[0, axis]
        ref = control.forced_response(siso, T=np.arange(50) * d.dt, U=u[:, axis], X0=x0).outputs
        # the same recursion summed in another order: round-off only (~50 steps of a few ulp)
        np.testing.assert_allclose(y[:, axis], -ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_the_bumpless_start_answers_a_first_step_without_the_derivative_kick():
    """The designed controller's first output for a constant input is its proportional part:
    from then on the output grows by the same step every period (the integral action alone),
    as it would had the input stood there for ever; started from 0 the same law answers the
    step with its high-frequency gain, over 40 times more."""
    d = design(crossover=0.1, delay=0.327)
    u = np.array([1e-7, -2e-7, 0.0])
    held = d.to_controller()
    y = np.array([held.step(u) for _ in range(6)])
    steps = np.diff(y, axis=0)
    # one constant increment per period: the integrator's, to round-off (a few ulp of y)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), rtol=1e-9, atol=1e-15)
    assert np.all(np.abs(steps[:, :2]) < 1e-2 * np.abs(y[0, :2]))
    cold = d.to_controller()
    cold.start = None
    cold.reset()
    kick = cold.step(u)
    assert np.all(np.abs(kick[:2]) > 40 * np.abs(y[0, :2]))
    assert np.all(kick[:2] * y[0, :2] > 0) and y[0, 2] == kick[2] == 0.0
    held.reset()  # a reset starts again from the start state
    np.testing.assert_array_equal(held.step(u), y[0])
    from models.controller import DiscreteController

    again = DiscreteController.from_json(held.to_json())
    np.testing.assert_array_equal(again.start, held.start)


def test_the_design_holds_its_margins_over_the_box_for_both_files():
    """The default PID form keeps 6 dB and 35 degrees over the mass x0.5-1.5, stiffness
    -4e-6..+1e-6 s^-2, latency x0.5-1.5 box at the corners and the middle of each range, for
    the Kalman loop (10 Hz, 0.327 s, 0.1 Hz) and the batch-LS loop (1 Hz, 0.5 s, 0.03 Hz);
    the lead form it replaces does not."""
    from models.dragfree_robustness import RobustnessBox, margins_over_box

    box = RobustnessBox(points=3)
    prm = SpacecraftParameters()
    for rate, delay, crossover in ((10.0, 0.327, 0.1), (1.0, 0.5, 0.03)):
        found = margins_over_box(design(prm, control_rate=rate, delay=delay, crossover=crossover), prm, box)
        assert not found.unstable
        assert found.worst_gain["gain_margin_db"] >= 6.0 and found.worst_phase["phase_margin_deg"] >= 35.0, rate
        old = margins_over_box(design(prm, control_rate=rate, delay=delay, crossover=crossover, shape="lead"),
                               prm, box)
        assert old.worst_gain["gain_margin_db"] < 6.0 and old.worst_phase["phase_margin_deg"] < 35.0
    with pytest.raises(ValueError, match="shape: expected one of pid, lead"):
        design(shape="pd")


def test_design_rejects_a_crossover_too_close_to_the_rate():
    with pytest.raises(ValueError, match="crossover: expected below a tenth of the control rate"):
        design(crossover=2.0)


def test_relative_motion_is_the_zoh_double_integrator_and_chunk_invariant():
    from models.spacecraft import RelativeMotion

    prm = SpacecraftParameters(stiffness=0.0)
    a = np.full((1000, 3), 1e-9)
    p = RelativeMotion(prm, 1000.0).step(a)
    t = np.arange(1000) / 1000.0  # p(t_k) with a held over [t_k, t_k+1)
    # the exact ZOH of a double integrator, stepped 1000 times: the round-off of the
    # recursion grows with the step count, to ~1e-10 relative: 1e-9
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


@pytest.mark.parametrize(("options", "message"), [
    (["--fmu", "--block-samples", "7"], ("--block-samples: expected a divisor of the control period's 100 samples "
                                         "(0.1 s at 1000 Hz: 1, 2, 4, 5, 10, 20, 25, 50, 100), got 7")),
    (["--fmu", "--fmu-step", "sample", "--block-samples", "10"],
     "--block-samples: expected 1 (or none) with --fmu-step 'sample', got 10"),
    (["--block-samples", "10"], "--fmu-step, --block-samples: expected with --fmu only"),
    ([], "--duration: expected at least 5.1 s (the measurement-error ASD needs 2.2 s of estimator rows"),
    (["--fmu"], "--duration: expected at least 5.1 s"),
])
def test_mgrs_dragfree_refuses_bad_fmu_steps_before_any_output(options, message, tmp_path, capsys):
    from pathlib import Path

    from mgrs_fmu.cli import main

    cfg = Path(__file__).resolve().parents[1] / "scenarios" / "dragfree.toml"
    out = tmp_path / "out"
    assert main(["-q", "dragfree", str(cfg), "--duration", "1", "-o", str(out), *options]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("name", ["dragfree.toml", "dragfree_ls.toml"])
def test_the_shortest_loop_runs_and_a_shorter_one_is_refused(name):
    """At shortest_duration the loop forms every figure (before it, a run of a few seconds
    ended in NumPy's 'need at least one array to concatenate' or an ASD's f_max); 1% shorter
    is refused up front, naming the duration and the minimum."""
    from mgrs_fmu.runs.loop import load_dragfree, run_dragfree, shortest_duration

    cfg = load_dragfree(Path(__file__).resolve().parents[1] / "scenarios" / name)
    cfg.duration = shortest_duration(cfg)
    s = run_dragfree(cfg)
    assert np.all(np.isfinite(s["measurement_error_asd_m_rthz"])) and np.all(np.isfinite(s["residual_rms_m"]))
    cfg.duration *= 0.99
    with pytest.raises(ValueError, match=r"^duration: expected at least [0-9.]+ s .* got [0-9.]+ s$"):
        run_dragfree(cfg)


@pytest.mark.parametrize("options", [[], ["--fmu"], ["--fmu", "--fmu-step", "sample"]])
def test_a_duration_between_control_periods_is_refused(options, tmp_path, capsys):
    """The library loop steps whole control periods and the FMU loop whole FMU steps: at
    5.15 s (half a 0.1 s period past 5.1 s) they would run 5.2 s and 5.15 s, and each report
    5.15. Refused before any output, naming the periods on either side."""
    from mgrs_fmu.cli import main

    cfg = Path(__file__).resolve().parents[1] / "scenarios" / "dragfree.toml"
    out = tmp_path / "out"
    assert main(["-q", "dragfree", str(cfg), "--duration", "5.15", "-o", str(out), *options]) == 2
    err = capsys.readouterr().err
    assert err == ("mgrs: error: --duration: expected a whole number of control periods (0.1 s at 10 Hz: 5.1 or "
                   "5.2 s), got 5.15 s\n")
    assert not out.exists()


def test_a_drag_free_file_too_short_is_named(tmp_path, capsys):
    from mgrs_fmu.cli import main

    text = (Path(__file__).resolve().parents[1] / "scenarios" / "dragfree.toml").read_text()
    assert "duration = 10000.0" in text
    cfg = tmp_path / "short.toml"
    cfg.write_text(text.replace("duration = 10000.0", "duration = 3.0").replace(
        'plant_scenario = "paper.toml"', f'plant_scenario = "{Path(__file__).resolve().parents[1]}/scenarios/paper.toml"'))
    out = tmp_path / "out"
    assert main(["-q", "dragfree", str(cfg), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mgrs: error: {cfg}: duration: expected at least 5.1 s") and err.count("\n") == 1
    assert not out.exists()


def test_the_shortest_loop_runs_in_libcosim(tmp_path):
    """Unstaged, libcosim adds three steps of latency to the loop (0.3 s in blocks): the
    shortest run still forms every figure there."""
    from mgrs_fmu.runs.loop import load_dragfree, shortest_duration
    from mgrs_fmu.runs.loop_fmu import run_dragfree_fmu

    cfg = load_dragfree(Path(__file__).resolve().parents[1] / "scenarios" / "dragfree.toml")
    cfg.duration = shortest_duration(cfg)
    s = run_dragfree_fmu(cfg, engine="libcosim", fmu_dir=tmp_path / "fmus", fmu_step="block")
    assert np.all(np.isfinite(s["measurement_error_asd_m_rthz"])) and np.all(np.isfinite(s["residual_rms_m"]))


def _paper_loop(duration, **loop):
    from mgrs_fmu.runs.loop import DragFreeConfig
    from models.scenario_toml import load_scenario

    root = Path(__file__).resolve().parents[1] / "scenarios"
    scenario = load_scenario(root / "paper.toml").replace("spin", frequency=10.0037)
    spacecraft = loop.pop("spacecraft", SpacecraftParameters())
    return DragFreeConfig(scenario, duration, spacecraft, **loop)


@pytest.mark.slow
def test_attitude_jitter_in_the_loop_agrees_with_eq_16_18():
    # Jitter ten times the paper's bound (rolling off above 1 Hz), no solar-pressure step:
    # the MC measurement error in the band is the noise floor through S† plus the zonal
    # slope of Eq. 16-17 through S† (models.systematics), within the spread of the ASD.
    from mgrs_fmu.runs.loop import run_dragfree

    prm = SpacecraftParameters(srp_force=0.0, attitude_asd=300e-6, attitude_corner=1.0)
    # the Kalman filter with 0.1 s blocks takes ~80 s to reach its floor: 150 s are judged
    s = run_dragfree(_paper_loop(250.0, spacecraft=prm, settle=100.0))
    measured = np.array(s["measurement_error_asd_m_rthz"])
    predicted = np.array(s["measurement_error_asd_predicted_m_rthz"])
    # the paper's shape couples tilts about housing x and y into p_y and p_x (spin along z)
    assert predicted[0] > 20 * s["measurement_floor_m_rthz"][0] and predicted[1] > 20 * s["measurement_floor_m_rthz"][1]
    np.testing.assert_allclose(measured[:2], predicted[:2], rtol=0.15)
    assert 0.7 < measured[2] / predicted[2] < 1.5  # z: the floor only
    assert s["attitude_jitter_bound_measured_rad_rthz"] == pytest.approx(s["attitude_jitter_bound_rad_rthz"], rel=0.15)
    # Eq. 18's order of magnitude: a few hundred nm/rad through S†
    assert 100e-9 < np.abs(s["attitude_mc_transfer_m_per_rad"]).max() < 600e-9


def test_batch_ls_in_the_loop_at_one_hertz():
    from mgrs_fmu.runs.loop import load_dragfree, run_dragfree

    cfg = load_dragfree(Path(__file__).resolve().parents[1] / "scenarios" / "dragfree_ls.toml")
    cfg.duration = 400.0
    s = run_dragfree(cfg)
    assert s["estimator"] == "ls" and s["control_rate_hz"] == 1.0 and s["latency_s"] == 0.5
    assert s["gain_margin_db"] >= 6.0 and s["phase_margin_deg"] >= 35.0
    assert s["margins_mass_x0.5"]["stable"] and s["margins_mass_x1.5"]["stable"]
    assert not s["thrust_saturated"]
    assert max(s["residual_rms_m"]) < 30e-9  # the paper's drag-free requirement


def test_a_dropout_holds_the_last_command():
    from mgrs_fmu.runs.loop import run_dragfree

    # after the start-up transient (solar-pressure step, filter convergence)
    s = run_dragfree(_paper_loop(200.0, dropouts=[[150.0, 5.0]]), traces=True)
    tr = s["traces"]
    assert s["rows_lost"] == 50
    t, thrust = tr["t_control"], tr["thrust"]
    held = (t > 150.0) & (t < 155.0)
    assert held.sum() >= 49 and np.all(thrust[held] == thrust[held][0])
    assert np.all(np.diff(thrust[(t > 156.0) & (t < 160.0)], axis=0) != 0)  # controlling again
    d = s["dropouts"][0]
    assert d["length_s"] == 5.0 and d["max_residual_m"] < 30e-9 and not d["saturated_after"]


def test_dragfree_file_errors_name_the_key(tmp_path):
    from mgrs_fmu.runs.loop import load_dragfree

    root = Path(__file__).resolve().parents[1] / "scenarios"
    base = (root / "dragfree.toml").read_text().replace('plant_scenario = "paper.toml"',
                                                        f'plant_scenario = "{root / "paper.toml"}"')
    for old, new, message in [
        ('estimator = "kf"', 'estimator = "ekf"', "loop.estimator: expected one of kf, ls"),
        ("block_duration = 0.1 ", "block_duration = -1.0 ", "loop.block_duration: expected a number > 0"),
        ("output_rate = 10.0 ", "output_rate = 10.0\ndropouts = [[5.0]] ", "loop.dropouts: expected a list of"),
        ("attitude_asd = 30e-6", "attitude_asd = -1.0", "spacecraft.attitude_asd: expected a number >= 0"),
    ]:
        assert old in base, old
        (tmp_path / "bad.toml").write_text(base.replace(old, new))
        with pytest.raises(ValueError, match=message.replace("(", r"\(")):
            load_dragfree(tmp_path / "bad.toml")


@pytest.mark.slow
def test_the_loop_as_four_fmus_follows_the_library_loop(tmp_path):
    # Spacecraft, plant, estimator and controller FMUs (built here, run through fmpy in the
    # harness and in libcosim) against the Python loop with the same seeds: the start-up
    # transient (solar-pressure step, p̂_z pulled from the shape's offset) is followed to a
    # fraction of a percent; the FMU timing differs by a sample (the plant sees p(t_i)
    # rather than p(t_i+1); libcosim adds one step per connection).
    from mgrs_fmu.fmi.host.check import check_fmu
    from mgrs_fmu.runs.loop import load_dragfree, run_dragfree
    from mgrs_fmu.runs.loop_fmu import build_dragfree_system, run_dragfree_fmu

    cfg = load_dragfree(Path(__file__).resolve().parents[1] / "scenarios" / "dragfree.toml")
    cfg.duration, cfg.settle = 12.0, 4.0
    cfg.dropouts = [(8.0, 1.5)]  # the estimator FMU publishes nothing then; the controller FMU holds
    system = build_dragfree_system(cfg, tmp_path)
    problems, _ = check_fmu(tmp_path / "MgrsSpacecraft.fmu", duration=0.01)
    assert problems == []
    lib = run_dragfree(cfg, traces=True)["traces"]
    for engine, tol in (("python", 2e-3), ("libcosim", 2e-2)):
        s = run_dragfree_fmu(cfg, engine=engine, system=system, traces=True)
        tr = s["traces"]
        p_lib = np.stack([np.interp(tr["t_p"], lib["t_p"], lib["p"][:, a]) for a in range(3)], axis=1)
        scale = np.abs(p_lib).max()
        assert scale > 50e-9  # a transient worth following
        assert np.abs(tr["p"] - p_lib).max() < tol * scale, engine
        f_lib = np.stack([np.interp(tr["t_control"], lib["t_control"], lib["thrust"][:, a]) for a in range(3)], axis=1)
        late = tr["t_control"] > 5.0
        assert np.abs(tr["thrust"][late] - f_lib[late]).max() < 5 * tol * np.abs(f_lib).max(), engine
        assert s["engine"] == engine and not s["thrust_saturated"]
        held = (tr["t_control"] > 8.05) & (tr["t_control"] < 9.45)
        assert held.sum() >= 13 and np.all(tr["thrust"][held] == tr["thrust"][held][0]), engine


def _paper_dragfree_text() -> str:
    root = Path(__file__).resolve().parents[1] / "scenarios"
    return (root / "dragfree.toml").read_text().replace('plant_scenario = "paper.toml"',
                                                        f'plant_scenario = "{root / "paper.toml"}"')


@pytest.mark.parametrize(("old", "new", "match"), [
    ('estimator = "kf"', 'estimator = "kalman"', r"loop\.estimator: expected one of kf, ls, got 'kalman'"),
    ("block_duration = 0.1 ", "block = 0.1 ", r"loop\.block: unknown key; expected one of "),
    ("block_duration = 0.1 ", "batch_duration = 0.1 ", r"loop\.batch_duration: unknown key; expected one of ")])
def test_old_spellings_of_the_loop_are_refused(tmp_path, old, new, match):
    from mgrs_fmu.runs.loop import load_dragfree

    base = _paper_dragfree_text()
    assert old in base
    (tmp_path / "old.toml").write_text(base.replace(old, new))
    with pytest.raises(ValueError, match=r"old\.toml: " + match):
        load_dragfree(tmp_path / "old.toml")


def test_fmu_build_controller_designs_the_dragfree_files_loop(tmp_path, capsys):
    """``mgrs fmu build controller --dragfree FILE``: the FMU carries the controller the
    library designs for that file's loop (the same computation: equal to the last bit)."""
    import json
    import zipfile

    from mgrs_fmu.cli import main
    from mgrs_fmu.runs.loop import load_dragfree, loop_controller
    from models.controller import DiscreteController

    (tmp_path / "df.toml").write_text(_paper_dragfree_text())
    out = tmp_path / "controller.fmu"
    assert main(["-q", "fmu", "build", "controller", "--dragfree", str(tmp_path / "df.toml"), "-o", str(out),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "controller"
    with zipfile.ZipFile(out) as fmu:
        built = DiscreteController.from_json(fmu.read("resources/controller.json").decode())
    design = loop_controller(load_dragfree(tmp_path / "df.toml"))
    assert design.a.size > 0  # a real controller was compared
    for name in ("a", "b", "c", "d", "start"):
        np.testing.assert_array_equal(getattr(built, name), getattr(design, name), err_msg=name)
    assert built.dt == design.dt == 0.1  # the file's 10 Hz control rate
    # and both sources at once, or none, are refused naming the options
    assert main(["-q", "fmu", "build", "controller", "-o", str(tmp_path / "x.fmu")]) == 2
    assert "--controller/--dragfree: expected one of them" in capsys.readouterr().err
