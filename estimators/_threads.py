"""One BLAS thread for the estimators' work.

Their matrices are small (blocks of 100–1000 samples by K sensors or 2N harmonics), and
BLAS threads only contend for them, the more so when the other cores are busy.
:func:`one_blas_thread` wraps a method so that it runs with one BLAS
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
    """Run ``method`` with BLAS limited to one thread."""
    @functools.wraps(method)
    def limited(*args: Any, **kwargs: Any) -> Any:
        global _controller
        if _controller is None:
            _controller = ThreadpoolController()
        with _controller.limit(limits=1, user_api="blas"):
            return method(*args, **kwargs)
    return limited  # type: ignore[return-value]
