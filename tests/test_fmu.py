"""The plant FMU (mgrs_fmu/fmi/export), built by the project's own exporter and run through fmpy:
its description, outputs, state, and the refusals of bad calls and inputs."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _fmus import SCENARIO, open_fmu, unzip
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
)
from fmpy.validation import validate_fmu

from models.plant import Plant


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
    md, fmu, vr = open_fmu(path)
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
    md, fmu, vr = open_fmu(path, "wrong_step")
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
        simulate_fmu(unzip(path), stop_time=0.01, step_size=2e-3, output_interval=2e-3, debug_logging=True,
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
    # The duration is a whole number of the FMU's 1 ms steps: 1.5 ms had been a false
    # "simulation stopped after 2 of 3 communication points", 0.1 ms "1 steps" of none.
    assert main(["fmu", "check", str(fmu), "--duration", "0.003"]) == 0
    assert "over 4 points at step 0.001 s (3 steps)" in capsys.readouterr().out
    for bad in ("0.0015", "0.0001"):
        assert main(["fmu", "check", str(fmu), "--duration", bad]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err == (f"mgrs: error: --duration: expected a whole number of the FMU's steps of "
                                     f"0.001 s, at least one, got {bad} s\n")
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
    md, fmu, vr = open_fmu(path, "state")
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



def test_a_non_finite_input_refuses_the_step_and_the_instance_goes_on(plant_fmu):
    """NaN on an input of the plant FMU: setReal keeps the last value, returns fmi2Warning
    and logs why; the next step is refused (fmi2Discard); with a finite value again the
    instance goes on, with the library's samples."""
    path, scenario = plant_fmu
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    from fmpy.fmi2 import (
        defaultCallbacks,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )

    messages = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message:
                                              messages.append((status, message.decode())))
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip(path), modelIdentifier=md.coSimulation.modelIdentifier,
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
unzipped = extract(path, unzipdir=sys.argv[2])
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
    run = subprocess.run([sys.executable, str(script), str(path), str(tmp_path / "unzipped")], capture_output=True,
                         text=True, timeout=300)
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


def test_fmu_components_leave_no_unzipped_fmu(plant_fmu, tmp_path, monkeypatch, capfd):
    """Every FmuComponent removes the FMU it unzipped: after a run, after an initialisation
    that failed (once the component is dropped) and after a libcosim run (which checks the
    initialisation through FmuComponents first). Without that, each `mgrs cosim` or
    `mgrs dragfree --fmu` left one unzipped FMU per component in the temporary directory."""
    import gc
    import tempfile

    from mgrs_fmu.fmi.host.libcosim import LibcosimFmu, run_libcosim
    from mgrs_fmu.fmi.host.master import FmuComponent, FmuError, Master

    path, _ = plant_fmu
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where fmpy.extract unzips
    plant = FmuComponent(path, "plant")
    assert plant.unzip_directory.parent == temp and plant.unzip_directory.is_dir()
    Master([plant], []).run(0.01, 1e-3)
    assert list(temp.iterdir()) == []
    refused = FmuComponent(path, "plant", {"noise_asd": -1.0})
    with pytest.raises(FmuError, match="noise_asd"):
        Master([refused], []).run(0.01, 1e-3)
    assert list(temp.iterdir()) == []  # the failed run frees its components too
    dropped = FmuComponent(path, "plant")  # never run: removed when collected
    assert any(temp.iterdir())
    del dropped
    gc.collect()
    assert list(temp.iterdir()) == []
    run_libcosim([LibcosimFmu(path, "plant")], [], 0.01, 1e-3, record=[("plant", "z[1]")], record_every=1)
    capfd.readouterr()
    assert list(temp.iterdir()) == []


def test_a_failed_run_frees_every_component(plant_fmu):
    """A component that fails its initialisation (a parameter the FMU cannot take, after
    instantiation) ends the run with its error; every component is freed, the one already
    initialised and the failed one, and a second terminate does nothing."""
    from mgrs_fmu.fmi.host.master import FmuComponent, Master

    path, _ = plant_fmu
    good = FmuComponent(path, "good")
    bad = FmuComponent(path, "bad", {"seed": "not a number"})
    with pytest.raises(ValueError, match="not a number"):
        Master([good, bad], []).run(0.01, 1e-3)
    assert good._state == "freed" and bad._state == "freed"
    assert not good.unzip_directory.exists() and not bad.unzip_directory.exists()
    good.terminate()  # nothing left to free


def test_check_of_a_failing_fmu_gives_its_reason_and_leaves_nothing(plant_fmu, tmp_path, monkeypatch):
    """`mgrs fmu check` (check_fmu) on an FMU that fails its initialisation reports the FMU's
    reason and removes the FMU it unzipped (fmpy's simulate_fmu keeps its copy on failure)."""
    import tempfile
    import zipfile

    from mgrs_fmu.fmi.host.check import check_fmu

    path, _ = plant_fmu
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(path) as good, zipfile.ZipFile(broken, "w", zipfile.ZIP_DEFLATED) as out:
        for item in good.infolist():
            data = good.read(item)
            if item.filename == "resources/scenario.toml":
                assert b"noise_asd = 3e-12" in data
                data = data.replace(b"noise_asd = 3e-12", b"noise_asd = -3e-12")
            out.writestr(item, data)
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    problems, summary = check_fmu(broken, duration=0.01)
    assert problems[0].startswith("simulation failed") and summary.endswith("failed")
    assert any("noise_asd" in p and "expected a number >= 0" in p for p in problems)
    assert list(temp.iterdir()) == []
    problems, summary = check_fmu(path, duration=0.01)
    assert problems == [] and "valid FMI 2.0" in summary
    assert list(temp.iterdir()) == []


def test_each_bundle_carries_the_core_modules_its_kind_imports(tmp_path):
    """A bundle carries the modules of models/ and estimators/ that its slave imports, and
    theirs in turn, not the whole packages: the controller (a discrete state space) needs no
    estimator and no plant, the pass-through nothing; and the FMU runs from what it carries."""
    import zipfile

    from mgrs_fmu.fmi.export.builder import build_controller_fmu, build_passthrough_fmu
    from mgrs_fmu.fmi.host.check import check_fmu
    from models.controller import DiscreteController

    controller = DiscreteController(a=[[0.5]], b=[[1.0, 0.0, 0.0]], c=[[1.0], [0.0], [0.0]], d=[[0.0] * 3] * 3,
                                    dt=0.1)
    carried = {}
    for name, path in (("controller", build_controller_fmu(tmp_path / "c.fmu", controller)),
                       ("passthrough", build_passthrough_fmu(tmp_path / "t.fmu"))):
        with zipfile.ZipFile(path) as fmu:
            files = [n.split("/", 2)[2] for n in fmu.namelist()
                     if n.startswith("resources/mgrs_") and n.endswith(".py") and n.count("/") == 3]
        carried[name] = sorted(f for f in files if f.startswith(("models/", "estimators/")))
        problems, _ = check_fmu(path, duration=0.2)
        assert problems == [], (name, problems)
    assert "models/controller.py" in carried["controller"], carried["controller"]
    assert not [f for f in carried["controller"] if f.startswith(("estimators/", "models/plant"))], carried
    all_models = len(list((Path(__file__).resolve().parents[1] / "models").glob("*.py")))
    assert len(carried["controller"]) < all_models // 2, carried["controller"]
    assert carried["passthrough"] == []
