"""The estimator, controller and spacecraft FMUs, and co-simulations of the FMUs through the
project's master, libcosim, system files and SSP archives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _fmus import open_fmu
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from models.plant import Plant


def test_estimator_fmu_is_valid(estimator_fmu):
    assert validate_fmu(str(estimator_fmu)) == []
    md = read_model_description(str(estimator_fmu))
    names = {v.name: v for v in md.modelVariables}
    assert names["method"].causality == "parameter" and names["z[6]"].causality == "input"
    assert names["p_hat.x"].unit == "m" and names["spin_frequency"].unit == "Hz"


@pytest.mark.parametrize("method", ["kf", "ls"])
def test_plant_fmu_into_estimator_fmu_matches_the_library(plant_fmu, estimator_fmu, method):
    """Both FMUs co-simulated by the Python master give the library's estimates exactly."""
    from estimators.batch_ls import BatchLSEstimator
    from estimators.kalman import KalmanEstimator
    from mgrs_fmu.fmi.host.master import FmuComponent, Master

    path, scenario = plant_fmu
    k = 6
    plant = FmuComponent(path, "plant")
    est = FmuComponent(estimator_fmu, "estimator", {"method": method})
    wires = [("plant", f"z[{i}]", "estimator", f"z[{i}]") for i in range(1, k + 1)]
    names = ["p_hat.x", "p_hat.y", "p_hat.z", "spin_frequency", "spin_frequency_std", "estimate_time", "estimates"]
    out = Master([plant, est], wires).run(12.0, 1e-3, record=[("estimator", n) for n in names])
    lib_plant = Plant(scenario, attitude_input=True)
    z = lib_plant.step(12001, p=np.zeros((12001, 3)), attitude=np.zeros((12001, 3))).z
    delay = lib_plant.antialias.group_delay_at_dc()
    cls = KalmanEstimator if method == "kf" else BatchLSEstimator
    # The estimator FMU takes the samples of its steps, z(t_1) … z(t_12000), stamped from t_1.
    lib = cls(1000.0, lib_plant.sensor_direction, delay=delay, start_time=1e-3).step(z[1:12001])
    assert out["estimator.estimates"][-1] == lib.time.size > 0
    assert out["estimator.estimate_time"][-1] == lib.time[-1]
    assert out["estimator.spin_frequency"][-1] == lib.spin_frequency[-1]
    assert [out[f"estimator.p_hat.{a}"][-1] for a in "xyz"] == list(lib.p[-1])


def test_libcosim_runs_the_system_with_its_one_step_delay(plant_fmu, estimator_fmu):
    """libcosim (libcosimpy) steps both FMUs in parallel: the estimator sees the plant's
    sample of t_i in the step ending at t_{i+1}. That is the library's estimator fed with
    z(t_0) … z(t_{n−1}) stamped from t_1: equal bit for bit."""
    from estimators.kalman import KalmanEstimator
    from mgrs_fmu.fmi.host.libcosim import LibcosimFmu, run_libcosim

    path, scenario = plant_fmu
    wires = [("plant", f"z[{k}]", "estimator", f"z[{k}]") for k in range(1, 7)]
    names = ("spin_frequency", "estimate_time", "p_hat.x", "p_hat.y", "p_hat.z", "estimates")
    out = run_libcosim([LibcosimFmu(path, "plant"), LibcosimFmu(estimator_fmu, "estimator", {"method": "kf"})],
                       wires, 8.0, 1e-3, record=[("estimator", n) for n in names])
    lib_plant = Plant(scenario, attitude_input=True)
    z = lib_plant.step(8000, p=np.zeros((8000, 3)), attitude=np.zeros((8000, 3))).z
    lib = KalmanEstimator(1000.0, lib_plant.sensor_direction, delay=lib_plant.antialias.group_delay_at_dc(),
                          start_time=1e-3).step(z)
    assert out["estimator.estimates"] == lib.time.size > 0
    assert out["estimator.estimate_time"] == lib.time[-1]
    assert out["estimator.spin_frequency"] == lib.spin_frequency[-1]
    assert [out[f"estimator.p_hat.{a}"] for a in "xyz"] == list(lib.p[-1])


def _c_fmu(tmp_path):
    """Compile tests/data/sine_source.c into an FMU (gcc, fmpy's FMI 2 headers)."""
    import os
    import shutil
    import subprocess
    import zipfile

    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on this machine")
    data = Path(__file__).with_name("data")
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = tmp_path / "SineSource.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-I", str(headers), str(data / "sine_source.c"), "-o", str(lib),
                    "-lm"], check=True)
    fmu = tmp_path / "SineSource.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(data / "sine_source.xml", "modelDescription.xml")
        z.write(lib, "binaries/linux64/SineSource.so")
    os.remove(lib)
    return fmu


def test_a_c_fmu_drives_the_plant_fmu(plant_fmu, tmp_path):
    """The master with an FMU this project did not build: a C sine source
    feeds the plant FMU's p.x; the plant's outputs equal the library's for that p."""
    from mgrs_fmu.fmi.host.master import FmuComponent, Master

    source = _c_fmu(tmp_path)
    assert validate_fmu(str(source)) == []
    path, scenario = plant_fmu
    sine = FmuComponent(source, "sine", {"amplitude": 2e-9, "frequency": 3.0})
    plant = FmuComponent(path, "plant")
    out = Master([sine, plant], [("sine", "y", "plant", "p.x")]).run(
        0.5, 1e-3, record=[("sine", "y")] + [("plant", f"z[{k}]") for k in range(1, 7)])
    t = out["time"]
    # its own clock (t + h summed) and libm: equal to the formula to rounding
    np.testing.assert_allclose(out["sine.y"], 2e-9 * np.sin(2 * np.pi * 3.0 * t), rtol=0, atol=1e-20)
    p = np.zeros((t.size, 3))
    p[:, 0] = out["sine.y"]  # the plant's step ending at t_i holds the source's value at t_i
    lib = Plant(scenario, attitude_input=True).step(t.size, p=p, attitude=np.zeros((t.size, 3)))
    np.testing.assert_array_equal(np.column_stack([out[f"plant.z[{k}]"] for k in range(1, 7)]), lib.z)


def _system(tmp_path, plant, estimator, **extra):
    import shutil

    shutil.copy(plant, tmp_path / "MgrsPlant.fmu")
    shutil.copy(estimator, tmp_path / "MgrsEstimator.fmu")
    text = """stop_time = 4.0
step = 0.001
record = ["estimator.spin_frequency", "estimator.estimates", "plant.z[1]"]

[[component]]
name = "plant"
fmu = "MgrsPlant.fmu"

[[component]]
name = "estimator"
fmu = "MgrsEstimator.fmu"
parameters = { method = "kf" }

[[connection]]
from = "plant.z[*]"
to = "estimator.z[*]"
""" + "".join(f"{k} = {v!r}\n" for k, v in extra.items())
    path = tmp_path / "system.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("engine", ["python", "libcosim"])
def test_cosim_cli_runs_a_system_file(plant_fmu, estimator_fmu, tmp_path, capsys, engine):
    import json

    from mgrs_fmu.cli import main

    system = _system(tmp_path, plant_fmu[0], estimator_fmu)
    args = ["-q", "cosim", str(system), "--engine", engine, "--json"]
    if engine == "python":
        args += ["--output", str(tmp_path / "series.csv")]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["engine"] == engine and result["last"]["estimator.estimates"] > 0
    assert abs(result["last"]["estimator.spin_frequency"] - 9.87) < 1e-6
    if engine == "python":
        series = np.loadtxt(tmp_path / "series.csv", delimiter=",", skiprows=1)
        assert series.shape == (4001, 4)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("stop_time = 4.0", "stop_time = -1"), "stop_time: expected a number > 0 s, got -1"),
    (lambda t: t.replace('fmu = "MgrsPlant.fmu"', 'fmu = "Missing.fmu"'), "fmu: expected an existing file"),
    (lambda t: t.replace('to = "estimator.z[*]"', 'to = "estimator.q[*]"'), "expected a variable of estimator, got 'q[1]'"),
    (lambda t: "stepsize = 1\n" + t, "unknown key 'stepsize'"),
    (lambda t: t + "extra = 1\n", "connection[0]: expected the keys from and to"),
    # between steps the Python master took the nearest step and libcosim the next
    (lambda t: t.replace("stop_time = 4.0", "stop_time = 4.0005"),
     "stop_time: expected a whole number of steps of 0.001 s, at least one, got 4.0005 s"),
])
def test_cosim_cli_bad_system_is_one_line(plant_fmu, estimator_fmu, tmp_path, capsys, edit, message):
    from mgrs_fmu.cli import main

    system = _system(tmp_path, plant_fmu[0], estimator_fmu)
    system.write_text(edit(system.read_text()))
    assert main(["-q", "cosim", str(system)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


@pytest.mark.parametrize("engine", ["python", "libcosim"])
def test_cosim_cli_stop_time_is_whole_steps(plant_fmu, estimator_fmu, tmp_path, capsys, engine):
    """--stop-time between steps is refused before anything runs or is written; on whole
    steps both engines stop there (libcosim had stepped past a stop time between steps)."""
    import json

    from mgrs_fmu.cli import main
    from mgrs_fmu.fmi.host.libcosim import LibcosimFmu, run_libcosim

    system = _system(tmp_path, plant_fmu[0], estimator_fmu)
    out = tmp_path / "series.csv"
    assert main(["-q", "cosim", str(system), "--engine", engine, "--stop-time", "0.0025", "--output", str(out)]) == 2
    assert capsys.readouterr().err == ("mgrs: error: --stop-time: expected a whole number of steps of 0.001 s, at "
                                       "least one, got 0.0025 s\n")
    assert not out.exists()
    assert main(["-q", "cosim", str(system), "--engine", engine, "--stop-time", "0.003", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["stop_time"] == 0.003
    # the library call rounds to whole steps as the Python master does: 2.4 steps are 2
    last = run_libcosim([LibcosimFmu(system.parent / "MgrsPlant.fmu", "plant")], [], 0.0024, 0.001,
                        record=[("plant", "z[1]")])
    series = run_libcosim([LibcosimFmu(system.parent / "MgrsPlant.fmu", "plant")], [], 0.002, 0.001,
                          record=[("plant", "z[1]")], record_every=1)
    assert last["plant.z[1]"] == series["plant.z[1]"][-1]


def test_ssp_runs_in_libcosim_and_fmpy(plant_fmu, estimator_fmu, tmp_path):
    """The system as an SSP archive: libcosim gives what it gives for the system file, bit
    for bit; fmpy.ssp (all components stepped, then connections, connectors 0 at start)
    feeds the estimator 0, z(t_1), z(t_2), … and equals the library fed that. Against the
    Python master (no delay) the estimates differ by the one-sample shift of the data only:
    within the stated standard deviations."""
    from estimators.kalman import KalmanEstimator
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp
    from mgrs_fmu.fmi.host.system import load_system, run_system

    system_file = _system(tmp_path, plant_fmu[0], estimator_fmu)
    system_file.write_text(system_file.read_text().replace('parameters = { method = "kf" }\n', "")
                           .replace('"plant.z[1]"', '"plant.z[1]", "estimator.p_hat.x", "estimator.spin_frequency_std", '
                                    '"estimator.p_std.x", "estimator.estimate_time"'))
    system = load_system(system_file)
    ssp = export_ssp(system, tmp_path / "system.ssp")
    direct = run_system(system, "libcosim")["last"]
    from_ssp = run_ssp(ssp, system.stop_time, system.step, engine="libcosim", record=system.record)
    for key, value in from_ssp.items():
        assert value == direct[key], key
    fmpy_last = run_ssp(ssp, system.stop_time, system.step, engine="fmpy")
    path, scenario = plant_fmu
    lib_plant = Plant(scenario, attitude_input=True)
    z = lib_plant.step(4001, p=np.zeros((4001, 3)), attitude=np.zeros((4001, 3))).z
    fed = np.vstack([np.zeros((1, 6)), z[1:4000]])
    lib = KalmanEstimator(1000.0, lib_plant.sensor_direction, delay=lib_plant.antialias.group_delay_at_dc(),
                          start_time=1e-3).step(fed)
    assert fmpy_last["estimator.spin_frequency"] == lib.spin_frequency[-1]
    assert fmpy_last["estimator.p_hat.x"] == lib.p[-1][0]
    python = run_system(system, "python")["last"]
    assert python["estimator.estimate_time"] == direct["estimator.estimate_time"]
    assert abs(python["estimator.spin_frequency"] - direct["estimator.spin_frequency"]) \
        < 2 * python["estimator.spin_frequency_std"]
    assert abs(python["estimator.p_hat.x"] - direct["estimator.p_hat.x"]) < 3 * python["estimator.p_std.x"]


def test_controller_fmu_runs_the_library_controller(tmp_path):
    """The mechanism for the drag-free controller: a discrete state space (here a random
    stable one) as an FMU; its outputs equal DiscreteController.step on the same inputs."""
    import control

    from mgrs_fmu.fmi.export.builder import build_controller_fmu
    from models.controller import DiscreteController

    sys_d = control.drss(4, 3, 3, dt=0.1)
    sys_d = control.ss(sys_d.A, sys_d.B, sys_d.C, sys_d.D, 0.1)
    ctrl = DiscreteController.from_statespace(sys_d)
    path = build_controller_fmu(tmp_path, ctrl)
    assert validate_fmu(str(path)) == []
    md, fmu, vr = open_fmu(path, "ctrl")
    names = {v.name: v for v in md.modelVariables}
    assert names["thrust.x"].unit == "N" and names["p_hat.z"].causality == "input"
    rng = np.random.default_rng(2)
    u = 1e-9 * rng.normal(size=(40, 3))
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    got = []
    for i in range(40):
        fmu.setReal([vr[f"p_hat.{a}"] for a in "xyz"], list(u[i]))
        fmu.doStep(currentCommunicationPoint=0.1 * i, communicationStepSize=0.1)
        got.append(fmu.getReal([vr[f"thrust.{a}"] for a in "xyz"]))
    with pytest.raises(FMICallException):
        fmu.doStep(currentCommunicationPoint=4.0, communicationStepSize=0.03)  # does not divide 0.1 s
    fmu.terminate()
    fmu.freeInstance()
    ref = DiscreteController.from_json(ctrl.to_json())
    assert got == [list(ref.step(row)) for row in u]
    # A step that divides the period (0.02 s, five a period): sample and hold. The output
    # changes on the step that starts a period, from the input held over that step.
    md, fmu, vr = open_fmu(path, "ctrl")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fine = []
    for i in range(40 * 5):
        # the input changes every sub-step; only the last one of a period counts
        fmu.setReal([vr[f"p_hat.{a}"] for a in "xyz"], list(u[i // 5] * (1.0 if i % 5 == 0 else 7.0)))
        fmu.doStep(currentCommunicationPoint=0.02 * i, communicationStepSize=0.02)
        fine.append(fmu.getReal([vr[f"thrust.{a}"] for a in "xyz"]))
    fmu.terminate()
    fmu.freeInstance()
    assert all(fine[5 * k + j] == got[k] for k in range(40) for j in range(5))


def test_estimator_fmu_state_get_set(estimator_fmu, plant_fmu):
    """Saved mid-run and restored, the estimator FMU repeats its estimates exactly."""
    path, scenario = plant_fmu
    z = Plant(scenario, attitude_input=True).step(6000, p=np.zeros((6000, 3)), attitude=np.zeros((6000, 3))).z
    md, fmu, vr = open_fmu(estimator_fmu, "est_state")
    assert md.coSimulation.canGetAndSetFMUstate
    ins = [vr[f"z[{k}]"] for k in range(1, 7)]
    outs = [vr["spin_frequency"], vr["p_hat.x"], vr["estimate_time"]]
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()

    def run(first, last):
        got = []
        for i in range(first, last):
            fmu.setReal(ins, list(z[i]))
            fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
            got.append(fmu.getReal(outs))
        return got

    run(0, 4005)
    saved = fmu.getFMUstate()
    once = run(4005, 6000)
    fmu.setFMUstate(saved)
    assert run(4005, 6000) == once
    assert once[-1][2] > 4.0  # estimates kept coming after the restore point
    fmu.freeFMUstate(saved)
    fmu.terminate()
    fmu.freeInstance()


def test_spacecraft_fmu_is_the_library_spacecraft(tmp_path, capsys):
    """mgrs fmu build spacecraft: valid, and p and attitude equal RelativeMotion and
    SpacecraftDisturbances on the same thrust commands bit for bit (commands clipped at
    thrust_max and counted); its state can be saved and restored."""
    from mgrs_fmu.cli import main
    from models.spacecraft import (
        RelativeMotion,
        SpacecraftDisturbances,
        SpacecraftParameters,
    )

    drag = tmp_path / "df.toml"
    root = Path(__file__).resolve().parents[1] / "scenarios"
    drag.write_text((root / "dragfree.toml").read_text().replace('plant_scenario = "paper.toml"',
                                                                 f'plant_scenario = "{root / "paper.toml"}"'))
    assert main(["-q", "fmu", "build", "spacecraft", "--dragfree", str(drag), "-o", str(tmp_path)]) == 0
    path = tmp_path / "MgrsSpacecraft.fmu"
    assert validate_fmu(str(path)) == []
    md, fmu, vr = open_fmu(path, "sc")
    names = {v.name: v for v in md.modelVariables}
    assert names["thrust.x"].causality == "input" and names["p.z"].unit == "m" and names["attitude.y"].unit == "rad"
    assert names["seed"].start == "1001" and float(names["attitude_asd"].start) == 30e-6
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rng = np.random.default_rng(3)
    u = 60e-6 * rng.normal(size=(1500, 3))  # some beyond the 100 µN limit
    att = [fmu.getReal([vr[f"attitude.{a}"] for a in "xyz"])]
    p = []
    for i in range(1500):
        if i == 700:
            saved = fmu.getFMUstate()
        fmu.setReal([vr[f"thrust.{a}"] for a in "xyz"], list(u[i]))
        fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
        p.append(fmu.getReal([vr[f"p.{a}"] for a in "xyz"]))
        att.append(fmu.getReal([vr[f"attitude.{a}"] for a in "xyz"]))
    clipped = fmu.getInteger([vr["saturated_steps"]])[0]
    fmu.setFMUstate(saved)
    again = []
    for i in range(700, 1500):
        fmu.setReal([vr[f"thrust.{a}"] for a in "xyz"], list(u[i]))
        fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
        again.append(fmu.getReal([vr[f"p.{a}"] for a in "xyz"]))
    fmu.freeFMUstate(saved)
    fmu.terminate()
    fmu.freeInstance()
    prm = SpacecraftParameters(attitude_asd=30e-6, attitude_corner=1.0)
    dist = SpacecraftDisturbances(prm, 1000.0, seed=1001)
    force, a_tm = dist.draw(1500)
    cmd = np.clip(u, -prm.thrust_max, prm.thrust_max)
    ref = RelativeMotion(prm, 1000.0).step(a_tm - (cmd + force) / prm.mass)
    np.testing.assert_array_equal(np.array(p), ref)
    np.testing.assert_array_equal(np.array(att), dist.attitude(1501))
    assert clipped == int(np.sum(np.any(cmd != u, axis=1))) > 0
    np.testing.assert_array_equal(np.array(again), ref[700:])


@pytest.mark.parametrize("engine", ["python", "libcosim"])
@pytest.mark.parametrize("edit, reason", [
    (lambda t: t.replace('{ method = "kf" }', '{ method = "xx" }'), "method: expected 'ls' or 'kf', got 'xx'"),
    (lambda t: t.replace("step = 0.001", "step = 0.002"), "communication step 0.002 s refused"),
])
def test_cosim_cli_fmu_failure_is_one_line(plant_fmu, estimator_fmu, tmp_path, capfd, engine, edit, reason):
    from mgrs_fmu.cli import main

    system = _system(tmp_path, plant_fmu[0], estimator_fmu)
    system.write_text(edit(system.read_text()))
    assert main(["-q", "cosim", str(system), "--engine", engine]) == 2
    captured = capfd.readouterr()
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    # libcosim prints an FMU's reason for a refused step in its own log (stdout); a failed
    # initialisation is caught before libcosim runs, with the reason in the one error line
    assert reason in (captured.err if engine == "python" or "method" in reason else captured.out)
