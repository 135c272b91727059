"""Writing sensor-data and estimate files (:mod:`.format`) in chunks, atomically.

Writers stream: datasets are chunked and grow with each ``append``, so a 1e5 s run at
1 kHz × 12 sensors never sits in memory. They are atomic (:mod:`.atomic`): the file appears at
its path only when the ``with`` block ends cleanly. Every file :class:`SensorDataWriter`
commits passes :func:`~mgrs_fmu.io.reader.read_sensor_data`: the writer makes the same
sample checks as the reader (:mod:`.checks`). Bad arguments raise the
:mod:`models.validation` errors (``name: expected …, got …``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any, Final

import h5py
import numpy as np

from models.validation import (
    InputShapeError,
    InputTypeError,
    InputValueError,
    fail,
    positive,
)

from .atomic import AtomicH5Writer
from .checks import _direction_problem, _SampleCheck
from .format import (
    _ESTIMATE_SHAPES,
    _ATTITUDE_TRUTH,
    _POLHODE_TRUTH,
    _TRUTH_SHAPES,
    ESTIMATE_FORMAT,
    FORMAT_VERSION,
    SENSOR_DATA_FORMAT,
    _argument_failure,
    _shape_text,
)

__all__ = ["EstimateWriter", "SensorDataWriter"]

_CHUNK_BYTES: Final[int] = 2**18
"""Target size of one HDF5 chunk [B]: inside HDF5's advised 10 KiB–1 MiB and h5py's 1 MiB
chunk cache."""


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
        raise InputShapeError(name, f"shape {meaning} as in time", str(array.shape))
    return array


def _time_rows(value: Any) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 1:
        raise InputShapeError("time", "shape (n,)", str(array.shape))
    return array



class SensorDataWriter(AtomicH5Writer):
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
    polhode : bool
        With ``truth``, also write ``truth/polhode_phase`` (φ_p wrapped to [−π, π) [rad])
        and ``truth/polhode_frequency`` (Ω_p/2π [Hz]), which :meth:`append` must then pass.
    attitude : bool
        With ``truth``, also write ``truth/attitude`` ``(N, 3)`` [rad], the housing's rotation
        vector α (ŝ^k actual = ŝ^k + α × ŝ^k), which :meth:`append` must then pass.
    attrs : mapping, optional
        More root attributes (str, int, float, bool or numeric arrays), e.g. the scenario
        as a JSON string, the seed, the software version; not ``format``,
        ``format_version`` or ``sample_rate``.

    Raises
    ------
    models.validation.InputError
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
        polhode: bool = False,
        attitude: bool = False,
        attrs: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(path, attrs)
        self.sample_rate = positive("sample_rate", sample_rate, "Hz")
        direction = np.asarray(sensor_direction, dtype=np.float64)
        if direction.ndim != 2 or direction.shape[1] != 3 or direction.shape[0] == 0:
            raise InputShapeError("sensor_direction", "shape (K, 3) with K >= 1", str(direction.shape))
        problem = _direction_problem(direction)
        if problem is not None:
            raise InputValueError("sensor_direction", *problem)
        self.sensor_direction = direction
        self.truth = bool(truth)
        self.polhode = bool(polhode)
        self.attitude = bool(attitude)
        for name, wanted in (("polhode", self.polhode), ("attitude", self.attitude)):
            if wanted and not self.truth:
                raise InputValueError(name, "False with truth=False", "True")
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
                if name in self._truth_names():
                    _growing_dataset(group, name, rest)

    def _truth_names(self) -> tuple[str, ...]:
        """The ``truth/`` datasets this writer writes, in file order."""
        return tuple(name for name in _TRUTH_SHAPES
                     if (self.polhode or name not in _POLHODE_TRUTH) and (self.attitude or name not in _ATTITUDE_TRUTH))

    def append(self, time: Any, z: Any, p: Any = None, spin_frequency: Any = None, spin_phase: Any = None, *,
               polhode_phase: Any = None, polhode_frequency: Any = None, attitude: Any = None) -> None:
        """Append the next samples.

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
        polhode_phase, polhode_frequency : array_like, optional
            ``(n,)`` polhode phase φ_p [rad] and Ω_p/2π [Hz] (truth; with ``polhode=True`` only).
        attitude : array_like, optional
            ``(n, 3)`` housing rotation vector α [rad] (truth; with ``attitude=True`` only).

        Raises
        ------
        models.validation.InputError
            Wrong shapes, ``time`` off the grid, ±inf in ``z``, truth given or missing
            against the writer's ``truth``; nothing of this call is written then.
        RuntimeError
            Outside the ``with`` block.
        """
        f = self._opened()
        time = _time_rows(time)
        n = time.shape[0]
        z = _rows("z", z, n, (self.sensor_direction.shape[0],))
        given = {"p": p, "spin_frequency": spin_frequency, "spin_phase": spin_phase}
        optional = (("polhode", self.polhode, {"polhode_phase": polhode_phase, "polhode_frequency": polhode_frequency}),
                    ("attitude", self.attitude, {"attitude": attitude}))
        for flag, wanted, items in optional:
            if wanted:
                given.update(items)
            elif any(value is not None for value in items.values()):
                raise InputValueError(f"{flag}=False", f"no {flag} truth",
                                      ", ".join(k for k, v in items.items() if v is not None))
        if self.truth:
            missing = [name for name, value in given.items() if value is None]
            if missing:
                names = list(given)
                flags = "".join(f", {flag}=True" for flag, wanted, _ in optional if wanted)
                raise InputValueError(f"truth=True{flags}",
                                      f"{', '.join(names[:-1])} and {names[-1]}", f"no {', '.join(missing)}")
            truth = {name: _rows(name, v, n, _TRUTH_SHAPES[name]) for name, v in given.items()}
        else:
            extra = [name for name, value in given.items() if value is not None]
            if extra:
                raise InputValueError("truth=False", "no truth arrays", ", ".join(extra))
            truth = {}
        self._check.feed(time, z)
        _append_rows(f["time"], time)
        _append_rows(f["z"], z)
        for name, rows in truth.items():
            _append_rows(f["truth"][name], rows)

    def _finish(self) -> None:
        self._check.finish()


class EstimateWriter(AtomicH5Writer):
    """Write an estimate file in chunks, atomically.

    Parameters
    ----------
    path : str or path-like
        The file to write; replaced only when the ``with`` block ends cleanly.
    method : str
        Name of the estimator (a smoother must say so in its name: an estimate is causal otherwise).
    attrs : mapping, optional
        More root attributes; not ``format``, ``format_version`` or ``method``.

    Raises
    ------
    models.validation.InputError
        An empty ``method`` or a reserved ``attrs`` key; at :meth:`append`, arrays of
        inconsistent shapes.
    """

    _reserved_attrs = ("format", "format_version", "method")

    def __init__(self, path: str | os.PathLike[str], *, method: str, attrs: Mapping[str, Any] | None = None) -> None:
        super().__init__(path, attrs)
        if not isinstance(method, str) or not method:
            fail("method", "a non-empty string", method, InputValueError if isinstance(method, str) else InputTypeError)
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
        """Append the next estimates.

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
        models.validation.InputError
            Inconsistent shapes or a name of the format's own; nothing of this call is
            written then.
        RuntimeError
            Outside the ``with`` block.
        """
        f = self._opened()
        time = _time_rows(time)
        m = time.shape[0]
        given = {"time": time, "p": p, "p_covariance": p_covariance, "spin_frequency": spin_frequency,
                 "spin_frequency_std": spin_frequency_std}
        rows = {name: _rows(name, given[name], m, rest) for name, rest in _ESTIMATE_SHAPES.items()}
        for name, value in (extra or {}).items():
            if name in _ESTIMATE_SHAPES or not isinstance(name, str) or not name:
                raise InputValueError("extra", "names other than the format's datasets", repr(name))
            array = np.asarray(value, dtype=float)
            if array.ndim < 1 or array.shape[0] != m:
                raise InputShapeError(f"extra[{name!r}]", f"{m} rows", f"shape {array.shape}")
            if name in f and f[name].shape[1:] != array.shape[1:]:
                raise InputShapeError(f"extra[{name!r}]", f"rows of shape {f[name].shape[1:]}", str(array.shape[1:]))
            rows[name] = array
        for name, array in rows.items():
            if name not in f:
                _growing_dataset(f, name, array.shape[1:])
            _append_rows(f[name], array)
        self.n_estimates += m
