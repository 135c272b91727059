"""SIGINT and SIGTERM during an ``mgrs`` command: a KeyboardInterrupt, so that a terminated run
cleans up as a Ctrl-C does (the atomic writers of :mod:`mgrs_fmu.io` remove their temporary
file on any exception and leave an earlier output untouched).

The handlers are the command's, installed by :func:`signals_interrupt` around its run and put
back afterwards; the library installs none. A signal is also recorded: Python drops an
exception raised inside a callback whose exceptions it ignores (an h5py weakref clean-up,
say) and prints it as "Exception ignored in …"; while the command runs such a dropped
KeyboardInterrupt is not printed (``sys.unraisablehook``), the command's progress callbacks
raise it again (:func:`checked`), and a run that ends with a signal recorded still exits as
interrupted.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

__all__ = ["checked", "raise_if_signalled", "signalled", "signals_interrupt"]

_received: list[int] = []
"""Signals received while :func:`signals_interrupt` is active: once interrupted, a command
stays interrupted until it ends."""


def _interrupt(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    raise_if_signalled()


def raise_if_signalled() -> None:
    """Raise KeyboardInterrupt naming the first signal received, if any (again at every
    call: an exception dropped on the way does not end the interruption)."""
    if _received:
        raise KeyboardInterrupt(f"signal {signal.Signals(_received[0]).name}")


def signalled() -> bool:
    """Whether a signal was received while the command runs."""
    return bool(_received)


def checked(update: Callable[[int], Any]) -> Callable[[int], None]:
    """``update`` as a progress callback that first raises a signal not yet raised."""
    def call(n: int) -> None:
        raise_if_signalled()
        update(n)

    return call


def _quiet_dropped_interrupt(previous: Callable[[Any], Any]) -> Callable[[Any], None]:
    def hook(unraisable: Any) -> None:
        if not (_received and isinstance(unraisable.exc_value, KeyboardInterrupt)):
            previous(unraisable)

    return hook


@contextlib.contextmanager
def signals_interrupt() -> Iterator[None]:
    """While the block runs, SIGTERM and SIGINT raise KeyboardInterrupt; afterwards the
    handlers are those of before. SIGINT ignored when the process started (a background
    job) stays ignored; off the main thread nothing is installed (Python allows handlers
    on the main thread only)."""
    _received.clear()
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}
    hook = sys.unraisablehook
    sys.unraisablehook = _quiet_dropped_interrupt(hook)
    try:
        for signum in (signal.SIGTERM, signal.SIGINT):
            if signal.getsignal(signum) is signal.SIG_IGN and signum == signal.SIGINT:
                continue
            previous[signum] = signal.signal(signum, _interrupt)
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        sys.unraisablehook = hook
        _received.clear()
