"""Run a system of FMUs in libcosim (libcosimpy), the system-level co-simulation engine.

:func:`run_libcosim` takes the same description as :class:`mgrs_fmu.fmi.host.master.Master`: FMU
paths with instance names and start values, connections by variable name, a fixed step.
libcosim steps all instances in parallel from the values of the previous communication
point, so every connection adds one step of delay: an estimator fed by the plant sees the
plant's sample of t_i in the step that ends at t_{i+1} (its first step sees the plant's
initial output). The Python master hands values on within the step instead; the two
therefore agree exactly once the estimator's input is delayed by one sample
(``tests/test_fmu.py`` checks this bit for bit).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from .master import FmuError

__all__ = ["LibcosimFmu", "run_libcosim"]


def _failed(what: str) -> NoReturn:
    """Raise :class:`FmuError` with libcosim's own account of the failure (the reason the
    FMU logged is in libcosim's log, printed at warning level and above). libcosimpy has no
    public call for libcosim's last error message; its own modules read it from
    ``libcosimpy._internal``, as this does."""
    from libcosimpy._internal import get_last_error_message

    raise FmuError(f"libcosim {what}: {get_last_error_message().strip() or 'no reason given'} "
                   "(the FMU's own reason is in libcosim's log above)")


def _last_value(observer, slave: int, variable) -> Any:
    """The value of the FMU variable ``variable`` (an fmpy ``ScalarVariable``) that the
    last-value ``observer`` holds for ``slave``."""
    return _last_values(observer, slave, variable.type, [variable.valueReference])[0]


def _last_values(observer, slave: int, kind: str, references: list[int]) -> list[Any]:
    """The values of the FMU variables of type ``kind`` (Real, Integer, Boolean or String) and
    value references ``references`` that the last-value ``observer`` holds for ``slave``."""
    getter = {"Real": observer.last_real_values, "Integer": observer.last_integer_values,
              "Boolean": observer.last_boolean_values, "String": observer.last_string_values}[kind]
    return [v.decode() if isinstance(v, bytes) else v for v in getter(slave_index=slave,
                                                                          variable_references=references)]


@dataclass
class LibcosimFmu:
    """One FMU instance of the system: ``path``, instance ``name``, start values."""

    path: str | Path
    name: str
    parameters: dict[str, Any] = field(default_factory=dict)


def _check_initialisation(fmus: Sequence[LibcosimFmu]) -> None:
    """Initialise each FMU once with its start values through fmpy, and raise its
    :class:`FmuError` (the FMU's reason) if that fails: libcosim 0.0.6 throws from its worker
    thread when an FMU's exitInitializationMode returns fmi2Error, which ends the process
    (std::terminate) instead of failing the run."""
    from .master import FmuComponent

    for fmu in fmus:
        component = FmuComponent(fmu.path, fmu.name, fmu.parameters)
        try:
            component.enter_initialization(0.0)
            component.exit_initialization()
        finally:
            component.terminate()


def _connect_integer(execution, *args) -> int:
    """``execution.connect_integer_variables(*args)`` as libcosimpy means it.

    libcosimpy (0.0.6, and its repository's newest 0.0.7) defines that method to call
    ``self.__connect_integer_variables``, a wrapper it never made: it stored the C function
    ``cosim_execution_connect_integer_variables`` as ``__connect_int_variables``, so the
    public method raises AttributeError. No other public call connects integers; this calls
    the stored wrapper with the execution's C pointer, the two name-mangled attributes the
    public method would have used."""
    return execution._CosimExecution__connect_int_variables(execution._CosimExecution__ptr, *args)


@dataclass
class _Execution:
    """A libcosim execution set up for a run: the instances' slave indices and variables by
    name, and the last-value observer."""

    execution: Any
    observer: Any
    index: dict[str, int]
    variables: dict[str, dict[str, Any]]

    def ref(self, instance: str, variable: str):
        """The fmpy ``ScalarVariable`` ``variable`` of ``instance``; a ValueError if it has none."""
        try:
            return self.variables[instance][variable]
        except KeyError:
            raise ValueError(f"{instance}: expected a variable of the FMU, got {variable!r}") from None


def _set_up(fmus: Sequence[LibcosimFmu], connections: Sequence[tuple[str, str, str, str]],
            step_ns: int) -> _Execution:
    """The execution of ``fmus`` at ``step_ns`` [ns] with their start values, the
    ``connections`` and a last-value observer."""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    execution = CosimExecution.from_step_size(step_size=step_ns)
    run = _Execution(execution, None, {}, {})
    for fmu in fmus:
        run.index[fmu.name] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu.path),
                                                                        instance_name=fmu.name))
        run.variables[fmu.name] = {v.name: v for v in read_model_description(str(fmu.path)).modelVariables}
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator=manipulator)
    for fmu in fmus:
        for name, value in fmu.parameters.items():
            var = run.ref(fmu.name, name)
            setter = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                      "Boolean": execution.boolean_initial_value, "String": execution.string_initial_value}[var.type]
            if not setter(run.index[fmu.name], var.valueReference, value):
                raise ValueError(f"{fmu.name}.{name}: libcosim refused the start value {value!r}")
    for src, src_var, dst, dst_var in connections:
        a, b = run.ref(src, src_var), run.ref(dst, dst_var)
        connect = {"Integer": lambda *args: _connect_integer(execution, *args),
                   "Boolean": execution.connect_boolean_variables}.get(a.type, execution.connect_real_variables)
        if connect(run.index[src], a.valueReference, run.index[dst], b.valueReference) != 0:  # 0 is success
            raise ValueError(f"libcosim refused the connection {src}.{src_var} -> {dst}.{dst_var}")
    run.observer = CosimObserver.create_last_value()
    execution.add_observer(observer=run.observer)
    return run


def _recorder(run: _Execution, record: Sequence[tuple[str, str]]):
    """A function returning the last value of each recorded ``"instance.variable"``, with one
    observer call per instance and type."""
    groups: dict[tuple[str, str], tuple[list[int], list[str]]] = {}
    for instance, variable in record:
        var = run.ref(instance, variable)
        references, keys = groups.setdefault((instance, var.type), ([], []))
        references.append(var.valueReference)
        keys.append(f"{instance}.{variable}")

    def values() -> dict[str, float]:
        out = {}
        for (instance, kind), (references, keys) in groups.items():
            out.update(zip(keys, _last_values(run.observer, run.index[instance], kind, references)))
        return out

    return values


def _run_to_end(execution, n: int, step: float, step_ns: int, timing: dict[str, float] | None,
                started: float) -> None:
    """``n`` steps of ``step`` [s], the first apart when ``timing`` is asked for."""
    import time as clock

    if timing is not None:  # the first step apart: libcosim initialises the FMUs in it
        if not execution.step(1):
            _failed(f"failed its first step (the FMUs' initialisation and the step to t = {step:g} s)")
        initialised = clock.perf_counter()
    # n steps, as the Python master takes them (libcosim would step past a stop time between steps)
    if (timing is None or n > 1) and not execution.simulate_until(target_time=n * step_ns):
        _failed("stopped before the end time")
    if timing is not None:
        timing.update(initialisation_s=initialised - started, steps_s=clock.perf_counter() - initialised,
                      steps_timed=max(n - 1, 0))


def _run_recording(execution, values, n: int, step: float, record_every: int, on_progress,
                   timing: dict[str, float] | None, started: float, first: int = 1) -> dict[str, Any]:
    """``n`` steps of ``step`` [s], the recorded ``values()`` after the ``first`` steps and
    every ``record_every`` steps after that, as arrays with ``time``."""
    import time as clock

    import numpy as np

    # libcosim initialises the FMUs in its first step, and the last-value observer has values
    # only after it: the first row is taken after that step (or later) and stamped with its end time.
    if not execution.step(1):
        _failed("failed its first step (the FMUs' initialisation and the step to t = {step:g} s)".format(step=step))
    initialised = clock.perf_counter()
    if first > 1 and not execution.step(first - 1):
        _failed(f"failed in the steps after t = {step:g} s")
    rows, times, done = [], [], first
    rows.append(values())
    times.append(done * step)
    while done + record_every <= n:
        if not execution.step(record_every):
            _failed(f"failed in the steps after t = {done * step:g} s")
        done += record_every
        rows.append(values())
        if on_progress is not None:
            on_progress(record_every)
        times.append(done * step)
    if timing is not None:
        timing.update(initialisation_s=initialised - started, steps_s=clock.perf_counter() - initialised,
                      steps_timed=done - 1)
    out = {key: np.array([r[key] for r in rows], dtype=float) for key in (rows[0] if rows else {})}
    out["time"] = np.array(times)
    return out


def run_libcosim(fmus: Sequence[LibcosimFmu], connections: Sequence[tuple[str, str, str, str]], stop_time: float,
                 step: float, *, record: Sequence[tuple[str, str]] = (), record_every: int | None = None,
                 record_first: int = 1, on_progress=None, timing: dict[str, float] | None = None):
    """Simulate to ``stop_time`` [s] at ``step`` [s]; return the last value of each recorded
    ``"instance.variable"`` (Real or Integer), or, with ``record_every``, ``time`` and each
    recorded variable at the communication point after the first ``record_first`` steps
    (default 1: libcosim has no values before its first step) and at every
    ``record_every``-th point after it (numpy arrays, as
    :meth:`mgrs_fmu.fmi.host.master.Master.run` returns them); then ``on_progress(n)`` is
    called with the steps done at every recorded point after the first.

    ``timing``, a dict, receives ``initialisation_s`` (the check through fmpy, the set-up and
    libcosim's first step, in which it initialises the FMUs), ``steps_s`` (the steps after
    it) and ``steps_timed`` (their number) [s, 1]."""
    import time as clock

    started = clock.perf_counter()
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)  # libcosim logs every FMI call at its default level
    _check_initialisation(fmus)
    step_ns = int(round(step * 1e9))
    if step_ns <= 0:
        raise ValueError(f"step: expected > 0 s, got {step!r}")
    run = _set_up(fmus, connections, step_ns)
    values = _recorder(run, record)
    if record_every is None:
        n = round(stop_time / step)
        if n < 1:
            raise ValueError(f"stop_time: expected at least one step of {step:g} s")
        _run_to_end(run.execution, n, step, step_ns, timing, started)
        return values()
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ValueError(f"record_every: expected an integer >= 1, got {record_every!r}")
    n = int(round(stop_time / step))
    if isinstance(record_first, bool) or not isinstance(record_first, int) or not 1 <= record_first <= max(n, 1):
        raise ValueError(f"record_first: expected an integer from 1 to the {n} steps, got {record_first!r}")
    if n < 1:
        raise ValueError(f"stop_time: expected at least one step of {step:g} s")
    return _run_recording(run.execution, values, n, step, record_every, on_progress, timing, started, record_first)
