"""What the FMU test modules (``test_fmu.py``, ``test_cosim.py``) share: the small scenario
their FMUs are built for, and FMI 2.0 callbacks that stay alive for the whole run."""

from __future__ import annotations

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from mgrs_fmu.fmi.host.master import fmi2_callbacks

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


# Not fmpy's default callbacks (see fmi2_callbacks): the tests' FMUs log through these,
# alive for the whole run (our FMUs double each % of the text they pass as the format).
MESSAGES: list[tuple[int, str]] = []
CALLBACKS = fmi2_callbacks(_keep_message)


def open_fmu(path, name="plant"):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    instantiate = fmu.instantiate
    fmu.instantiate = lambda visible=False, callbacks=None, loggingOn=False: instantiate(
        visible=visible, callbacks=callbacks or CALLBACKS, loggingOn=loggingOn)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, fmu, vr

