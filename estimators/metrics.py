"""Figures of merit for the MGRS estimators (paper Sec. VII), in one namespace.

Three modules, one job each, whose public names are re-exported here:

- :mod:`estimators.spectra`: log-spaced ASDs (:func:`asd_log`), the sensor-noise floor of
  p̂ (:func:`mc_noise_floor_asd`) and of a batch average (:func:`batch_average_floor`),
  per-decade ASD ratios with their uncertainty (:func:`asd_ratio_by_decade`);
- :mod:`estimators.crlb`: the Cramér–Rao bound on the spin frequency
  (:func:`spin_frequency_crlb`, :func:`crlb_from_asd`, :func:`harmonic_information`);
- :mod:`estimators.scores`: the truth seen through an estimator's output filter
  (:func:`truth_batch_average`, :func:`filtered_truth`) and the NEES (:func:`nees`,
  :func:`nees_band`).
"""

from __future__ import annotations

from .crlb import (
    HarmonicInformation,
    crlb_from_asd,
    harmonic_information,
    spin_frequency_crlb,
)
from .scores import filtered_truth, nees, nees_band, truth_batch_average
from .spectra import (
    DecadeRatio,
    asd_log,
    asd_ratio_by_decade,
    batch_average_floor,
    load_speckit,
    mc_noise_floor_asd,
    shortest_record,
)

__all__ = [
    "DecadeRatio",
    "HarmonicInformation",
    "asd_log",
    "asd_ratio_by_decade",
    "batch_average_floor",
    "crlb_from_asd",
    "filtered_truth",
    "harmonic_information",
    "load_speckit",
    "mc_noise_floor_asd",
    "nees",
    "nees_band",
    "shortest_record",
    "spin_frequency_crlb",
    "truth_batch_average",
]
