"""The two phases of the polhode stage (:mod:`estimators.polhode`, step 2), as pure functions.

φ_s(t) = 2π f_s0 t + ε_s and φ_p(t) = 2π f_p0 t + ε_p: exact references of integer cycles
(:func:`models.phase.wrapped_phase`), zero at the acquisition's centre, and a Kalman filter
(filterpy's ``predict`` / ``update``) on [ε, δω, ω̇] of each phase, without process noise,
so that its state is the weighted least-squares fit of the phase measurements with the
acquisition's prior. A block's measurement is the least-squares (δ_s, δ_p) of its residual
phasors: for a phase error (δ_s, δ_p) the residual of line (n, j) is i(nδ_s + jδ_p) c_nj.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
from filterpy.kalman import predict, update

from models.phase import wrapped_phase

__all__ = ["InnovationScale", "PhaseMeasurement", "PhaseReference", "PhaseTrack", "RotationBasis",
           "block_phases", "block_time", "initial_track", "measure_phases", "phase_reference", "predict_track",
           "rotation_basis", "rotation_projection", "solve_normal", "transition", "update_track"]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class PhaseReference:
    """The phases' exact references: φ(i) = 2π(rate·i + offset) at sample i, zero at the
    acquisition's centre (sample ``(acquisition_samples − 1)/2``, time ``t_ref``)."""

    sample_rate: float  # fs [Hz]
    block_samples: int  # M [1]
    spin_frequency: float  # f_s0 [Hz]
    polhode_frequency: float  # f_p0 [Hz]
    rate_s: float  # f_s0/fs [cycles per sample]
    rate_p: float  # f_p0/fs [cycles per sample]
    offset_s: float  # [cycles]
    offset_p: float  # [cycles]
    t_ref: float  # the acquisition's centre [s]


def phase_reference(spin_frequency: float, polhode_frequency: float, sample_rate: float, acquisition_samples: int,
                    block_samples: int) -> PhaseReference:
    """The references of both phases, zero at the acquisition's centre."""
    fs = float(sample_rate)
    rate_s, rate_p = spin_frequency / fs, polhode_frequency / fs
    i_ref = 0.5 * (acquisition_samples - 1)
    return PhaseReference(sample_rate=fs, block_samples=block_samples, spin_frequency=spin_frequency,
                          polhode_frequency=polhode_frequency, rate_s=rate_s, rate_p=rate_p,
                          offset_s=-math.fmod(rate_s * i_ref, 1.0), offset_p=-math.fmod(rate_p * i_ref, 1.0),
                          t_ref=i_ref / fs)


def block_time(ref: PhaseReference, i0: int) -> float:
    """Centre of the block starting at sample ``i0``, from the acquisition's centre [s]."""
    return (i0 + 0.5 * (ref.block_samples - 1)) / ref.sample_rate - ref.t_ref


def block_phases(ref: PhaseReference, i0: int, x: np.ndarray) -> tuple[float, float, float, float]:
    """Centre phases and per-sample steps (c_s, d_s, c_p, d_p) of the block starting at
    ``i0`` for the state ``x`` (6,) [rad]."""
    half = 0.5 * (ref.block_samples - 1)
    c_s = float(wrapped_phase(np.array([i0]), ref.rate_s, offset=ref.offset_s)[0]) \
        + _TWO_PI * ref.rate_s * half + x[0]
    c_p = float(wrapped_phase(np.array([i0]), ref.rate_p, offset=ref.offset_p)[0]) \
        + _TWO_PI * ref.rate_p * half + x[3]
    fs = ref.sample_rate
    return c_s, _TWO_PI * ref.rate_s + x[1] / fs, c_p, _TWO_PI * ref.rate_p + x[4] / fs


def _kinematics(dt: float) -> np.ndarray:
    """F over ``dt`` of one phase's [ε, δω, ω̇] (constant acceleration)."""
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def transition(dt: float) -> np.ndarray:
    """F over ``dt`` [s] of both phases' [ε_s, δω_s, ω̇_s, ε_p, δω_p, ω̇_p] (block diagonal)."""
    f = np.zeros((6, 6))
    f[:3, :3] = f[3:, 3:] = _kinematics(dt)
    return f


_H = np.zeros((2, 6))
_H[0, 0] = _H[1, 3] = 1.0  # the phases ε_s, ε_p are measured


@dataclass(frozen=True)
class PhaseTrack:
    """The Kalman filter's state on [ε_s, δω_s, ω̇_s, ε_p, δω_p, ω̇_p] (rad, rad/s, rad/s²)."""

    x: np.ndarray  # (6, 1)
    P: np.ndarray  # (6, 6)
    time: float  # of the state, from the acquisition's centre [s]


def initial_track(spin_std: float, polhode_std: float, ref: PhaseReference, drift_prior: float,
                  acquisition_samples: int) -> PhaseTrack:
    """The acquisition's prior at its centre (t = 0), where the phases are zero.

    The first block is predicted from there, so that its phases carry the frequency prior's
    spread over the time between. f_p ∝ f_s (Eq. 3–4, θ_p fixed): a drift of the spin
    drifts the polhode by f_p/f_s of it.
    """
    sd = _TWO_PI * drift_prior
    sd_p = sd * ref.polhode_frequency / ref.spin_frequency
    p = np.diag([1e-8, (_TWO_PI * 3.0 * spin_std) ** 2, sd * sd,
                 1e-6, (_TWO_PI * 3.0 * polhode_std + 0.01 / acquisition_samples * ref.sample_rate) ** 2,
                 sd_p * sd_p])
    return PhaseTrack(x=np.zeros((6, 1)), P=p, time=0.0)


def predict_track(track: PhaseTrack, t: float) -> PhaseTrack:
    """The state predicted to time ``t`` [s] (no process noise)."""
    x, p = predict(track.x, track.P, F=transition(t - track.time), Q=np.zeros((6, 6)))
    return PhaseTrack(x=x, P=p, time=t)


def update_track(track: PhaseTrack, measurement: np.ndarray, r: np.ndarray) -> PhaseTrack:
    """The state after the phase measurement (2, 1) [rad] of covariance ``r`` (2, 2) [rad²]."""
    x, p = update(track.x, track.P, measurement, r, _H)
    return PhaseTrack(x=x, P=p, time=track.time)


class RotationBasis(NamedTuple):
    """The phasors' derivatives by the two phases, i n c and i j c (lines, 2j+1, K) [m], and the
    weight of each phasor, M·gain/σ² where it is measured (0 elsewhere) [1/m²]."""

    weight: np.ndarray
    spin: np.ndarray
    polhode: np.ndarray


def rotation_basis(coef: np.ndarray, n: np.ndarray, j: np.ndarray, measured: np.ndarray, gain: np.ndarray,
                   sigma2: np.ndarray, block_samples: int) -> RotationBasis:
    """The basis of a common rotation (n δ_s + j δ_p) of the lines ``coef`` (lines, 2j+1, K),
    ``measured`` (lines, 2j+1, K) where a phasor is learnable and its sensor complete."""
    va, vb = 1j * n[..., None] * coef, 1j * j[..., None] * coef
    w = np.where(measured, block_samples * gain[..., None] / sigma2[None, None, :], 0.0)
    return RotationBasis(w, va, vb)


def rotation_projection(basis: RotationBasis, y: np.ndarray) -> np.ndarray:
    """The weighted projections Σ w Re(ūᴴ y) of ``y`` on both rotations (2,)."""
    w = basis.weight
    return np.array([np.sum(w * (np.conj(u) * y).real) for u in (basis.spin, basis.polhode)])


class PhaseMeasurement(NamedTuple):
    """A block's phase measurement: the phase errors (δ_s, δ_p) (2,) [rad], the Cholesky
    factor of the normal matrix (:func:`scipy.linalg.cho_factor`, for :func:`solve_normal`)
    and the stated covariance ``r`` (2, 2) [rad²]."""

    delta: np.ndarray
    factor: tuple[np.ndarray, bool]
    r: np.ndarray


def solve_normal(measurement: PhaseMeasurement, y: np.ndarray) -> np.ndarray:
    """N⁻¹ y for the measurement's normal matrix N and ``y`` (2,) or (2, n)."""
    return scipy.linalg.cho_solve(measurement.factor, y)


def measure_phases(basis: RotationBasis, phasors: np.ndarray) -> PhaseMeasurement | None:
    """The least-squares (δ_s, δ_p) of the residual ``phasors`` ≈ i(n δ_s + j δ_p) c; None when
    the normal matrix is not positive definite.

    The stated covariance is the inverse normal matrix times the fit's χ²/dof when above 1
    (Birge ratio): lines not yet learnt, or leaking into a neighbour within the block, make
    the phasors scatter more than their noise, and the measurement is then worth less.
    """
    w, va, vb = basis
    normal = np.array([[np.sum(w * (np.conj(u) * v).real) for v in (va, vb)] for u in (va, vb)])
    rhs = rotation_projection(basis, phasors)
    if not np.all(np.isfinite(normal)):
        return None
    try:
        factor = scipy.linalg.cho_factor(normal)
    except np.linalg.LinAlgError:  # not positive definite: no phase information
        return None
    delta = scipy.linalg.cho_solve(factor, rhs)
    cov = scipy.linalg.cho_solve(factor, np.eye(2))
    fit = phasors - va * delta[0] - vb * delta[1]
    terms = 2 * int(np.count_nonzero(w))
    chi2 = float(np.sum(w * np.abs(fit) ** 2)) / max(terms - 2, 1)
    return PhaseMeasurement(delta, factor, cov * max(1.0, chi2))


class InnovationScale:
    """By how much a filter's normalised innovations u_k (unit variance, uncorrelated if its
    measurement model holds) exceed that model: their long-run variance by batch means,
    λ = max(1, mean over batches of (Σ_batch u)² / b), batches of b = ⌊√n⌋ of the n so far
    (the batch-means rule: b grows without bound and n/b too, so correlations shorter than
    a batch are counted, and a persistent bias as well, since the mean square is taken
    about zero). A state that is a weighted sum of the measurements, with weights smooth
    over a batch, has its variance scaled by about λ when the excess is uniform in time."""

    def __init__(self) -> None:
        self._cumulative = np.zeros(64)  # Σ_{i<k} u_i at index k
        self.count = 0

    def add(self, u: float) -> None:
        if self.count + 1 >= self._cumulative.size:
            self._cumulative = np.concatenate([self._cumulative, np.zeros(self._cumulative.size)])
        self._cumulative[self.count + 1] = self._cumulative[self.count] + u
        self.count += 1

    def factor(self) -> float:
        """λ [1]; 1 before the first innovation."""
        n = self.count
        if n == 0:
            return 1.0
        b = math.isqrt(n)
        groups = n // b
        sums = np.diff(self._cumulative[: groups * b + 1 : b])
        return max(1.0, float(sums @ sums) / (groups * b))
