"""The Kalman estimator's block steps as pure functions (:mod:`estimators.kalman`): the phase
measurement from a block's harmonic phasors, the learning of each harmonic's noise, the
template update that keeps the common rotation, the acquisition's white levels and prior,
and the output rows of the blocks collected.

Shapes: N harmonics, K sensors; template rows (α_1 … α_N, β_1 … β_N), so (2N, K).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from models.phase import wrapped_phase

from ._mc_noise import mc_positions

__all__ = ["BlockRow", "HarmonicNoise", "PhaseInnovation", "TemplateNormals", "initial_covariance", "keep_rotation",
           "learn_harmonic_noise", "noise_weight", "phase_innovation", "row_arrays", "white_levels"]

_TWO_PI = 2.0 * math.pi


class BlockRow(NamedTuple):
    """The FIR outputs of one block with the filter state they are reported with."""

    centres: np.ndarray  # (r,) global sample index of each output
    z0: np.ndarray  # (r, K) z_0 [m]
    t_block: float  # block centre, since the first sample [s]
    x: np.ndarray  # (3,) filter state [θ, δω, ω̇] after the block
    p: np.ndarray  # (3, 3) its covariance
    drift_probability: float  # [1]
    scale: float  # in-band noise scale [1]
    offsets: np.ndarray  # (K,) static sensor offsets [m]
    band_var: np.ndarray  # (K,) relative in-band noise [m²]
    attitude: list[np.ndarray] | None = None  # (r, 3) tilt [rad], its (3, 3) covariance and (3,) std


class PhaseInnovation(NamedTuple):
    """A block's residual phasors ρ = Xᵀz̃ − G̃c (2N, K), G̃ c_D (2N, K), and the sums
    Σ c_Dᵀ W ρ and Σ c_Dᵀ W G̃ c_D over the sensors measured (δθ = num/den, R = 1/den)."""

    rho: np.ndarray
    g_cd: np.ndarray
    num: float
    den: float


def phase_innovation(rhs: np.ndarray, gram: np.ndarray, coef: np.ndarray, c_d: np.ndarray, weight: np.ndarray,
                     good: np.ndarray, complete: bool) -> PhaseInnovation:
    """The weighted least-squares phase error of a block from its phasors ``rhs`` (2N, K),
    Gram ``gram`` (2N, 2N), template ``coef`` and its derivative ``c_d`` (2N, K), weights
    ``weight`` (2N, K) [1/m²]; the sensors ``good`` only (all when ``complete``)."""
    rho = rhs - gram @ coef
    g_cd = gram @ c_d
    w_cd = weight * c_d
    if complete:  # sums over all elements: what np.sum computes, without its wrapper
        num = np.add.reduce(w_cd * rho, axis=None)
        den = np.add.reduce(w_cd * g_cd, axis=None)
    else:
        num = np.add.reduce(np.where(good[None, :], w_cd * rho, 0.0), axis=None)
        den = np.add.reduce(np.where(good[None, :], w_cd * g_cd, 0.0), axis=None)
    return PhaseInnovation(rho, g_cd, num, den)


class HarmonicNoise(NamedTuple):
    """The noise of each harmonic and sensor, learnt from the residual phasors."""

    mean: np.ndarray  # (2N, K) mean residual phasor
    var: np.ndarray  # (N, K) variance per sample [m²]
    count: np.ndarray  # (N, K) blocks learnt, the prior's weight among them [1]


def noise_weight(var: np.ndarray) -> np.ndarray:
    """The weights 1/σ² (2N, K) [1/m²] of the cos and sin rows of the noise ``var`` (N, K)."""
    return 1.0 / np.concatenate([var, var])


def learn_harmonic_noise(noise: HarmonicNoise, resid: np.ndarray, good: np.ndarray, complete: bool,
                         memory_blocks: float, block_samples: int) -> HarmonicNoise:
    """The noise after a block's phase-corrected phasors ``resid`` (2N, K), gain
    1/min(blocks + 1, ``memory_blocks``): a running mean, then an exponential memory; the
    sensors ``good`` only (all when ``complete``)."""
    n = noise.var.shape[0]
    scale = 0.5 * block_samples
    count = noise.count
    gain = 1.0 / np.minimum(count + 1.0, memory_blocks)
    gain2 = np.concatenate([gain, gain])
    dev = resid - noise.mean
    power = 0.5 * (dev[:n] ** 2 + dev[n:] ** 2) / scale
    new = (1.0 - gain) * noise.var + gain * power
    if complete:  # every sensor learns
        return HarmonicNoise(noise.mean + gain2 * dev, new, count + 1.0)
    return HarmonicNoise(np.where(good[None, :], noise.mean + gain2 * dev, noise.mean),
                         np.where(good[None, :], new, noise.var), np.where(good[None, :], count + 1.0, count))


class TemplateNormals:
    """The template's normal equations Σ_b G̃_b c = Σ_b X_bᵀ z̃_b over the blocks (2N, 2N) and
    (2N, K), with the Gram of the blocks each sensor missed (taken off its own solve)."""

    def __init__(self, n_harmonics: int, n_sensors: int) -> None:
        self.gram = np.zeros((2 * n_harmonics, 2 * n_harmonics), order="F")  # as each G̃ is: the sums run contiguous
        self.rhs = np.zeros((2 * n_harmonics, n_sensors))
        self.missing: dict[int, np.ndarray] = {}

    def add(self, gram: np.ndarray, rhs: np.ndarray, good: np.ndarray) -> None:
        """A block's Gram G̃ and phasors Xᵀz̃, the sensors not ``good`` left out of theirs."""
        self.gram += gram
        if good.all():
            self.rhs += rhs
            return
        for j in np.flatnonzero(~good):
            self.missing[j] = self.missing.get(j, 0.0) + gram
        self.rhs += np.where(good[None, :], rhs, 0.0)

    def solve(self) -> np.ndarray | None:
        """The template (2N, K); None when the equations are singular."""
        coef = np.zeros(self.rhs.shape)
        try:
            coef[:] = np.linalg.solve(self.gram, self.rhs)
            for j, missing in self.missing.items():
                coef[:, j] = np.linalg.solve(self.gram - missing, self.rhs[:, j])
        except np.linalg.LinAlgError:
            return None
        return coef

    def clear(self) -> None:
        """No block learnt (the arrays kept, zeroed)."""
        self.gram[:] = 0.0
        self.rhs[:] = 0.0
        self.missing = {}


def keep_rotation(old: np.ndarray, new: np.ndarray, c_d: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The re-solved template ``new`` with the common phase rotation (along ``c_d``, in the
    metric ``weight``) of ``old``: the filter's own phase errors are not learnt."""
    change = new - old
    vv = float(np.sum(weight * c_d * c_d))
    if vv > 0:
        change -= c_d * (float(np.sum(weight * c_d * change)) / vv)
    return old + change


def white_levels(resid: np.ndarray, count: np.ndarray, dof: int) -> np.ndarray:
    """Per-sample noise variance (K,) [m²] from the summed squared residuals ``resid`` of
    ``count`` blocks of ``dof`` degrees of freedom each; a sensor without any gets the largest
    level of the others (1 when none has one)."""
    sigma2 = resid / np.maximum(count * dof, 1)
    return np.where(sigma2 > 0, sigma2, np.nanmax(sigma2[sigma2 > 0]) if np.any(sigma2 > 0) else 1.0)


def initial_covariance(frequency_std: float, acquisition_duration: float, drift_prior: float) -> np.ndarray:
    """The filters' prior on [θ, δω, ω̇] (3, 3): 3σ of the acquisition's frequency, held over
    the acquisition, and the drift prior [Hz/s]."""
    sw = _TWO_PI * frequency_std * 3.0
    return np.diag([(sw * acquisition_duration) ** 2 + 1e-6, sw**2, (_TWO_PI * drift_prior) ** 2])


def row_arrays(parts: list[BlockRow], *, frequency0: float, rate: float, ref_offset: float, sample_rate: float,
               s_pinv: np.ndarray, sensor_direction: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The output rows of the blocks collected: data times [s] since the first sample, p̂
    (r, 3) [m] and its covariance (r, 3, 3) [m²], the spin frequency and its σ [Hz] at each
    row from the state after its block, and the extras ``z0``, ``spin_drift``,
    ``spin_drift_std``, ``drift_probability``, ``spin_phase``."""
    counts = [c.centres.size for c in parts]
    centres = np.concatenate([c.centres for c in parts])
    z0 = np.concatenate([c.z0 for c in parts])
    t_block = np.repeat([c.t_block for c in parts], counts)
    x = np.repeat(np.array([c.x for c in parts]), counts, axis=0)
    p = np.repeat(np.array([c.p for c in parts]), counts, axis=0)
    drift_prob = np.repeat([c.drift_probability for c in parts], counts)
    scale = np.repeat([c.scale for c in parts], counts)
    offsets = np.repeat(np.array([c.offsets for c in parts]), counts, axis=0)
    band_var = np.repeat(np.array([c.band_var for c in parts]), counts, axis=0)
    rows = centres.size
    t_data = centres / sample_rate
    dt = t_data - t_block
    # Frequency at each row time and its variance, from the state after the block.
    h = np.stack([np.zeros(rows), np.ones(rows), dt], axis=1) / _TWO_PI
    f = frequency0 + np.einsum("ri,ri->r", h, x)
    f_var = np.einsum("ri,rij,rj->r", h, p, h)
    phase = wrapped_phase(centres, rate, offset=ref_offset) + (x[:, 0] + x[:, 1] * dt + 0.5 * x[:, 2] * dt * dt)
    phase = np.mod(phase + math.pi, _TWO_PI) - math.pi
    # MC position (Eq. 24-25) from the sensors with data.
    p_hat, p_cov = mc_positions(z0, s_pinv, sensor_direction, scale, band_var, offsets)
    extras = {"z0": z0, "spin_drift": x[:, 2] / _TWO_PI,
              "spin_drift_std": np.sqrt(np.maximum(p[:, 2, 2], 0.0)) / _TWO_PI,
              "drift_probability": drift_prob, "spin_phase": phase}
    if parts[0].attitude is not None:
        extras["attitude"] = np.concatenate([c.attitude[0] for c in parts])
        extras["attitude_covariance"] = np.repeat(np.array([c.attitude[1] for c in parts]), counts, axis=0)
        extras["attitude_std"] = np.repeat(np.array([c.attitude[2] for c in parts]), counts, axis=0)
    return t_data, p_hat, p_cov, f, np.sqrt(np.maximum(f_var, 0.0)), extras
