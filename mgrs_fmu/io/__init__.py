"""HDF5 sensor-data and estimate files (``shared/reference/data-format.md``).

Two files carry everything between the plant, the estimators and a user's lab:

* the *sensor-data file*: root attributes ``format = "mgrs-sensor-data"``,
  ``format_version = 1``, ``sample_rate`` [Hz]; datasets ``time`` ``(N,)`` [s], ``z``
  ``(N, K)`` [m] (the sensor outputs of Eq. 8, NaN for a missing sample) and
  ``sensor_direction`` ``(K, 3)`` [1]; optional group ``truth/`` with ``p`` ``(N, 3)`` [m],
  ``spin_frequency`` ``(N,)`` [Hz] and ``spin_phase`` ``(N,)`` [rad];
* the *estimate file*: root attributes ``format = "mgrs-estimate"``, ``format_version = 1``,
  ``method``; datasets ``time`` ``(M,)`` [s], ``p`` ``(M, 3)`` [m], ``p_covariance``
  ``(M, 3, 3)`` [m²], ``spin_frequency`` ``(M,)`` [Hz], ``spin_frequency_std`` ``(M,)`` [Hz].

Readers accept any file with the required items, whoever wrote it, ignore items they do not
know, and reject a bad file with a :class:`DataFileError` naming the item, what was expected
and what came.  Writers stream: datasets are chunked and grow with each ``append``, so a
1e5 s run at 1 kHz × 12 sensors never sits in memory.  They are atomic: the file is built
under a temporary name beside ``path`` and moved onto it only when the ``with`` block ends
cleanly; an exception, Ctrl-C or SIGTERM removes the temporary file and leaves whatever was
at ``path`` untouched.  Only a SIGKILL or a power cut can leave a ``.NAME.*.part`` file
behind, never a partial file at ``path``.

Every file :class:`SensorDataWriter` commits passes :func:`read_sensor_data`: the writer
makes the same sample checks as the reader.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import os
import secrets
import signal
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, Final

import h5py
import numpy as np

from models.sensors import DIRECTION_NORM_TOLERANCE

__all__ = [
    "SENSOR_DATA_FORMAT",
    "ESTIMATE_FORMAT",
    "FORMAT_VERSION",
    "DIRECTION_NORM_TOLERANCE",
    "TIME_TOLERANCE",
    "DataFileError",
    "SensorData",
    "SensorChunk",
    "Estimate",
    "SensorDataWriter",
    "EstimateWriter",
    "read_sensor_data",
    "iter_sensor_chunks",
    "read_estimate",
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

_CHUNK_BYTES: Final[int] = 2**18
"""Target size of one HDF5 chunk [B]: inside HDF5's advised 10 KiB–1 MiB and h5py's 1 MiB
chunk cache."""

_CHECK_ROWS: Final[int] = 2**20
"""Rows checked at a time when reading a whole file, to bound the temporaries."""

_TRUTH_SHAPES: Final[dict[str, tuple[int, ...]]] = {"p": (3,), "spin_frequency": (), "spin_phase": ()}
"""Per-sample shape of each known ``truth/`` dataset."""

_ESTIMATE_SHAPES: Final[dict[str, tuple[int, ...]]] = {
    "time": (),
    "p": (3,),
    "p_covariance": (3, 3),
    "spin_frequency": (),
    "spin_frequency_std": (),
}
"""Per-estimate shape of each estimate dataset, in file order."""


class DataFileError(ValueError):
    """A sensor-data or estimate file that does not follow ``data-format.md``.

    The message names the file, the item (attribute or dataset), what was expected and
    what the file holds.
    """


_Fail = Callable[[str, str, str], Exception]
"""``fail(item, expected, got)`` builds the exception to raise for a bad item."""


def _file_failure(path: str | os.PathLike[str]) -> _Fail:
    def fail(item: str, expected: str, got: str) -> Exception:
        return DataFileError(f"{os.fspath(path)}: {item}: expected {expected}, got {got}")

    return fail


def _argument_failure(item: str, expected: str, got: str) -> Exception:
    return ValueError(f"{item}: expected {expected}, got {got}")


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
        ``spin_frequency`` ``(N,)`` [Hz], ``spin_phase`` ``(N,)`` [rad]; None when the file
        has no ``truth/`` group or was read with ``load=False``.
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


# ----------------------------------------------------------------------------- checks
def _direction_problem(direction: np.ndarray) -> tuple[str, str] | None:
    """``(expected, got)`` if ``direction`` ``(K, 3)`` has a row that is not a unit vector."""
    with np.errstate(over="ignore"):  # a huge component: norm inf, rejected below
        norm = np.linalg.norm(direction, axis=1)
    bad = ~(np.abs(norm - 1.0) <= DIRECTION_NORM_TOLERANCE)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    return (
        f"unit vectors (|norm - 1| <= {DIRECTION_NORM_TOLERANCE:g})",
        f"norm {float(norm[k])!r} in row {k}",
    )


class _SampleCheck:
    """Checks samples block by block, in file order, as they are read or written.

    ``time`` must lie on the uniform grid ``time[0] + i / sample_rate`` (within
    :data:`TIME_TOLERANCE`), ``z`` must be finite or NaN, and, checked by :meth:`finish`,
    there must be at least one sample and every sensor column must hold a finite value.
    """

    def __init__(self, sample_rate: float, n_sensors: int, fail: _Fail) -> None:
        self.sample_rate = sample_rate
        self.fail = fail
        self.n_seen = 0
        self.t0 = 0.0
        self.has_data = np.zeros(n_sensors, dtype=bool)

    def feed(self, time: np.ndarray, z: np.ndarray) -> None:
        """Check the next ``time`` ``(n,)`` [s] and ``z`` ``(n, K)`` [m]."""
        n = time.shape[0]
        if n == 0:
            return
        if self.n_seen == 0:
            self.t0 = float(time[0])
            if not np.isfinite(self.t0):
                raise self.fail("time", "finite values [s]", f"time[0] = {self.t0!r}")
        # A sample_rate so small that the grid overflows has no finite instants to match.
        with np.errstate(over="ignore", invalid="ignore"):
            grid = self.t0 + (self.n_seen + np.arange(n)) / self.sample_rate
            scale = max(abs(self.t0), abs(float(grid[-1])))
            tolerance = TIME_TOLERANCE / self.sample_rate + 16 * np.finfo(float).eps * scale
            off = ~(np.abs(time - grid) <= tolerance) | ~np.isfinite(grid)
        if off.any():
            i = int(np.argmax(off))
            raise self.fail(
                "time",
                f"uniform samples at 1/sample_rate = {1 / self.sample_rate:g} s from "
                f"time[0] = {self.t0!r} s, i.e. time[{self.n_seen + i}] = {float(grid[i])!r} s",
                f"{float(time[i])!r} s",
            )
        finite = np.isfinite(z)
        if not finite.all():
            infinite = np.argwhere(np.isinf(z))
            if infinite.size:
                i, k = (int(v) for v in infinite[0])
                raise self.fail(
                    "z",
                    "finite values or NaN for a missing sample [m]",
                    f"z[{self.n_seen + i}, {k}] = {float(z[i, k])!r}",
                )
        self.has_data |= finite.any(axis=0)
        self.n_seen += n

    def finish(self) -> None:
        """Check what needs all samples: at least one, and no sensor left without data."""
        if self.n_seen == 0:
            raise self.fail("time", "at least 1 sample", "0 samples")
        empty = np.flatnonzero(~self.has_data)
        if empty.size:
            raise self.fail(
                "z",
                "at least one finite sample in every sensor column",
                f"only NaN in column(s) {empty.tolist()}",
            )


# ----------------------------------------------------------------------------- reading
def _python_value(value: Any) -> Any:
    """An HDF5 attribute as a Python value: bytes decoded, size-1 arrays and numpy scalars
    unwrapped."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return value


@contextlib.contextmanager
def _open_h5(path: str | os.PathLike[str]) -> Iterator[h5py.File]:
    """Open ``path`` for reading: OSError if it cannot be opened, DataFileError if it is
    not HDF5 or HDF5 cannot read it (a truncated file, say)."""
    with open(path, "rb"):  # FileNotFoundError, IsADirectoryError, PermissionError as such
        pass
    fail = _file_failure(path)
    if not h5py.is_hdf5(path):
        raise fail("file", "an HDF5 file", "a file without the HDF5 signature")
    try:
        with h5py.File(path, "r") as f:
            yield f
    except OSError as error:  # h5py's word for an HDF5 library error
        raise fail("file", "a readable HDF5 file", str(error)) from error


def _root_attr(f: h5py.File, name: str, fail: _Fail) -> Any:
    if name not in f.attrs:
        raise fail(name, "a root attribute", "none")
    return _python_value(f.attrs[name])


def _check_format(f: h5py.File, expected: str, fail: _Fail) -> None:
    """Check the root attributes ``format`` and ``format_version``."""
    fmt = _root_attr(f, "format", fail)
    if not isinstance(fmt, str) or fmt != expected:  # an array would compare elementwise
        raise fail("format", repr(expected), repr(fmt))
    version = _root_attr(f, "format_version", fail)
    # MATLAB and others store every number as a double: 1.0 is version 1.
    if isinstance(version, bool) or not isinstance(version, numbers.Real) or version != FORMAT_VERSION:
        raise fail("format_version", repr(FORMAT_VERSION), repr(version))


def _shape_text(rows: str, rest: tuple[int, ...]) -> str:
    """A dataset's shape in symbols: ``_shape_text("N", (3,)) == "(N, 3)"``."""
    return "(" + ", ".join([rows, *map(str, rest)]) + (",)" if not rest else ")")


def _member(group: h5py.Group, name: str, item: str, expected: str, fail: _Fail) -> Any:
    """The object at ``name`` in ``group``, None if absent; ``item`` and ``expected`` (what
    should be there) spell the failure of a link to nothing."""
    if name not in group:
        return None
    try:
        return group[name]
    except KeyError as error:  # a soft or external link to nothing
        raise fail(item, expected, f"a link that cannot be resolved ({error.args[0]})") from None


def _float_dataset(group: h5py.Group, name: str, fail: _Fail) -> h5py.Dataset:
    """The floating-point dataset ``name`` of ``group``."""
    item = name if group.name == "/" else f"{group.name.lstrip('/')}/{name}"
    ds = _member(group, name, item, "a dataset", fail)
    if ds is None:
        raise fail(item, "a dataset", "nothing")
    if not isinstance(ds, h5py.Dataset):
        raise fail(item, "a dataset", f"a {type(ds).__name__}")
    if ds.dtype.kind != "f":
        raise fail(item, "floating-point values", f"dtype {ds.dtype}")
    return ds


def _check_shape(ds: h5py.Dataset, want: tuple[int | None, ...], meaning: str, fail: _Fail) -> None:
    """Check ``ds`` has shape ``want`` (None: any length), spelled ``meaning``."""
    got = ds.shape
    if got is None:
        raise fail(ds.name.lstrip("/"), f"shape {meaning}", "a null dataspace (h5py.Empty)")
    if len(got) == len(want) and all(w is None or g == w for g, w in zip(got, want)):
        return
    hint = ""
    if len(got) > 1 and len(got) == len(want) and all(w is None or g == w for g, w in zip(got[::-1], want)):
        hint = " (transposed? column-major writers such as MATLAB reverse the axes)"
    raise fail(ds.name.lstrip("/"), f"shape {meaning}", f"{got}{hint}")


def _is_positive_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and 0 < value < np.inf


@dataclass(frozen=True)
class _SensorLayout:
    """The checked items of a sensor-data file, data not yet read."""

    sample_rate: float
    sensor_direction: np.ndarray
    time: h5py.Dataset
    z: h5py.Dataset
    truth: dict[str, h5py.Dataset] | None
    attrs: dict[str, Any]


def _sensor_layout(f: h5py.File, fail: _Fail) -> _SensorLayout:
    """Check everything of a sensor-data file but the samples."""
    _check_format(f, SENSOR_DATA_FORMAT, fail)
    rate = _root_attr(f, "sample_rate", fail)
    if not _is_positive_real(rate):
        raise fail("sample_rate", "a finite number > 0 [Hz]", repr(rate))

    time = _float_dataset(f, "time", fail)
    _check_shape(time, (None,), "(N,)", fail)
    n = time.shape[0]
    z = _float_dataset(f, "z", fail)
    _check_shape(z, (n, None), f"(N, K) with N = {n} as in time", fail)
    k = z.shape[1]
    if k == 0:
        raise fail("z", "at least 1 sensor column", f"shape {z.shape}")
    ds = _float_dataset(f, "sensor_direction", fail)
    _check_shape(ds, (k, 3), f"(K, 3) with K = {k} as in z", fail)
    direction = np.asarray(ds[...], dtype=np.float64)
    problem = _direction_problem(direction)
    if problem is not None:
        raise fail("sensor_direction", *problem)

    truth = None
    group = _member(f, "truth", "truth", "a group", fail)
    if group is not None:
        if not isinstance(group, h5py.Group):
            raise fail("truth", "a group", f"a {type(group).__name__}")
        truth = {}
        for name, rest in _TRUTH_SHAPES.items():
            if name in group:
                truth[name] = _float_dataset(group, name, fail)
                _check_shape(truth[name], (n, *rest), _shape_text(f"N = {n}", rest), fail)
    attrs = {name: _python_value(value) for name, value in f.attrs.items()}
    return _SensorLayout(float(rate), direction, time, z, truth, attrs)


def _read_rows(layout: _SensorLayout, rows: slice) -> tuple[np.ndarray, np.ndarray, dict | None]:
    """``time``, ``z`` and ``truth/`` datasets at ``rows``, as float64."""
    time = np.asarray(layout.time[rows], dtype=np.float64)
    z = np.asarray(layout.z[rows], dtype=np.float64)
    if layout.truth is None:
        return time, z, None
    return time, z, {name: np.asarray(ds[rows], dtype=np.float64) for name, ds in layout.truth.items()}


def read_sensor_data(path: str | os.PathLike[str], *, load: bool = True) -> SensorData:
    """Read and check a sensor-data file.

    Parameters
    ----------
    path : str or path-like
        The HDF5 file.
    load : bool
        Read ``time``, ``z`` and ``truth/`` too (default).  With False only the attributes
        and ``sensor_direction`` are read and the shapes, dtypes and directions checked;
        the sample checks (uniform ``time``, finite-or-NaN ``z``, no all-NaN column) need
        the data and happen in :func:`iter_sensor_chunks` as it reads.

    Returns
    -------
    SensorData
        Arrays as float64 (a float32 file is widened exactly).

    Raises
    ------
    DataFileError
        The file is not HDF5, or lacks a required item, or an item has the wrong value,
        shape or dtype; ``sensor_direction`` rows are not unit vectors; ``time`` is not
        uniform at 1/``sample_rate``; ``z`` holds ±inf or a column of NaN only.
    OSError
        The file cannot be opened (FileNotFoundError, PermissionError, ...).
    """
    fail = _file_failure(path)
    with _open_h5(path) as f:
        layout = _sensor_layout(f, fail)
        n = layout.time.shape[0]
        if not load:
            return SensorData(None, None, layout.sensor_direction, layout.sample_rate, None, layout.attrs, n)
        time, z, truth = _read_rows(layout, slice(None))
    check = _SampleCheck(layout.sample_rate, layout.sensor_direction.shape[0], fail)
    for start in range(0, n, _CHECK_ROWS):
        check.feed(time[start : start + _CHECK_ROWS], z[start : start + _CHECK_ROWS])
    check.finish()
    return SensorData(time, z, layout.sensor_direction, layout.sample_rate, truth, layout.attrs, n)


def iter_sensor_chunks(path: str | os.PathLike[str], n: int) -> Iterator[SensorChunk]:
    """Read a sensor-data file ``n`` samples at a time, for files too long for memory.

    The file is checked as :func:`read_sensor_data` checks it, the samples chunk by chunk
    as they come: a ``time`` off the grid raises at the chunk that holds it, an all-NaN
    sensor column after the last chunk.  The file stays open until the iterator is
    exhausted or closed.

    Parameters
    ----------
    path : str or path-like
        The HDF5 file.
    n : int
        Samples per chunk (> 0); the last chunk may be shorter.

    Yields
    ------
    SensorChunk
        Consecutive chunks in file order.

    Raises
    ------
    DataFileError, OSError
        As :func:`read_sensor_data`, on the first ``next``.
    ValueError
        ``n`` is not a positive integer (at the call).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"n must be a positive integer number of samples, got {n!r}")
    return _chunks(path, int(n))


def _chunks(path: str | os.PathLike[str], n: int) -> Iterator[SensorChunk]:
    fail = _file_failure(path)
    with _open_h5(path) as f:
        layout = _sensor_layout(f, fail)
        check = _SampleCheck(layout.sample_rate, layout.sensor_direction.shape[0], fail)
        for start in range(0, layout.time.shape[0], n):
            time, z, truth = _read_rows(layout, slice(start, start + n))
            check.feed(time, z)
            yield SensorChunk(start, time, z, truth)
        check.finish()


def read_estimate(path: str | os.PathLike[str]) -> Estimate:
    """Read and check an estimate file.

    Parameters
    ----------
    path : str or path-like
        The HDF5 file.

    Returns
    -------
    Estimate
        Arrays as float64.

    Raises
    ------
    DataFileError
        The file is not HDF5, or lacks a required item, or an item has the wrong value,
        shape or dtype.
    OSError
        The file cannot be opened.
    """
    fail = _file_failure(path)
    with _open_h5(path) as f:
        _check_format(f, ESTIMATE_FORMAT, fail)
        method = _root_attr(f, "method", fail)
        if not isinstance(method, str):
            raise fail("method", "a string", repr(method))
        time = _float_dataset(f, "time", fail)
        _check_shape(time, (None,), "(M,)", fail)
        m = time.shape[0]
        arrays = {}
        for name, rest in _ESTIMATE_SHAPES.items():
            ds = _float_dataset(f, name, fail)
            _check_shape(ds, (m, *rest), _shape_text(f"M = {m}", rest), fail)
            arrays[name] = np.asarray(ds[...], dtype=np.float64)
        attrs = {name: _python_value(value) for name, value in f.attrs.items()}
    return Estimate(**arrays, method=method, attrs=attrs)


# ----------------------------------------------------------------------------- writing
_NOT_MAIN_THREAD: Final = object()
"""Stands for a handler never replaced: off the main thread Python sets no signal handler."""


def _set_handler(signum: int, handler: Any) -> Any:
    """Install ``handler`` for ``signum``; return the previous one, or _NOT_MAIN_THREAD."""
    if threading.current_thread() is not threading.main_thread():
        return _NOT_MAIN_THREAD
    previous = signal.signal(signum, handler)
    return signal.SIG_DFL if previous is None else previous  # None: set outside Python


def _restore_handler(signum: int, previous: Any) -> None:
    if previous is not _NOT_MAIN_THREAD:
        signal.signal(signum, previous)


_terminated: list[int] = []  # SIGINTs and SIGTERMs seen while a writer is open (see _signal_interrupts)


def _signal_interrupts(signum: int, frame: FrameType | None) -> None:
    # Only a flag, for SIGINT as for SIGTERM: raising from the handler (Python's own
    # KeyboardInterrupt for SIGINT) is lost when it happens to run inside a callback whose
    # exceptions Python ignores (an h5py weakref clean-up), which prints a traceback and
    # goes on: a Ctrl-C during `mgrs simulate` was lost that way and the run completed.
    # The writer's next call (append, or the commit) raises KeyboardInterrupt, so an
    # interrupted run stops within one chunk.
    _terminated.append(signum)


def _raise_if_terminated() -> None:
    if _terminated:
        signum = _terminated[0]
        _terminated.clear()
        raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def _growing_dataset(group: h5py.Group, name: str, rest: tuple[int, ...]) -> h5py.Dataset:
    """An empty float64 dataset of rows of shape ``rest`` that grows along axis 0."""
    rows_per_chunk = max(1, _CHUNK_BYTES // (8 * math.prod(rest)))
    return group.create_dataset(
        name,
        shape=(0, *rest),
        maxshape=(None, *rest),
        chunks=(rows_per_chunk, *rest),
        dtype=np.float64,
    )


def _append_rows(ds: h5py.Dataset, rows: np.ndarray) -> None:
    n = ds.shape[0]
    ds.resize(n + rows.shape[0], axis=0)
    ds[n:] = rows


def _rows(name: str, value: Any, n: int, rest: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float64 array of shape ``(n, *rest)``."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (n, *rest):
        meaning = _shape_text(f"n = {n}", rest)
        raise ValueError(f"{name}: expected shape {meaning} as in time, got {array.shape}")
    return array


def _time_rows(value: Any) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError(f"time: expected shape (n,), got {array.shape}")
    return array


class _AtomicH5Writer:
    """An HDF5 file built under a temporary name beside ``path``, moved onto ``path`` only
    when the ``with`` block ends cleanly; single use.

    Subclasses lay out the file in :meth:`_create` and check it in :meth:`_finish`.  While
    the block runs, SIGTERM makes the next append or the commit raise KeyboardInterrupt
    (main thread only), so a terminated run cleans up as a Ctrl-C does; during the commit or the clean-up, SIGINT and SIGTERM
    are held back and delivered right after.
    """

    _reserved_attrs: tuple[str, ...] = ("format", "format_version")

    def __init__(self, path: str | os.PathLike[str], attrs: Mapping[str, Any] | None) -> None:
        self.path = Path(path)
        self.attrs = dict(attrs or {})
        reserved = sorted(set(self.attrs) & set(self._reserved_attrs))
        if reserved:
            raise ValueError(
                f"attrs: expected none of the format's own attributes "
                f"{list(self._reserved_attrs)}, got {reserved}"
            )
        self._file: h5py.File | None = None
        self._tmp: Path | None = None
        self._entered = False
        self._previous_sigterm: Any = _NOT_MAIN_THREAD
        self._previous_sigint: Any = _NOT_MAIN_THREAD

    def _create(self, f: h5py.File) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        """Last checks before the commit; raise to discard the file."""

    def set_attrs(self, **values: Any) -> None:
        """Add or replace root attributes while the file is open (not the format's own)."""
        f = self._opened()
        reserved = sorted(set(values) & set(self._reserved_attrs))
        if reserved:
            raise ValueError(f"attrs: expected none of the format's own attributes {list(self._reserved_attrs)}, got {reserved}")
        for name, value in values.items():
            f.attrs[name] = value

    def _opened(self) -> h5py.File:
        if self._file is None:
            name = type(self).__name__
            raise RuntimeError(f"{name} is not open: use it as `with {name}(...) as out:`")
        return self._file

    def __enter__(self):  # noqa: ANN204 - returns the subclass
        if self._entered:
            raise RuntimeError(f"{type(self).__name__} for {self.path} was used already")
        self._entered = True
        if self.path.is_dir():
            raise IsADirectoryError(f"output path {self.path} is a directory")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"output directory {self.path.parent} does not exist")
        _terminated.clear()
        self._previous_sigterm = _set_handler(signal.SIGTERM, _signal_interrupts)
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # started with it ignored: leave it so
            self._previous_sigint = _set_handler(signal.SIGINT, _signal_interrupts)
        try:
            self._tmp = self.path.parent / f".{self.path.name}.{secrets.token_hex(4)}.part"
            self._file = h5py.File(self._tmp, "x")
            for name, value in self.attrs.items():
                try:
                    self._file.attrs[name] = value
                except TypeError as error:
                    raise TypeError(
                        f"attrs[{name!r}]: expected str, int, float, bool or a numeric "
                        f"array, got {type(value).__name__}"
                    ) from error
            self._create(self._file)
        except BaseException:
            self._close(commit=False)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: Any, tb: Any) -> None:
        if exc_type is None and _terminated:
            self._close(commit=False)
            _raise_if_terminated()
        _terminated.clear()
        self._close(commit=exc_type is None)

    def _close(self, *, commit: bool) -> None:
        """Commit (run :meth:`_finish`, move the file onto ``path``) or discard the file,
        then give SIGINT and SIGTERM their handlers back."""
        held: list[int] = []

        def hold(signum: int, frame: FrameType | None) -> None:
            held.append(signum)

        during = _set_handler(signal.SIGINT, hold)  # the writer's, or what was there before it
        _set_handler(signal.SIGTERM, hold)
        try:
            if commit:
                self._finish()
                self._opened().close()
                os.replace(self._tmp, self.path)
                self._tmp = None
        finally:
            if self._file is not None:
                with contextlib.suppress(Exception):
                    self._file.close()
                self._file = None
            if self._tmp is not None:
                self._tmp.unlink(missing_ok=True)
                self._tmp = None
            _restore_handler(signal.SIGINT, during if self._previous_sigint is _NOT_MAIN_THREAD
                             else self._previous_sigint)
            _restore_handler(signal.SIGTERM, self._previous_sigterm)
            if held:
                signal.raise_signal(held[0])


class SensorDataWriter(_AtomicH5Writer):
    """Write a sensor-data file in chunks, atomically.

    Parameters
    ----------
    path : str or path-like
        The file to write; replaced only when the ``with`` block ends cleanly.
    sample_rate : float
        Samples per second [Hz], > 0.
    sensor_direction : array_like
        ``(K, 3)`` unit vectors ŝ^k [1] from the housing centre to each sensor.
    truth : bool
        Write ``truth/p``, ``truth/spin_frequency`` and ``truth/spin_phase``: every
        :meth:`append` must then pass them, and none of them otherwise.
    attrs : mapping, optional
        More root attributes (str, int, float, bool or numeric arrays), e.g. the scenario
        as a JSON string, the seed, the software version; not ``format``,
        ``format_version`` or ``sample_rate``.

    Raises
    ------
    ValueError
        A bad ``sample_rate``, ``sensor_direction`` or ``attrs`` key; at :meth:`append`,
        arrays of the wrong shape, ``time`` off the uniform grid or ``z`` with ±inf; at the
        end of the block, no sample or a sensor column with NaN only (nothing is written).
    FileNotFoundError, IsADirectoryError
        On entering the block, when ``path``'s directory is missing or ``path`` is one.

    Examples
    --------
    >>> with SensorDataWriter("run.h5", sample_rate=1e3, sensor_direction=dirs) as out:
    ...     for c in chunks:
    ...         out.append(c.time, c.z, p=c.p, spin_frequency=c.spin_frequency,
    ...                    spin_phase=c.spin_phase)
    """

    _reserved_attrs = ("format", "format_version", "sample_rate")

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        sample_rate: float,
        sensor_direction: Any,
        truth: bool = True,
        attrs: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(path, attrs)
        if not _is_positive_real(sample_rate):
            raise ValueError(f"sample_rate must be a finite number > 0 Hz, got {sample_rate!r}")
        self.sample_rate = float(sample_rate)
        direction = np.asarray(sensor_direction, dtype=np.float64)
        if direction.ndim != 2 or direction.shape[1] != 3 or direction.shape[0] == 0:
            raise ValueError(f"sensor_direction: expected shape (K, 3) with K >= 1, got {direction.shape}")
        problem = _direction_problem(direction)
        if problem is not None:
            raise ValueError(f"sensor_direction: expected {problem[0]}, got {problem[1]}")
        self.sensor_direction = direction
        self.truth = bool(truth)
        self._check = _SampleCheck(self.sample_rate, direction.shape[0], _argument_failure)

    @property
    def n_samples(self) -> int:
        """Samples appended so far."""
        return self._check.n_seen

    def _create(self, f: h5py.File) -> None:
        f.attrs["format"] = SENSOR_DATA_FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["sample_rate"] = self.sample_rate
        f.create_dataset("sensor_direction", data=self.sensor_direction)
        _growing_dataset(f, "time", ())
        _growing_dataset(f, "z", (self.sensor_direction.shape[0],))
        if self.truth:
            group = f.create_group("truth")
            for name, rest in _TRUTH_SHAPES.items():
                _growing_dataset(group, name, rest)

    def append(self, time: Any, z: Any, p: Any = None, spin_frequency: Any = None, spin_phase: Any = None) -> None:
        """Append the next samples (raises KeyboardInterrupt if SIGTERM arrived meanwhile).

        Parameters
        ----------
        time : array_like
            ``(n,)`` sample instants [s], continuing the uniform grid of the earlier ones.
        z : array_like
            ``(n, K)`` sensor outputs [m], NaN for a missing sample.
        p : array_like, optional
            ``(n, 3)`` housing centre relative to the TM mass centre [m] (truth).
        spin_frequency : array_like, optional
            ``(n,)`` spin frequency ω_s/2π [Hz] (truth).
        spin_phase : array_like, optional
            ``(n,)`` spin phase φ_s [rad] (truth).

        Raises
        ------
        ValueError
            Wrong shapes, ``time`` off the grid, ±inf in ``z``, truth given or missing
            against the writer's ``truth``; nothing of this call is written then.
        RuntimeError
            Outside the ``with`` block.
        """
        _raise_if_terminated()
        f = self._opened()
        time = _time_rows(time)
        n = time.shape[0]
        z = _rows("z", z, n, (self.sensor_direction.shape[0],))
        given = {"p": p, "spin_frequency": spin_frequency, "spin_phase": spin_phase}
        if self.truth:
            missing = [name for name, value in given.items() if value is None]
            if missing:
                raise ValueError(f"truth=True: expected p, spin_frequency and spin_phase, got no {', '.join(missing)}")
            truth = {name: _rows(name, v, n, _TRUTH_SHAPES[name]) for name, v in given.items()}
        else:
            extra = [name for name, value in given.items() if value is not None]
            if extra:
                raise ValueError(f"truth=False: expected no truth arrays, got {', '.join(extra)}")
            truth = {}
        self._check.feed(time, z)
        _append_rows(f["time"], time)
        _append_rows(f["z"], z)
        for name, rows in truth.items():
            _append_rows(f["truth"][name], rows)

    def _finish(self) -> None:
        self._check.finish()


class EstimateWriter(_AtomicH5Writer):
    """Write an estimate file in chunks, atomically.

    Parameters
    ----------
    path : str or path-like
        The file to write; replaced only when the ``with`` block ends cleanly.
    method : str
        Name of the estimator (a smoother must say so in its name, data-format.md).
    attrs : mapping, optional
        More root attributes; not ``format``, ``format_version`` or ``method``.

    Raises
    ------
    ValueError
        An empty ``method`` or a reserved ``attrs`` key; at :meth:`append`, arrays of
        inconsistent shapes.
    """

    _reserved_attrs = ("format", "format_version", "method")

    def __init__(self, path: str | os.PathLike[str], *, method: str, attrs: Mapping[str, Any] | None = None) -> None:
        super().__init__(path, attrs)
        if not isinstance(method, str) or not method:
            raise ValueError(f"method must be a non-empty string, got {method!r}")
        self.method = method
        self.n_estimates = 0

    def _create(self, f: h5py.File) -> None:
        f.attrs["format"] = ESTIMATE_FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["method"] = self.method
        for name, rest in _ESTIMATE_SHAPES.items():
            _growing_dataset(f, name, rest)

    def append(self, time: Any, p: Any, p_covariance: Any, spin_frequency: Any, spin_frequency_std: Any,
               extra: Mapping[str, Any] | None = None) -> None:
        """Append the next estimates (raises KeyboardInterrupt if SIGTERM arrived meanwhile).

        Parameters
        ----------
        time : array_like
            ``(m,)`` instants the estimates refer to [s].
        p : array_like
            ``(m, 3)`` estimated **p** [m].
        p_covariance : array_like
            ``(m, 3, 3)`` its covariance [m²].
        spin_frequency : array_like
            ``(m,)`` estimated spin frequency [Hz].
        spin_frequency_std : array_like
            ``(m,)`` its standard deviation [Hz].
        extra : mapping of str to array_like, optional
            Further per-estimate datasets beyond the format's (readers ignore unknown items),
            each with m rows and the same trailing shape in every call, e.g. ``z0`` (m, K).

        Raises
        ------
        ValueError
            Inconsistent shapes or a name of the format's own; nothing of this call is
            written then.
        RuntimeError
            Outside the ``with`` block.
        """
        _raise_if_terminated()
        f = self._opened()
        time = _time_rows(time)
        m = time.shape[0]
        given = {"time": time, "p": p, "p_covariance": p_covariance, "spin_frequency": spin_frequency,
                 "spin_frequency_std": spin_frequency_std}
        rows = {name: _rows(name, given[name], m, rest) for name, rest in _ESTIMATE_SHAPES.items()}
        for name, value in (extra or {}).items():
            if name in _ESTIMATE_SHAPES or not isinstance(name, str) or not name:
                raise ValueError(f"extra: expected names other than the format's datasets, got {name!r}")
            array = np.asarray(value, dtype=float)
            if array.ndim < 1 or array.shape[0] != m:
                raise ValueError(f"extra[{name!r}]: expected {m} rows, got shape {array.shape}")
            if name in f and f[name].shape[1:] != array.shape[1:]:
                raise ValueError(f"extra[{name!r}]: expected rows of shape {f[name].shape[1:]}, got {array.shape[1:]}")
            rows[name] = array
        for name, array in rows.items():
            if name not in f:
                _growing_dataset(f, name, array.shape[1:])
            _append_rows(f[name], array)
        self.n_estimates += m
