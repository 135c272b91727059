"""The estimator contract: what every estimator of :mod:`estimators` offers its callers.

An estimator is a streaming object (DESIGN.md, "Streaming core"): :meth:`Estimator.step`
takes the next samples of the K sensors, any number at a time, and returns the estimates
they complete; :meth:`Estimator.finish` ends the record. The numbers do not depend on the
chunking. Both methods return one type, :class:`Estimates`: the interchange format's
estimate datasets (data-format.md) as fields, the method's own per-estimate datasets in
``extras`` and its settings in ``attributes``, so a caller (``mgrs estimate``, the drag-free
loop, the estimator FMU, the scenarios) needs no knowledge of the method.

The parts both estimators share are here too, written once: the checks of their
arguments, the sensor geometry (S† of Eq. 25 and the opposing pairs of Sec. V.A) and the
science and calibration modes of an output.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from models.sensors import calibration_mode, opposing_pairs, pseudo_inverse, science_mode

from ._inputs import check_sample_rate, check_sensor_direction, check_time

__all__ = ["Estimates", "Estimator", "SensorLayout"]

# Datasets of the interchange format's estimate file, in its order (data-format.md).
FORMAT_FIELDS = ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std")


@dataclass(frozen=True, eq=False)
class Estimates:
    """Estimates of p and the spin frequency: rows along the first axis, SI units.

    Attributes
    ----------
    time : numpy.ndarray
        ``(m,)`` the instant each estimate refers to [s] (the readout delay taken off).
    p : numpy.ndarray
        ``(m, 3)`` estimated **p** [m] (Eq. 25); NaN where the sensors with data do not
        span 3-D.
    p_covariance : numpy.ndarray
        ``(m, 3, 3)`` its covariance as the estimator believes it [m²].
    spin_frequency : numpy.ndarray
        ``(m,)`` estimated spin frequency ω_s/2π [Hz].
    spin_frequency_std : numpy.ndarray
        ``(m,)`` its standard deviation as the estimator believes it [Hz].
    extras : dict of str to numpy.ndarray
        The method's own per-estimate datasets, each with m rows (an estimate file's items
        beyond the format's). Both methods give ``z0`` ``(m, K)`` [m] (Eq. 23) and, for a
        layout of opposing pairs, ``science`` and ``calibration`` ``(m, K/2)`` [m]
        (Sec. V.A); see each estimator for the rest.
    attributes : dict of str to object
        The method's settings as an estimate file's root attributes, at the time of the
        estimates: ``output_filter`` (the taps [1] through which the estimate sees p,
        centred on its time), ``n_harmonics`` [1], ``config`` (the settings as text) and
        the method's own.
    """

    time: np.ndarray
    p: np.ndarray
    p_covariance: np.ndarray
    spin_frequency: np.ndarray
    spin_frequency_std: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    attributes: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def p_std(self) -> np.ndarray:
        """``(m, 3)`` standard deviation of each component of p [m]."""
        return np.sqrt(np.maximum(np.diagonal(self.p_covariance, axis1=1, axis2=2), 0.0))

    @classmethod
    def empty(cls, extras: Mapping[str, Sequence[int]], attributes: Mapping[str, Any] | None = None) -> Estimates:
        """No estimates: zero rows, with ``extras`` of the given trailing shapes."""
        z = np.zeros(0)
        return cls(z, np.zeros((0, 3)), np.zeros((0, 3, 3)), z, z.copy(),
                   {name: np.zeros((0, *shape)) for name, shape in extras.items()}, dict(attributes or {}))

    @classmethod
    def concatenate(cls, parts: Sequence[Estimates], empty: Estimates) -> Estimates:
        """The rows of ``parts`` in order; ``empty`` when none has a row. The attributes are
        those of the last part with rows."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return empty
        if len(parts) == 1:
            return parts[0]
        rows = {name: np.concatenate([getattr(p, name) for p in parts]) for name in FORMAT_FIELDS}
        extras = {name: np.concatenate([p.extras[name] for p in parts]) for name in parts[0].extras}
        return cls(**rows, extras=extras, attributes=dict(parts[-1].attributes))


@runtime_checkable
class Estimator(Protocol):
    """What an estimator offers (``BatchLSEstimator``, ``KalmanEstimator``).

    Attributes
    ----------
    config : object
        The method's settings (a frozen dataclass).
    sample_rate : float
        fs of the samples [Hz].
    sensor_direction : numpy.ndarray
        ``(K, 3)`` unit vectors ŝ^k in the frame of p [1].
    """

    config: Any
    sample_rate: float
    sensor_direction: np.ndarray

    def step(self, z: np.ndarray) -> Estimates:
        """Take the next samples ``(n, K)`` [m] (NaN: missing); return the estimates they complete."""
        ...

    def finish(self) -> Estimates:
        """End of the record: the estimates still held (none for a causal estimator), with
        the final ``attributes``."""
        ...

    @property
    def output_filter(self) -> np.ndarray:
        """Taps [1] (summing to 1) of the filter through which an estimate sees p, centred on
        the estimate's data instant; ``[1.0]`` while it is not known."""
        ...

    @property
    def latency(self) -> float:
        """Time from an estimate's data instant to the last sample it uses [s], >= 0."""
        ...

    @property
    def samples_needed(self) -> int:
        """Samples before the first estimate can come [1]."""
        ...


class SensorLayout:
    """The arguments and geometry both estimators share, checked once.

    Parameters
    ----------
    sample_rate : float
        fs [Hz].
    sensor_direction : numpy.ndarray
        ``(K, 3)`` unit vectors ŝ^k in the frame of p [1], spanning 3-D.
    delay : float
        Readout delay of the data (anti-alias group delay) [s], taken off the times.
    start_time : float
        Time of the first sample that will be passed [s].

    Attributes
    ----------
    n_sensors : int
        K [1].
    s_pinv : numpy.ndarray
        ``(3, K)`` S† of Eq. 25.
    pairs : numpy.ndarray
        ``(K/2, 2)`` int indices of opposing sensors, ``(0, 2)`` when the layout has none.

    Raises
    ------
    InputError
        ``sample_rate`` not a finite number > 0; ``sensor_direction`` not finite unit
        vectors (K >= 3, 3) spanning 3-D; ``delay`` or ``start_time`` not finite.
    """

    def __init__(self, sample_rate: float, sensor_direction: np.ndarray, delay: float, start_time: float) -> None:
        self.sample_rate = check_sample_rate(sample_rate)
        self.sensor_direction = check_sensor_direction(sensor_direction)
        self.n_sensors = self.sensor_direction.shape[0]
        self.delay = check_time("delay", delay)
        self.start_time = check_time("start_time", start_time)
        self.s_pinv = pseudo_inverse(self.sensor_direction)
        try:
            self.pairs = opposing_pairs(self.sensor_direction)
        except ValueError:
            self.pairs = np.zeros((0, 2), dtype=int)

    def mode_extras(self, z0: np.ndarray) -> dict[str, np.ndarray]:
        """``science`` and ``calibration`` (m, K/2) [m] of ``z0`` (m, K), none without pairs."""
        if not self.pairs.size:
            return {}
        return {"science": science_mode(z0, self.pairs), "calibration": calibration_mode(z0, self.pairs)}

    def mode_shapes(self) -> dict[str, tuple[int, ...]]:
        """Trailing shapes of :meth:`mode_extras`."""
        if not self.pairs.size:
            return {}
        return {"science": (self.pairs.shape[0],), "calibration": (self.pairs.shape[0],)}
