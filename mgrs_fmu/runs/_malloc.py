"""glibc's heap for a sweep point's large, short-lived arrays, whatever the worker was started with.

Dask's nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``
(``distributed.nanny.pre-spawn-environ``), so that memory freed by a task goes back to the
system. Setting any of glibc's malloc thresholds also turns off its dynamic mmap threshold:
every array above 128 KiB is then mapped afresh and its pages faulted in anew each time it
is made. A sweep point makes many such arrays (the plant's chunks, the estimators' blocks),
so a point on a Dask worker runs markedly slower than in the local pool (the figures are in
the documentation's notes on the harness).

:func:`point_heap` gives a point the thresholds that glibc's dynamic rule grows to on a
64-bit machine (mmap 32 MiB, trim twice that), so its arrays are reused from the heap,
and afterwards sets back the thresholds the environment asked for and trims the heap
(``malloc_trim(0)``): what the point freed goes back to the system, as the worker's
settings meant. Where no threshold was set (glibc dynamic, the local pool's workers) or
the C library is not glibc, it does nothing. The price is a higher peak memory of the
worker: freed arrays are kept for reuse.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import platform
from collections.abc import Iterator

__all__ = ["point_heap"]

M_TRIM_THRESHOLD = -1  # mallopt parameters, <malloc.h>
M_MMAP_THRESHOLD = -3
POINT_MMAP_THRESHOLD = 32 * 2**20  # glibc's DEFAULT_MMAP_THRESHOLD_MAX on 64-bit machines
POINT_TRIM_THRESHOLD = 2 * POINT_MMAP_THRESHOLD  # the dynamic rule: trim = 2 x mmap
GLIBC_MMAP_THRESHOLD = 128 * 2**10  # glibc's default mmap threshold
GLIBC_TRIM_THRESHOLD = 128 * 2**10  # and trim threshold
_VARIABLES = {"MALLOC_TRIM_THRESHOLD_": "glibc.malloc.trim_threshold",
              "MALLOC_MMAP_THRESHOLD_": "glibc.malloc.mmap_threshold"}


def _libc() -> ctypes.CDLL | None:
    """glibc, when this process runs on it, else None."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None


def _tunables() -> dict[str, str]:
    """``GLIBC_TUNABLES`` as a dict (``name=value`` entries separated by colons)."""
    pairs = (item.split("=", 1) for item in os.environ.get("GLIBC_TUNABLES", "").split(":") if "=" in item)
    return {name: value for name, value in pairs}


def _set_thresholds() -> dict[str, int]:
    """The thresholds the environment sets, by variable name [bytes] (its variable first, then
    ``GLIBC_TUNABLES``); an unreadable value counts as set, to glibc's default."""
    tunables, found = _tunables(), {}
    for variable, tunable in _VARIABLES.items():
        text = os.environ.get(variable, tunables.get(tunable))
        if text is not None:
            try:
                found[variable] = int(text, 0)
            except ValueError:
                found[variable] = GLIBC_MMAP_THRESHOLD
    return found


@contextlib.contextmanager
def point_heap() -> Iterator[None]:
    """Inside: mmap and trim thresholds of 32 and 64 MiB when the environment fixed glibc's
    (see the module notes); after: the environment's thresholds again and the heap trimmed."""
    fixed = _set_thresholds()
    libc = _libc() if fixed else None
    if libc is not None:
        libc.mallopt(M_MMAP_THRESHOLD, POINT_MMAP_THRESHOLD)
        libc.mallopt(M_TRIM_THRESHOLD, POINT_TRIM_THRESHOLD)
    try:
        yield
    finally:
        if libc is not None:
            libc.mallopt(M_MMAP_THRESHOLD, fixed.get("MALLOC_MMAP_THRESHOLD_", GLIBC_MMAP_THRESHOLD))
            libc.mallopt(M_TRIM_THRESHOLD, fixed.get("MALLOC_TRIM_THRESHOLD_", GLIBC_TRIM_THRESHOLD))
            libc.malloc_trim(0)
