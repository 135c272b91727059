"""SSP archives with parameters (mgrs_fmu/fmi/host/ssp.py: export_ssp, run_ssp).

The system: plant → estimator (z[1..6]); plant z[1..3] → controller u[1..3] and the
estimator's ``estimates`` → the controller's ``input_count``. The controller is a running
sum at the 1 ms step (x' = x + u, y = x + u), so with ``hold_without_new_input`` it adds
only the inputs of the steps that brought new estimates (the Kalman filter publishes them
in bursts, two in 4 s) and without it every step's: the Boolean parameter shows in its
output by orders of magnitude.

Each parameter below differs from the FMU's start value (plant: seed 1, noise ASD
3 pm/√Hz from the scenario; estimator: 10 Hz output, no dropouts; controller built without
hold), one of each SSV type: Integer, Real, Boolean and String.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

PARAMETERS = {
    "plant": {"seed": 7, "noise_asd": 2e-12},
    "estimator": {"output_rate": 20.0},
    "controller": {"hold_without_new_input": True},
}
# libcosim sets String variables, fmpy.ssp does not: the estimates published at 4.0 s are dropped.
STRING = {"estimator": {"dropouts": "3.9:0.2"}}
RECORD = ["plant.z[1]", "estimator.estimates", "estimator.p_hat.x", "controller.thrust.x"]
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    import control

    from mgrs_fmu.fmi.export import build_controller_fmu, build_estimator_fmu, build_plant_fmu
    from models.controller import DiscreteController
    from models.scenario_toml import load_scenario

    d = tmp_path_factory.mktemp("ssp_fmus")
    root = Path(__file__).resolve().parents[1]
    scenario = load_scenario(root / "scenarios" / "paper_six_sensors.toml").replace("testmass", l_max=60)
    eye = np.eye(3)
    running_sum = DiscreteController.from_statespace(control.ss(eye, eye, eye, eye, 1e-3))
    return {"plant": build_plant_fmu(d / "plant", scenario),
            "estimator": build_estimator_fmu(d / "estimator", scenario),
            "controller": build_controller_fmu(d / "controller", running_sum,
                                               inputs=[(f"u[{k}]", "m") for k in (1, 2, 3)])}


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return json.dumps(value) if isinstance(value, str) else repr(value)


def _system(directory, fmus, parameters, *, name="system", stop_time=4.0):
    """Write and load the system file (see the module notes) with ``parameters`` by component."""
    from mgrs_fmu.fmi.host.system import load_system

    lines = [f"stop_time = {stop_time!r}", "step = 0.001", f"record = {json.dumps(RECORD)}"]
    for comp, fmu in fmus.items():
        lines += ["", "[[component]]", f"name = {json.dumps(comp)}", f"fmu = {json.dumps(str(fmu))}"]
        values = parameters.get(comp, {})
        if values:
            lines.append("parameters = { " + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in values.items())
                         + " }")
    for src, dst in [("plant.z[*]", "estimator.z[*]"), *((f"plant.z[{k}]", f"controller.u[{k}]") for k in (1, 2, 3)),
                     ("estimator.estimates", "controller.input_count")]:
        lines += ["", "[[connection]]", f"from = {json.dumps(src)}", f"to = {json.dumps(dst)}"]
    path = directory / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return load_system(path)


def _merge(*parts):
    out: dict[str, dict] = {}
    for part in parts:
        for comp, values in part.items():
            out.setdefault(comp, {}).update(values)
    return out


def _bindings(ssd_element, component):
    """``{name: (SSV element, value text)}`` of the component's inline parameter set."""
    comp = ssd_element.find(f"ssd:System/ssd:Elements/ssd:Component[@name='{component}']", NS)
    found = comp.findall("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet/"
                         "ssv:Parameters/ssv:Parameter", NS)
    return {p.get("name"): (p[0].tag.split("}")[1], p[0].get("value")) for p in found}


def test_export_writes_the_parameters_as_typed_inline_bindings(fmus, tmp_path):
    from fmpy.ssp.ssd import read_ssd, validate_tree
    from lxml import etree

    from mgrs_fmu.fmi.host.ssp import export_ssp

    ssp = export_ssp(_system(tmp_path, fmus, _merge(PARAMETERS, STRING)), tmp_path / "system.ssp")
    text = zipfile.ZipFile(ssp).read("SystemStructure.ssd")
    root = ElementTree.fromstring(text)
    assert _bindings(root, "plant") == {"seed": ("Integer", "7"), "noise_asd": ("Real", "2e-12")}
    assert _bindings(root, "estimator") == {"output_rate": ("Real", "20.0"), "dropouts": ("String", "3.9:0.2")}
    assert _bindings(root, "controller") == {"hold_without_new_input": ("Boolean", "true")}
    # libcosim's parser (boost property_tree) matches the element names with their prefixes.
    assert b"<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet" in text
    # No connector for a parameter: both engines find parameters among the FMU's variables.
    connectors = {c.get("name") for c in root.iterfind(".//ssd:Connector", NS)}
    assert not connectors & {"seed", "noise_asd", "output_rate", "dropouts", "hold_without_new_input"}
    # The SSD is valid SSP 1.0 and every inline set a valid SSV ParameterSet (fmpy's schemas).
    read_ssd(str(ssp), validate=True)
    sets = etree.fromstring(text).findall(".//ssv:ParameterSet", NS)
    assert len(sets) == 3
    for parameter_set in sets:
        validate_tree(parameter_set, "SystemStructureParameterValues.xsd")


def _first(node, name):
    """The first child element of ``node`` named ``name`` with its prefix, as OMSimulator's
    pugixml ``child(name)`` finds it (no namespace resolution)."""
    return next((c for c in node.childNodes if c.nodeType == c.ELEMENT_NODE and c.tagName == name), None)


def _oms_information(node):
    """OMSimulator's path to its simulation information under ``node`` (Model.cpp,
    System.cpp): the first ssd:Annotations, its first ssc:Annotation, which must be of type
    org.openmodelica, then oms:Annotations/oms:SimulationInformation."""
    annotation = _first(_first(node, "ssd:Annotations"), "ssc:Annotation")
    assert annotation.getAttribute("type") == "org.openmodelica"
    return _first(_first(annotation, "oms:Annotations"), "oms:SimulationInformation")


def test_export_writes_what_omsimulator_needs(fmus, tmp_path):
    """OMSimulator's own program reads the system's master and step only from its vendor
    annotation (without it: "[NewSystem] internal error", "Unable to add System"), warns of
    "deprecated content" for a DefaultExperiment without one, and gets and sets each
    connection by its connectors' SSC type. The archive keeps valid SSP 1.0 (libcosim and
    fmpy.ssp run it in the tests above and below)."""
    from xml.dom import minidom

    from fmpy.ssp.ssd import read_ssd

    from mgrs_fmu.fmi.host.ssp import export_ssp

    system = _system(tmp_path, fmus, PARAMETERS)
    system.record += [("controller", "hold_without_new_input"), ("estimator", "dropouts")]
    ssp = export_ssp(system, tmp_path / "system.ssp")
    text = zipfile.ZipFile(ssp).read("SystemStructure.ssd")
    root = minidom.parseString(text).documentElement
    # Bound to the URI OMSimulator writes; its pugixml matches the literal "oms:" prefix.
    assert root.getAttribute("xmlns:oms") \
        == "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
    top = _first(root, "ssd:System")
    # Model::getSystemType: a FixedStepMaster with a description makes a weakly coupled system;
    # SystemWC reads the solver from the description and the step from stepSize.
    master = _first(_oms_information(top), "oms:FixedStepMaster")
    assert master.getAttribute("description") == "oms-ma"
    assert float(master.getAttribute("stepSize")) == system.step == 0.001
    # SSP orders ssd:Annotations last in a system.
    assert [c.tagName for c in top.childNodes if c.nodeType == c.ELEMENT_NODE][-1] == "ssd:Annotations"
    information = _oms_information(_first(root, "ssd:DefaultExperiment"))
    assert {k: information.getAttribute(k) for k in ("resultFile", "loggingInterval", "bufferSize")} \
        == {"resultFile": "system_res.mat", "loggingInterval": "0", "bufferSize": "10"}
    # Connectors typed as the FMU variables: OMSimulator's getReal finds no Integer variable.
    types = {(c.parentNode.parentNode.getAttribute("name"), c.getAttribute("name")):
             next(t.tagName for t in c.childNodes if t.nodeType == t.ELEMENT_NODE)
             for c in root.getElementsByTagName("ssd:Connector")}
    assert types[("estimator", "estimates")] == types[("controller", "input_count")] == "ssc:Integer"
    assert types[("plant", "z[1]")] == types[("controller", "u[1]")] == "ssc:Real"
    assert types[("controller", "hold_without_new_input")] == "ssc:Boolean"
    assert types[("estimator", "dropouts")] == "ssc:String"
    read_ssd(str(ssp), validate=True)


def test_libcosim_runs_the_archive_with_the_parameters(fmus, tmp_path):
    """libcosim on the archive equals libcosim on the system file with the same start values,
    bit for bit, in every recorded output; with the FMUs' defaults every one of them differs."""
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp
    from mgrs_fmu.fmi.host.system import run_system

    system = _system(tmp_path, fmus, _merge(PARAMETERS, STRING))
    got = run_ssp(export_ssp(system, tmp_path / "system.ssp"), system.stop_time, system.step, record=system.record)
    direct = run_system(system, "libcosim")["last"]
    defaults = _system(tmp_path, fmus, {}, name="defaults")
    default = run_ssp(export_ssp(defaults, tmp_path / "defaults.ssp"), defaults.stop_time, defaults.step,
                      record=defaults.record)
    assert got == direct
    for key in RECORD:
        assert got[key] != default[key], key


def _fmpy_steps(stop_time: float, step: float) -> int:
    """The steps fmpy.ssp.simulate_ssp takes: it steps while time < stop_time, time summed
    step by step (4001 for 4 s at 1 ms: the sum falls short of 4.0)."""
    time, n = 0.0, 0
    while time < stop_time:
        time += step
        n += 1
    return n


def test_fmpy_runs_the_archive_with_the_parameters(fmus, tmp_path):
    """fmpy.ssp, like libcosim, passes each output on at the end of the step (one step of
    delay per connection); it starts its connectors at 0 where libcosim passes the initial
    outputs. The plant, the estimate count and the controller (which adds inputs only after
    the first estimates) therefore equal libcosim's run of the same steps exactly; the
    estimate differs by the estimator's first sample (0 instead of z(0)), far less than
    the parameters change it."""
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp
    from mgrs_fmu.fmi.host.system import run_system

    system = _system(tmp_path, fmus, PARAMETERS)
    got = run_ssp(export_ssp(system, tmp_path / "system.ssp"), system.stop_time, system.step, engine="fmpy")
    defaults = _system(tmp_path, fmus, {}, name="defaults")
    default = run_ssp(export_ssp(defaults, tmp_path / "defaults.ssp"), defaults.stop_time, defaults.step,
                      engine="fmpy")
    system.stop_time = _fmpy_steps(system.stop_time, system.step) * system.step
    reference = run_system(system, "libcosim")["last"]
    for key in ("plant.z[1]", "estimator.estimates", "controller.thrust.x"):
        assert got[key] == reference[key], key
    for key in RECORD:
        assert got[key] != default[key], key
    assert abs(got["estimator.p_hat.x"] - reference["estimator.p_hat.x"]) \
        < 1e-3 * abs(got["estimator.p_hat.x"] - default["estimator.p_hat.x"])
    assert got["estimator.estimates"] > 1.5 * default["estimator.estimates"]  # 20 Hz rows, not 10 Hz
    # Held: the sum over the few steps with new estimates, not over all 4001.
    assert 0 < abs(got["controller.thrust.x"]) < abs(default["controller.thrust.x"]) / 100


@pytest.mark.parametrize("case, message", [
    ("string", "component estimator: parameter 'dropouts': fmpy.ssp sets no String variable"),
    ("prefix name", "component plant2: parameter 'seed': fmpy.ssp would apply 'plant2.seed' to component plant"),
])
def test_fmpy_refuses_what_it_cannot_apply(fmus, tmp_path, case, message):
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp

    if case == "string":
        system = _system(tmp_path, fmus, STRING)
    else:  # fmpy.ssp gives a parameter named "plant2.seed" to component "plant" too
        system = _system(tmp_path, {**fmus, "plant2": fmus["plant"]}, {"plant2": {"seed": 7}})
    ssp = export_ssp(system, tmp_path / "system.ssp")
    with pytest.raises(ValueError, match=message):
        run_ssp(ssp, system.stop_time, system.step, engine="fmpy")


def _rewrite_ssd(ssp, edit):
    with zipfile.ZipFile(ssp) as z:
        items = {name: z.read(name) for name in z.namelist()}
    items["SystemStructure.ssd"] = edit(items["SystemStructure.ssd"].decode()).encode()
    with zipfile.ZipFile(ssp, "w") as z:
        for name, data in items.items():
            z.writestr(name, data)


def test_a_value_libcosim_drops_is_an_error(fmus, tmp_path):
    """SSP 1.0: a later ParameterBinding overrides an earlier one; libcosim applies only the
    first binding of a component (its default parameter set): the value it left out is
    named, not dropped."""
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp

    system = _system(tmp_path, fmus, {"plant": {"seed": 7}})
    ssp = export_ssp(system, tmp_path / "system.ssp")
    first = ('<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="plant"><ssv:Parameters>'
             '<ssv:Parameter name="seed"><ssv:Integer value="7" /></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>'
             '</ssd:ParameterValues></ssd:ParameterBinding>')
    _rewrite_ssd(ssp, lambda text: text.replace(first, first + first.replace('"7"', '"9"'), 1))
    with pytest.raises(ValueError, match="component plant: parameter 'seed': libcosim did not apply 9, "
                                         "the FMU reads 7"):
        run_ssp(ssp, system.stop_time, system.step, record=system.record)


@pytest.mark.parametrize("engine", ["libcosim", "fmpy"])
def test_bindings_neither_engine_reads_are_refused(fmus, tmp_path, engine):
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp

    system = _system(tmp_path, fmus, {"plant": {"seed": 7}})
    ssp = export_ssp(system, tmp_path / "system.ssp")
    _rewrite_ssd(ssp, lambda text: text.replace("<ssd:ParameterBinding>", '<ssd:ParameterBinding prefix="plant.">'))
    with pytest.raises(ValueError, match=r"component plant: expected ParameterBindings of SSV parameter sets without "
                                         r"prefix or mapping \(libcosim applies neither\), got type None, "
                                         r"prefix 'plant.'"):
        run_ssp(ssp, system.stop_time, system.step, engine=engine, record=system.record)


@pytest.mark.parametrize("parameters, message", [
    ({"plant": {"sed": 7}}, "component plant: parameter 'sed': expected a variable of MgrsPlant.fmu, it has none"),
    ({"plant": {"seed": 2.5}}, r"parameter 'seed': expected an integer in \[-2\^31, 2\^31\) for the Integer "
                               "variable, got 2.5"),
    ({"plant": {"seed": 2**31}}, "parameter 'seed': expected an integer .* got 2147483648"),
    ({"plant": {"noise_asd": "2e-12"}}, "parameter 'noise_asd': expected a finite number for the Real variable, "
                                        "got '2e-12'"),
    ({"controller": {"hold_without_new_input": 1}}, "component controller: parameter 'hold_without_new_input': "
                                                    "expected true or false for the Boolean variable, got 1"),
    ({"estimator": {"dropouts": 3}}, "expected a string for the String variable, got 3"),
    ({"plant": {"z[1]": 0.0}}, r"parameter 'z\[1\]': expected a parameter or an input that is not constant "
                               r"\(libcosim applies no other\), got causality output"),
])
def test_export_refuses_parameters_it_cannot_write(fmus, tmp_path, parameters, message):
    from mgrs_fmu.fmi.host.ssp import export_ssp

    system = _system(tmp_path, fmus, parameters)
    with pytest.raises(ValueError, match=message):
        export_ssp(system, tmp_path / "system.ssp")
    assert not list(tmp_path.glob("system.ssp*"))  # nothing written


def test_cosim_cli_exports_the_parameters(fmus, tmp_path, capsys):
    from mgrs_fmu.cli import main

    system = _system(tmp_path, fmus, PARAMETERS)
    out = tmp_path / "system.ssp"
    assert main(["-q", "cosim", str(system.path), "--stop-time", "0.01", "--export-ssp", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["ssp"] == str(out)
    assert _bindings(ElementTree.fromstring(zipfile.ZipFile(out).read("SystemStructure.ssd")), "plant") \
        == {"seed": ("Integer", "7"), "noise_asd": ("Real", "2e-12")}
    bad = _system(tmp_path, fmus, {"plant": {"seed": 2.5}}, name="bad")
    assert main(["-q", "cosim", str(bad.path), "--export-ssp", str(tmp_path / "bad.ssp")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "component plant: parameter 'seed': expected an integer" in err


@pytest.mark.slow
def test_an_archive_that_travels_carries_self_contained_fmus_and_runs_the_same(fmus, tmp_path):
    """export_ssp(..., self_contained=True), what `mgrs cosim --export-ssp` writes: every FMU
    in the archive carries its runtime, and libcosim runs the archive to the same recorded
    outputs, bit for bit, as the archive of linked FMUs."""
    from mgrs_fmu.fmi.host.ssp import export_ssp, run_ssp

    system = _system(tmp_path, fmus, _merge(PARAMETERS, STRING))
    travels = export_ssp(system, tmp_path / "travels.ssp", self_contained=True)
    with zipfile.ZipFile(travels) as archive:
        for comp in fmus:
            inner = tmp_path / f"{comp}.fmu"
            inner.write_bytes(archive.read(f"resources/{comp}.fmu"))
            with zipfile.ZipFile(inner) as fmu:
                assert "runtime=self-contained" in fmu.read("resources/mgrs_python.txt").decode(), comp
    linked = export_ssp(system, tmp_path / "linked.ssp")
    assert run_ssp(travels, system.stop_time, system.step, record=system.record) == \
        run_ssp(linked, system.stop_time, system.step, record=system.record)


def test_a_failed_export_leaves_nothing_behind(fmus, tmp_path):
    """An archive whose writing fails (here: a plant FMU whose record names another Python, so
    no self-contained copy of it can be made here) raises the reason and leaves neither the
    archive nor its hidden .part file."""
    from mgrs_fmu.fmi.host.ssp import export_ssp

    other = tmp_path / "plant_py27.fmu"
    with zipfile.ZipFile(fmus["plant"]) as src, zipfile.ZipFile(other, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "resources/mgrs_python.txt":
                data = b"\n".join(b"version=2.7.18" if line.startswith(b"version=") else line
                                  for line in data.splitlines())
            dst.writestr(item, data)
    system = _system(tmp_path, {**fmus, "plant": other}, {})
    with pytest.raises(ValueError, match="built for Python 2.7"):
        export_ssp(system, tmp_path / "system.ssp", self_contained=True)
    assert sorted(p.name for p in tmp_path.iterdir() if "system.ssp" in p.name) == []
