"""The FMUs (mgrs_fmu/fmi/export), built by the project's own exporter and run through fmpy, libcosim and a C host."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.validation import validate_fmu

from mgrs_fmu.fmi.export.builder import build_plant_fmu
from models.plant import Plant
from models.scenario import load_scenario

SCENARIO = """[testmass]
l_max = 60
[sensors]
layout = "octahedral"
count = 6
[spin]
axis = [1.0, 1.0, 1.0]
frequency = 9.87
[simulation]
seed = 3
"""


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmu")
    (d / "sc.toml").write_text(SCENARIO)
    return build_plant_fmu(d / "out", d / "sc.toml"), load_scenario(d / "sc.toml")


def _keep_message(env, instance, status, category, message):
    MESSAGES.append((status, message.decode(errors="replace").replace("%%", "%")))


# fmpy's default callbacks log through one process-wide proxy that points at the logger of
# the latest simulate_fmu call, freed when that call returns; an FMU that logs an error
# through them afterwards calls freed memory. The tests' FMUs log through these instead,
# alive for the whole run (our FMUs double each % of the text they pass as the format).
MESSAGES: list[tuple[int, str]] = []
CALLBACKS = fmi2CallbackFunctions()
CALLBACKS.logger = fmi2CallbackLoggerTYPE(_keep_message)
CALLBACKS.allocateMemory = defaultCallbacks.allocateMemory
CALLBACKS.freeMemory = defaultCallbacks.freeMemory


def _open(path, name="plant"):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    instantiate = fmu.instantiate
    fmu.instantiate = lambda visible=False, callbacks=None, loggingOn=False: instantiate(
        visible=visible, callbacks=callbacks or CALLBACKS, loggingOn=loggingOn)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, fmu, vr


def test_model_description_is_valid_and_complete(plant_fmu):
    path, _ = plant_fmu
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    names = {v.name: v for v in md.modelVariables}
    assert [f"z[{k}]" for k in range(1, 7)] == [n for n in names if n.startswith("z[")]
    assert names["z[1]"].unit == "m" and names["p.x"].unit == "m" and names["attitude.x"].unit == "rad"
    assert names["spin_frequency"].causality == "parameter" and names["p.x"].causality == "input"
    assert float(names["spin_frequency"].start) == 9.87  # exact start values
    assert {u.name for u in md.unitDefinitions} >= {"m", "rad", "Hz"}
    assert len(md.initialUnknowns) == len(md.outputs) == 8


def test_outputs_equal_the_library_bit_for_bit(plant_fmu):
    """Same scenario, seed and inputs (p and attitude held per step): same samples."""
    path, scenario = plant_fmu
    md, fmu, vr = _open(path)
    n = 500
    rng = np.random.default_rng(0)
    p = 1e-9 * rng.normal(size=(n, 3))
    att = 1e-6 * rng.normal(size=(n, 3))
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    inputs = [vr[f"p.{a}"] for a in "xyz"] + [vr[f"attitude.{a}"] for a in "xyz"]
    outputs = [vr[f"z[{k}]"] for k in range(1, 7)] + [vr["spin_phase"]]
    fmu.setReal(inputs, [*p[0], *att[0]])
    fmu.exitInitializationMode()
    got = [fmu.getReal(outputs)]
    for i in range(1, n):
        fmu.setReal(inputs, [*p[i], *att[i]])
        fmu.doStep(currentCommunicationPoint=(i - 1) / 1000.0, communicationStepSize=1e-3)
        got.append(fmu.getReal(outputs))
    fmu.terminate()
    fmu.freeInstance()
    got = np.array(got)
    lib = Plant(scenario, attitude_input=True).step(n, p=p, attitude=att)
    np.testing.assert_array_equal(got[:, :6], lib.z)
    np.testing.assert_array_equal(got[:, 6], lib.spin_phase)


def test_a_wrong_step_is_refused_with_a_message(plant_fmu):
    path, _ = plant_fmu
    md, fmu, vr = _open(path, "wrong_step")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    z1 = fmu.getReal([vr["z[1]"]])
    with pytest.raises(FMICallException) as err:
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=2e-3)
    assert err.value.status == 3  # fmi2Error: the step was not taken (the reason is logged)
    assert fmu.getReal([vr["z[1]"]]) == z1  # the step did nothing
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)  # the right step still works
    assert fmu.getReal([vr["z[1]"]]) != z1
    fmu.terminate()
    fmu.freeInstance()
    # The master is told why, through the FMI logger.
    messages = []
    with pytest.raises(FMICallException, match="status 3"):
        simulate_fmu(str(path), stop_time=0.01, step_size=2e-3, output_interval=2e-3, debug_logging=True,
                     logger=lambda *args: messages.append(args[-1].decode()))
    assert any("communication step 0.002 s refused" in m and "period 0.001 s" in m for m in messages)


def test_cli_builds_and_checks(tmp_path, capsys):
    import zipfile

    from mgrs_fmu.cli import main

    (tmp_path / "sc.toml").write_text(SCENARIO)
    assert main(["-q", "fmu", "build", "plant", "--scenario", str(tmp_path / "sc.toml"), "-o", str(tmp_path)]) == 0
    fmu = tmp_path / "MgrsPlant.fmu"
    assert main(["fmu", "check", str(fmu)]) == 0
    assert "valid FMI 2.0 co-simulation" in capsys.readouterr().out
    # A copy whose model description lost its ModelStructure fails the check.
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                start, end = text.index("<ModelStructure>"), text.index("</ModelStructure>") + len("</ModelStructure>")
                data = (text[:start] + text[end:]).encode()
            dst.writestr(item, data)
    assert main(["fmu", "check", str(broken)]) == 1
    assert "problem:" in capsys.readouterr().out
    import json

    assert main(["fmu", "check", str(broken), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["valid"] is False and out["problems"]


def test_cli_build_with_a_bad_scenario_is_one_line(tmp_path, capsys):
    from mgrs_fmu.cli import main

    (tmp_path / "bad.toml").write_text("[sensors]\ncount = 5\n")
    assert main(["-q", "fmu", "build", "plant", "--scenario", str(tmp_path / "bad.toml"), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sensors.count: expected 12" in err
    assert not list(tmp_path.glob("*.fmu"))


def test_state_get_set_and_reset_continue_bit_for_bit(plant_fmu):
    path, _ = plant_fmu
    md, fmu, vr = _open(path, "state")
    assert md.coSimulation.canGetAndSetFMUstate
    outputs = [vr[f"z[{k}]"] for k in range(1, 7)]
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for i in range(50):
        fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
    saved = fmu.getFMUstate()
    p_in = [vr[f"p.{a}"] for a in "xyz"]

    def steps():
        got = []
        for i in range(50, 80):
            fmu.setReal(p_in, [1e-9 * i, -2e-9, 0.5e-9 * (i % 7)])  # inputs go through the setters
            fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
            got.append(fmu.getReal(outputs))
        return got

    run = steps()
    fmu.setFMUstate(saved)
    again = steps()
    assert again == run
    fmu.freeFMUstate(saved)
    # reset: initialised again from the parameters, the run starts over from sample 0
    fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    values = fmu.getReal(outputs)
    fmu.terminate()
    fmu.freeInstance()
    import tomllib

    from models.scenario import scenario_from_dict

    lib = Plant(scenario_from_dict(tomllib.loads(SCENARIO)), attitude_input=True)
    assert values == list(lib.step(1, p=np.zeros((1, 3)), attitude=np.zeros((1, 3))).z[0])


@pytest.fixture(scope="module")
def estimator_fmu(tmp_path_factory):
    from mgrs_fmu.fmi.export.builder import build_estimator_fmu

    d = tmp_path_factory.mktemp("efmu")
    (d / "sc.toml").write_text(SCENARIO)
    return build_estimator_fmu(d / "out", d / "sc.toml")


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
])
def test_cosim_cli_bad_system_is_one_line(plant_fmu, estimator_fmu, tmp_path, capsys, edit, message):
    from mgrs_fmu.cli import main

    system = _system(tmp_path, plant_fmu[0], estimator_fmu)
    system.write_text(edit(system.read_text()))
    assert main(["-q", "cosim", str(system)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_ssp_runs_in_libcosim_and_fmpy(plant_fmu, estimator_fmu, tmp_path):
    """The system as an SSP archive: libcosim gives what it gives for the system file, bit
    for bit; fmpy.ssp (all components stepped, then connections, connectors 0 at start)
    feeds the estimator 0, z(t_1), z(t_2), … and equals the library fed that. Against the
    Python master (no delay) the estimates differ by the one-sample shift of the data only:
    within the stated standard deviations."""
    from estimators.kalman import KalmanEstimator
    from mgrs_fmu.fmi.host.system import export_ssp, load_system, run_ssp, run_system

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
    md, fmu, vr = _open(path, "ctrl")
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
    md, fmu, vr = _open(path, "ctrl")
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
    md, fmu, vr = _open(estimator_fmu, "est_state")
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
    from models.spacecraft import RelativeMotion, SpacecraftDisturbances, SpacecraftParameters

    drag = tmp_path / "df.toml"
    root = Path(__file__).resolve().parents[1] / "scenarios"
    drag.write_text((root / "dragfree.toml").read_text().replace('plant_scenario = "paper.toml"',
                                                                 f'plant_scenario = "{root / "paper.toml"}"'))
    assert main(["-q", "fmu", "build", "spacecraft", "--dragfree", str(drag), "-o", str(tmp_path)]) == 0
    path = tmp_path / "MgrsSpacecraft.fmu"
    assert validate_fmu(str(path)) == []
    md, fmu, vr = _open(path, "sc")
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


def test_a_non_finite_input_refuses_the_step_and_the_instance_goes_on(plant_fmu):
    """NaN on an input of the plant FMU: setReal keeps the last value, returns fmi2Warning
    and logs why; the next step is refused (fmi2Discard); with a finite value again the
    instance goes on, with the library's samples."""
    path, scenario = plant_fmu
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    messages = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message:
                                              messages.append((status, message.decode())))
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="nan")
    fmu.instantiate(loggingOn=True, callbacks=callbacks)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    z_index = vr["z[1]"]
    first = []
    for i in range(3):
        fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
        first.append(fmu.getReal([z_index])[0])
    fmu.setReal([vr["p.x"]], [float("nan")])
    with pytest.raises(FMICallException) as err:
        fmu.doStep(currentCommunicationPoint=3e-3, communicationStepSize=1e-3)
    assert err.value.status == 2  # fmi2Discard
    fmu.setReal([vr["p.x"]], [0.0])
    for i in range(3, 6):
        fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
        first.append(fmu.getReal([z_index])[0])
    fmu.terminate()
    fmu.freeInstance()
    lib = Plant(scenario, attitude_input=True).step(7, p=np.zeros((7, 3)), attitude=np.zeros((7, 3)))
    assert first == list(lib.z[1:7, 0])
    warnings = [m for status, m in messages if status == 1]  # fmi2Warning: the value was not taken
    assert any("p.x: expected a finite value, got nan" in m for m in warnings)
    refusals = [m for status, m in messages if status == 2]  # fmi2Discard: the step refused
    assert any("step at t = 0.003 s refused: non-finite value set on p.x" in m for m in refusals)


# A Python host of its own (fmpy), so that a crash shows as its exit status and not as a
# crash of the test run: instances stepped before initialisation and instances whose
# initialisation failed on a parameter value, then collected, then a good instance.
_HOST = r'''
import gc, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

path = sys.argv[1]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
unzipped = extract(path)
messages = {}

def instance(name):
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, inst, status, category, message: messages.setdefault(inst.decode(), []).append([status, message.decode()]))
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate(loggingOn=True, callbacks=callbacks)
    fmu._keep = callbacks
    fmu.setupExperiment(startTime=0.0)
    return fmu

def status(call):
    try:
        call()
        return 0
    except FMICallException as error:
        return error.status

result = {}
for rep in range(2):
    early = instance(f"early{rep}")
    result[f"early{rep}"] = [status(lambda: early.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3))]
    early.enterInitializationMode()
    early.exitInitializationMode()
    result[f"early{rep}"].append(status(lambda: early.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)))
    early.terminate()
    early.freeInstance()
    for name, value in (("noise_asd", -1.0), ("sample_rate", 0.0)):
        bad = instance(f"{name}{rep}")
        bad.enterInitializationMode()
        bad.setReal([vr[name]], [value])
        result[f"{name}{rep}"] = [status(bad.exitInitializationMode),
                                  status(lambda: bad.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3))]
        bad.terminate()
        bad.freeInstance()
    del early, bad
    gc.collect()
good = instance("good")
good.enterInitializationMode()
good.exitInitializationMode()
z = [good.getReal([vr["z[1]"]])[0]]
for i in range(5):
    good.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
    z.append(good.getReal([vr["z[1]"]])[0])
good.terminate()
good.freeInstance()
gc.collect()
print(json.dumps({"status": result, "messages": messages, "z": z}))
'''


def test_a_step_before_initialisation_and_bad_parameters_are_refused_and_the_host_lives(plant_fmu, tmp_path):
    """doStep before exitInitializationMode, and an initialisation that fails on a parameter
    value: each refused with a logged reason that names the parameter, the expected and the
    received value, and the host goes on (and exits cleanly) with a good instance giving the
    library's samples. Each refusal is fmi2Error, as FMI has it for a call that could not be
    carried out."""
    import json
    import subprocess

    path, scenario = plant_fmu
    script = tmp_path / "host.py"
    script.write_text(_HOST)
    run = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    for rep in range(2):
        assert out["status"][f"early{rep}"] == [3, 0]  # refused (fmi2Error), then fine once initialised
        # exitInitializationMode says the parameter is wrong; the step after it is refused
        assert out["status"][f"noise_asd{rep}"] == [3, 3] and out["status"][f"sample_rate{rep}"] == [3, 3]
        errors = {name: [m for status, m in out["messages"][f"{name}{rep}"] if status == 3]  # fmi2Error level
                  for name in ("early", "noise_asd", "sample_rate")}
        assert any("refused: the instance is not initialised" in m for m in errors["early"])
        assert any("initialisation failed: sensors.noise_asd: expected a number >= 0 [m/√Hz], got -1.0" in m
                   for m in errors["noise_asd"])
        assert any("doStep at t = 0.0 s refused: initialisation failed: sensors.noise_asd" in m
                   for m in errors["noise_asd"])
        assert any("sensors.sample_rate" in m and "got 0.0" in m for m in errors["sample_rate"])
    lib = Plant(scenario, attitude_input=True).step(6, p=np.zeros((6, 3)), attitude=np.zeros((6, 3)))
    assert out["z"] == list(lib.z[:, 0])


def test_harness_and_libcosim_report_the_fmus_reason(plant_fmu, capfd):
    """A failed FMI call in the harness is an FmuError naming the component, the call and the
    reason the FMU logged; libcosim's failure is an FmuError too (its log has the reason)."""
    from mgrs_fmu.fmi.host.libcosim import LibcosimFmu, run_libcosim
    from mgrs_fmu.fmi.host.master import FmuComponent, FmuError, Master

    path, _ = plant_fmu
    with pytest.raises(FmuError, match=r"plant \(.*\): fmi2ExitInitializationMode returned fmi2Error: .*"
                                       r"sensors\.noise_asd: expected a number >= 0 \[m/√Hz\], got -1\.0"):
        Master([FmuComponent(path, "plant", {"noise_asd": -1.0})], []).run(0.01, 1e-3)
    with pytest.raises(FmuError, match=r"fmi2DoStep \(step 0\.002 s\) at t = 0 s returned fmi2Error: "
                                       r"\[fmi2Error\] communication step 0\.002 s refused"):
        Master([FmuComponent(path, "plant")], []).run(0.01, 2e-3)
    # libcosim itself would end the process on that fmi2Error: the run checks initialisation first
    with pytest.raises(FmuError, match=r"plant \(.*\): fmi2ExitInitializationMode returned fmi2Error: .*"
                                       r"sensors\.noise_asd: expected a number >= 0 \[m/√Hz\], got -1\.0"):
        run_libcosim([LibcosimFmu(path, "plant", {"noise_asd": -1.0})], [], 0.01, 1e-3,
                     record=[("plant", "z[1]")], record_every=1)
    capfd.readouterr()
    with pytest.raises(FmuError, match="libcosim failed its first step"):  # a refused step: libcosim's own error
        run_libcosim([LibcosimFmu(path, "plant")], [], 0.01, 2e-3, record=[("plant", "z[1]")], record_every=1)
    assert "communication step 0.002 s refused" in capfd.readouterr().out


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
