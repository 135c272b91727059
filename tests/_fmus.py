"""What the FMU test modules (``test_fmu.py``, ``test_cosim.py``) share: the small scenario
their FMUs are built for, FMI 2.0 callbacks that stay alive for the whole run, and FMUs
unzipped beside themselves (in pytest's temporary directories, which pytest removes)."""

from __future__ import annotations

import tempfile
from pathlib import Path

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


def unzip(path) -> str:
    """The FMU at ``path`` unzipped into a new directory beside it (not fmpy's default, a
    temporary directory nobody removes)."""
    return str(extract(str(path), unzipdir=tempfile.mkdtemp(prefix="unzipped_", dir=Path(path).parent)))


def open_fmu(path, name="plant"):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    instantiate = fmu.instantiate
    fmu.instantiate = lambda visible=False, callbacks=None, loggingOn=False: instantiate(
        visible=visible, callbacks=callbacks or CALLBACKS, loggingOn=loggingOn)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, fmu, vr

