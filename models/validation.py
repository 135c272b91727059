"""The one family of input checks, used by models, estimators, the data files and the scenarios.

Every check raises a subclass of :class:`InputError`, whose message has one grammar::

    name: expected <what was expected>, got <what came>

One error type per kind of mistake:

- :class:`InputTypeError` (also a :class:`TypeError`): a value of the wrong kind, such as a
  string, ``None`` or a bool where a number belongs, a complex array where real samples do;
- :class:`InputValueError`: a value of the right kind outside its domain (not finite, out of
  range, not one of the choices, not unit vectors);
- :class:`InputShapeError` (an :class:`InputValueError`): an array of the wrong shape.

Callers that check a whole document raise their own subclass with the same grammar:
``ScenarioError`` (a scenario's TOML) and ``DataFileError`` (a sensor-data or estimate file)
catch an :class:`InputError` and name the key or the file item.

Each check returns the value converted (``float``, ``int``, a float64 array), so a caller writes
``rate = positive("sample_rate", rate, "Hz")`` and goes on with a clean value.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence
from typing import Any, NoReturn

import numpy as np

__all__ = [
    "InputError",
    "InputTypeError",
    "InputValueError",
    "InputShapeError",
    "show",
    "fail",
    "real",
    "positive",
    "non_negative",
    "in_range",
    "integer",
    "choice",
    "real_array",
    "per_channel",
    "vector_rows",
    "unit_vectors",
    "generator",
]


class InputError(ValueError):
    """A bad input: ``name: expected …, got …``.

    Attributes
    ----------
    name : str
        The parameter, key or item that is wrong (``"sample_rate"``, ``"sensors.count"``).
    expected : str
        What was expected, with its unit.
    got : str
        What came, as shown by :func:`show`.
    """

    def __init__(self, name: str, expected: str, got: str) -> None:
        super().__init__(f"{name}: expected {expected}, got {got}")
        self.name, self.expected, self.got = name, expected, got


class InputTypeError(InputError, TypeError):
    """A value of the wrong kind (a string, None or a bool where a number belongs)."""


class InputValueError(InputError):
    """A value of the right kind outside its domain (not finite, out of range, not a choice)."""


class InputShapeError(InputValueError):
    """An array of the wrong shape."""


def show(value: object) -> str:
    """The received value as error messages show it: numpy scalars unwrapped, large arrays cut."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        return np.array2string(value, threshold=12)
    return repr(value)


def fail(name: str, expected: str, got: object, kind: type[InputError] = InputValueError, *,
         shown: bool = False) -> NoReturn:
    """Raise ``kind(name, expected, got)``; ``got`` is passed through :func:`show` unless ``shown``."""
    raise kind(name, expected, got if shown else show(got))


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def real(name: str, value: Any, unit: str = "", *, finite: bool = True) -> float:
    """``value`` as a float: a real number (not a bool), finite unless ``finite=False``."""
    if not _is_real(value):
        fail(name, f"a real number{_unit(unit)}", value, InputTypeError)
    out = float(value)
    if finite and not math.isfinite(out):
        fail(name, f"a finite number{_unit(unit)}", value)
    return out


def positive(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float: a finite real number > 0."""
    out = real(name, value, unit)
    if not out > 0.0:
        fail(name, f"a number > 0{_unit(unit)}", value)
    return out


def non_negative(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float: a finite real number >= 0."""
    out = real(name, value, unit)
    if not out >= 0.0:
        fail(name, f"a number >= 0{_unit(unit)}", value)
    return out


def in_range(name: str, value: Any, low: float, high: float, unit: str = "", *,
             low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float in the interval from ``low`` to ``high`` (closed unless ``*_open``)."""
    out = real(name, value, unit)
    above = out > low if low_open else out >= low
    below = out < high if high_open else out <= high
    if not (above and below):
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        fail(name, f"a number in {interval}{_unit(unit)}", value)
    return out


def integer(name: str, value: Any, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int: an integer (Python or numpy, not a bool) in [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        fail(name, "an integer", value, InputTypeError)
    out = int(value)
    if (minimum is not None and out < minimum) or (maximum is not None and out > maximum):
        if maximum is None:
            bound = f"an integer >= {minimum}"
        elif minimum is None:
            bound = f"an integer <= {maximum}"
        else:
            bound = f"an integer in [{minimum}, {maximum}]"
        fail(name, bound, value)
    return out


def choice(name: str, value: Any, options: Iterable[Any]) -> Any:
    """``value`` itself if it is one of ``options``."""
    options = tuple(options)
    if not any(value == option and type(value) is type(option) for option in options):
        listed = ", ".join(repr(o) for o in options[:-1])
        listed = f"{listed} or {options[-1]!r}" if listed else repr(options[0])
        fail(name, listed, value)
    return value


def real_array(name: str, value: Any, shape: Sequence[int | None] | None = None, unit: str = "", *,
               allow_nan: bool = False, finite: bool = True) -> np.ndarray:
    """``value`` as a float64 array of real numbers.

    Parameters
    ----------
    shape : sequence of int or None, optional
        The shape wanted; None in a place accepts any length there.
    allow_nan : bool
        NaN allowed (a missing sample); ±inf still refused when ``finite``.
    finite : bool
        Refuse non-finite entries (NaN too unless ``allow_nan``).
    """
    try:
        array = np.asarray(value)
    except ValueError:  # a ragged nested sequence
        fail(name, f"an array of real numbers{_unit(unit)}", "a ragged sequence", InputTypeError, shown=True)
    if array.dtype.kind not in "iuf":
        fail(name, f"an array of real numbers{_unit(unit)}", f"dtype {array.dtype}", InputTypeError, shown=True)
    array = array.astype(float, copy=False)
    if shape is not None:
        ok = array.ndim == len(shape) and all(w is None or w == n for w, n in zip(shape, array.shape))
        if not ok:
            wanted = "(" + ", ".join("n" if w is None else str(w) for w in shape) + ("," if len(shape) == 1 else "") + ")"
            fail(name, f"shape {wanted}", f"shape {array.shape}", InputShapeError, shown=True)
    if finite:
        bad = np.isinf(array) if allow_nan else ~np.isfinite(array)
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            index = f"[{', '.join(map(str, where))}]" if where else ""
            what = "finite or NaN values" if allow_nan else "finite values"
            fail(name, f"{what}{_unit(unit)}", f"{name}{index} = {float(array[where])!r}", shown=True)
    return array


def per_channel(name: str, value: Any, channels: int, unit: str = "") -> np.ndarray:
    """``value`` as a read-only ``(channels,)`` float64 array of finite values >= 0: a scalar for
    every channel, or one value per channel (an ASD per sensor or per axis, say)."""
    array = real_array(name, value, unit=unit)
    if array.ndim > 1 or (array.ndim == 1 and array.shape[0] != channels):
        fail(name, f"a scalar or shape ({channels},)", f"shape {array.shape}", InputShapeError, shown=True)
    if np.any(array < 0.0):
        fail(name, f"values >= 0{_unit(unit)}", value)
    out = np.array(np.broadcast_to(array, (channels,)))
    out.flags.writeable = False
    return out


def vector_rows(name: str, value: Any, *, minimum_rows: int = 1) -> np.ndarray:
    """``value`` as a ``(K, 3)`` float64 array of finite values, K >= ``minimum_rows``: one
    3-vector per row (sensor directions, a geometry matrix)."""
    vectors = real_array(name, value)
    if vectors.ndim != 2 or vectors.shape[1] != 3 or vectors.shape[0] < minimum_rows:
        fail(name, f"shape (K, 3) with K >= {minimum_rows}", f"shape {vectors.shape}", InputShapeError, shown=True)
    return vectors


def unit_vectors(name: str, value: Any, tolerance: float, *, minimum_rows: int = 1,
                 span_3d: bool = False) -> np.ndarray:
    """``value`` as ``(K, 3)`` float64 unit vectors: |norm − 1| <= ``tolerance`` in each row."""
    vectors = vector_rows(name, value, minimum_rows=minimum_rows)
    norm = np.linalg.norm(vectors, axis=1)
    off = np.abs(norm - 1.0) > tolerance
    if off.any():
        row = int(np.argmax(off))
        fail(name, f"unit vectors (|norm - 1| <= {tolerance:g})", f"norm {norm[row]:.12g} in row {row}", shown=True)
    if span_3d:
        rank = int(np.linalg.matrix_rank(vectors))
        if rank < 3:
            fail(name, "directions spanning 3-D (rank 3)", f"rank {rank}", shown=True)
    return vectors


def generator(name: str, value: Any) -> np.random.Generator:
    """``value`` itself if it is a ``numpy.random.Generator`` (made with ``default_rng(seed)``)."""
    if not isinstance(value, np.random.Generator):
        fail(name, "a numpy.random.Generator (numpy.random.default_rng(seed))", type(value).__name__,
             InputTypeError, shown=True)
    return value
