"""Reading sensor-data and estimate files (:mod:`.format`), checked item by item.

Readers accept any file with the required items, whoever wrote it (h5py, MATLAB, a lab's
own tools), ignore items they do not know, and reject a bad file with a
:class:`~mgrs_fmu.io.format.DataFileError` naming the file, the item, what was expected and
what came. A long file can be read in chunks (:func:`iter_sensor_chunks`), checked as it
streams.
"""

from __future__ import annotations

import contextlib
import numbers
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Final

import h5py
import numpy as np

from models.validation import integer

from .checks import _direction_problem, _SampleCheck
from .format import (
    _ESTIMATE_SHAPES,
    _TRUTH_SHAPES,
    ESTIMATE_FORMAT,
    FORMAT_VERSION,
    SENSOR_DATA_FORMAT,
    Estimate,
    SensorChunk,
    SensorData,
    _Fail,
    _file_failure,
    _is_positive_real,
    _shape_text,
)

__all__ = ["iter_sensor_chunks", "read_estimate", "read_sensor_data"]

_CHECK_ROWS: Final[int] = 2**20
"""Rows checked at a time when reading a whole file, to bound the temporaries."""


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
    models.validation.InputError
        ``n`` is not an integer >= 1 (at the call).
    """
    return _chunks(path, integer("n", n, minimum=1))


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
