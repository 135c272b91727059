"""One way to build an estimator by name: ``mgrs estimate``, the drag-free loop and the
estimator FMU all ask here, so the same settings give the same estimator everywhere.

Methods: ``ls``, the paper's batch least squares (Sec. VII, :mod:`estimators.batch_ls`),
one row per batch of ``block_duration``; ``kf``, the Kalman filter
(:mod:`estimators.kalman`), phase-measurement blocks of ``block_duration``, rows at
``output_rate`` through an output filter of ``attenuation``.

Acquisition rule (``kf``): the Kalman filter needs at least one block of acquisition data
(``KalmanConfig`` refuses ``acquisition_duration < block_duration``), so the acquisition is
``max(KalmanConfig's default acquisition_duration, block_duration)``: the default (3 s)
for blocks up to 3 s, one block beyond, the same for every caller.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.validation import InputError, choice, fail, positive

from .base import Estimator
from .batch_ls import BatchLSConfig, BatchLSEstimator
from .choices import ATTITUDE_MODES, METHODS, POLHODE_MODES
from .kalman import KalmanConfig, KalmanEstimator
from .polhode import PolhodeConfig, PolhodeEstimator

__all__ = ["estimator_config", "make_estimator"]


def _check_option(name: str, value: Any, unit: str) -> float | None:
    """``value`` as a finite number > 0 in ``unit``, or None."""
    if value is None:
        return None
    try:
        return positive(name, value, unit)
    except InputError as exc:
        fail(name, f"{exc.expected} or None", exc.got, type(exc), shown=True)


def estimator_config(method: str, *, block_duration: float | None = None, output_rate: float | None = None,
                     attenuation: float | None = None, attitude: str = "off") -> BatchLSConfig | KalmanConfig:
    """The configuration of the estimator ``method`` (see the module notes).

    Parameters
    ----------
    method : str
        ``"ls"`` or ``"kf"``.
    block_duration : float or None
        ``ls``: the batch length; ``kf``: the phase-measurement block [s]. None: the
        configuration's default (1 s for both).
    output_rate : float or None
        ``kf`` only: the row rate [Hz]; None: the default (10 Hz).
    attenuation : float or None
        ``kf`` only: stop-band attenuation of the output filter [dB]; None: the default (100 dB).
    attitude : str
        The attitude stage (:mod:`estimators.attitude_stage`): ``"off"`` (default), ``"on"`` or
        ``"auto"`` (on when the data show a tilt).

    Returns
    -------
    BatchLSConfig or KalmanConfig
        For ``kf`` with a block, ``acquisition_duration = max(KalmanConfig.acquisition_duration,
        block_duration)``.

    Raises
    ------
    InputError
        an unknown ``method``; an option that is not a number > 0; ``output_rate`` or
        ``attenuation`` given for ``ls`` (one row per batch, no output filter); a value
        the configuration refuses.
    """
    choice("method", method, METHODS)
    choice("attitude", attitude, ATTITUDE_MODES)
    block_duration = _check_option("block_duration", block_duration, "s")
    output_rate = _check_option("output_rate", output_rate, "Hz")
    attenuation = _check_option("attenuation", attenuation, "dB")
    if method == "ls":
        if output_rate is not None:
            fail("output_rate", "None for method 'ls' (one estimate per batch)", output_rate)
        if attenuation is not None:
            fail("attenuation", "None for method 'ls' (it has no output filter)", attenuation)
        settings = {"attitude": attitude} if block_duration is None else {"attitude": attitude,
                                                                             "block_duration": block_duration}
        return BatchLSConfig(**settings)
    settings: dict[str, float | str] = {"attitude": attitude}
    if block_duration is not None:
        settings["block_duration"] = block_duration
        settings["acquisition_duration"] = max(KalmanConfig.acquisition_duration, block_duration)
    if output_rate is not None:
        settings["output_rate"] = output_rate
    if attenuation is not None:
        settings["attenuation"] = attenuation
    return KalmanConfig(**settings)


def make_estimator(method: str, sample_rate: float, sensor_direction: np.ndarray, *, delay: float = 0.0,
                   start_time: float = 0.0, block_duration: float | None = None, output_rate: float | None = None,
                   attenuation: float | None = None, polhode: str | PolhodeConfig = "off",
                   attitude: str = "off") -> Estimator:
    """The estimator called ``method`` for data of this rate and sensor layout.

    Parameters
    ----------
    method : str
        ``"ls"`` (:class:`~estimators.batch_ls.BatchLSEstimator`) or ``"kf"``
        (:class:`~estimators.kalman.KalmanEstimator`).
    sample_rate : float
        Samples per second of z [Hz].
    sensor_direction : numpy.ndarray
        Sensor directions (K, 3) [1], unit vectors.
    delay : float
        Readout delay of z (the anti-alias group delay) [s], taken off the estimate times.
    start_time : float
        Time of the first sample [s].
    block_duration, output_rate, attenuation : float or None
        As in :func:`estimator_config` ([s], [Hz], [dB]).
    attitude : str
        As in :func:`estimator_config`.
    polhode : str or PolhodeConfig
        The polhode stage (:mod:`estimators.polhode`): ``"off"`` (default: none),
        ``"auto"`` (decided from the data; without a polhode the estimates are those of
        ``"off"``, bit for bit, the first rows held until the decision), ``"on"``, or a
        :class:`~estimators.polhode.PolhodeConfig`.

    Returns
    -------
    Estimator
        A :class:`~estimators.batch_ls.BatchLSEstimator` or
        :class:`~estimators.kalman.KalmanEstimator`, behind a
        :class:`~estimators.polhode.PolhodeEstimator` unless ``polhode`` is ``"off"``.

    Raises
    ------
    InputError
        as :func:`estimator_config`, and for arguments the estimator refuses (naming them).
    """
    config = estimator_config(method, block_duration=block_duration, output_rate=output_rate,
                              attenuation=attenuation, attitude=attitude)
    if not isinstance(polhode, PolhodeConfig):
        polhode = PolhodeConfig(mode=choice("polhode", polhode, POLHODE_MODES))
    cls = BatchLSEstimator if method == "ls" else KalmanEstimator
    core = cls(sample_rate, sensor_direction, config=config, delay=delay, start_time=start_time)
    return core if polhode.mode == "off" else PolhodeEstimator(core, polhode)
