"""SSP archives of a co-simulated system (:mod:`.system`): :func:`export_ssp` writes one,
:func:`run_ssp` runs one in libcosim or fmpy.

A component's parameters are written as one ``ssd:ParameterBinding`` holding an inline
``ssv:ParameterSet`` in ``ssd:ParameterValues`` (SSP 1.0), with bare variable names (no ``prefix``) and the element of the FMU variable's
type (``ssv:Real``, ``ssv:Integer``, ``ssv:Boolean``, ``ssv:String``). That is the form
both consumers read as written:

- libcosim (``ssp_parser.cpp``) reads component-level bindings only, inline
  (``ssd:ParameterValues/ssv:ParameterSet``) or from a ``source`` file; it matches the
  literal prefixes ``ssd:``/``ssv:``, ignores ``prefix`` and mappings, needs no connector
  for a parameter (names go to the FMU's variables), applies the first binding of each
  component (``cosim_ssp_*_execution_create`` use the default set), and drops with a log
  warning a value whose type is not the variable's or whose variable is not a parameter or
  input (``ssp_loader.cpp``: "SSP allows ignoring failures"). :func:`run_ssp` therefore
  reads every value back after the first step and raises for one that was dropped.
- fmpy.ssp (``read_ssd``) reads inline sets and ``source`` files (those it validates
  against the SSV schema), but ``simulate_ssp`` applies no binding of the SSD, only the
  ``parameter_set`` it is handed, named ``component.variable`` (FMPy issue #234), and its
  ``set_value`` takes no String. :func:`run_ssp` hands it the bindings that ``read_ssd``
  read and refuses a String parameter, naming it.

An inline set keeps the archive one file per FMU plus the SSD; a ``source`` file would
work in both as well (relative to the SSD, which sits at the archive's root).

OMSimulator (v3.0, its own program: ``OMSimulator --mode=cs X.ssp``) reads the master and
its step from nothing in SSP 1.0 but its vendor annotation, so the SSD carries one (allowed
by SSP: ``ssc:Annotation`` holds any element; libcosim and fmpy.ssp skip it):

- on the system, ``ssd:Annotations/ssc:Annotation type="org.openmodelica"/oms:Annotations/
  oms:SimulationInformation/oms:FixedStepMaster description="oms-ma" stepSize="…"`` (the
  system file's step). Without it ``Model::getSystemType`` finds no system type and the
  import aborts ("[NewSystem] internal error", "Unable to add System"); the program takes
  start, stop time and tolerance from its command line but the step of an SSP only from here.
- on ``ssd:DefaultExperiment``, the same annotation with ``oms:SimulationInformation`` and
  OMSimulator's own defaults (``resultFile="NAME_res.mat"``, ``loggingInterval="0"``,
  ``bufferSize="10"``): a DefaultExperiment without an ``ssc:Annotation`` loads with the
  warning "Wrong/deprecated content detected".

OMSimulator matches element names with these literal prefixes (pugixml); ``oms`` is bound
to the URI OMSimulator itself writes. Its algebraic-loop solver (``AlgLoop.cpp``) gets and
sets Real variables only: an Integer connection (``estimates`` → ``input_count``,
``samples`` → ``input_samples``) inside a loop it detects fails ("[getReal] Unknown signal
…"). It detects one at initialisation when an FMU's ``InitialUnknowns`` list no
``dependencies`` (FMI 2.0: then they depend on every input): the drag-free loop's four
FMUs close such a loop, which no SSD content removes; an FMU whose initial outputs depend on
no input says so with ``dependencies=""``. Connectors are typed as the FMU's variables
(``ssc:Real``, ``ssc:Integer``, ``ssc:Boolean``, ``ssc:String``): OMSimulator gets and sets
a connection by its input's type, and by a variable of that name and type only.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .system import System

__all__ = ["export_ssp", "run_ssp"]

_SSP_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
           "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
           "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
           # OMSimulator's vendor annotations (its Snapshot.cpp writes this URI for "oms").
           "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
_OMS_ANNOTATION = "org.openmodelica"
# The SSC connector type of an FMU variable's type (fmpy's names, FMI 2.0 and 3.0); an FMI 2.0
# Enumeration is an Integer on the wire (and libcosim refuses ssc:Enumeration).
_SSC_TYPES = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String",
              "Integer": "Integer", "Enumeration": "Integer",
              **{f"{u}Int{n}": "Integer" for u in ("", "U") for n in (8, 16, 32, 64)}}
_SSV_EXPECTED = {"Real": "a finite number", "Integer": "an integer in [-2^31, 2^31)", "Boolean": "true or false",
                 "String": "a string"}
_INT32 = 2**31


def _ssv_text(where: str, variable, value: Any) -> str:
    """``value`` as the text of an SSV value for the FMU ``variable`` (an fmpy
    ``ScalarVariable``), whose type names the element: ssv:Real, ssv:Integer, ssv:Boolean
    or ssv:String. ``where`` names the component and the parameter in the errors."""
    if variable.causality not in ("parameter", "input") or variable.variability == "constant":
        raise ValueError(f"{where}: expected a parameter or an input that is not constant (libcosim applies no "
                         f"other), got causality {variable.causality}, variability {variable.variability}")
    kind = variable.type
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "Real" and number and math.isfinite(value):
        return repr(float(value))  # the shortest text that reads back as the same double
    if kind == "Integer" and number and isinstance(value, int) and -_INT32 <= value < _INT32:
        return str(value)
    if kind == "Boolean" and isinstance(value, bool):
        return "true" if value else "false"
    if kind == "String" and isinstance(value, str):
        return value
    if kind not in _SSV_EXPECTED:
        raise ValueError(f"{where}: expected a Real, Integer, Boolean or String variable (libcosim reads no other "
                         f"SSV value), got {kind}")
    raise ValueError(f"{where}: expected {_SSV_EXPECTED[kind]} for the {kind} variable, got {value!r}")


def export_ssp(system: System, path: str | Path, *, self_contained: bool = False) -> Path:
    """Write ``system`` as an SSP 1.0 archive: ``SystemStructure.ssd`` and the FMUs under
    ``resources/``. The connectors listed are the connected and the recorded variables; a
    component's parameters are an inline SSV parameter set in its ``ssd:ParameterBindings``,
    each value typed as its FMU variable is (see the module notes). The system and the
    default experiment carry OMSimulator's annotation (fixed-step master, the system's step;
    see the module notes). With ``self_contained`` each linked FMU of this project goes in as
    its self-contained copy (``builder.self_contained_copy``: the archive then runs where no
    Python is installed; ``mgrs cosim --export-ssp`` writes it so); other FMUs go in as they
    are. Written atomically.

    Raises
    ------
    ValueError
        A parameter, named with its component, that is not a variable of the component's
        FMU, is not a parameter or input, or whose value does not fit the variable's type
        (Real: a finite number; Integer: an integer in [-2^31, 2^31); Boolean; String); a
        connected or recorded variable of a type no SSD connector has (Binary, Clock).
    """
    import tempfile
    import zipfile
    from xml.etree.ElementTree import tostring

    from ...io.atomic import atomic_path

    path = Path(path)
    root = _system_structure(system)
    # a failed write leaves nothing half-written behind, and an archive already there untouched
    with atomic_path(path) as tmp, tempfile.TemporaryDirectory(prefix="mgrs_ssp_") as work, \
            zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root))
        for comp in system.components:
            fmu = _travelling(comp["fmu"], Path(work) / f"{comp['name']}.fmu") if self_contained else comp["fmu"]
            z.write(fmu, f"resources/{comp['name']}.fmu")
    return path


def _used_variables(system: System) -> dict[str, list[str]]:
    """Per component, its connected and recorded variables (the SSD's connectors)."""
    used: dict[str, list[str]] = {c["name"]: [] for c in system.components}
    for src, a, dst, b in system.connections:
        used[src].append(a)
        used[dst].append(b)
    for name, variable in system.record:
        used[name].append(variable)
    return used


def _ssd_connectors(el, system: System, comp: dict[str, Any], used: list[str], by_name: dict) -> None:
    """The component's ``ssd:Connectors``, each typed as its FMU variable."""
    from xml.etree.ElementTree import SubElement

    connectors = SubElement(el, "ssd:Connectors")
    for variable in dict.fromkeys(used):
        v = by_name[variable]
        kind = v.causality if v.causality in ("input", "output", "parameter") else "output"
        if v.type not in _SSC_TYPES:
            raise ValueError(f"{system.path}: component {comp['name']}: variable {variable!r}: expected a "
                             f"Real, Integer, Boolean, String or Enumeration variable for an SSD connector, "
                             f"got {v.type}")
        con = SubElement(connectors, "ssd:Connector", {"name": variable, "kind": kind})
        # Typed as the FMU variable: OMSimulator gets and sets a connection by this type.
        SubElement(con, "ssc:" + _SSC_TYPES[v.type])


def _ssd_parameters(el, system: System, comp: dict[str, Any], by_name: dict) -> None:
    """The component's parameters as an inline SSV parameter set in its ``ssd:ParameterBindings``."""
    from xml.etree.ElementTree import SubElement

    binding = SubElement(SubElement(el, "ssd:ParameterBindings"), "ssd:ParameterBinding")
    parameter_set = SubElement(SubElement(binding, "ssd:ParameterValues"), "ssv:ParameterSet",
                               {"version": "1.0", "name": comp["name"]})
    parameters = SubElement(parameter_set, "ssv:Parameters")
    for name, value in comp["parameters"].items():
        where = f"{system.path}: component {comp['name']}: parameter {name!r}"
        if name not in by_name:
            raise ValueError(f"{where}: expected a variable of {comp['fmu'].name}, it has none of that name")
        text = _ssv_text(where, by_name[name], value)
        # No unit attribute: the value is in the FMU variable's own unit, and an SSV
        # unit would have to be declared in ssv:Units to mean anything.
        SubElement(SubElement(parameters, "ssv:Parameter", {"name": name}), "ssv:" + by_name[name].type,
                   {"value": text})


def _system_structure(system: System):
    """The ``ssd:SystemStructureDescription`` of ``system`` (see :func:`export_ssp`)."""
    from xml.etree.ElementTree import Element, SubElement

    from fmpy import read_model_description

    root = Element("ssd:SystemStructureDescription", {**{f"xmlns:{k}": v for k, v in _SSP_NS.items()},
                                                      "version": "1.0", "name": system.path.stem})
    sys_el = SubElement(root, "ssd:System", {"name": system.path.stem})
    elements = SubElement(sys_el, "ssd:Elements")
    used = _used_variables(system)
    for comp in system.components:
        by_name = {v.name: v for v in read_model_description(str(comp["fmu"])).modelVariables}
        el = SubElement(elements, "ssd:Component", {"name": comp["name"], "type": "application/x-fmu-sharedlibrary",
                                                    "source": f"resources/{comp['name']}.fmu"})
        _ssd_connectors(el, system, comp, used[comp["name"]], by_name)
        if comp["parameters"]:
            _ssd_parameters(el, system, comp, by_name)
    connections = SubElement(sys_el, "ssd:Connections")
    for src, a, dst, b in system.connections:
        SubElement(connections, "ssd:Connection", {"startElement": src, "startConnector": a, "endElement": dst,
                                                   "endConnector": b})
    # OMSimulator's master and step (see the module notes); last in ssd:System, as SSP orders it.
    _oms_information(sys_el, "oms:FixedStepMaster", {"description": "oms-ma", "stepSize": repr(system.step)})
    experiment = SubElement(root, "ssd:DefaultExperiment", {"startTime": "0", "stopTime": repr(system.stop_time)})
    _oms_information(experiment, attributes={"resultFile": f"{system.path.stem}_res.mat", "loggingInterval": "0",
                                             "bufferSize": "10"})
    return root


def _travelling(fmu: Path, copy: Path) -> Path:
    """``fmu`` as a system that travels carries it: its self-contained copy at ``copy`` if it
    is one of this project's linked FMUs, else ``fmu`` itself."""
    import zipfile

    from ..export.builder import self_contained_copy

    with zipfile.ZipFile(fmu) as archive:
        ours = "resources/mgrs_python.txt" in archive.namelist()
    return self_contained_copy(fmu, copy) if ours else Path(fmu)  # another exporter's: as it was built


def _oms_information(parent, child: str | None = None, attributes: dict[str, str] | None = None) -> None:
    """Append to ``parent`` OMSimulator's annotation ``ssd:Annotations/ssc:Annotation
    type="org.openmodelica"/oms:Annotations/oms:SimulationInformation``, holding ``child``
    with ``attributes`` (on a system) or carrying them itself (on the DefaultExperiment)."""
    from xml.etree.ElementTree import SubElement

    annotation = SubElement(SubElement(parent, "ssd:Annotations"), "ssc:Annotation", {"type": _OMS_ANNOTATION})
    information = SubElement(SubElement(annotation, "oms:Annotations"), "oms:SimulationInformation",
                             {} if child else dict(attributes or {}))
    if child:
        SubElement(information, child, dict(attributes or {}))


def _ssv_value(where: str, variable, parameter) -> Any:
    """The value of the SSV ``parameter`` (an fmpy.ssp ``Parameter``, its value as text) for
    the FMU ``variable`` (``None``: the FMU has no variable of that name)."""
    if variable is None:
        raise ValueError(f"{where}: expected a variable of the component's FMU, it has none of that name")
    if parameter.type != variable.type:
        raise ValueError(f"{where}: expected an SSV {variable.type} value (the FMU variable's type), "
                         f"got {parameter.type}")
    if variable.type not in _SSV_EXPECTED:
        raise ValueError(f"{where}: expected a Real, Integer, Boolean or String variable, got {variable.type}")
    text = parameter.value
    try:
        if variable.type == "Real":
            return float(text)
        if variable.type == "Integer":
            return int(text)
        if variable.type == "Boolean":
            return {"true": True, "1": True, "false": False, "0": False}[text.strip()]
        if text is not None:
            return text
    except (KeyError, TypeError, ValueError, AttributeError):
        pass
    raise ValueError(f"{where}: expected {_SSV_EXPECTED[variable.type]} as the SSV value, got {text!r}")


def _bound(element) -> bool:
    """Whether ``element`` (an fmpy.ssp element) or anything inside it has parameter bindings."""
    return bool(getattr(element, "parameterBindings", None)) or any(_bound(e) for e in getattr(element, "elements", []))


def _ssp_components(path: Path, unzipped: Path) -> tuple[dict[str, dict[str, Any]],
                                                          dict[str, dict[str, tuple[Any, Any]]]]:
    """The FMU variables of each component of the SSP ``path`` (extracted in ``unzipped``),
    ``{component: {name: ScalarVariable}}``, and the values its ParameterBindings give,
    ``{component: {name: (ScalarVariable, value)}}`` (a later binding overrides an earlier
    one, as SSP 1.0 says). Bindings that libcosim would not read are refused: on a system,
    with a prefix or a parameter mapping, or in a sub-system."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import Component, read_ssd

    top = read_ssd(str(path), validate=False).system
    if top.parameterBindings:
        raise ValueError(f"{path}: system {top.name}: expected parameter bindings on components only (libcosim "
                         "reads no other), got bindings on the system")
    variables: dict[str, dict[str, Any]] = {}
    parameters: dict[str, dict[str, tuple[Any, Any]]] = {}
    for element in top.elements:
        where = f"{path}: component {element.name}"
        if not isinstance(element, Component):
            if _bound(element):
                raise ValueError(f"{where}: expected parameter bindings in the top-level system only (libcosim reads "
                                 "a flat system), got bindings inside it")
            continue
        by_name = {v.name: v for v in read_model_description(str(unzipped / element.source)).modelVariables}
        variables[element.name] = by_name
        bound = {}
        for binding in element.parameterBindings:
            if binding.type not in (None, "application/x-ssp-parameter-set") or binding.prefix \
                    or binding.parameterMapping:
                raise ValueError(f"{where}: expected ParameterBindings of SSV parameter sets without prefix or "
                                 f"mapping (libcosim applies neither), got type {binding.type!r}, prefix "
                                 f"{binding.prefix!r} and {len(binding.parameterMapping)} mapping(s)")
            for parameter_set in binding.parameterValues:
                bound.update({p.name: p for p in parameter_set.parameters})
        parameters[element.name] = {}
        for name, parameter in bound.items():
            value = _ssv_value(f"{where}: parameter {name!r}", by_name.get(name), parameter)
            parameters[element.name][name] = (by_name[name], value)
    return variables, parameters


def _run_fmpy_ssp(path: Path, components: list[str], parameters: dict[str, dict[str, tuple[Any, Any]]],
                  stop_time: float, step: float) -> dict[str, float]:
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    # simulate_ssp applies no binding of the SSD itself, only the parameter set it is handed,
    # named "component.variable" and matched to each component by the prefix of the name.
    handed = ParameterSet(name="parameter bindings")
    for name, values in parameters.items():
        for variable, (var, value) in values.items():
            where = f"{path}: component {name}: parameter {variable!r}"
            if var.type == "String":
                raise ValueError(f"{where}: fmpy.ssp sets no String variable (fmpy.ssp.simulation.set_value takes "
                                 "Real, Integer and Boolean); run the archive with libcosim")
            full = f"{name}.{variable}"
            clash = [other for other in components if other != name and full.startswith(other)]
            if clash:
                raise ValueError(f"{where}: fmpy.ssp would apply {full!r} to component {clash[0]} too (it matches "
                                 "names by prefix); expected component names none of which begins another")
            handed.parameters.append(Parameter(name=full, type=var.type, value=value))
    result = simulate_ssp(str(path), stop_time=stop_time, step_size=step, parameter_set=handed)
    return {name: float(result[name][-1]) for name in result.dtype.names if name != "time"}


def _run_libcosim_ssp(path: Path, unzipped: Path, variables: dict[str, dict[str, Any]],
                      parameters: dict[str, dict[str, tuple[Any, Any]]], stop_time: float, step: float,
                      record: list[tuple[str, str]]) -> dict[str, float]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from .libcosim import _failed, _last_value

    for name, variable in record:
        if variable not in variables.get(name, {}):
            raise ValueError(f"record: expected 'component.variable' of {path.name}, got {name}.{variable}")
    if int(round(stop_time / step)) < 1:
        raise ValueError(f"stop_time: expected at least one step of {step:g} s, got {stop_time!r}")
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(ssp_path=str(unzipped), step_size=int(round(step * 1e9)))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    index = {s.name.decode() if isinstance(s.name, bytes) else s.name: s.index for s in execution.slave_infos()}
    # libcosim applies the first binding of each component and drops, with a warning in its
    # log, a value it cannot apply (ssp_loader.cpp): every value is read back after the
    # first step, in which libcosim initialises the FMUs.
    if not execution.step(1):
        _failed(f"failed its first step (the FMUs' initialisation and the step to t = {step:g} s)")
    for name, values in parameters.items():
        for variable, (var, value) in values.items():
            got = _last_value(observer, index[name], var)
            if got != value and not (isinstance(value, float) and math.isnan(value) and math.isnan(got)):
                raise ValueError(f"{path}: component {name}: parameter {variable!r}: libcosim did not apply "
                                 f"{value!r}, the FMU reads {got!r} (libcosim applies the first ParameterBinding "
                                 "of a component; its log above says why it dropped a value)")
    if not execution.simulate_until(target_time=int(round(stop_time * 1e9))):
        _failed("stopped before the end time")
    return {f"{name}.{variable}": float(_last_value(observer, index[name], variables[name][variable]))
            for name, variable in record}


def run_ssp(path: str | Path, stop_time: float, step: float, *, engine: str = "libcosim",
            record: list[tuple[str, str]] | None = None) -> dict[str, float]:
    """Run an SSP archive in libcosim (``CosimExecution.from_ssp_file``) or with
    ``fmpy.ssp.simulate_ssp``; return the last value of each recorded
    ``"component.variable"`` (libcosim: ``record``; fmpy: every connector).

    The components' parameter bindings are applied by both engines (see the module notes):
    libcosim reads them itself, and every value is read back after its first step; fmpy.ssp
    is handed them as its ``parameter_set``.

    Raises
    ------
    ValueError
        A bound parameter, named with its component, that the engine cannot apply: not a
        variable of the FMU, an SSV type other than the variable's, a String in fmpy.ssp,
        a value libcosim dropped; and bindings neither engine reads as SSP 1.0 means them
        (on a system, with a prefix or a mapping, in a sub-system).
    FmuError
        libcosim failed a step (its own reason in the message).
    """
    if engine not in ("libcosim", "fmpy"):
        raise ValueError(f"engine: expected 'libcosim' or 'fmpy', got {engine!r}")
    import tempfile
    import zipfile

    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="mgrs_ssp_") as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        variables, parameters = _ssp_components(path, Path(tmp))
        if engine == "fmpy":
            return _run_fmpy_ssp(path, list(variables), parameters, stop_time, step)
        return _run_libcosim_ssp(path, Path(tmp), variables, parameters, stop_time, step, list(record or []))
