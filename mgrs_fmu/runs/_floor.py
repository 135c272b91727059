"""What a benchmark's figure is measured against: the machine's rate for the work that cannot
be avoided, timed in the same process, on the same core, just before the figure.

A real-time factor moves with the machine (its CPU, its BLAS kernel, what else runs on it);
its ratio to a floor measured in the same minute does not, or much less: ``floor_ratio`` =
wall time / floor time, 1 when the code does nothing beyond the floor's work.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

__all__ = ["cpu_model", "gaussian_seconds", "matmul_seconds", "one_core", "shortest"]


def cpu_model() -> str:
    """The CPU's model name, as the machine of an absolute figure."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@contextmanager
def one_core() -> Iterator[int | None]:
    """Pin this process to one core of those it may use (the lowest) while the block runs,
    so that a figure and its floor are timed on the same core; yields the core, or None
    where affinity cannot be set."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    before = os.sched_getaffinity(0)
    core = min(before)
    os.sched_setaffinity(0, {core})
    try:
        yield core
    finally:
        os.sched_setaffinity(0, before)


def shortest(fn: Callable[[], object], repeats: int = 5) -> float:
    """The shortest of ``repeats`` wall times of ``fn()`` [s] (the least disturbed run)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def gaussian_seconds(count: int, *, per_call: int = 1_000_000, repeats: int = 5) -> float:
    """Time [s] for NumPy's generator (SFC64, the plant's bit generator) to draw ``count``
    standard normals, into a preallocated array of ``per_call`` at a time."""
    rng = np.random.Generator(np.random.SFC64(0))
    buf = np.empty(max(1, min(int(count), per_call)))
    calls, rest = divmod(int(count), buf.size)
    tail = buf[:rest]

    def draw() -> None:
        for _ in range(calls):
            rng.standard_normal(out=buf)
        if rest:
            rng.standard_normal(out=tail)

    return shortest(draw, repeats)


def matmul_seconds(rows: int, inner: int, cols: int, times: int, *, repeats: int = 5) -> float:
    """Time [s] of ``times`` real matrix products (rows × inner) @ (inner × cols) into a
    preallocated result, at the BLAS rate of this thread."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((max(1, rows), max(1, inner)))
    b = rng.standard_normal((max(1, inner), max(1, cols)))
    out = np.empty((a.shape[0], b.shape[1]))
    one = shortest(lambda: np.matmul(a, b, out=out), repeats)
    return one * times
