"""The interchange format's names, attributes and dataset shapes, the error a reader raises for
a file that does not follow it, and the types the reader returns.

The format, in SI units; readers accept any file with the required items, whoever wrote it,
and ignore items they do not know; writers may add items.

Sensor-data file: root attributes ``format = "mgrs-sensor-data"``, ``format_version = 1``,
``sample_rate`` [Hz]; datasets ``time`` ``(N,)`` [s], ``z`` ``(N, K)`` [m] (the sensor
outputs of Eq. 8, NaN for a missing sample) and ``sensor_direction`` ``(K, 3)`` [1];
optional group ``truth/`` with ``p`` ``(N, 3)`` [m], ``spin_frequency`` ``(N,)`` [Hz] and
``spin_phase`` ``(N,)`` [rad], for a polhode optionally ``polhode_phase`` ``(N,)`` [rad]
and ``polhode_frequency`` ``(N,)`` [Hz], and with attitude jitter optionally ``attitude``
``(N, 3)`` [rad] (the housing's small rotation vector that turns the sensors' nominal
directions into their actual ones, right-handed, in housing axes).

Estimate file: root attributes ``format = "mgrs-estimate"``, ``format_version = 1``,
``method``; datasets ``time`` ``(M,)`` [s], ``p`` ``(M, 3)`` [m], ``p_covariance``
``(M, 3, 3)`` [m²], ``spin_frequency`` ``(M,)`` [Hz], ``spin_frequency_std`` ``(M,)`` [Hz].
An estimate at ``time[i]`` uses only samples up to ``time[i]`` plus at most one block
(causal, as on board), unless the method's name says it is a smoother.
"""

from __future__ import annotations

import numbers
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from models.sensors import DIRECTION_NORM_TOLERANCE
from models.validation import InputError, InputValueError

__all__ = [
    "DIRECTION_NORM_TOLERANCE",
    "ESTIMATE_FORMAT",
    "FORMAT_VERSION",
    "SENSOR_DATA_FORMAT",
    "TIME_TOLERANCE",
    "DataFileError",
    "Estimate",
    "SensorChunk",
    "SensorData",
]

SENSOR_DATA_FORMAT: Final[str] = "mgrs-sensor-data"
"""Value of the root attribute ``format`` of a sensor-data file."""

ESTIMATE_FORMAT: Final[str] = "mgrs-estimate"
"""Value of the root attribute ``format`` of an estimate file."""

FORMAT_VERSION: Final[int] = 1
"""The ``format_version`` this module reads and writes."""

TIME_TOLERANCE: Final[float] = 1e-3
"""Largest accepted deviation of ``time`` from the uniform grid, in sample periods [1].

``time[i]`` must lie within 1e-3/``sample_rate`` (1 µs at 1 kHz), plus float64 rounding, of
``time[0] + i/sample_rate``: a sample rate off by more than 1e-3/N, or a skipped or
repeated sample, fails."""

_TRUTH_SHAPES: Final[dict[str, tuple[int, ...]]] = {"p": (3,), "spin_frequency": (), "spin_phase": (),
                                                   "polhode_phase": (), "polhode_frequency": (),
                                                   "attitude": (3,)}
"""Per-sample shape of each known ``truth/`` dataset."""

_POLHODE_TRUTH: Final[tuple[str, ...]] = ("polhode_phase", "polhode_frequency")
"""The optional ``truth/`` items of a polhode: φ_p wrapped to [−π, π) [rad] and Ω_p/2π [Hz]."""

_ATTITUDE_TRUTH: Final[tuple[str, ...]] = ("attitude",)
"""The optional ``truth/`` item of attitude jitter: the housing's rotation vector α [rad]
(ŝ^k actual = ŝ^k + α × ŝ^k, housing axes), the plant's own attitude input."""

_ESTIMATE_SHAPES: Final[dict[str, tuple[int, ...]]] = {
    "time": (),
    "p": (3,),
    "p_covariance": (3, 3),
    "spin_frequency": (),
    "spin_frequency_std": (),
}
"""Per-estimate shape of each estimate dataset, in file order."""


class DataFileError(InputError):
    """A sensor-data or estimate file that does not follow the interchange format.

    The message reads ``FILE: ITEM: expected …, got …``: the file, the item (attribute or
    dataset), what was expected and what the file holds.

    Attributes
    ----------
    path : str
        The file.
    item : str
        The attribute or dataset that is wrong (``"sample_rate"``, ``"truth/p"``).
    """

    def __init__(self, path: str | os.PathLike[str], item: str, expected: str, got: str) -> None:
        super().__init__(f"{os.fspath(path)}: {item}", expected, got)
        self.path, self.item = os.fspath(path), item


_Fail = Callable[[str, str, str], Exception]
"""``fail(item, expected, got)`` builds the exception to raise for a bad item."""


def _file_failure(path: str | os.PathLike[str]) -> _Fail:
    """The :data:`_Fail` of a reader of ``path``: a :class:`DataFileError` naming the file."""
    def fail(item: str, expected: str, got: str) -> Exception:
        return DataFileError(path, item, expected, got)

    return fail


def _argument_failure(item: str, expected: str, got: str) -> Exception:
    """The :data:`_Fail` of a writer: an :class:`~models.validation.InputValueError`."""
    return InputValueError(item, expected, got)


def _shape_text(rows: str, rest: tuple[int, ...]) -> str:
    """A dataset's shape in symbols: ``_shape_text("N", (3,)) == "(N, 3)"``."""
    return "(" + ", ".join([rows, *map(str, rest)]) + (",)" if not rest else ")")


def _is_positive_real(value: Any) -> bool:
    """Whether ``value`` is a real number (not a bool) in (0, inf)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and 0 < value < np.inf


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class SensorData:
    """The content of a sensor-data file.

    Attributes
    ----------
    time : numpy.ndarray or None
        ``(N,)`` sample instants [s]; None when read with ``load=False``.
    z : numpy.ndarray or None
        ``(N, K)`` sensor outputs [m], NaN for a missing sample; None when ``load=False``.
    sensor_direction : numpy.ndarray
        ``(K, 3)`` unit vectors ŝ^k [1] from the housing centre to each sensor.
    sample_rate : float
        Samples per second [Hz].
    truth : dict of str to numpy.ndarray, or None
        The ``truth/`` datasets the file has among ``p`` ``(N, 3)`` [m],
        ``spin_frequency`` ``(N,)`` [Hz], ``spin_phase`` ``(N,)`` [rad], ``polhode_phase``
        ``(N,)`` [rad], ``polhode_frequency`` ``(N,)`` [Hz] and ``attitude`` ``(N, 3)``
        [rad]; None when the file has no
        ``truth/`` group or was read with ``load=False``.
    attrs : dict
        All root attributes, strings decoded, numpy scalars as Python scalars.
    n_samples : int
        N, also when the data were not loaded.
    """

    time: np.ndarray | None
    z: np.ndarray | None
    sensor_direction: np.ndarray
    sample_rate: float
    truth: dict[str, np.ndarray] | None
    attrs: dict[str, Any]
    n_samples: int

    @property
    def n_sensors(self) -> int:
        """K, the number of sensors."""
        return self.sensor_direction.shape[0]

    @property
    def duration(self) -> float:
        """N / sample_rate [s]."""
        return self.n_samples / self.sample_rate


@dataclass(frozen=True, eq=False)
class SensorChunk:
    """Consecutive samples of a sensor-data file, from :func:`iter_sensor_chunks`.

    Attributes
    ----------
    start : int
        Index in the file of the first sample.
    time : numpy.ndarray
        ``(n,)`` sample instants [s].
    z : numpy.ndarray
        ``(n, K)`` sensor outputs [m], NaN for a missing sample.
    truth : dict of str to numpy.ndarray, or None
        The same rows of the file's ``truth/`` datasets, None without ``truth/``.
    """

    start: int
    time: np.ndarray
    z: np.ndarray
    truth: dict[str, np.ndarray] | None


@dataclass(frozen=True, eq=False)
class Estimate:
    """The content of an estimate file.

    Attributes
    ----------
    time : numpy.ndarray
        ``(M,)`` instant each estimate refers to [s] (a batch's mid-time for a batch).
    p : numpy.ndarray
        ``(M, 3)`` estimated **p** [m].
    p_covariance : numpy.ndarray
        ``(M, 3, 3)`` its covariance as the estimator believes it [m²].
    spin_frequency : numpy.ndarray
        ``(M,)`` estimated spin frequency ω_s/2π [Hz].
    spin_frequency_std : numpy.ndarray
        ``(M,)`` its standard deviation as the estimator believes it [Hz].
    method : str
        Name of the estimator.
    attrs : dict
        All root attributes, strings decoded, numpy scalars as Python scalars.
    """

    time: np.ndarray
    p: np.ndarray
    p_covariance: np.ndarray
    spin_frequency: np.ndarray
    spin_frequency_std: np.ndarray
    method: str
    attrs: dict[str, Any]
