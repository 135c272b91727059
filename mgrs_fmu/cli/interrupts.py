"""SIGINT and SIGTERM during an ``mgrs`` command: a KeyboardInterrupt, so that a terminated run
cleans up as a Ctrl-C does (the atomic writers of :mod:`mgrs_fmu.io` remove their temporary
file on any exception and leave an earlier output untouched).

The handlers are the command's, installed by :func:`signals_interrupt` around its run and put
back afterwards; the library installs none. A signal is also recorded: Python drops an
exception raised inside a callback whose exceptions it ignores (an h5py clean-up, say), so
the command's progress callbacks call :func:`raise_if_signalled`, and a run that ends with a
signal recorded but never raised still exits as interrupted.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

__all__ = ["checked", "raise_if_signalled", "signalled", "signals_interrupt"]

_received: list[int] = []
"""Signals received while :func:`signals_interrupt` is active, not yet raised."""


def _interrupt(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    raise_if_signalled()


def raise_if_signalled() -> None:
    """Raise KeyboardInterrupt naming the signal if one was received and not yet raised."""
    if _received:
        signum = _received[0]
        _received.clear()
        raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def signalled() -> bool:
    """Whether a signal was received and its KeyboardInterrupt lost on the way."""
    return bool(_received)


def checked(update: Callable[[int], Any]) -> Callable[[int], None]:
    """``update`` as a progress callback that first raises a signal not yet raised."""
    def call(n: int) -> None:
        raise_if_signalled()
        update(n)

    return call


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
    try:
        for signum in (signal.SIGTERM, signal.SIGINT):
            if signal.getsignal(signum) is signal.SIG_IGN and signum == signal.SIGINT:
                continue
            previous[signum] = signal.signal(signum, _interrupt)
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
