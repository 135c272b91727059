"""Progress bars for long runs: on a terminal only, never in CI logs, pipes or files."""

from __future__ import annotations

import os
import sys
from typing import TextIO

from tqdm import tqdm

__all__ = ["progress_bar", "progress_enabled"]


def progress_enabled(stream: TextIO | None = None) -> bool:
    """Whether a progress bar belongs on ``stream`` (default ``sys.stderr``).

    True only when the stream is a terminal and the environment variable ``CI`` is unset
    or empty: CI systems set ``CI``, and a redirected bar is just carriage-return noise.
    """
    stream = sys.stderr if stream is None else stream
    if os.environ.get("CI"):
        return False
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


def progress_bar(
    total: int, *, desc: str, unit: str = "it", enabled: bool | None = None
) -> tqdm:
    """A tqdm bar on ``sys.stderr``; a no-op bar when not enabled.

    Parameters
    ----------
    total : int
        Number of units the run will take.
    desc : str
        Label shown before the bar.
    unit : str
        Name of one unit, e.g. ``"sample"``.
    enabled : bool, optional
        Force the bar on or off; default :func:`progress_enabled`.

    Returns
    -------
    tqdm.tqdm
        Use as a context manager and ``update(n)`` it; it vanishes when closed.
    """
    if enabled is None:
        enabled = progress_enabled(sys.stderr)
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        unit_scale=True,
        file=sys.stderr,
        disable=not enabled,
        leave=False,
        dynamic_ncols=True,
    )
