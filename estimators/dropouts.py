"""Estimator dropouts: the intervals in which an estimator's rows are lost.

A schedule is a list of intervals [start, start + length) in seconds. In the drag-free
loop (``mgrs_fmu.runs.loop.run_dragfree``) the rows of a control period that ends inside
one are lost and the controller holds its command; the estimator FMU (``MgrsEstimator``)
does not publish the estimates of a communication point inside one. Both ask
:meth:`DropoutSchedule.covers` of the same schedule.

The text form, a parameter of the estimator FMU and what ``str()`` gives back, is
``"start:length,start:length"`` with each number in Python's ``repr`` (the shortest text
that reads back as the same float), so ``DropoutSchedule.parse(str(s)) == s``; the empty
text is the empty schedule.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from models.validation import InputTypeError, fail

__all__ = ["DropoutSchedule"]

_TEXT_FORM = "'start:length,...' in seconds"


def _interval(item: Any) -> tuple[float, float] | None:
    """``item`` as (start, length) [s] when it is a pair of finite real numbers with
    length > 0, else None."""
    if isinstance(item, (str, bytes)):
        return None
    try:
        start, length = item
    except (TypeError, ValueError):
        return None
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) for v in (start, length)):
        return None
    if not length > 0:
        return None
    return float(start), float(length)


@dataclass(frozen=True)
class DropoutSchedule:
    """Intervals [start, start + length) [s] in which estimates are lost.

    Parameters
    ----------
    intervals : iterable of (float, float)
        ``(start, length)`` pairs [s]: start finite, length finite and > 0. Any iterable of
        pairs is taken (a list of lists read from TOML, another schedule); it is stored as a
        tuple of float pairs in the given order. Overlapping intervals are allowed.

    Raises
    ------
    ValueError
        ``dropouts: expected a list of (start, length > 0) pairs in seconds, got ... in
        item i`` for an item that is not a pair of finite numbers with length > 0, or when
        ``intervals`` is not a list of pairs (a string: use :meth:`parse`).

    Examples
    --------
    >>> s = DropoutSchedule.parse("3000:60, 4000.5:1e-3")
    >>> s.covers(3059.9), s.covers(3060.0), s.total
    (True, False, 60.001)
    >>> str(s)
    '3000.0:60.0,4000.5:0.001'
    """

    intervals: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        expected = "a list of (start, length > 0) pairs in seconds"
        if isinstance(self.intervals, (str, bytes)):
            fail("dropouts", f"{expected} (DropoutSchedule.parse reads the text form {_TEXT_FORM})", self.intervals,
                 InputTypeError)
        try:
            items = list(self.intervals)
        except TypeError:
            fail("dropouts", expected, self.intervals, InputTypeError)
        cleaned = []
        for i, item in enumerate(items):
            pair = _interval(item)
            if pair is None:
                fail("dropouts", expected, f"{item!r} in item {i}", shown=True)
            cleaned.append(pair)
        object.__setattr__(self, "intervals", tuple(cleaned))

    @classmethod
    def parse(cls, text: str) -> DropoutSchedule:
        """The schedule written as ``"start:length,start:length"`` [s].

        Blanks around items and empty items are ignored; ``""`` is the empty schedule.

        Raises
        ------
        ValueError
            ``dropouts: expected 'start:length,...' in seconds, got '...'`` (the whole text)
            when an item is not two numbers separated by ``:``, or a number is not finite,
            or a length is not > 0.
        """
        if not isinstance(text, str):
            fail("dropouts", f"a text {_TEXT_FORM}", text, InputTypeError)
        pairs = []
        for item in filter(None, (part.strip() for part in text.split(","))):
            try:
                start, length = (float(v) for v in item.split(":"))
            except ValueError:
                fail("dropouts", _TEXT_FORM, text)
            if _interval((start, length)) is None:
                fail("dropouts", f"{_TEXT_FORM} with finite start and length > 0", text)
            pairs.append((start, length))
        return cls(tuple(pairs))

    def format(self) -> str:
        """The text form ``"start:length,..."``, numbers in ``repr`` (read back by :meth:`parse`)."""
        return ",".join(f"{start!r}:{length!r}" for start, length in self.intervals)

    __str__ = format

    def covers(self, t: float) -> bool:
        """Whether time ``t`` [s] lies in a dropout: ``any(start <= t < start + length)``."""
        return any(start <= t < start + length for start, length in self.intervals)

    @property
    def total(self) -> float:
        """Sum of the lengths [s] (overlaps counted once per interval)."""
        return float(sum(length for _, length in self.intervals))

    def __iter__(self) -> Iterator[tuple[float, float]]:
        return iter(self.intervals)

    def __len__(self) -> int:
        return len(self.intervals)

    def __bool__(self) -> bool:
        return bool(self.intervals)

