"""The names a caller chooses an estimator by: the methods of :func:`estimators.factory.make_estimator`
and the modes of the polhode stage (:class:`estimators.polhode.PolhodeConfig`) and of the
attitude stage (:mod:`estimators.attitude_stage`). One list of
each, for every caller (the command line, the runs, the FMUs, the scenarios) to check
against; importing them imports nothing else.
"""

from __future__ import annotations

__all__ = ["ATTITUDE_MODES", "METHODS", "POLHODE_MODES"]

METHODS = ("ls", "kf")
"""``"ls"``: the paper's batch least squares (:mod:`estimators.batch_ls`); ``"kf"``: the
Kalman filter (:mod:`estimators.kalman`)."""

POLHODE_MODES = ("auto", "on", "off")
"""The polhode stage: decided from the data, always, or never (:mod:`estimators.polhode`)."""

ATTITUDE_MODES = ("auto", "on", "off")
"""The attitude stage (the housing's tilt read from the harmonics and its systematic taken
out): decided from the data, always, or never."""
