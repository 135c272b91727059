"""A fixed-step co-simulation master for FMI 2.0 and 3.0 Co-Simulation FMUs and Python components.

Any FMU is loaded with fmpy (:class:`FmuComponent`); Python objects with the same small
interface (:class:`PythonComponent`) sit in the loop beside them. Connections go by
variable name, ``("plant", "z[1]") → ("estimator", "z[1]")``.

Order: components are stepped in the order given (Gauss–Seidel). After a component's
step its outputs at the new time are passed at once to the inputs they feed, so a chain
plant → estimator runs without delay: the estimator's step that ends at t_{i+1} sees the
plant's sample at t_{i+1}, exactly as the library does when it hands the estimator the
plant's samples in order. Initialisation runs in the same order: a component leaves
initialisation mode after its inputs got the initial outputs upstream.

A failed FMI call (a refused step, an initialisation that failed) raises :class:`FmuError`,
which names the component, the call, the time and the reason the FMU logged: an
:class:`FmuComponent` always turns the FMU's logging on and keeps its warning and error
messages for that purpose (``logging=True`` forwards every message to the
``mgrs_fmu.fmi.host.master`` logger as well).
"""

from __future__ import annotations

import ctypes
import logging
import math
import shutil
import weakref
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

__all__ = ["Connection", "FmuComponent", "FmuError", "Master", "PythonComponent", "fmi2_callbacks"]

log = logging.getLogger(__name__)

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


def fmi2_callbacks(logger: Callable[..., None]) -> Any:
    """FMI 2.0 callbacks for fmpy's ``FMU2Slave.instantiate`` that log through ``logger``
    ``(environment, instance, status, category, message)``, with fmpy's memory functions.

    Not fmpy's default callbacks: they log through one process-wide proxy that points at the
    logger of the latest ``simulate_fmu`` call, freed when that call returns, so an FMU that
    logs through them afterwards calls freed memory. Keep the result alive as long as the
    instance.
    """
    from fmpy.fmi2 import (
        defaultCallbacks,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    return callbacks


class FmuError(RuntimeError):
    """An FMI call that did not succeed, with the reason the FMU logged for it."""


class PythonComponent(Protocol):
    """What the master needs of a Python component. ``terminate`` is called once for every
    component when a run ends, also when it failed, whatever state the component is in
    (not initialised, or after a failed call)."""

    name: str

    def set(self, variable: str, value: float) -> None: ...
    def get(self, variable: str) -> float: ...
    def enter_initialization(self, start_time: float) -> None: ...
    def exit_initialization(self) -> None: ...
    def step(self, time: float, step: float) -> None: ...
    def terminate(self) -> None: ...


class FmuComponent:
    """An FMI 2.0 or 3.0 Co-Simulation FMU, any vendor's, loaded with fmpy.

    ``parameters`` (name → value) are set before initialisation (Real/Float64,
    Integer/Int32, Boolean or String by the variable's type). The FMI calls are named as
    the FMU's version names them (fmi2DoStep, fmi3DoStep…) in errors.

    The FMU is unzipped into a temporary directory (``unzip_directory``), removed by
    :meth:`terminate` once the instance is freed, or when the component is collected (or
    the interpreter exits) without it: runs, sweeps and failed initialisations leave no
    unzipped FMUs behind.
    """

    def __init__(self, path: str | Path, name: str, parameters: dict[str, Any] | None = None,
                 *, logging: bool = False) -> None:
        from fmpy import extract, read_model_description

        self.path = Path(path)
        self.name = name
        md = read_model_description(str(self.path))
        if md.coSimulation is None:
            raise ValueError(f"{self.path}: expected a Co-Simulation FMU, it has no CoSimulation interface")
        self.model_description = md
        self.version = 3 if md.fmiVersion.startswith("3") else 2
        self.variables = {v.name: v for v in md.modelVariables}
        self._dir = extract(str(self.path))
        self._remove_dir = weakref.finalize(self, shutil.rmtree, self._dir, True)
        if self.version == 2:
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._dir,
                                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            self._get_reals, self._set_reals = self.fmu.getReal, self.fmu.setReal
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=self._dir,
                                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            self._get_reals, self._set_reals = self.fmu.getFloat64, self.fmu.setFloat64
        self.parameters = dict(parameters or {})
        self._logging = logging
        self._messages: deque[tuple[int, int, str]] = deque(maxlen=20)  # (number, status, text), warnings up
        self._logged = 0
        self._callbacks = None  # kept alive while the instance is
        # What terminate() may call: "loaded" (the library only), "instantiated",
        # "initialised", "error" (an fmiError: free only), "fatal" (nothing), "freed".
        self._state = "loaded"
        self._read_buffers: dict = {}
        self._write_buffers: dict = {}
        for key in self.parameters:
            self._variable(key)

    def _fmi(self, call: str) -> str:
        """The FMI function's name in this FMU's version (``DoStep`` → fmi2DoStep/fmi3DoStep)."""
        if self.version == 3:
            call = {"GetReal": "GetFloat64", "SetReal": "SetFloat64",
                    "Instantiate": "InstantiateCoSimulation"}.get(call, call)
        return f"fmi{self.version}{call}"

    def _status(self, status: int) -> str:
        return f"fmi{self.version}{_STATUS[status]}" if status in _STATUS else str(status)

    def _log3(self, env, status, category, message) -> None:
        self._log(env, None, status, category, message)

    def _log(self, env, instance, status, category, message) -> None:
        text = message.decode(errors="replace").replace("%%", "%") if message else ""  # see native/mgrs_fmi.c
        self._logged += 1
        if status >= 1:
            self._messages.append((self._logged, status, text))
        if self._logging:
            log.info("%s: %s", self.name, text)

    def _logged_since(self, mark: int, *, worst: int = 1) -> list[str]:
        """The messages of status ``worst`` or worse logged after message number ``mark``."""
        return [f"[{self._status(status)}] {text}" for seq, status, text in self._messages
                if seq > mark and status >= worst]

    def _call(self, what: str, function: Callable[..., Any], *args: Any, time: float | None = None,
              step: float | None = None) -> Any:
        """``function(*args)``; an FMI status worse than fmi2Warning becomes :class:`FmuError`
        with the messages the FMU logged during the call (nothing is formatted otherwise)."""
        from fmpy.fmi1 import FMICallException

        mark = self._logged
        try:
            return function(*args)
        except FMICallException as error:
            if error.status >= 3 and self._state != "freed":
                self._state = "fatal" if error.status >= 4 else "error"
            reasons = self._logged_since(mark) or ["the FMU logged no reason"]
            size = "" if step is None else f" (step {step:g} s)"
            at = "" if time is None else f" at t = {time:g} s"
            raise FmuError(f"{self.name} ({self.path.name}): {what}{size}{at} returned "
                           f"{self._status(error.status)}: {'; '.join(reasons)}") from None

    def _variable(self, name: str):
        try:
            return self.variables[name]
        except KeyError:
            raise ValueError(f"{self.name}: expected a variable of {self.path.name}, got {name!r}") from None

    def set(self, variable: str, value: Any) -> None:
        v = self._variable(variable)
        vr = [v.valueReference]
        if v.type in ("Real", "Float64"):
            self._set_reals(vr, [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self.fmu.setInteger(vr, [int(value)])
        elif v.type == "Int32":
            self.fmu.setInt32(vr, [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        else:
            self.fmu.setString(vr, [str(value)])

    def get(self, variable: str) -> Any:
        v = self._variable(variable)
        vr = [v.valueReference]
        if v.type in ("Real", "Float64"):
            return self._get_reals(vr)[0]
        if v.type in ("Integer", "Enumeration"):
            return self.fmu.getInteger(vr)[0]
        if v.type == "Int32":
            return self.fmu.getInt32(vr)[0]
        if v.type == "Boolean":
            return self.fmu.getBoolean(vr)[0]
        return self.fmu.getString(vr)[0]

    def real_references(self, variables: Sequence[str]) -> list[int] | None:
        """Value references of ``variables`` when all are Real (for batched transfers), else None."""
        vs = [self._variable(v) for v in variables]
        return [v.valueReference for v in vs] if all(v.type in ("Real", "Float64") for v in vs) else None

    def get_reals(self, references: list[int]) -> list[float]:
        return list(self.read_reals(references))

    def _buffers(self, cache: dict, references: Sequence[int]):
        """(value references, values, n): C arrays for ``references``, made at their first use."""
        key = tuple(references)
        entry = cache.get(key)
        if entry is None:
            if self.version == 2:
                from fmpy.fmi2 import fmi2Real, fmi2ValueReference

                real, reference = fmi2Real, fmi2ValueReference
            else:
                from fmpy.fmi3 import fmi3Float64, fmi3ValueReference

                real, reference = fmi3Float64, fmi3ValueReference
            entry = cache[key] = ((reference * len(key))(*key), (real * len(key))(), len(key))
        return entry

    def read_reals(self, references: Sequence[int]):
        """The Real values of ``references`` as a C array of doubles, the same array (overwritten)
        at the next call with these references: copy what is kept."""
        vr, values, n = self._buffers(self._read_buffers, references)
        if self.version == 2:
            self._call("fmi2GetReal", self.fmu.fmi2GetReal, self.fmu.component, vr, n, values)
        else:
            self._call("fmi3GetFloat64", self.fmu.fmi3GetFloat64, self.fmu.component, vr, n, values, n)
        return values

    def set_reals(self, references: Sequence[int], values) -> None:
        """Set the Real ``references`` to ``values`` (a sequence of numbers, or a C array of
        doubles as :meth:`read_reals` returns)."""
        vr, buffer, n = self._buffers(self._write_buffers, references)
        if not (isinstance(values, ctypes.Array) and len(values) == n and values._type_ is buffer._type_):
            buffer[:] = [float(v) for v in values]
            values = buffer
        if self.version == 2:
            self._call("fmi2SetReal", self.fmu.fmi2SetReal, self.fmu.component, vr, n, values)
        else:
            self._call("fmi3SetFloat64", self.fmu.fmi3SetFloat64, self.fmu.component, vr, n, values, n)

    def enter_initialization(self, start_time: float) -> None:
        mark = self._logged
        try:
            if self.version == 2:
                self._callbacks = fmi2_callbacks(self._log)
                self.fmu.instantiate(loggingOn=True, callbacks=self._callbacks)
            else:
                self.fmu.instantiate(loggingOn=True, logMessage=self._log3)
        except Exception as error:  # fmpy raises a plain Exception when instantiation returns NULL
            reasons = self._logged_since(mark) or [str(error)]
            raise FmuError(f"{self.name} ({self.path.name}): {self._fmi('Instantiate')} failed: "
                           f"{'; '.join(reasons)}") from None
        self._state = "instantiated"
        if self.version == 2:
            self._call("fmi2SetupExperiment", lambda: self.fmu.setupExperiment(startTime=start_time), time=start_time)
        for key, value in self.parameters.items():
            self._call(f"setting parameter {key} = {value!r}", self.set, key, value)
        if self.version == 2:
            self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)
        else:
            self._call("fmi3EnterInitializationMode", lambda: self.fmu.enterInitializationMode(startTime=start_time),
                       time=start_time)

    def exit_initialization(self) -> None:
        mark = self._logged
        call = self._fmi("ExitInitializationMode")
        self._call(call, self.fmu.exitInitializationMode)
        self._state = "initialised"
        # An FMU that cannot return an error status there (pythonfmu's, for one) may log it instead.
        errors = self._logged_since(mark, worst=3)  # fmi2Error or worse
        if errors:
            raise FmuError(f"{self.name} ({self.path.name}): {call} logged an error: {'; '.join(errors)}")

    def step(self, time: float, step: float) -> None:
        self._call(self._fmi("DoStep"), self.fmu.doStep, time, step, time=time, step=step)

    @property
    def unzip_directory(self) -> Path:
        """Where the FMU is unzipped while the component lives."""
        return Path(self._dir)

    def terminate(self) -> None:
        """End the component in whatever state it is: terminate an initialised instance,
        free any instance (which unloads the FMU's library; after an fmiError only that, as
        FMI allows; after fmiFatal nothing), unload the library of one never instantiated,
        then remove the unzipped FMU. A second call does nothing. A failed terminate is an
        :class:`FmuError`, raised after the rest is done."""
        state, self._state = self._state, "freed"
        try:
            if state == "initialised":
                self._call(self._fmi("Terminate"), self.fmu.terminate)
        finally:
            try:
                if state in ("instantiated", "initialised", "error"):
                    self.fmu.freeInstance()
                elif state == "loaded":
                    self.fmu.freeLibrary()
            finally:
                self._remove_dir()


@dataclass(frozen=True)
class Connection:
    """Output ``source.variable`` feeds input ``target.variable``."""

    source: str
    source_variable: str
    target: str
    target_variable: str


class Master:
    """Fixed-step master over ``components`` (stepped in this order) and ``connections``."""

    def __init__(self, components: Sequence[Any], connections: Iterable[Connection | tuple[str, str, str, str]]) -> None:
        self.components = {c.name: c for c in components}
        if len(self.components) != len(components):
            raise ValueError("components: expected distinct names")
        self.order = [c.name for c in components]
        self.connections = [c if isinstance(c, Connection) else Connection(*c) for c in connections]
        for c in self.connections:
            for name in (c.source, c.target):
                if name not in self.components:
                    raise ValueError(f"connection {c}: expected one of the components, got {name!r}")

        # Per source: batched Real transfers (one get and one set per target FMU, over the
        # connections whose two ends are Real) and the connections left to pass one by one.
        self._plan: dict[str, tuple[list, list]] = {}
        for name in self.order:
            mine = [c for c in self.connections if c.source == name]
            batched, single = [], []
            src = self.components[name]
            for target in dict.fromkeys(c.target for c in mine):
                dst = self.components[target]
                group, refs, drefs = [], [], []
                for c in mine:
                    if c.target != target:
                        continue
                    ends = ((src.real_references([c.source_variable]), dst.real_references([c.target_variable]))
                            if hasattr(src, "real_references") and hasattr(dst, "real_references") else (None, None))
                    if ends[0] is not None and ends[1] is not None:
                        refs += ends[0]
                        drefs += ends[1]
                    else:
                        group.append(c)
                if refs:
                    batched.append((dst, refs, drefs))
                single.extend(group)
            self._plan[name] = (batched, single)

    def _transfer(self, source: str) -> None:
        batched, single = self._plan[source]
        src = self.components[source]
        for dst, refs, drefs in batched:
            dst.set_reals(drefs, src.read_reals(refs) if hasattr(src, "read_reals") else src.get_reals(refs))
        for c in single:
            self.components[c.target].set(c.target_variable, src.get(c.source_variable))

    def _record_plan(self, record: Sequence[tuple[str, str]], out: dict[str, np.ndarray]) -> list:
        """(read, columns) pairs: ``read()`` returns the values of ``columns`` (arrays of ``out``)
        — one batched get per component for its Real variables, one get for each other."""
        plan, reals = [], {}
        for c, v in record:
            component = self.components[c]
            refs = component.real_references([v]) if hasattr(component, "real_references") else None
            if refs is None:
                plan.append(((lambda get=component.get, v=v: (get(v),)), [out[f"{c}.{v}"]]))
            else:
                reals.setdefault(c, ([], []))
                reals[c][0].extend(refs)
                reals[c][1].append(out[f"{c}.{v}"])
        for c, (refs, columns) in reals.items():
            component = self.components[c]
            read = component.read_reals if hasattr(component, "read_reals") else component.get_reals
            plan.append(((lambda read=read, refs=refs: read(refs)), columns))
        return plan

    def run(self, stop_time: float, step: float, *, start_time: float = 0.0,
            record: Sequence[tuple[str, str]] = (), record_every: int = 1,
            on_progress: Callable[[int], None] | None = None,
            timing: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """Simulate from ``start_time`` to ``stop_time`` [s] at communication step ``step`` [s].

        Returns ``time`` and each recorded ``"component.variable"`` at every
        ``record_every``-th communication point (start included). ``on_progress(n)`` is
        called every 1000 steps (and at the end) with the steps done since the last call.
        ``timing``, a dict, receives ``initialisation_s`` (instantiation to the end of
        initialisation) and ``steps_s`` (the steps, transfers and records after it) [s].
        """
        import time as clock

        started = clock.perf_counter()
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"step: expected a finite number > 0 s, got {step!r}")
        if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
            raise ValueError(f"record_every: expected an integer >= 1, got {record_every!r}")
        n = int(round((stop_time - start_time) / step))
        if n < 1:
            raise ValueError(f"stop_time: expected at least one step of {step:g} s after {start_time:g} s")
        kept = n // record_every + 1
        out = {f"{c}.{v}": np.empty(kept) for c, v in record}
        reads = self._record_plan(record, out)
        times = start_time + step * np.arange(n + 1)
        try:
            for name in self.order:
                self.components[name].enter_initialization(start_time)
            for name in self.order:
                self.components[name].exit_initialization()
                self._transfer(name)
            initialised = clock.perf_counter()
            for i in range(n + 1):
                if i % record_every == 0:
                    row = i // record_every
                    for read, columns in reads:
                        for column, value in zip(columns, read()):
                            column[row] = value
                if i == n:
                    break
                for name in self.order:
                    self.components[name].step(times[i], step)
                    self._transfer(name)
                if on_progress is not None and ((i + 1) % 1000 == 0 or i + 1 == n):
                    on_progress((i + 1) - 1000 * (i // 1000))
            if timing is not None:
                timing.update(initialisation_s=initialised - started, steps_s=clock.perf_counter() - initialised)
        except BaseException:
            self._terminate_all(quiet=True)  # the run's own error is the one to raise
            raise
        self._terminate_all(quiet=False)
        out["time"] = times[::record_every]
        return out

    def _terminate_all(self, *, quiet: bool) -> None:
        """Terminate every component, whatever its state (after a failure too, so that no
        instance is left alive); the first failure is raised after all are done, or with
        ``quiet`` logged as a warning."""
        first = None
        for name in self.order:
            try:
                self.components[name].terminate()
            except Exception as error:
                if quiet:
                    log.warning("%s: terminate after the failed run: %s", name, error)
                elif first is None:
                    first = error
        if first is not None:
            raise first
