"""Drive an FMU through fmpy with inputs that depend only on the step number, saving or
restoring its serialised state on the way (``tests/test_fmu_state.py``).

``python _state_driver.py FMU RESTORE.bin START STEPS OUT.npy`` instantiates the FMU afresh
in this process, deserialises the state in RESTORE.bin, sets it, takes STEPS steps from
step number START and saves the Real outputs after each step to OUT.npy: the other process
of a state handed between processes.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

#: input amplitude by unit: a small motion of the test mass, a small tilt, a small force
_AMPLITUDE = {"m": 1e-8, "rad": 1e-6, "N": 1e-5}


class Driven:
    """One instance of the FMU at ``path``, instantiated and initialised unless ``restore``
    (then only instantiated: the state set later brings the rest)."""

    def __init__(self, path, name: str = "driven", *, initialise: bool = True) -> None:
        md = read_model_description(str(path))
        self.version = 3 if md.fmiVersion.startswith("3") else 2
        unzipped = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="driven_", dir=Path(path).parent))
        cls = FMU3Slave if self.version == 3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                       instanceName=name)
        self.step = float(md.defaultExperiment.stepSize)
        reals = "Float64" if self.version == 3 else "Real"
        self.inputs = [(v.valueReference, _AMPLITUDE.get(v.unit or v.declaredType and v.declaredType.unit, 1e-3), j)
                       for j, v in enumerate(md.modelVariables) if v.causality == "input" and v.type == reals]
        self.outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == reals]
        self.fmu.instantiate()
        if initialise:
            if self.version == 3:
                self.fmu.enterInitializationMode(startTime=0.0)
            else:
                self.fmu.setupExperiment(startTime=0.0)
                self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()

    def _set(self, values):
        if self.version == 3:
            self.fmu.setFloat64([vr for vr, _, _ in self.inputs], values)
        else:
            self.fmu.setReal([vr for vr, _, _ in self.inputs], values)

    def _get(self):
        return self.fmu.getFloat64(self.outputs) if self.version == 3 else self.fmu.getReal(self.outputs)

    def run(self, start: int, steps: int) -> np.ndarray:
        """Steps number ``start`` … ``start + steps − 1``; the Real outputs after each."""
        rows = []
        for i in range(start, start + steps):
            if self.inputs:
                self._set([a * math.sin(0.37 * i + j) for _, a, j in self.inputs])
            self.fmu.doStep(i * self.step, self.step)
            rows.append(self._get())
        return np.array(rows)

    def save(self) -> bytes:
        state = self.fmu.getFMUState()
        data = bytes(self.fmu.serializeFMUState(state))
        self.fmu.freeFMUState(state)
        return data

    def restore(self, data: bytes) -> None:
        state = self.fmu.deserializeFMUState(data)
        self.fmu.setFMUState(state)
        self.fmu.freeFMUState(state)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


if __name__ == "__main__":
    fmu_path, restore, start, steps, out = sys.argv[1:6]
    driven = Driven(fmu_path, "restored", initialise=False)
    driven.restore(Path(restore).read_bytes())
    np.save(out, driven.run(int(start), int(steps)))
    driven.close()
