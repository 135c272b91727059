"""A co-simulated system described in TOML, run by ``mgrs cosim SYSTEM``.

::

    stop_time = 10.0          # s
    step = 0.001              # s, the communication step
    engine = "python"         # or "libcosim" (``--engine`` overrides)
    record = ["estimator.spin_frequency", "estimator.p_hat.x"]

    [[component]]
    name = "plant"
    fmu = "MgrsPlant.fmu"     # relative to this file
    parameters = { seed = 3 }

    [[component]]
    name = "estimator"
    fmu = "MgrsEstimator.fmu"
    parameters = { method = "kf" }

    [[connection]]
    from = "plant.z[*]"       # [*]: every index the source has
    to = "estimator.z[*]"

Components are stepped in the order listed (Python engine: :class:`mgrs_fmu.harness.Master`,
outputs handed on within the step; libcosim: :func:`mgrs_fmu.cosim.run_libcosim`, one step
of delay per connection).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["System", "load_system", "run_system"]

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


def load_system(path: str | Path) -> System:
    """Read and check a system file; FMU paths are resolved against its directory."""
    from fmpy import read_model_description

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML: {error}") from None
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ValueError(f"{path}: unknown key {unknown[0]!r}; expected one of {', '.join(sorted(_TOP))}")
    stop_time = _positive(data, "stop_time", path)
    step = _positive(data, "step", path)
    engine = data.get("engine", "python")
    if engine not in _ENGINES:
        raise ValueError(f"{path}: engine: expected one of {', '.join(_ENGINES)}, got {engine!r}")
    components = []
    variables: dict[str, list[str]] = {}
    for i, comp in enumerate(data.get("component", [])):
        where = f"{path}: component[{i}]"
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
        components.append({"name": name, "fmu": fmu_path, "parameters": dict(comp.get("parameters", {}))})
    if not components:
        raise ValueError(f"{path}: component: expected at least one [[component]], got none")

    def check(name: str, variable: str, where: str) -> None:
        if name not in variables:
            raise ValueError(f"{where}: expected a component of this file, got {name!r}")
        if variable not in variables[name]:
            raise ValueError(f"{where}: {name} has no variable {variable!r}")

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
            if src not in variables:
                raise ValueError(f"{where}: from: expected a component of this file, got {src!r}")
            stem, dstem = src_var[:-3], dst_var[:-3]
            indices = [v[len(stem) + 1 : -1] for v in variables[src] if re.fullmatch(re.escape(stem) + r"\[\d+\]", v)]
            if not indices:
                raise ValueError(f"{where}: from: {src} has no variable {stem}[i]")
            pairs = [(f"{stem}[{k}]", f"{dstem}[{k}]") for k in indices]
        else:
            pairs = [(src_var, dst_var)]
        for a, b in pairs:
            check(src, a, f"{where}: from")
            check(dst, b, f"{where}: to")
            connections.append((src, a, dst, b))
    record = []
    for i, item in enumerate(data.get("record", [])):
        name, variable = _split(item, f"{path}: record[{i}]")
        check(name, variable, f"{path}: record[{i}]")
        record.append((name, variable))
    return System(path, stop_time, step, engine, components, connections, record)


def run_system(system: System, engine: str | None = None) -> dict[str, Any]:
    """Run ``system``; return the engine, the wall time and the last value of each recorded
    variable (and, with the Python engine, the recorded series)."""
    import time

    engine = engine or system.engine
    if engine not in _ENGINES:
        raise ValueError(f"engine: expected one of {', '.join(_ENGINES)}, got {engine!r}")
    start = time.perf_counter()
    if engine == "python":
        from .harness import FmuComponent, Master

        parts = [FmuComponent(c["fmu"], c["name"], c["parameters"]) for c in system.components]
        series = Master(parts, system.connections).run(system.stop_time, system.step, record=system.record)
        last = {key: float(values[-1]) for key, values in series.items() if key != "time"}
    else:
        from .cosim import LibcosimFmu, run_libcosim

        parts = [LibcosimFmu(c["fmu"], c["name"], c["parameters"]) for c in system.components]
        last = {k: float(v) for k, v in run_libcosim(parts, system.connections, system.stop_time, system.step,
                                                     record=system.record).items()}
        series = None
    wall = time.perf_counter() - start
    return {"engine": engine, "stop_time": system.stop_time, "step": system.step, "wall_time": wall,
            "real_time_factor": system.stop_time / wall, "last": last, "series": series}
