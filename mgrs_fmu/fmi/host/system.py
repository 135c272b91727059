"""A co-simulated system described in TOML, run by ``mgrs cosim SYSTEM``.

::

    stop_time = 10.0          # s, a whole number of steps
    step = 0.001              # s, the communication step
    engine = "python"         # or "libcosim" (``--engine`` overrides)
    record = ["estimator.spin_frequency", "estimator.p_hat.x"]   # "plant.z[*]": every index

    [[component]]
    name = "plant"
    fmu = "MgrsPlant.fmu"     # relative to this file
    parameters = { seed = 3 }

    [[component]]
    name = "estimator"
    fmu = "MgrsEstimator.fmu"
    parameters = { method = "kf" }

    [[connection]]
    from = "plant.z[*]"       # [*]: every index the source has (z[1], z[2], …;
    to = "estimator.z[*]"     #  also multi-indices, z_block[1,1], z_block[1,2], …)

Components are stepped in the order listed (Python engine: :class:`mgrs_fmu.fmi.host.master.Master`,
outputs handed on within the step; libcosim: :func:`mgrs_fmu.fmi.host.libcosim.run_libcosim`, one step
of delay per connection).

SSP archives of a system: :mod:`.ssp`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable
from typing import Any

__all__ = ["System", "load_system", "run_system", "whole_steps"]

_TOP = {"stop_time", "step", "engine", "record", "component", "connection"}
_ENGINES = ("python", "libcosim")


@dataclass
class System:
    """A parsed system file (see the module notes)."""

    path: Path
    stop_time: float
    step: float
    engine: str
    components: list[dict[str, Any]]
    connections: list[tuple[str, str, str, str]]
    record: list[tuple[str, str]] = field(default_factory=list)


def _split(text: str, where: str) -> tuple[str, str]:
    if not isinstance(text, str) or "." not in text:
        raise ValueError(f"{where}: expected 'component.variable', got {text!r}")
    name, variable = text.split(".", 1)
    return name, variable


def _positive(data: dict, key: str, path: Path) -> float:
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{path}: {key}: expected a number > 0 s, got {value!r}")
    return float(value)


def whole_steps(stop_time: float, step: float, field: str = "stop_time", *, steps: str = "steps") -> int:
    """The number of communication steps of ``step`` [s] in ``stop_time`` [s]; a ValueError
    naming ``field`` (and the ``steps``) unless that is a whole number (up to the round-off
    of decimal times), at least one: the Python master would round it and libcosim step
    past it."""
    ratio = stop_time / step
    n = round(ratio)
    if not (n >= 1 and abs(ratio - n) <= 1e-9 * n):
        raise ValueError(f"{field}: expected a whole number of {steps} of {step:g} s, at least one, "
                         f"got {stop_time:g} s")
    return n


def _read_component(comp: dict, where: str, path: Path, variables: dict[str, list[str]]) -> dict[str, Any]:
    """One ``[[component]]`` checked, its FMU path resolved against the file's directory; the
    names of its FMU's variables go into ``variables``."""
    from fmpy import read_model_description

    extra = sorted(set(comp) - {"name", "fmu", "parameters"})
    if extra:
        raise ValueError(f"{where}: unknown key {extra[0]!r}; expected name, fmu, parameters")
    name, fmu = comp.get("name"), comp.get("fmu")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name or ""):
        raise ValueError(f"{where}: name: expected an identifier, got {name!r}")
    if name in variables:
        raise ValueError(f"{where}: name: expected a name not used before, got {name!r}")
    if not isinstance(fmu, str):
        raise ValueError(f"{where}: fmu: expected the path of an .fmu file, got {fmu!r}")
    fmu_path = (path.parent / fmu).resolve()
    if not fmu_path.is_file():
        raise ValueError(f"{where}: fmu: expected an existing file, got {str(fmu_path)!r}")
    variables[name] = [v.name for v in read_model_description(str(fmu_path)).modelVariables]
    return {"name": name, "fmu": fmu_path, "parameters": dict(comp.get("parameters", {}))}


def _check_variable(variables: dict[str, list[str]], name: str, variable: str, where: str) -> None:
    if name not in variables:
        raise ValueError(f"{where}: expected a component of this file, got {name!r}")
    if variable not in variables[name]:
        raise ValueError(f"{where}: expected a variable of {name}, got {variable!r}")


def _indices(variables: dict[str, list[str]], name: str, stem: str, where: str) -> list[str]:
    """The indices i of the variables stem[i] of component ``name`` (also multi-indices)."""
    if name not in variables:
        raise ValueError(f"{where}: expected a component of this file, got {name!r}")
    found = [v[len(stem) + 1 : -1] for v in variables[name]
             if re.fullmatch(re.escape(stem) + r"\[\d+(?:,\d+)*\]", v)]
    if not found:
        raise ValueError(f"{where}: expected variables {stem}[i] of {name}, got none")
    return found


def _read_connections(data: dict, path: Path, variables: dict[str, list[str]]) -> list[tuple[str, str, str, str]]:
    """The ``[[connection]]`` tables, each ``[*]`` pair spelt out index by index."""
    connections = []
    for i, con in enumerate(data.get("connection", [])):
        where = f"{path}: connection[{i}]"
        if set(con) != {"from", "to"}:
            raise ValueError(f"{where}: expected the keys from and to, got {sorted(con)}")
        src, src_var = _split(con["from"], f"{where}: from")
        dst, dst_var = _split(con["to"], f"{where}: to")
        if src_var.endswith("[*]") != dst_var.endswith("[*]"):
            raise ValueError(f"{where}: expected [*] on both ends or on neither")
        if src_var.endswith("[*]"):
            stem, dstem = src_var[:-3], dst_var[:-3]
            pairs = [(f"{stem}[{k}]", f"{dstem}[{k}]") for k in _indices(variables, src, stem, f"{where}: from")]
        else:
            pairs = [(src_var, dst_var)]
        for a, b in pairs:
            _check_variable(variables, src, a, f"{where}: from")
            _check_variable(variables, dst, b, f"{where}: to")
            connections.append((src, a, dst, b))
    return connections


def _read_record(data: dict, path: Path, variables: dict[str, list[str]]) -> list[tuple[str, str]]:
    """The ``record`` list, each ``[*]`` spelt out index by index."""
    record = []
    for i, item in enumerate(data.get("record", [])):
        where = f"{path}: record[{i}]"
        name, variable = _split(item, where)
        names = ([f"{variable[:-3]}[{k}]" for k in _indices(variables, name, variable[:-3], where)]
                 if variable.endswith("[*]") else [variable])
        for one in names:
            _check_variable(variables, name, one, where)
            record.append((name, one))
    return record


def load_system(path: str | Path) -> System:
    """Read and check a system file; FMU paths are resolved against its directory."""
    from ...io.tomlfiles import read_toml, refuse_unknown

    path = Path(path)
    data = read_toml(path)
    refuse_unknown(data, _TOP, path)
    stop_time = _positive(data, "stop_time", path)
    step = _positive(data, "step", path)
    whole_steps(stop_time, step, f"{path}: stop_time")
    engine = data.get("engine", "python")
    if engine not in _ENGINES:
        raise ValueError(f"{path}: engine: expected one of {', '.join(_ENGINES)}, got {engine!r}")
    variables: dict[str, list[str]] = {}
    components = [_read_component(comp, f"{path}: component[{i}]", path, variables)
                  for i, comp in enumerate(data.get("component", []))]
    if not components:
        raise ValueError(f"{path}: component: expected at least one [[component]], got none")
    connections = _read_connections(data, path, variables)
    return System(path, stop_time, step, engine, components, connections, _read_record(data, path, variables))


def run_system(system: System, engine: str | None = None, *,
               on_progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run ``system``; return the engine, the wall time and the last value of each recorded
    variable (and, with the Python engine, the recorded series). ``on_progress(n)`` is
    called as ``n`` more communication steps are done (Python engine)."""
    import time

    engine = engine or system.engine
    if engine not in _ENGINES:
        raise ValueError(f"engine: expected one of {', '.join(_ENGINES)}, got {engine!r}")
    start = time.perf_counter()
    if engine == "python":
        from .master import FmuComponent, Master

        parts = [FmuComponent(c["fmu"], c["name"], c["parameters"]) for c in system.components]
        series = Master(parts, system.connections).run(system.stop_time, system.step, record=system.record,
                                                       on_progress=on_progress)
        last = {key: float(values[-1]) for key, values in series.items() if key != "time"}
    else:
        from .libcosim import LibcosimFmu, run_libcosim

        parts = [LibcosimFmu(c["fmu"], c["name"], c["parameters"]) for c in system.components]
        last = {k: float(v) for k, v in run_libcosim(parts, system.connections, system.stop_time, system.step,
                                                     record=system.record).items()}
        series = None
    wall = time.perf_counter() - start
    return {"engine": engine, "stop_time": system.stop_time, "step": system.step, "wall_time": wall,
            "real_time_factor": system.stop_time / wall, "last": last, "series": series}
