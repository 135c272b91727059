"""The paper's equations of Sec. VII as pure functions, one each (Sun et al.).

The estimators (:mod:`estimators.batch_ls`, :mod:`estimators.kalman`) call these; nothing
here keeps state. Angles in radians, times in seconds, lengths in metres.

Departure from the paper, stated once: Eq. 28 writes the spin phase as arctan(−A_1/B_1).
With the sign convention of Eq. 20 (z ∝ −H_1 e^{−iφ_s} + c.c.) that angle decreases as φ_s
grows; :func:`first_harmonic_phase` returns its negative, −atan2(−A_1, B_1), a phase that
advances with φ_s (plus a constant of the sensor, which cancels in Eq. 26). atan2 rather
than arctan keeps the quadrant, so the phase is defined on the whole circle.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "elapsed_phase",
    "first_harmonic_phase",
    "harmonic_design",
    "mass_centre",
    "spin_rate",
]

_TWO_PI = 2.0 * math.pi


def harmonic_design(n_samples: int, sample_rate: float, frequency: float, n_harmonics: int,
                    reference: float) -> np.ndarray:
    """Design matrix of the harmonic fit of Eq. 22: columns 1, cos(nφ), sin(nφ), n = 1 … N.

    z^k ≈ z_0^k + Σ_n A_n^k cos(nφ_s) + B_n^k sin(nφ_s) with φ_s = 2π f (t − t_ref); the
    least-squares solution of X c = z gives c = (z_0, A_1 … A_N, B_1 … B_N).

    Parameters
    ----------
    n_samples : int
        Samples in the batch M [1].
    sample_rate : float
        fs [Hz].
    frequency : float
        Spin frequency of the fit [Hz].
    n_harmonics : int
        N [1].
    reference : float
        Time of φ = 0 after the batch's first sample [s].

    Returns
    -------
    numpy.ndarray
        ``(M, 2N + 1)``: column 0 the constant, then cos for n = 1…N, then sin for n = 1…N.

    References
    ----------
    Sun et al., Eq. 22.
    """
    tau = np.arange(n_samples) / sample_rate - reference
    # Phase in cycles reduced before multiplying by n keeps n·φ exact enough for N ~ 100.
    cycles = frequency * tau
    n = np.arange(1, n_harmonics + 1)
    arg = 2.0 * np.pi * np.outer(cycles, n)
    return np.hstack([np.ones((n_samples, 1)), np.cos(arg), np.sin(arg)])


def mass_centre(s_pinv: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """The MC estimate p̂ = S† z of Eq. 25 from the zero-frequency components z_0^k.

    Parameters
    ----------
    s_pinv : numpy.ndarray
        ``(3, K)`` S† (:func:`models.sensors.pseudo_inverse`).
    z0 : numpy.ndarray
        ``(K,)`` z_0^k [m] (Eq. 23: p·ŝ^k + c^k).

    Returns
    -------
    numpy.ndarray
        ``(3,)`` p̂ [m].

    References
    ----------
    Sun et al., Eq. 23–25.
    """
    return s_pinv @ z0


def first_harmonic_phase(a1: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Spin phase of each sensor from its fitted first harmonic (Eq. 28), signed so that it
    advances with φ_s (see the module notes).

    Parameters
    ----------
    a1, b1 : numpy.ndarray
        ``(K,)`` A_1^k and B_1^k of Eq. 22 at the phase reference [m].

    Returns
    -------
    numpy.ndarray
        ``(K,)`` −atan2(−A_1^k, B_1^k) in (−π, π] [rad].

    References
    ----------
    Sun et al., Eq. 28.
    """
    return -np.arctan2(-a1, b1)


def elapsed_phase(phase_1: np.ndarray, phase_2: np.ndarray, frequency: float, dt: float) -> np.ndarray:
    """Elapsed phase φ_2 − φ_1 + 2πn between two times of Eq. 26, the integer cycle count n
    from a prior spin frequency.

    n is the whole number of cycles that brings the wrapped difference nearest to the
    prior's advance 2π f Δt; it is right while |f − f_s| Δt < 1/2 (the paper's condition
    "known to better than 1/(t_2 − t_1)", halved for a rounding to the nearest integer).

    Parameters
    ----------
    phase_1, phase_2 : numpy.ndarray
        ``(K,)`` wrapped phases at t_1 and t_2 [rad].
    frequency : float
        Prior spin frequency [Hz].
    dt : float
        t_2 − t_1 [s].

    Returns
    -------
    numpy.ndarray
        ``(K,)`` ω_s (t_2 − t_1) [rad].

    References
    ----------
    Sun et al., Eq. 26.
    """
    predicted = _TWO_PI * frequency * dt
    step = phase_2 - phase_1
    cycles = np.round((predicted - step) / _TWO_PI)
    return step + _TWO_PI * cycles


def spin_rate(advance: np.ndarray, dt: float) -> np.ndarray:
    """The spin-rate estimate ω̂_s = (φ_2 − φ_1 + 2πn)/(t_2 − t_1) of Eq. 27.

    Parameters
    ----------
    advance : numpy.ndarray
        Elapsed phases (:func:`elapsed_phase`) [rad].
    dt : float
        t_2 − t_1 [s].

    Returns
    -------
    numpy.ndarray
        ω̂_s per entry [rad/s].

    References
    ----------
    Sun et al., Eq. 27.
    """
    return advance / dt
