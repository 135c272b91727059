"""Run an FMU's bundle the way a host does and print what it loaded (``python -m`` by the
builder of self-contained FMUs, :mod:`.standalone`).

``python _discover.py RESOURCES BUNDLE FMI_VERSION`` imports the bundle found in the
staged resource directory RESOURCES with its child-process server, instantiates it,
initialises it, takes a few seconds of steps at its own period, saves, serialises and
restores its state, resets and frees it, then prints one
JSON object: ``modules`` (module name → file, for every module in ``sys.modules`` that has
one) and ``libraries`` (every shared object mapped into the process). What an FMU carries is
found from this: the imports the kind really makes, not a hand list.
"""

import json
import math
import sys
from pathlib import Path

#: simulated time the discovery run steps [s]: long enough for an estimator's first blocks
DURATION = 2.5
#: at most this many steps (a fast-stepping FMU reaches its lazy imports well before)
MAX_STEPS = 3000


def main(resources: str, bundle: str, fmi_version: int) -> dict:
    sys.path.insert(0, resources)
    entry = __import__(bundle)
    __import__(f"{bundle}.child")  # what serving an instance out of process imports
    instance = entry.instantiate("discover", "", resources, fmi_version, 0, 0)
    if instance.failure:
        raise SystemExit(f"the FMU's bundle does not instantiate: {instance.failure}")
    instance.setup_experiment(0.0, math.inf)
    instance.enter_initialization()
    instance.exit_initialization()
    period = getattr(instance.slave, "period", None) or 1e-3
    steps = max(1, min(MAX_STEPS, math.ceil(DURATION / period)))
    state = instance.get_state()
    for i in range(steps):
        instance.do_step(i * period, period)
    for name in ("get_real", "get_integer", "get_boolean", "get_string"):
        kind = name.split("_")[1].capitalize()
        refs = tuple(v.value_reference for v in instance.slave.variables if v.type == kind)
        if refs:
            getattr(instance, name)(refs)
    saved = instance.serialize_state(state) if hasattr(instance, "serialize_state") else None
    if isinstance(saved, bytes):
        state = instance.deserialize_state(saved)
    instance.set_state(state)
    instance.do_step(0.0, period)
    instance.reset()
    instance.free()
    modules = {name: str(Path(m.__file__).resolve()) for name, m in list(sys.modules.items())
               if isinstance(getattr(m, "__file__", None), str)}
    libraries = set()
    with open("/proc/self/maps") as maps:
        for line in maps:
            parts = line.split(None, 5)
            if len(parts) == 6 and ".so" in parts[5]:
                libraries.add(parts[5].strip())
    return {"modules": modules, "libraries": sorted(libraries)}


if __name__ == "__main__":
    found = main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
    sys.stdout.write(json.dumps(found) + "\n")
