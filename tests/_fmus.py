"""What the FMU test modules (``test_fmu.py``, ``test_cosim.py``) share: the small scenario
their FMUs are built for, and FMI 2.0 callbacks that stay alive for the whole run."""

from __future__ import annotations

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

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


def open_fmu(path, name="plant"):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    instantiate = fmu.instantiate
    fmu.instantiate = lambda visible=False, callbacks=None, loggingOn=False: instantiate(
        visible=visible, callbacks=callbacks or CALLBACKS, loggingOn=loggingOn)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, fmu, vr

