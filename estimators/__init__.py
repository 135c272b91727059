"""Estimators of the test-mass mass centre and spin (paper Sec. VII).

``base``: the contract every estimator keeps (:class:`Estimator`) and the one estimates type
(:class:`Estimates`); ``equations``: the paper's Eq. 22–28 as pure functions;
``batch_ls``: the paper's batch least-squares algorithm (the reference);
``kalman``: a Kalman filter of the spin phase with all harmonics;
``spin_acquisition``: initial spin frequency by FFT-peak interpolation (Sec. VII.B);
``metrics``: log-spaced ASD, MC noise floor (``spectra``), Cramér–Rao bound (``crlb``),
NEES and filtered truth (``scores``);
``factory``: an estimator (``ls`` or ``kf``) by name, one acquisition rule for all callers;
``dropouts``: the schedule of intervals in which estimates are lost.
"""

from .base import Estimates, Estimator, SensorLayout
from .batch_ls import BatchLSConfig, BatchLSEstimator, HarmonicFit
from .dropouts import DropoutSchedule
from .equations import (
    elapsed_phase,
    first_harmonic_phase,
    harmonic_design,
    mass_centre,
    spin_rate,
)
from .factory import METHODS, estimator_config, make_estimator
from .fir import Decimator, DelayedDecimator, kaiser_lowpass
from .kalman import KalmanConfig, KalmanEstimator, output_filter_taps
from .metrics import (
    DecadeRatio,
    HarmonicInformation,
    asd_log,
    asd_ratio_by_decade,
    batch_average_floor,
    crlb_from_asd,
    filtered_truth,
    harmonic_information,
    load_speckit,
    mc_noise_floor_asd,
    nees,
    nees_band,
    shortest_record,
    spin_frequency_crlb,
    truth_batch_average,
)
from .polhode import POLHODE_MODES
from .spin_acquisition import (
    SpinFrequencyGuess,
    initial_spin_frequency,
    jacobsen,
    macleod,
    quinn_second,
)

__all__ = [
    "METHODS",
    "POLHODE_MODES",
    "BatchLSConfig",
    "BatchLSEstimator",
    "DecadeRatio",
    "Decimator",
    "DelayedDecimator",
    "DropoutSchedule",
    "Estimates",
    "Estimator",
    "HarmonicFit",
    "HarmonicInformation",
    "KalmanConfig",
    "KalmanEstimator",
    "SensorLayout",
    "SpinFrequencyGuess",
    "asd_log",
    "asd_ratio_by_decade",
    "batch_average_floor",
    "crlb_from_asd",
    "elapsed_phase",
    "estimator_config",
    "filtered_truth",
    "first_harmonic_phase",
    "harmonic_design",
    "harmonic_information",
    "initial_spin_frequency",
    "jacobsen",
    "kaiser_lowpass",
    "load_speckit",
    "macleod",
    "make_estimator",
    "mass_centre",
    "mc_noise_floor_asd",
    "nees",
    "nees_band",
    "output_filter_taps",
    "quinn_second",
    "shortest_record",
    "spin_frequency_crlb",
    "spin_rate",
    "truth_batch_average",
]
