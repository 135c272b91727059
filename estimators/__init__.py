"""Estimators of the test-mass mass centre and spin (paper Sec. VII).

``base``: the contract every estimator keeps (:class:`Estimator`) and the one estimates type
(:class:`Estimates`); ``equations``: the paper's Eq. 22–28 as pure functions;
``batch_ls``: the paper's batch least-squares algorithm (the reference);
``kalman``: a Kalman filter of the spin phase with all harmonics;
``spectral``: initial spin frequency by FFT-peak interpolation (Sec. VII.B);
``metrics``: log-spaced ASD, MC noise floor, Cramér–Rao bound, NEES;
``factory``: an estimator (``ls`` or ``kf``) by name, one acquisition rule for all callers;
``dropouts``: the schedule of intervals in which estimates are lost.
"""

from .base import Estimates, Estimator
from .batch_ls import BatchLSConfig, BatchLSEstimator
from .dropouts import DropoutSchedule
from .equations import (
                        elapsed_phase,
                        first_harmonic_phase,
                        harmonic_design,
                        mass_centre,
                        sensor_pseudo_inverse,
                        spin_rate,
)
from .factory import METHODS, estimator_config, make_estimator
from .kalman import KalmanConfig, KalmanEstimator, output_filter_taps
from .metrics import (
                        asd_log,
                        asd_ratio_by_decade,
                        crlb_from_asd,
                        mc_noise_floor_asd,
                        spin_frequency_crlb,
)
from .spectral import SpinFrequencyGuess, initial_spin_frequency

__all__ = [
    "METHODS",
    "BatchLSConfig",
    "BatchLSEstimator",
    "DropoutSchedule",
    "Estimates",
    "Estimator",
    "KalmanConfig",
    "KalmanEstimator",
    "SpinFrequencyGuess",
    "asd_log",
    "asd_ratio_by_decade",
    "crlb_from_asd",
    "elapsed_phase",
    "estimator_config",
    "first_harmonic_phase",
    "harmonic_design",
    "initial_spin_frequency",
    "make_estimator",
    "mass_centre",
    "mc_noise_floor_asd",
    "output_filter_taps",
    "sensor_pseudo_inverse",
    "spin_frequency_crlb",
    "spin_rate",
]
