"""The FMI side of every slave, for both versions: modes, statuses and messages.

The FMU's native library (``native/mgrs_fmi.c``) calls :func:`instantiate` and then the
methods of :class:`Instance`, one per FMI function. Each returns an FMI status (the same
numbers in FMI 2.0 and 3.0: OK 0, Warning 1, Discard 2, Error 3, Fatal 4), with bit 8 set
when messages wait in :meth:`Instance.take_log`; a get returns the list of values, or a
status when it failed. Nothing raises towards the library: every failure is a message with
its reason and a status.

The rules, the same for every slave:

- **Instantiation** fails (the library returns NULL) with one message naming the cause: a
  wrong instantiation token, a package missing from the Python the FMU runs in (with the
  paths searched), a bundle of the same name that is not this FMU's.
- **Parameters** are set before exitInitializationMode; the slave checks their values
  there, and a value out of range makes exitInitializationMode return Error with the
  parameter's name, expected and actual value. Every later step is refused with that reason.
- **Inputs** set to a non-finite value (NaN is a missing sample where the input allows it)
  are not taken: the set returns Warning and the next step is refused (Discard); the
  instance goes on once the input is valid again.
- **Steps** start where the FMU is: a ``currentCommunicationPoint`` other than the time
  reached (the start time, the end of the last step, a restored state's time) beyond
  rounding (1e-9 s, or 1e-12 of the time) is refused with an Error naming both times.
  The slave's step rule (one sample period up to rounding, relative 1e-9, or a
  divisor of its period) is checked by the slave; a refused step returns Error with the
  reason. A step shorter than 1e-9 s that ends at the stop time (a master's rounding of the
  stop time: OMSimulator's last step is 1.09e-13 s), or anywhere when the master gave no
  stop time (OMSimulator gives none), is a no-op that returns OK; with a stop time, such a
  step elsewhere is refused. A step that raised returns Error, and so does every later one
  (the model's state is unknown).
- **FMI 3.0's ``time``** (value reference 0) reads the communication point reached.
- **FMU state** (get/set) covers the slave and these rules' own state. A serialised state
  (:meth:`Instance.serialize_state`) names its kind and build and carries the SHA-256 of
  its payload: another kind's, another build's, a cut or an altered state is refused with
  an Error; it unpickles only the classes an FMU state holds.

Only the standard library is imported here (see :mod:`.slave`).
"""

from __future__ import annotations

import hashlib
import importlib
import io
import json
import math
import pickle
import sys
from pathlib import Path
from typing import Any

from .slave import Slave, StepRefused, Variable

__all__ = ["Instance", "instantiate", "record_digest", "SLIVER"]

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
LOG_PENDING = 0x100
#: a trailing step shorter than this [s] that ends at the stop time is a no-op
SLIVER = 1e-9
_CATEGORY = {OK: "logAll", WARNING: "logStatusWarning", DISCARD: "logStatusDiscard", ERROR: "logStatusError",
             FATAL: "logStatusFatal"}
_TIME = Variable("time", "Real", "independent", "continuous", "simulation time", attribute="time", unit=None,
                 value_reference=0)
_SETTABLE = {"parameter": ("instantiated", "initialization"),
             "input": ("instantiated", "initialization", "step")}


class Instance:
    """One FMU instance: a slave and the FMI rules around it (see the module notes)."""

    def __init__(self, name: str, fmi_version: int, logging_on: bool) -> None:
        self.name = name
        self.fmi_version = fmi_version
        self.logging_on = bool(logging_on)
        self.failure: str | None = None  # why instantiation failed
        self.out_of_process = ""  # why this interpreter cannot serve the FMU (the native library starts a child)
        self.slave: Slave | None = None
        self.mode = "instantiated"
        self.start_time = 0.0
        self.stop_time = math.inf
        self.time = 0.0  # the communication point reached [s]: FMI 3.0's variable ``time``
        self._broken: str | None = None  # why no step can be taken any more
        self._bad_inputs: list[str] = []
        self._log: list[tuple[int, str, str]] = []
        self._by_reference: dict[int, Any] = {}
        self.kind = self.digest = self.bundle = ""  # what a serialised state must name (set at instantiation)
        self._serialized: tuple[Any, bytes] | None = None  # the last state serialised, and its bytes

    # ---- messages ----
    def message(self, status: int, text: str) -> None:
        """Queue ``text`` for the host's logger (info messages only with logging on)."""
        if status > OK or self.logging_on:
            self._log.append((status, _CATEGORY[status], text))

    def _done(self, status: int) -> int:
        return status | LOG_PENDING if self._log else status

    def _fail(self, status: int, text: str) -> int:
        self.message(status, text)
        return self._done(status)

    def take_log(self) -> list[tuple[int, str, str]]:
        items, self._log = self._log, []
        return items

    # ---- set-up ----
    def open(self, slave: Slave) -> None:
        self.slave = slave
        self._by_reference = {v.value_reference: v for v in slave.variables}
        if self.fmi_version == 3:  # the independent variable, value reference 0
            self._by_reference[0] = _TIME
        self._getters: dict[tuple, list] = {}
        self._setters: dict[tuple, tuple[bool, list]] = {}
        self._recent_get: tuple = (None, None, None)  # (references, kind, getters) of the last get

    def set_debug_logging(self, on: int) -> int:
        self.logging_on = bool(on)
        return self._done(OK)

    def setup_experiment(self, start: float, stop: float) -> int:
        if self.mode != "instantiated":
            return self._fail(ERROR, f"the experiment is set up before initialisation, not in mode {self.mode}")
        if not (math.isfinite(start) and stop >= start):
            return self._fail(ERROR, f"start and stop time: expected finite start <= stop, got {start!r}, {stop!r}")
        self.start_time, self.stop_time = float(start), float(stop)
        self.time = self.start_time
        return self._done(OK)

    def enter_initialization(self) -> int:
        if self.mode != "instantiated":
            return self._fail(ERROR, f"enterInitializationMode: expected the instantiated mode, got {self.mode}")
        self.mode = "initialization"
        return self._done(OK)

    def exit_initialization(self) -> int:
        if self.mode != "initialization":
            return self._fail(ERROR, f"exitInitializationMode: expected initialization mode, got {self.mode}")
        try:
            self.slave.initialise()
        except Exception as error:  # noqa: BLE001 - every failure becomes a message and a status
            self._broken = f"initialisation failed: {_text(error)}"
            self.mode = "step"
            return self._fail(ERROR, f"{self._broken}; every step will be refused")
        self.mode = "step"
        return self._done(OK)

    def terminate(self) -> int:
        self.mode = "terminated"
        return self._done(OK)

    def reset(self) -> int:
        try:
            self.slave.reset()
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"reset failed: {_text(error)}")
        self.mode, self._broken, self._bad_inputs = "instantiated", None, []
        self.start_time, self.stop_time, self.time = 0.0, math.inf, 0.0
        self.open(self.slave)  # the slave's attributes are new objects: new getters and setters
        return self._done(OK)

    def free(self) -> None:
        self.slave = None
        self._serialized = None

    # ---- steps ----
    def do_step(self, time: float, step: float) -> int:
        if self._broken is not None:
            return self._fail(ERROR, f"doStep at t = {time!r} s refused: {self._broken}")
        if self.mode != "step":
            return self._fail(ERROR, f"doStep at t = {time!r} s refused: the instance is not initialised "
                                     "(expected exitInitializationMode before the first step)")
        if abs(time - self.time) > max(SLIVER, 1e-12 * abs(time)):
            return self._fail(ERROR, f"doStep at t = {time!r} s refused: the FMU is at t = {self.time!r} s "
                                     "(currentCommunicationPoint must be the time the last step, the start time "
                                     "or a restored state reached)")
        if self._bad_inputs:
            names, self._bad_inputs = ", ".join(dict.fromkeys(self._bad_inputs)), []
            return self._fail(DISCARD, f"step at t = {time!r} s refused: non-finite value set on {names}")
        if 0.0 <= step < SLIVER and (math.isinf(self.stop_time) or abs(time + step - self.stop_time) <= SLIVER):
            # A master's rounding of its stop time: at the stop time it gave, or, when it gave
            # none (OMSimulator), the only place such a step comes from.
            self.time = time + step
            self.message(OK, f"step of {step!r} s at t = {time!r} s (the stop time's rounding): nothing to do")
            return self._done(OK)
        try:
            self.slave.step(time, step)
        except StepRefused as refusal:
            return self._fail(ERROR, str(refusal))
        except Exception as error:  # noqa: BLE001
            self._broken = f"the step at t = {time!r} s failed: {_text(error)}"
            return self._fail(ERROR, f"{self._broken}; this and every later step are refused")
        self.time = time + step
        return self._done(OK)

    # ---- values ----
    def _variables(self, references, kind: str, what: str):
        try:
            variables = [self._by_reference[int(r)] for r in references]
        except KeyError as missing:
            raise _Refused(f"{what} {kind}: no variable has value reference {missing.args[0]}") from None
        wrong = [v.name for v in variables if v.type != kind]
        if wrong:
            raise _Refused(f"{what} {kind}: {', '.join(wrong)} is not of type {kind}")
        return variables

    # The getters and setters of a list of references are made once, at its first use: a
    # master asks for the same lists at every step. Consecutive elements of one list
    # attribute (a block of samples) are read and written as one slice.
    def _get(self, references, kind: str):
        try:
            recent = self._recent_get
            if recent[0] is references and recent[1] == kind:  # the native library's tuple again
                return recent[2]()
            key = (kind, tuple(references))
            read = self._getters.get(key)
            if read is None:
                read = self._getters[key] = self._read_function(self._variables(references, kind, "get"))
            self._recent_get = (references, kind, read)
            return read()
        except _Refused as refusal:
            return self._fail(ERROR, str(refusal))
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"get {kind} failed: {_text(error)}")

    def _getter(self, variable: Variable):
        return (lambda: self.time) if variable is _TIME else self.slave.getter(variable)

    def _read_function(self, variables: list[Variable]):
        """A function returning the values of ``variables`` as a list: a block (see
        :func:`_runs`) as one slice, the other variables one by one."""
        runs = _runs(variables)
        if all(len(run) == 1 for run in runs):
            getters = [self._getter(v) for v in variables]
            return lambda: [get() for get in getters]
        readers = [self._reader(run) for run in runs]
        return lambda: _values(readers)

    def _reader(self, run: list[Variable]):
        """A function returning the values of ``run`` (see :func:`_runs`) as a list."""
        if len(run) == 1:
            get = self._getter(run[0])
            return lambda: [get()]
        slave, attribute, start, stop = self.slave, run[0].attribute, run[0].index, run[-1].index + 1
        return lambda: list(map(float, getattr(slave, attribute)[start:stop]))

    def _set(self, references, values, kind: str) -> int:
        try:
            key = (kind, tuple(references))
            plan = self._setters.get(key)
            if plan is None:
                variables = self._variables(references, kind, "set")
                runs = _runs(variables)
                one_by_one = all(len(run) == 1 for run in runs)
                plan = self._setters[key] = (one_by_one, [(v, self.slave.setter(v)) for v in variables] if one_by_one
                                             else [(run, [(v, self.slave.setter(v)) for v in run],
                                                    _slice_writer(self.slave, run) if len(run) > 1 else None)
                                                   for run in runs])
            one_by_one, entries = plan
            if one_by_one:  # no block
                status = self._set_each(entries, values)
            else:
                status, values, at = OK, list(values), 0
                for run, singles, writer in entries:
                    part, at = values[at:at + len(run)], at + len(run)
                    if writer is not None and self.mode in _SETTABLE.get(run[0].causality, ()) and writer(part):
                        continue
                    status = max(status, self._set_each(singles, part))
        except _Refused as refusal:
            return self._fail(ERROR, str(refusal))
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"set {kind} failed: {_text(error)}")
        return self._done(status)

    def _set_each(self, entries, values) -> int:
        """Set the (variable, setter) ``entries`` one by one; the status (OK or WARNING)."""
        status = OK
        for (variable, put), value in zip(entries, values):
            if self.mode not in _SETTABLE.get(variable.causality, ()):
                when = {"parameter": "before exitInitializationMode", "input": "after instantiation",
                        "output": "never (it is an output)"}
                raise _Refused(f"{variable.name}: a {variable.variability} {variable.causality} is set "
                               f"{when.get(variable.causality, 'never')}, not in mode "
                               f"{self.mode}")
            try:
                put(value)
            except ValueError as error:
                if variable.causality != "input":
                    raise _Refused(str(error)) from None
                self._bad_inputs.append(variable.name)
                self.message(WARNING, f"{error}; it is ignored and the next step is refused")
                status = WARNING
        return status

    def get_real(self, references):
        return self._get(references, "Real")

    def get_integer(self, references):
        return self._get(references, "Integer")

    def get_boolean(self, references):
        return self._get(references, "Boolean")

    def get_string(self, references):
        return self._get(references, "String")

    def set_real(self, references, values) -> int:
        return self._set(references, values, "Real")

    def set_integer(self, references, values) -> int:
        return self._set(references, values, "Integer")

    def set_boolean(self, references, values) -> int:
        return self._set(references, values, "Boolean")

    def set_string(self, references, values) -> int:
        return self._set(references, values, "String")

    # ---- FMU state ----
    def get_state(self):
        try:
            return (self.mode, self.start_time, self.stop_time, self.time, self._broken, list(self._bad_inputs),
                    self.slave.get_state())
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"getFMUState failed: {_text(error)}")

    def set_state(self, state) -> int:
        try:
            self.mode, self.start_time, self.stop_time, self.time, self._broken, bad, slave_state = state
            self._bad_inputs = list(bad)
            self.slave.set_state(slave_state)
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"setFMUState failed: {_text(error)}")
        return self._done(OK)

    # ---- serialised FMU state ----
    def serialize_state(self, state) -> bytes | int:
        """The bytes of ``state`` (from :meth:`get_state`): :data:`STATE_MAGIC`, a JSON header
        (kind, build digest, payload length and SHA-256) and the pickled state."""
        cached = self._serialized
        if cached is not None and cached[0] is state:
            return cached[1]
        try:
            data = _state_bytes(state, self.kind, self.digest)
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"SerializeFMUState failed: {_text(error)}")
        self._serialized = (state, data)
        return data

    def deserialize_state(self, data: bytes):
        """A state for :meth:`set_state` from bytes of :meth:`serialize_state`, or an Error
        that says why not: not such bytes, another kind's or another build's state, cut
        short or altered."""
        try:
            return _state_from_bytes(bytes(data), self.kind, self.digest, self.bundle)
        except _Refused as refusal:
            return self._fail(ERROR, f"DeserializeFMUState refused: {refusal}")
        except Exception as error:  # noqa: BLE001
            return self._fail(ERROR, f"DeserializeFMUState failed: {_text(error)}")


def _state_bytes(state, kind: str, digest: str) -> bytes:
    """``state`` serialised: :data:`STATE_MAGIC`, the JSON header's length (4 bytes, little
    endian), the header (``kind``, build ``digest``, payload length and SHA-256) and the
    pickled state."""
    payload = pickle.dumps(state, protocol=5)
    header = json.dumps({"kind": kind, "digest": digest, "bytes": len(payload),
                         "sha256": hashlib.sha256(payload).hexdigest()}).encode()
    return STATE_MAGIC + len(header).to_bytes(4, "little") + header + payload


def _state_from_bytes(data: bytes, kind: str, digest: str, bundle: str):
    """The state :func:`_state_bytes` made, checked to be one of the ``kind`` FMU of build
    ``digest`` (bundle ``bundle``), whole and unaltered; :class:`_Refused` says why not."""
    if not data.startswith(STATE_MAGIC):
        raise _Refused(f"these {len(data)} bytes are not a serialised state of an mgrs-fmu FMU")
    at = len(STATE_MAGIC) + 4
    size = int.from_bytes(data[len(STATE_MAGIC):at], "little")
    try:
        header = json.loads(data[at:at + size])
        its_kind, its_digest, length, digest_payload = header["kind"], header["digest"], header["bytes"], header["sha256"]
    except (ValueError, KeyError, TypeError):
        raise _Refused(f"the state's header is cut short or unreadable ({len(data)} bytes)") from None
    if its_kind != kind:
        raise _Refused(f"a state of the {its_kind} FMU, this FMU is the {kind}")
    if its_digest != digest:
        raise _Refused(f"a state of another build of the {its_kind} FMU (build {its_digest}, this FMU's {digest})")
    payload = data[at + size:]
    if len(payload) != length:
        raise _Refused(f"the state is cut short or extended: {len(payload)} bytes of payload, its header says "
                       f"{length}")
    if hashlib.sha256(payload).hexdigest() != digest_payload:
        raise _Refused("the state's bytes were altered (their SHA-256 is not the one recorded)")
    return _StateUnpickler(io.BytesIO(payload), bundle).load()


#: the first bytes of a serialised state
STATE_MAGIC = b"MGRSFMU\x01"


class _StateUnpickler(pickle.Unpickler):
    """Unpickles only what FMU states hold: numpy arrays and generators, containers, and the
    classes of this FMU's bundle and of the packages it runs on (no other callable)."""

    _MODULES = ("numpy", "scipy", "filterpy", "collections", "copyreg", "datetime")
    _BUILTINS = frozenset({"complex", "set", "frozenset", "slice", "range", "bytearray", "object", "dict", "list",
                           "tuple", "float", "int", "bool", "str", "bytes"})

    def __init__(self, file, bundle: str) -> None:
        super().__init__(file)
        self._bundle = bundle

    def find_class(self, module: str, name: str):
        top = module.split(".")[0]
        if (module == "builtins" and name in self._BUILTINS) or top in self._MODULES or top == self._bundle:
            return super().find_class(module, name)
        raise _Refused(f"the state names {module}.{name}, which no state of this FMU holds")


class _Refused(Exception):
    pass


def _slice_writer(slave: Slave, run: list[Variable]):
    """For a run of Real inputs or parameters of ``slave`` (see :func:`_runs`): a function that
    sets them from a list of values as one slice and returns True, or returns False, setting
    nothing, when a value is not one the variables take (the values then go one by one)."""
    attribute, start, stop = run[0].attribute, run[0].index, run[-1].index + 1
    allow_nan = run[0].allow_nan

    def put(values) -> bool:
        values = [float(v) for v in values]
        if not (not any(map(math.isinf, values)) if allow_nan else all(map(math.isfinite, values))):
            return False
        getattr(slave, attribute)[start:stop] = values
        return True
    return put


def _values(readers) -> list:
    """The values the ``readers`` (see :meth:`Instance._reader`) return, in one list."""
    if len(readers) == 1:
        return readers[0]()
    out = []
    for read in readers:
        out += read()
    return out


#: the fewest variables taken as a block by :func:`_runs` (fewer go one by one: faster so)
BLOCK_RUN = 8


def _runs(variables: list[Variable]) -> list[list[Variable]]:
    """``variables`` in order, cut into runs: at least :data:`BLOCK_RUN` Real elements of one
    list attribute with consecutive indices and the same causality and NaN rule (a block),
    or single variables."""
    runs: list[list[Variable]] = []
    for v in variables:
        last = runs[-1][-1] if runs else None
        if (last is not None and v is not _TIME and last is not _TIME and v.type == "Real" and last.type == "Real"
                and v.index is not None and last.index is not None and v.attribute == last.attribute
                and v.index == last.index + 1 and v.causality == last.causality and v.allow_nan == last.allow_nan):
            runs[-1].append(v)
        else:
            runs.append([v])
    return [part for run in runs for part in ([run] if len(run) >= BLOCK_RUN else [[v] for v in run])]


def _text(error: BaseException) -> str:
    return str(error) if isinstance(error, (ValueError, StepRefused)) else f"{type(error).__name__}: {error}"


def _use_site(paths: list[str], own_python: bool) -> None:
    """The build's site-packages: first on sys.path in a Python this FMU started, after the
    host's own otherwise (a Python host keeps its packages)."""
    import site

    missing = [p for p in paths if p not in sys.path and Path(p).is_dir()]
    before = list(sys.path)
    for p in missing:
        site.addsitedir(p)  # also runs their .pth files
    added = [p for p in sys.path if p not in before]
    if own_python and added:
        sys.path[:] = added + [p for p in sys.path if p not in added]


def _use_runtime(root: Path, spec: dict, own_python: bool) -> tuple[str, str]:
    """A self-contained FMU's runtime (``resources/python``): the interpreter this FMU started
    from it has it on sys.path already; a Python that was running before (the host's, or
    one another FMU started) serves the FMU when it would import every package the FMU
    carries in the same build (``.dist-info/RECORD``) or lacks it, and then gets the FMU's
    standard library and packages after its own paths. Returns the log line, and why the
    FMU must run out of process instead (empty when it need not)."""
    home = root / "python"
    if own_python:
        return f"runs in process, in the Python {sys.version.split()[0]} it carries (self-contained)", ""
    differ = _host_distributions_differ(spec.get("distributions", {}))
    if differ:
        return "", (f"the Python running in this process ({sys.executable or 'the host'}) imports other builds "
                    f"of packages this FMU carries: {', '.join(differ)}")
    lib = home / spec["python"]
    for path in (lib, lib / "lib-dynload", lib / "site-packages"):
        if str(path) not in sys.path:
            sys.path.append(str(path))
    return (f"runs in process, in the running Python {sys.version.split()[0]} (its packages are the builds this "
            "FMU carries; what it lacks comes from the FMU)"), ""


def record_digest(dist) -> str:
    """A digest of a distribution's RECORD (its files and their hashes): equal for one build."""
    return hashlib.sha256((dist.read_text("RECORD") or dist.version).encode()).hexdigest()[:16]


def _host_distributions_differ(distributions: dict) -> list[str]:
    """The carried ``distributions`` this Python would import in another build (RECORD
    digest differs), as text; one the Python lacks is no difference."""
    import importlib.metadata
    import importlib.util

    differ = []
    for name, info in sorted(distributions.items()):
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            if any(t in sys.modules or importlib.util.find_spec(t) is not None for t in info.get("top", [])):
                differ.append(f"{name} (a package of that name without its metadata)")
            continue
        if record_digest(dist) != info["record"]:
            differ.append(f"{name} {dist.version} (the FMU carries {info['version']} of another build)"
                          if dist.version == info["version"] else f"{name} {dist.version} (the FMU carries "
                          f"{info['version']})")
    return differ


def _repoint(bundle: str, root: Path) -> None:
    """A bundle imported before from an FMU directory since removed (hosts unpack to
    temporary directories) is the same code — its name carries its hash — but what it has
    not imported yet must be looked up in this FMU's copy."""
    for name, module in list(sys.modules.items()):
        if name != bundle and not name.startswith(bundle + "."):
            continue
        paths = getattr(module, "__path__", None)
        if paths is not None and not all(Path(p).is_dir() for p in paths):
            paths[:] = [str(root.joinpath(*name.split(".")))]


def instantiate(bundle: str, name: str, token: str, resources: str, fmi_version: int, logging_on: int,
                own_python: int) -> Instance:
    """The instance of the FMU at ``resources`` (its bundle package ``bundle``); on failure
    an Instance whose ``failure`` says why, the message queued."""
    instance = Instance(name, int(fmi_version), bool(logging_on))
    root = Path(resources)
    try:
        _repoint(bundle, root)
        spec = json.loads((root / bundle / "fmu.json").read_text())
        loaded = json.loads((Path(sys.modules[bundle].__path__[0]) / "fmu.json").read_text())
        if loaded.get("digest") != spec.get("digest"):
            raise RuntimeError(f"the package {bundle} imported in this process is not this FMU's "
                               f"(digest {loaded.get('digest')!r}, expected {spec.get('digest')!r})")
        if token and token != spec["token"]:
            raise RuntimeError(f"instantiation token: expected {spec['token']!r} (this FMU's model description), "
                               f"got {token!r}")
        if spec.get("runtime") == "self-contained":
            said, elsewhere = _use_runtime(root, spec, bool(own_python))
            if elsewhere:
                instance.out_of_process = elsewhere
                return instance
            instance.message(OK, said)
        else:
            _use_site(spec["site"], bool(own_python))
            instance.message(OK, f"runs in process, in {'the Python it started' if own_python else 'the host Python'} "
                                 f"{sys.version.split()[0]} with the build's site-packages (a linked FMU)")
        try:
            module = importlib.import_module(f"{bundle}.slaves.{spec['kind']}")
        except ImportError as error:
            missing = getattr(error, "name", None) or str(error)
            raise RuntimeError(f"a package this FMU needs cannot be imported ({type(error).__name__}: {error}); "
                               f"the FMU looks in {', '.join(spec['site']) or 'no site-packages'} (recorded at build) "
                               f"after {sys.executable or 'the host'}'s own paths: install {missing!r} there, "
                               "or rebuild the FMU with `mgrs fmu build` in a Python that has it") from None
        instance.kind, instance.digest, instance.bundle = spec["model"], spec["digest"], bundle
        instance.open(getattr(module, spec["class"])(spec["config"], root))  # parsed afresh: its own
    except Exception as error:  # noqa: BLE001 - reported through the host's logger
        instance.failure = f"{_text(error)}"
        instance.message(ERROR, f"instantiation failed: {instance.failure}")
    return instance
