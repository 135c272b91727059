"""What the scripts in ``scenarios/`` share."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

__all__ = ["reporting"]


def reporting(report: Callable[[Any], None]):
    """Give a scenario's ``run`` a keyword ``show=False``: with ``show=True`` it also calls
    ``report`` on the result (printing the figures), as the script's ``main`` does."""
    def wrap(run: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(run)
        def run_and_report(*args: Any, show: bool = False, **kwargs: Any) -> Any:
            result = run(*args, **kwargs)
            if show:
                report(result)
            return result
        return run_and_report
    return wrap
