"""The batch least-squares estimator's steps (:mod:`estimators.batch_ls`) as functions over
small state records: p̂ of a batch from the sensors with data, the in-band scale of its
covariance, the phase differencing of Eq. 26–27 with the sensors' unwrapped phases and the
long-baseline fit frequency, and the stated σ of f̂ from consecutive estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from models.sensors import pseudo_inverse

from .equations import elapsed_phase, mass_centre, spin_rate

__all__ = ["BatchCentre", "NoiseScale", "SpinScatter", "UnwrappedPhases", "batch_centre", "learn_noise_scale",
           "phase_rates", "spin_scatter"]


class _RunningLine:
    """Least-squares slope of y(t) for several channels, from running centred sums (Welford)."""

    def __init__(self, channels: int) -> None:
        self.n = 0
        self.mean_t = 0.0
        self.mean_y = np.zeros(channels)
        self.c_tt = 0.0
        self.c_ty = np.zeros(channels)

    def update(self, t: float, y: np.ndarray) -> None:
        self.n += 1
        dt = t - self.mean_t
        self.mean_t += dt / self.n
        dy = y - self.mean_y
        self.mean_y = self.mean_y + dy / self.n
        self.c_tt += dt * (t - self.mean_t)
        self.c_ty = self.c_ty + dt * (y - self.mean_y)

    def slope(self) -> np.ndarray:
        return self.c_ty / self.c_tt


class UnwrappedPhases:
    """The unwrapped phases of the sensors since the first batch with a phase, and the
    running line through them that gives the long-baseline frequency."""

    def __init__(self, phase: np.ndarray, t_ref: float) -> None:
        self.previous = phase
        self.unwrapped = phase.copy()
        self.first_unwrapped = phase.copy()
        self.weight_sum = np.zeros_like(phase)
        self.line = _RunningLine(phase.size)
        self.line.update(0.0, np.zeros_like(phase))
        self.first_time = t_ref
        self.previous_time = t_ref

    def advance(self, advance: np.ndarray, phase: np.ndarray, use: np.ndarray, mean: float, dt: float,
                t_ref: float) -> None:
        """The phases after a batch: ``advance`` (K,) [rad] for the sensors used, the
        consensus ``mean`` [rad/s] for the others (so that their unwrapped phase and the
        long-baseline fit stay consistent and their cycle count is right when their data
        return)."""
        every = bool(use.all())
        if not every:
            advance = np.where(use, advance, mean * dt)
        self.unwrapped = self.unwrapped + advance
        if every:
            self.previous = phase
        else:
            carried = np.mod(self.previous + mean * dt + np.pi, 2.0 * np.pi) - np.pi
            self.previous = np.where(use, phase, carried)
        self.previous_time = t_ref

    def fit_frequency(self, t_ref: float, weight: np.ndarray) -> float:
        """The long-baseline frequency [Hz]: the slope of a straight-line fit to each sensor's
        unwrapped phase over all batches so far (running, centred sums), the sensors weighted
        by their accumulated ``weight`` (SNR² of the batches they were used in)."""
        self.line.update(t_ref - self.first_time, self.unwrapped - self.first_unwrapped)
        self.weight_sum = self.weight_sum + weight
        slope = self.line.slope()
        acc = self.weight_sum > 0
        ws = self.weight_sum
        if not acc.all():
            ws, slope = ws[acc], slope[acc]
        return float(np.sum(ws * slope) / np.sum(ws)) / (2.0 * np.pi)


def phase_rates(track: UnwrappedPhases, phase: np.ndarray, snr: np.ndarray, use: np.ndarray, f_prev: float,
                dt: float) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Eq. 26–27 between the previous batch and this one: the elapsed phase (K,) [rad], the
    inverse-variance (SNR²) weighted mean rate [rad/s] over the sensors ``use``d, its standard
    error [Hz] (the common scale of the variances from the scatter over the sensors), and the
    weights."""
    advance = elapsed_phase(track.previous, phase, f_prev, dt)
    every = bool(use.all())  # the usual batch: no selection to make
    omega = spin_rate(advance if every else advance[use], dt)  # per sensor [rad/s]
    w = snr**2 if every else snr[use] ** 2  # inverse phase variance
    w_sum = np.sum(w)
    mean = float(np.sum(w * omega) / w_sum)
    used = w.size
    if used > 1:
        scatter = np.sum(w * (omega - mean) ** 2) / (used - 1)
        f_std = math.sqrt(scatter / w_sum) / (2.0 * np.pi)
    else:
        f_std = math.sqrt(2.0) / (snr[use][0] * dt) / (2.0 * np.pi)
    return advance, mean, f_std, w


@dataclass(frozen=True)
class SpinScatter:
    """The running moments of consecutive estimates d_i = f̂_i − f̂_{i−1} at the batch cadence."""

    previous: float | None = None  # the last f̂ at the batch cadence [Hz]
    second: float | None = None  # running mean of (d − d̄)² [Hz²]
    excess: float = 0.0  # of (d − d̄)(d' − d̄) + ⅔(d − d̄)², 0 for independent batch phases [Hz²]
    deviation: float | None = None  # the last d − d̄ at the batch cadence [Hz]
    step: float = 0.0  # d̄, the spin-down's step per batch [Hz]
    batches: float = 1.0  # weight of the running means [batches]


def spin_scatter(state: SpinScatter, f_batch: float, cross_std: float, ratio: float,
                 memory_batches: float) -> tuple[SpinScatter, float]:
    """The moments after ``f_batch`` [Hz] and its stated σ [Hz] (module notes of
    :mod:`estimators.batch_ls`); the cross-sensor statement ``cross_std`` is the first
    batch's prior; ``ratio`` the time since the previous batch over the batch length."""
    second = 3.0 * cross_std * cross_std if state.second is None else state.second  # var d = 3σ²
    step, excess, batches = state.step, state.excess, state.batches
    cadence = abs(ratio - 1.0) <= 1e-9
    deviation = None
    if cadence and state.previous is not None:
        deviation = f_batch - state.previous - step  # about d̄ of the batches before
        batches = min(batches + 1.0, memory_batches)
        step += deviation / batches
        second += (deviation * deviation - second) / batches
        if state.deviation is not None:
            excess += (deviation * state.deviation + 2.0 / 3.0 * deviation * deviation - excess) / memory_batches
    state = SpinScatter(previous=f_batch if cadence else None, second=second, excess=excess, deviation=deviation,
                        step=step, batches=batches)
    var = second * min(max(1.0 / 3.0 + excess / second, 1.0 / 3.0), 1.0) if second > 0 else 0.0
    return state, math.sqrt(var) / max(ratio, 1.0)


@dataclass(frozen=True)
class NoiseScale:
    """The in-band scale c of Cov p̂, learnt from the cross-sensor residual."""

    scale: float = 1.0  # [1], the residual statement as one batch's prior
    batches: float = 1.0  # weight of its running mean [batches]


def learn_noise_scale(state: NoiseScale, dev: np.ndarray, var_z0: np.ndarray, hat_squared: np.ndarray,
                      offset_batches: int, memory_batches: float) -> NoiseScale:
    """One batch's cross-sensor residual about the sensors' offsets, ``dev`` (k,) [m], into the
    scale: ``var_z0`` (k,) [m²] the residual statement of the k sensors with data,
    ``hat_squared`` (k, k) the elementwise square of their I − S S†. The offsets' mean over
    ``offset_batches`` batches adds 1/n of the residual's variance to dev's (exact with every
    sensor, to O(1/n) without some)."""
    n = offset_batches
    if n == 0 or dev.size <= 3 or var_z0.min() <= 0.0:
        return state
    inv = 1.0 / var_z0
    sample = float(dev @ (dev * inv)) * n / ((n + 1) * float(hat_squared @ var_z0 @ inv))
    batches = min(state.batches + 1.0, memory_batches)
    return replace(state, scale=state.scale + (sample - state.scale) / batches, batches=batches)


class BatchCentre:
    """p̂ of a batch (3,) [m] with what its covariance and the noise scale need: S† of the
    sensors used (3, k), the cross-sensor residual about the offsets ``dev`` (k,) [m], the
    residual statement ``var_z0`` (k,) [m²] and the square of I − S S† (k, k)."""

    __slots__ = ("dev", "hat_squared", "p", "s_pinv", "var_z0")

    def __init__(self, p: np.ndarray, s_pinv: np.ndarray, dev: np.ndarray, var_z0: np.ndarray,
                 hat_squared: np.ndarray) -> None:
        self.p, self.s_pinv, self.dev, self.var_z0, self.hat_squared = p, s_pinv, dev, var_z0, hat_squared


def batch_centre(z0: np.ndarray, var_z0: np.ndarray, good: np.ndarray, sensor_direction: np.ndarray,
                 s_pinv: np.ndarray, hat_squared: np.ndarray, offset_mean: np.ndarray, t0: float) -> BatchCentre:
    """The MC estimate from the sensors with data in this batch (Eq. 24–25). With all of them
    (``z0`` of every sensor), the cross-sensor residual z0 − S p̂ (the sensors' static
    offsets, which S† ignores) is averaged; without some, that average is taken off the
    others first, so losing a sensor does not step p̂."""
    if good.all():
        p = mass_centre(s_pinv, z0)
        resid0 = z0 - sensor_direction @ p
        return BatchCentre(p, s_pinv, resid0 - offset_mean, var_z0, hat_squared)
    if good.sum() < 3 or np.linalg.matrix_rank(sensor_direction[good]) < 3:
        raise ValueError(f"batch at {t0:g} s: the sensors with data ({int(good.sum())} of "
                         f"{good.size}) do not span 3-D; expected at least 3 independent directions")
    s_used = pseudo_inverse(sensor_direction[good])
    z0_good = z0[good] - offset_mean[good]
    p = mass_centre(s_used, z0_good)
    hat = np.eye(s_used.shape[1]) - sensor_direction[good] @ s_used
    return BatchCentre(p, s_used, z0_good - sensor_direction[good] @ p, var_z0[good], hat * hat)
