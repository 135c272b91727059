"""The FMUs in hosts without Python: a C host (mgrs_fmu/fmi/host/native/fmi_host.c) started
with an empty environment, each FMU's library opened RTLD_NOW | RTLD_LOCAL; both FMI
versions; failures at instantiation the FMI way; steps as real masters send them."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from mgrs_fmu.fmi.export.builder import (build_controller_fmu, build_estimator_fmu, build_plant_fmu,
                                         build_spacecraft_fmu)
from mgrs_fmu.fmi.host.c_host import compile_c_host, run_c_host, unzip_fmu
from models.plant import Plant

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="needs a C compiler")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Every kind in both versions, unzipped, and the compiled host."""
    import control

    from models.controller import DiscreteController
    from models.scenario import scenario_from_dict

    root = tmp_path_factory.mktemp("hosts")
    scenario = scenario_from_dict({"sensors": {"count": 6, "layout": "octahedral"}, "simulation": {"seed": 5}})
    sys_d = control.ss(np.diag([0.5, 0.2, -0.3]), np.eye(3), np.eye(3), 0.1 * np.eye(3), 0.01)
    controller = DiscreteController.from_statespace(sys_d)
    fmus = {}
    for version in (2, 3):
        out = root / f"v{version}"
        fmus["plant", version] = build_plant_fmu(out, scenario, fmi_version=version)
        fmus["estimator", version] = build_estimator_fmu(out, scenario, method="ls", block_duration=2.0,
                                                         fmi_version=version)
        fmus["controller", version] = build_controller_fmu(out, controller, fmi_version=version)
        fmus["spacecraft", version] = build_spacecraft_fmu(out, seed=7, fmi_version=version)
    host = compile_c_host(root)
    return {"fmus": fmus, "host": host, "root": root, "scenario": scenario, "controller": controller}


def _hosted(built, kind, version, outputs=(), tag=""):
    fmu, vr = unzip_fmu(built["fmus"][kind, version], built["root"] / f"u_{kind}{version}{tag}")
    fmu.outputs = [vr[name] for name in outputs]
    return fmu, vr


@pytest.mark.parametrize("version", [2, 3])
def test_every_fmu_is_valid(built, version):
    for kind in ("plant", "estimator", "controller", "spacecraft"):
        assert validate_fmu(str(built["fmus"][kind, version])) == [], kind


@pytest.mark.parametrize("version", [2, 3])
def test_plant_runs_under_an_empty_environment_bit_for_bit(built, version):
    """1000 steps in the C host under env -i: the plant's outputs equal Plant.step's (inputs
    held at 0), to the last bit (printed with 17 significant digits: a double round-trips)."""
    scenario = built["scenario"]
    names = [f"z[{k + 1}]" for k in range(6)]
    fmu, _ = _hosted(built, "plant", version, names)
    run = run_c_host(built["host"], [fmu], 1e-3, 1000)
    assert run.returncode == 0 and run.freed, run.stderr[-2000:]
    lib = Plant(scenario, attitude_input=True).step(1001, p=np.zeros((1001, 3)), attitude=np.zeros((1001, 3)))
    assert np.array_equal(np.array(run.rows), lib.z)


@pytest.mark.slow
def test_all_kinds_together_and_no_crash_at_exit(built):
    """The four FMI 2.0 FMUs and the four FMI 3.0 ones in one process under env -i, 1000 steps,
    four times (scenarios/fmu_hosts.py makes hundreds of such runs): every run exits 0 after
    every FMI call returned (no Py_Finalize at exit, the crash of pythonfmu's FMUs). Outputs of each kind are the same in both versions. (The
    estimator's inputs are not connected here: its first batch, at 2 s, is not reached.)"""
    outputs = {"plant": ["z[1]"], "estimator": ["p_hat.x", "spin_frequency"], "controller": ["thrust.x"],
               "spacecraft": ["p.x", "attitude.y"]}
    fmus = [_hosted(built, kind, version, outputs[kind])[0] for version in (2, 3) for kind in outputs]
    half = sum(len(v) for v in outputs.values())
    for run_number in range(4):
        run = run_c_host(built["host"], fmus, 1e-3, 1000, quiet=True)
        assert run.returncode == 0 and run.freed, (run_number, run.returncode, run.stderr[-2000:])
        last = run.rows[-1]
        assert last[:half] == last[half:]  # FMI 2.0 and 3.0 give the same numbers
    assert all(math.isfinite(v) for v in last) and last[0] != 0.0


def test_a_python_that_is_gone_fails_at_instantiation_and_others_run(built):
    """The recorded libpython is not there: instantiation returns NULL after one message with
    a category that says where it looked and how to fix it; a good FMU in the same process
    (instantiated after it: it starts Python) runs."""
    bad, _ = _hosted(built, "plant", 2, tag="_nopython")
    record = bad.directory / "resources" / "mgrs_python.txt"
    record.write_text("".join(line if not line.startswith("libpython=") else "libpython=/nowhere/libpython3.11.so\n"
                              for line in record.read_text().splitlines(keepends=True)))
    good, _ = _hosted(built, "spacecraft", 3, ["p.x"])
    run = run_c_host(built["host"], [bad, good], 1e-3, 10)
    assert run.returncode == 1 and run.freed
    assert "FMU 0: fmi2Instantiate returned NULL" in run.stderr
    line = next(x for x in run.stderr.splitlines() if x.startswith("[logStatusError] fmu0"))
    assert "/nowhere/libpython3.11.so" in line and "mgrs fmu build" in line and "MGRS_FMU_LIBPYTHON" in line
    assert len(run.rows) == 11  # the good one stepped, after initialisation and 10 steps
    # The variable that overrides the record brings it back.
    import sysconfig

    real = str(__import__("pathlib").Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY"))
    run = run_c_host(built["host"], [bad], 1e-3, 10, environment={"MGRS_FMU_LIBPYTHON": real})
    assert run.returncode == 0, run.stderr[-2000:]


def test_a_missing_package_a_wrong_python_and_a_wrong_token_fail_at_instantiation(built):
    missing, _ = _hosted(built, "controller", 2, tag="_missing")
    bundle = next(p for p in (missing.directory / "resources").iterdir() if p.name.startswith("mgrs_controller_"))
    slave = bundle / "slaves" / "controller_slave.py"
    slave.write_text(slave.read_text() + "\nimport mgrs_no_such_package  # noqa\n")
    other, _ = _hosted(built, "controller", 3, tag="_version")
    record = other.directory / "resources" / "mgrs_python.txt"
    record.write_text(record.read_text().replace("version=3.", "version=2."))
    token, _ = _hosted(built, "spacecraft", 2, tag="_token")
    token.token = "{00000000-0000-0000-0000-000000000000}"
    good, _ = _hosted(built, "plant", 2, ["z[1]"], tag="_good")
    run = run_c_host(built["host"], [missing, other, token, good], 1e-3, 5)
    assert run.returncode == 1 and run.freed and len(run.rows) == 6
    errors = [x for x in run.stderr.splitlines() if x.startswith("[logStatusError]")]
    assert any("fmu0" in x and "'mgrs_no_such_package'" in x and "site-packages" in x for x in errors), errors
    assert any("fmu1" in x and "this FMU was built for Python 2." in x for x in errors), errors
    assert any("fmu2" in x and "instantiation token: expected" in x for x in errors), errors
    assert all(f"FMU {k}:" in run.stderr for k in range(3)) and "FMU 3:" not in run.stderr


@pytest.mark.parametrize("version", [2, 3])
def test_a_parameter_out_of_range_is_an_error_at_initialisation(built, version):
    bad, vr = _hosted(built, "plant", version, tag="_param")
    bad.set_reals = {vr["noise_asd"]: -1.0}
    good, _ = _hosted(built, "spacecraft", version, ["p.x"], tag="_param")
    run = run_c_host(built["host"], [bad, good], 1e-3, 5)
    assert run.returncode == 1 and run.freed and len(run.rows) == 6
    assert "FMU 0: initialisation returned status 3" in run.stderr  # fmi2Error / fmi3Error
    assert "[logStatusError] fmu0: initialisation failed: sensors.noise_asd: expected a number >= 0 [m/√Hz]" in run.stderr


@pytest.mark.parametrize("version", [2, 3])
def test_steps_as_masters_send_them(built, version):
    """A step off by rounding (relative 5e-10) is taken; a trailing sliver (< 1e-9 s) that
    ends at the stop time, or any sliver when the master gave no stop time (OMSimulator
    gives none), does nothing and returns OK; a different step, or a sliver before the stop
    time the master gave, is refused with its reason (Error). FMI 3.0's ``time`` reads the
    communication point reached."""
    from mgrs_fmu.fmi.host.master import FmuComponent, FmuError

    path = built["fmus"]["plant", version]
    plant = FmuComponent(path, "plant")
    plant.enter_initialization(0.0)
    plant.exit_initialization()
    z = [plant.get("z[1]")]
    plant.step(0.0, 1e-3 * (1 + 5e-10))
    z.append(plant.get("z[1]"))
    with pytest.raises(FmuError, match=r"communication step 0\.0015 s refused: this plant steps one sample"):
        plant.step(1e-3, 1.5e-3)
    plant.step(1e-3 * (1 + 5e-10), 1.09e-13)  # no stop time given: a sliver is the stop time's rounding
    assert plant.get("z[1]") == z[-1]
    plant.terminate()
    lib = Plant(built["scenario"], attitude_input=True).step(2, p=np.zeros((2, 3)), attitude=np.zeros((2, 3)))
    assert z == list(lib.z[:, 0])

    # with a stop time, as OMSimulator sends its last step (1.09e-13 s)
    from _fmus import unzip
    from fmpy import read_model_description

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = unzip(path)
    if version == 2:
        from fmpy.fmi2 import FMU2Slave

        # not fmpy's default callbacks, whose logger may be freed by now (see _fmus)
        from _fmus import CALLBACKS

        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="MgrsPlant", instanceName="sliver")
        fmu.instantiate(callbacks=CALLBACKS)
        fmu.setupExperiment(startTime=0.0, stopTime=0.002 + 1.09e-13)
        fmu.enterInitializationMode()
        get = fmu.getReal
    else:
        from fmpy.fmi3 import FMU3Slave

        fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="MgrsPlant", instanceName="sliver")
        fmu.instantiate()
        fmu.enterInitializationMode(startTime=0.0, stopTime=0.002 + 1.09e-13)
        get = fmu.getFloat64
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    with pytest.raises(FMICallException, match="status 3"):
        fmu.doStep(1e-3, 1.09e-13)  # a sliver, but not at the stop time given
    fmu.doStep(1e-3, 1e-3)
    before = get([vr["z[1]"]])
    fmu.doStep(0.002, 1.09e-13)  # no exception: OK
    assert get([vr["z[1]"]]) == before
    if version == 3:
        assert get([0]) == [0.002 + 1.09e-13]  # time, the independent variable
    fmu.terminate()
    fmu.freeInstance()


def test_both_versions_declare_the_same_variables_and_give_the_same_numbers(built):
    """Names, value references, types, causality, units, descriptions and start values are
    those of the FMI 2.0 FMU (FMI 3.0 adds only its independent variable ``time``); driven
    through the master with the same inputs, with an FMU state saved and restored, each kind
    gives the same outputs bit for bit in both versions."""
    from fmpy import read_model_description

    from mgrs_fmu.fmi.host.master import FmuComponent

    fmi3_type = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    inputs = {"plant": ["p.x", "attitude.z"], "estimator": [f"z[{k}]" for k in range(1, 7)],
              "controller": ["p_hat.x", "p_hat.y"], "spacecraft": ["thrust.x"]}
    for kind in ("plant", "estimator", "controller", "spacecraft"):
        md2 = read_model_description(str(built["fmus"][kind, 2]))
        md3 = read_model_description(str(built["fmus"][kind, 3]))
        v2 = {v.name: v for v in md2.modelVariables}
        v3 = {v.name: v for v in md3.modelVariables if v.name != "time"}
        assert list(v2) == list(v3)
        for name, a in v2.items():
            b = v3[name]
            assert (a.valueReference, fmi3_type[a.type], a.causality, a.variability, a.unit, a.description,
                    a.start) == (b.valueReference, b.type, b.causality, b.variability, b.unit, b.description,
                                 b.start), (kind, name)
        outputs = [v.name for v in md2.modelVariables if v.causality == "output"]
        n = 2300 if kind == "estimator" else 400  # the ls estimator (2 s batches) publishes at 2 s
        series = {}
        for version in (2, 3):
            c = FmuComponent(built["fmus"][kind, version], kind)
            c.enter_initialization(0.0)
            c.exit_initialization()
            values = _inputs(built, kind, n + 100)
            step = 0.01 if kind == "controller" else 1e-3
            rows, saved = [], None
            for i in range(n):
                for name, value in zip(inputs[kind], values[i]):
                    c.set(name, value)
                c.step(i * step, step)
                rows.append([c.get(name) for name in outputs])
                if i == n - 100:
                    saved = c.fmu.getFMUstate() if version == 2 else c.fmu.getFMUState()
            (c.fmu.setFMUstate if version == 2 else c.fmu.setFMUState)(saved)
            for i in range(n - 99, n):  # the same steps again from the saved state
                for name, value in zip(inputs[kind], values[i]):
                    c.set(name, value)
                c.step(i * step, step)
                rows.append([c.get(name) for name in outputs])
            c.terminate()
            series[version] = np.array(rows, dtype=float)
        assert np.array_equal(series[2], series[3]), kind
        assert np.array_equal(series[2][n - 99:n], series[2][n:]), kind  # restored state: the same steps again
        assert np.any(series[2] != 0.0), kind  # a real signal was compared


def _inputs(built, kind, n):
    """Inputs for ``n`` steps: the library plant's samples for the estimator, small random
    numbers for the others (the same for both versions)."""
    if kind == "estimator":
        return Plant(built["scenario"]).step(n).z
    return 1e-9 * np.random.default_rng(11).normal(size=(n, 2 if kind in ("plant", "controller") else 1))


def test_cli_builds_and_checks_fmi_3(tmp_path, capsys):
    from mgrs_fmu.cli import main

    assert main(["fmu", "build", "spacecraft", "--fmi-version", "3", "--output", str(tmp_path)]) == 0
    path = tmp_path / "MgrsSpacecraft.fmu"
    assert f"wrote {path}" in capsys.readouterr().out
    assert main(["fmu", "check", str(path)]) == 0
    assert "valid FMI 3.0 co-simulation" in capsys.readouterr().out
    assert main(["fmu", "build", "spacecraft", "--fmi-version", "4", "--output", str(tmp_path)]) == 2
    assert "--fmi-version" in capsys.readouterr().err


def test_a_python_home_without_its_standard_library_is_refused_not_fatal(built):
    """Python started with a wrong home ends the process ("Fatal Python error"): the library
    checks the home first and refuses with the path, and a later FMU of the process still
    starts Python with the right one."""
    bad, _ = _hosted(built, "spacecraft", 2, tag="_home")
    record = bad.directory / "resources" / "mgrs_python.txt"
    record.write_text("".join(line if not line.startswith("home=") else "home=/nowhere\n"
                              for line in record.read_text().splitlines(keepends=True)))
    good, _ = _hosted(built, "spacecraft", 3, ["p.x"], tag="_home")
    run = run_c_host(built["host"], [bad, good], 1e-3, 3)
    assert run.returncode == 1 and run.freed and len(run.rows) == 4, run.stderr[-2000:]
    line = next(x for x in run.stderr.splitlines() if x.startswith("[logStatusError] fmu0"))
    assert "is not under /nowhere" in line and "MGRS_FMU_PYTHONHOME" in line


@pytest.mark.parametrize("out_of_process", [False, True], ids=["in_process", "out_of_process"])
def test_instances_in_threads_at_once_give_the_numbers_of_one_thread(built, out_of_process):
    """Six plant instances (three seeds, both versions), the estimator and the spacecraft, each
    created, stepped 400 times and freed in a thread of its own, all at once (the C host's
    -t, as libcosim's worker pool and OMSimulator's parallel mode call FMUs): every output
    line equals the sequential run's, bit for bit; so with each instance in a child process."""
    seeds = {}
    fmus = []
    for version in (2, 3):
        for seed in (5, 6, 7):
            fmu, vr = _hosted(built, "plant", version, ["z[1]", "z[6]"], tag=f"t{seed}")
            fmu.set_integers = {vr["seed"]: seed}
            seeds[seed] = vr["seed"]
            fmus.append(fmu)
    fmus.append(_hosted(built, "estimator", 2, ["p_hat.x", "spin_frequency"], tag="t")[0])
    fmus.append(_hosted(built, "spacecraft", 3, ["p.x", "attitude.y"], tag="t")[0])
    environment = {"MGRS_FMU_OUT_OF_PROCESS": "1"} if out_of_process else None
    one = run_c_host(built["host"], fmus, 1e-3, 400, environment=environment)
    many = run_c_host(built["host"], fmus, 1e-3, 400, environment=environment, threads=True)
    assert one.returncode == 0 and one.freed, one.stderr[-2000:]
    assert many.returncode == 0 and many.freed, many.stderr[-2000:]
    assert len(one.rows) == 401 and many.rows == one.rows
    assert one.rows[-1][0] != one.rows[-1][2]  # the seeds differ: the instances are not one


@pytest.mark.parametrize("version", [2, 3])
def test_initial_outputs_depend_on_inputs_only_where_they_are_computed_from_them(built, version, tmp_path):
    """The one-sample plant computes sample 0 at initialisation from its initial inputs: its
    initial unknowns name no dependencies (FMI: on every input). The estimator, controller,
    spacecraft and the block plant start from their start values or initial state:
    dependencies="" — so a master that looks for loops at initialisation (OMSimulator) finds
    none around the drag-free loop."""
    import zipfile
    from xml.etree import ElementTree

    def initial(path):
        root = ElementTree.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
        tag = ".//InitialUnknowns/Unknown" if version == 2 else ".//InitialUnknown"
        return {u.get("dependencies") for u in root.iterfind(tag)}

    block = build_plant_fmu(tmp_path, built["scenario"], fmi_version=version, block_samples=10)
    assert initial(built["fmus"]["plant", version]) == {None}
    for kind in ("estimator", "controller", "spacecraft"):
        assert initial(built["fmus"][kind, version]) == {""}, kind
    assert initial(block) == {""}
