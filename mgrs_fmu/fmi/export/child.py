"""An FMU instance served out of process (the bundle's ``child`` module).

Where the host's process runs a Python that cannot serve the FMU (another version, or
other builds of the packages it carries), the native library (``native/mgrs_fmi.c``) starts
the FMU's own interpreter in a child process and calls :func:`serve` there. Each FMI call
is then one request and one reply over the socket the child holds as file descriptor 3;
the frames are those the native library's notes describe (tagged items: ``i`` int64, ``d``
double, ``s`` text, ``y`` bytes, ``U``/``D``/``I``/``S`` arrays). Every call goes to the
same :class:`.runtime.Instance` methods as in process, so the numbers are the same. The
child ends when the socket closes (the instance freed, or the host gone).

Only the standard library is imported here (see :mod:`.slave`).
"""

from __future__ import annotations

import os
import socket
import struct
import sys

from . import runtime

__all__ = ["serve"]

_I, _D, _U32 = struct.Struct("<q"), struct.Struct("<d"), struct.Struct("<I")


def _decode(frame: bytes) -> list:
    items, at = [], 0
    while at < len(frame):
        tag = frame[at:at + 1]
        at += 1
        if tag == b"i":
            items.append(_I.unpack_from(frame, at)[0])
            at += 8
        elif tag == b"d":
            items.append(_D.unpack_from(frame, at)[0])
            at += 8
        elif tag in (b"s", b"y"):
            n = _U32.unpack_from(frame, at)[0]
            data = frame[at + 4:at + 4 + n]
            items.append(data.decode() if tag == b"s" else data)
            at += 4 + n
        elif tag in (b"U", b"D", b"I"):
            n = _U32.unpack_from(frame, at)[0]
            code, width = {b"U": ("I", 4), b"D": ("d", 8), b"I": ("q", 8)}[tag]
            items.append(struct.unpack_from(f"<{n}{code}", frame, at + 4))
            at += 4 + width * n
        elif tag == b"S":
            n = _U32.unpack_from(frame, at)[0]
            at += 4
            texts = []
            for _ in range(n):
                m = _U32.unpack_from(frame, at)[0]
                texts.append(frame[at + 4:at + 4 + m].decode())
                at += 4 + m
            items.append(tuple(texts))
        else:
            raise ValueError(f"unknown item tag {tag!r} at byte {at - 1}")
    return items


def _text(value: str) -> bytes:
    data = value.encode()
    return _U32.pack(len(data)) + data + b"\0"


def _encode(status: int, log: list, values: list) -> bytes:
    out = [b"i", _I.pack(status), b"i", _I.pack(len(log))]
    for level, category, text in log:
        out += [b"i", _I.pack(level), b"s", _text(category), b"s", _text(text)]
    for kind, value in values:
        if kind == "i":
            out += [b"i", _I.pack(value)]
        elif kind == "y":
            out += [b"y", _U32.pack(len(value)), bytes(value)]
        elif kind == "D":
            out += [b"D", _U32.pack(len(value)), struct.pack(f"<{len(value)}d", *value)]
        elif kind == "I":
            out += [b"I", _U32.pack(len(value)), struct.pack(f"<{len(value)}q", *(int(v) for v in value))]
        else:  # "S"
            out += [b"S", _U32.pack(len(value))] + [_text(str(v)) for v in value]
    return b"".join(out)


_GETS = {"get_real": "D", "get_integer": "I", "get_boolean": "I", "get_string": "S"}
_SETS = ("set_real", "set_integer", "set_boolean", "set_string")


class _Server:
    def __init__(self, bundle: str, resources: str) -> None:
        self.bundle, self.resources = bundle, resources
        self.instance: runtime.Instance | None = None
        self.states: dict[int, object] = {}
        self.next_state = 1

    def handle(self, op: str, args: list) -> tuple[int, list]:
        """The status and the values of one call."""
        inst = self.instance
        if op == "instantiate":
            name, token, fmi_version, logging_on, reason = args
            built_for = self._built_for()
            if built_for != f"{sys.version_info.major}.{sys.version_info.minor}":
                inst = self.instance = runtime.Instance(name, fmi_version, logging_on)
                inst.failure = (f"the FMU's own interpreter ({sys.executable}) runs Python "
                                f"{sys.version.split()[0]}, this FMU was built for Python {built_for}: rebuild it "
                                "with mgrs fmu build")
                inst.message(runtime.ERROR, f"instantiation failed: {inst.failure}")
                return runtime.ERROR, []
            inst = self.instance = runtime.instantiate(self.bundle, name, token, self.resources, fmi_version,
                                                       logging_on, 1)
            if inst.failure:
                return runtime.ERROR, []
            inst._log = [m for m in inst.take_log() if m[0] > runtime.OK]  # not "runs in process"
            inst.message(runtime.OK, f"runs out of process, in the FMU's own Python {sys.version.split()[0]} "
                                     f"(child process {os.getpid()}): {reason}")
            return runtime.OK, []
        if op == "call":
            method, *rest = args
            return getattr(inst, method)(*rest), []
        if op in _GETS:
            values = getattr(inst, op)(tuple(args[0]))
            return (values, []) if isinstance(values, int) else (runtime.OK, [(_GETS[op], values)])
        if op in _SETS:
            values = args[1]
            if op == "set_boolean":
                values = [bool(v) for v in values]
            return getattr(inst, op)(tuple(args[0]), values), []
        if op == "get_state":
            state = inst.get_state()
            if isinstance(state, int):
                return state, []
            return runtime.OK, [("i", self._keep(state))]
        if op == "set_state":
            return inst.set_state(self.states[args[0]]), []
        if op == "free_state":
            self.states.pop(args[0], None)
            return runtime.OK, []
        if op == "serialize_state":
            data = inst.serialize_state(self.states[args[0]])
            return (data, []) if isinstance(data, int) else (runtime.OK, [("y", data)])
        if op == "deserialize_state":
            state = inst.deserialize_state(args[0])
            return (state, []) if isinstance(state, int) else (runtime.OK, [("i", self._keep(state))])
        if op == "free":
            if inst is not None:
                inst.free()
            return runtime.OK, []
        return runtime.ERROR, []

    def _built_for(self) -> str:
        """The Python version (major.minor) the FMU's record names."""
        text = open(os.path.join(self.resources, "mgrs_python.txt"), encoding="utf-8").read()
        record = dict(line.split("=", 1) for line in text.splitlines() if "=" in line)
        return ".".join(record.get("version", "").split(".")[:2])

    def _keep(self, state) -> int:
        number, self.next_state = self.next_state, self.next_state + 1
        self.states[number] = state
        return number


def _read(sock: socket.socket, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        chunk = sock.recv(min(left, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def serve(fd: int, resources: str) -> None:
    """Answer the native library's requests on the socket ``fd`` until it closes."""
    sock = socket.socket(fileno=fd)
    server = _Server(__name__.rsplit(".", 1)[0], resources)
    while True:
        head = _read(sock, 4)
        if head is None:
            return
        frame = _read(sock, _U32.unpack(head)[0])
        if frame is None:
            return
        items = _decode(frame)
        op, args = items[0], items[1:]
        try:
            status, values = server.handle(op, args)
        except Exception as error:  # noqa: BLE001 - a failure is a message and an Error, as in process
            status, values = runtime.ERROR, []
            if server.instance is not None:
                server.instance.message(runtime.ERROR, f"{op} failed: {type(error).__name__}: {error}")
        log = server.instance.take_log() if server.instance is not None else []
        reply = _encode(int(status) & 0xFF, log, values)
        sock.sendall(_U32.pack(len(reply)) + reply)
        if op == "free":
            return
