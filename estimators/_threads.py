"""One BLAS thread for the estimators' work.

Their matrices are small (blocks of 100–1000 samples by K sensors or 2N harmonics), and
BLAS threads only contend for them: with OpenBLAS's default of one thread per core,
``mgrs estimate`` ran 1.3× slower on an idle 2-core machine and 20–100× slower with the
other core busy. :func:`one_blas_thread` wraps a method so that it runs with one BLAS
thread and gives the caller's setting back after.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]

_F = TypeVar("_F", bound=Callable[..., Any])
_controller: ThreadpoolController | None = None  # made at the first call: the BLAS libraries are loaded by then


def one_blas_thread(method: _F) -> _F:
    """Run ``method`` with BLAS limited to one thread (about 13 µs a call)."""
    @functools.wraps(method)
    def limited(*args: Any, **kwargs: Any) -> Any:
        global _controller
        if _controller is None:
            _controller = ThreadpoolController()
        with _controller.limit(limits=1, user_api="blas"):
            return method(*args, **kwargs)
    return limited  # type: ignore[return-value]
