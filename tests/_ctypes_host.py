"""A host in a few lines of ctypes, for any Python (``tests/test_self_contained.py`` runs it
under other Python versions, where the project's packages are not installed).

``python _ctypes_host.py VERSION UNZIPPED MODEL TOKEN STEP N VR[,VR...]`` loads the FMU's
library from the unzipped directory, instantiates it with logging on, initialises it at
t = 0, takes N steps of STEP seconds and prints the listed Reals after initialisation and
after each step (``%.17g``), then every message the FMU logged, prefixed ``log:``.
Only the standard library is imported.
"""

import ctypes
import sys
from pathlib import Path

LOG = []


def main(version: int, unzipped: str, model: str, token: str, step: float, steps: int, refs: list[int]) -> int:
    folder = "linux64" if version == 2 else "x86_64-linux"
    lib = ctypes.CDLL(str(Path(unzipped) / "binaries" / folder / f"{model}.so"), mode=ctypes.RTLD_LOCAL)
    resources = Path(unzipped, "resources")
    n = len(refs)
    vr = (ctypes.c_uint * n)(*refs)
    out = (ctypes.c_double * n)()
    if version == 2:
        Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                  ctypes.c_char_p)

        class Callbacks(ctypes.Structure):
            _fields_ = [("logger", Logger), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                        ("step_finished", ctypes.c_void_p), ("environment", ctypes.c_void_p)]

        logger = Logger(lambda env, name, status, category, text: LOG.append(text.decode().replace("%%", "%")))
        callbacks = Callbacks(logger, None, None, None, None)
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                        ctypes.POINTER(Callbacks), ctypes.c_int, ctypes.c_int]
        c = lib.fmi2Instantiate(b"ctypes", 1, token.encode(), resources.as_uri().encode(), ctypes.byref(callbacks),
                                0, 1)
        if not c:
            print("\n".join(f"log: {m}" for m in LOG))
            return 1
        c = ctypes.c_void_p(c)
        lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]
        lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
        lib.fmi2EnterInitializationMode(c)
        lib.fmi2ExitInitializationMode(c)

        def get():
            return lib.fmi2GetReal(c, vr, ctypes.c_size_t(n), out)

        def do_step(t):
            return lib.fmi2DoStep(c, t, step, 1)

        def finish():
            lib.fmi2Terminate(c)
            lib.fmi2FreeInstance(c)
    else:
        Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
        logger = Logger(lambda env, status, category, text: LOG.append(text.decode()))
        lib.fmi3InstantiateCoSimulation.restype = ctypes.c_void_p
        lib.fmi3InstantiateCoSimulation.argtypes = [
            ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool, ctypes.c_bool, ctypes.c_bool,
            ctypes.c_bool, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p, Logger, ctypes.c_void_p]
        c = lib.fmi3InstantiateCoSimulation(b"ctypes", token.encode(), str(resources).encode() + b"/", False, True,
                                            False, False, None, 0, None, logger, None)
        if not c:
            print("\n".join(f"log: {m}" for m in LOG))
            return 1
        c = ctypes.c_void_p(c)
        lib.fmi3EnterInitializationMode.argtypes = [ctypes.c_void_p, ctypes.c_bool, ctypes.c_double,
                                                    ctypes.c_double, ctypes.c_bool, ctypes.c_double]
        lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0)
        lib.fmi3ExitInitializationMode(c)
        lib.fmi3DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                                   ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool),
                                   ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_double)]
        flags = [ctypes.c_bool() for _ in range(3)]
        reached = ctypes.c_double()

        def get():
            return lib.fmi3GetFloat64(c, vr, ctypes.c_size_t(n), out, ctypes.c_size_t(n))

        def do_step(t):
            return lib.fmi3DoStep(c, t, step, True, *(ctypes.byref(f) for f in flags), ctypes.byref(reached))

        def finish():
            lib.fmi3Terminate(c)
            lib.fmi3FreeInstance(c)
    status = get()
    print(" ".join(f"{v:.17g}" for v in out))
    for i in range(steps):
        status = max(status, do_step(i * step), get())
        print(" ".join(f"{v:.17g}" for v in out))
    finish()
    print("\n".join(f"log: {m}" for m in LOG))
    return 0 if status <= 1 else 1


if __name__ == "__main__":
    a = sys.argv[1:]
    sys.exit(main(int(a[0]), a[1], a[2], a[3], float(a[4]), int(a[5]), [int(x) for x in a[6].split(",")]))
