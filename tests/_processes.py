"""Waiting on a child process by its output, not by the clock.

A test that signals a child must know the child reached the point the signal is meant for.
The child says so with a line on its stdout; :func:`wait_for_line` reads up to that line.
Its timeout only guards against a child that never gets there (the test then fails saying
so, with what the child printed); the test's outcome never depends on how fast either
process runs.
"""

from __future__ import annotations

import subprocess
import threading

import pytest

__all__ = ["wait_for_line"]

GUARD = 120.0
"""Seconds a child may take to reach its readiness line before the test fails [s]: far
beyond any real run, so a loaded machine only makes the test slower."""


def wait_for_line(child: subprocess.Popen, line: str, *, timeout: float = GUARD) -> list[str]:
    """Read ``child.stdout`` (text mode) up to and including the line ``line``.

    Returns the lines read before it. Fails the test (and kills the child) when the child
    ends or closes its stdout without printing ``line``, or has not printed it after
    ``timeout`` seconds; the message gives the lines read and the child's stderr.
    """
    before: list[str] = []
    found = threading.Event()

    def read() -> None:
        for text in iter(child.stdout.readline, ""):
            if text.rstrip("\n") == line:
                found.set()
                return
            before.append(text)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout)
    if found.is_set():
        return before
    timed_out = reader.is_alive()
    child.kill()
    reader.join()
    stderr = child.stderr.read() if child.stderr is not None else ""
    child.wait()
    why = (f"not printed after {timeout:g} s" if timed_out
           else f"the child's stdout ended first (status {child.returncode})")
    pytest.fail(f"readiness line {line!r}: {why}; stdout before it: {''.join(before)!r}; stderr:\n{stderr}")
