"""modelDescription.xml of a slave, FMI 2.0 or 3.0, from one declaration.

The two versions carry the same variables with the same value references, names, units,
descriptions and start values; FMI 3.0 adds its independent variable ``time`` (value
reference 0) and spells the types Float64 and Int32. Outputs have no direct feedthrough
(``dependencies=""``: an output at t + h comes from the inputs held over the step) and are
the initial unknowns: on every input where the slave computes them at initialisation from
its inputs (the plant one sample a step), on none otherwise
(``Slave.initial_outputs_from_inputs``). Parameters and inputs have exact start values
(``repr`` of the float, so a host that sends them back sets the same number).
"""

from __future__ import annotations

import datetime
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, tostring

from .slave import Slave, Variable

__all__ = ["model_description", "LOG_CATEGORIES"]

LOG_CATEGORIES = (("logStatusWarning", "warnings"), ("logStatusDiscard", "refused steps of an input set to a "
                  "non-finite value"), ("logStatusError", "errors, each with its reason"),
                  ("logStatusFatal", "fatal errors"), ("logAll", "information messages (with logging on)"))
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def _start_text(variable: Variable, value) -> str:
    if variable.type == "Real":
        return repr(float(value))
    if variable.type == "Boolean":
        return "true" if value else "false"
    return str(int(value)) if variable.type == "Integer" else str(value)


def _co_simulation(root: Element, fmi_version: int, model_name: str) -> None:
    """The ``CoSimulation`` element: the capabilities of every slave in either version."""
    if fmi_version == 2:
        root.set("numberOfEventIndicators", "0")
        SubElement(root, "CoSimulation", {
            "modelIdentifier": model_name, "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "false", "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false"})
    else:
        SubElement(root, "CoSimulation", {
            "modelIdentifier": model_name, "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
            "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
            "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false", "canReturnEarlyAfterIntermediateUpdate": "false",
            "canHandleVariableCommunicationStepSize": "false", "hasEventMode": "false"})


def _units_and_categories(root: Element, slave: Slave, step: float | None) -> None:
    """``UnitDefinitions``, ``LogCategories`` and, with a ``step``, the ``DefaultExperiment``."""
    units = SubElement(root, "UnitDefinitions")
    for name, dims in slave.units.items():
        unit = SubElement(units, "Unit", {"name": name})
        if dims:
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in dims.items()})
    categories = SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES:
        SubElement(categories, "Category", {"name": name, "description": text})
    if step is not None:
        SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stepSize": repr(float(step))})


def _variable(variables: Element, slave: Slave, variable: Variable, fmi_version: int) -> None:
    """One variable: a ``ScalarVariable`` with its type element (2.0), or its typed element (3.0)."""
    attrs = {"name": variable.name, "valueReference": str(variable.value_reference),
             "causality": variable.causality, "variability": variable.variability,
             "description": variable.description}
    if variable.causality == "output":
        attrs["initial"] = variable.initial
    start = None if variable.causality == "output" else _start_text(variable, slave.get(variable))
    if fmi_version == 2:
        sv = SubElement(variables, "ScalarVariable", attrs)
        typed = SubElement(sv, variable.type)
        if start is not None:
            typed.set("start", start)
        if variable.unit is not None:
            typed.set("unit", variable.unit)
    else:
        typed = SubElement(variables, _FMI3_TYPES[variable.type], attrs)
        if variable.unit is not None:
            typed.set("unit", variable.unit)
        if start is not None:
            if variable.type == "String":
                SubElement(typed, "Start", {"value": start})
            else:
                typed.set("start", start)


def _model_variables(root: Element, slave: Slave, fmi_version: int) -> None:
    """``ModelVariables``: FMI 3.0's ``time`` first, then the slave's variables."""
    variables = SubElement(root, "ModelVariables")
    if fmi_version == 3:  # the independent variable FMI 3.0 asks for (value reference 0)
        time = {"name": "time", "valueReference": "0", "causality": "independent", "variability": "continuous",
                "description": "simulation time"}
        SubElement(variables, "Float64", {**time, **({"unit": "s"} if "s" in slave.units else {})})
    for variable in slave.variables:
        _variable(variables, slave, variable, fmi_version)


def _model_structure(root: Element, slave: Slave, fmi_version: int) -> None:
    """``ModelStructure``: the outputs, with no direct feedthrough, and the initial unknowns."""
    structure = SubElement(root, "ModelStructure")
    outputs = [(i, v) for i, v in enumerate(slave.variables, start=1) if v.causality == "output"]
    # no attribute: on every input (the plant's sample 0); "": on none (see Slave)
    initial_dependencies = {} if slave.initial_outputs_from_inputs else {"dependencies": ""}
    if fmi_version == 2:
        if outputs:
            listed = SubElement(structure, "Outputs")
            for index, _ in outputs:
                SubElement(listed, "Unknown", {"index": str(index), "dependencies": ""})
            initial = SubElement(structure, "InitialUnknowns")
            for index, _ in outputs:
                SubElement(initial, "Unknown", {"index": str(index), **initial_dependencies})
    else:
        for _, v in outputs:
            SubElement(structure, "Output", {"valueReference": str(v.value_reference), "dependencies": ""})
        for _, v in outputs:
            SubElement(structure, "InitialUnknown", {"valueReference": str(v.value_reference), **initial_dependencies})


def model_description(slave: Slave, *, fmi_version: int, model_name: str, token: str, version: str,
                      step: float | None = None) -> bytes:
    """The model description of ``slave`` (a declared, not initialised, slave) as UTF-8 XML.

    ``token``: the GUID (FMI 2.0) or instantiation token (3.0); ``step``: the default
    experiment's step [s], if the slave has one.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version: expected 2 or 3, got {fmi_version!r}")
    root = Element("fmiModelDescription", {
        "fmiVersion": f"{fmi_version}.0", "modelName": model_name,
        ("guid" if fmi_version == 2 else "instantiationToken"): token,
        "description": slave.description, "author": slave.author, "version": version,
        "generationTool": f"mgrs-fmu {version}",
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "variableNamingConvention": "structured"})
    _co_simulation(root, fmi_version, model_name)
    _units_and_categories(root, slave, step)
    _model_variables(root, slave, fmi_version)
    _model_structure(root, slave, fmi_version)
    return minidom.parseString(tostring(root, encoding="unicode")).toprettyxml(indent="  ", encoding="UTF-8")
