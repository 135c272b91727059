"""The attitude stage of the Kalman estimator: the housing's tilt read from the spin
harmonics, and its systematic (paper Sec. V.B, Eq. 16–18) taken out of the harmonic model
and of the MC.

A small rotation α of the housing (the sensors' directions move by α × ŝ^k) moves every
sensor's longitude φ^k and latitude θ^k on the spinning shape. With the spin axis ŝ (of the
estimator's phase, right-handed; :func:`spin_axis`) the layout gives both, per unit
rotation about an axis e (:class:`TiltGeometry`):

    δφ^k = e·(ŝ − cos θ^k ŝ^k) / sin²θ^k,   δθ^k = −e·(ŝ^k × ŝ) / sin θ^k.

A sensor's template T^k depends on φ^k − φ (the body turns under it), so the longitude
part of a rotation is −δφ^k ∂T^k/∂φ: known from the template alone, which fixes the tilt's
scale. The latitude part δθ^k Λ^k(φ), Λ^k = ∂T^k/∂θ, is a property of the shape, learnt
from the data (:meth:`AttitudeStage.update`): the whitened residual phasors of the latest
blocks carry the two tilts' signature as the leading pair of their second moment (the
common phase, which the phase filter takes, projected out), mixed by an unknown 2×2 matrix
and a common-phase part; the known longitude part of every sensor fixes both. A rotation
about ŝ shifts every longitude alike: it is the spin phase, kept only as the phase jitter
within a block.

Per sample the residual of the K sensors (the low-frequency subspace projected out, so the
MC motion does not enter) is fitted by the three rotations' gradients, weights 1/σ_k²;
the normal equations, smoothed by a low-pass (a local least-squares fit, streamed across
blocks, so the samples leave the stage half its length late), give α̂(t). Its modulation
of the harmonics is subtracted from the residual the MC is read from, which removes the
tilt's lines aliased onto the MC band (a tilt at n f_s ± f moves harmonic n's line to f),
and α̂(t) goes through the MC's own output filter into the rows.

The zonal (n = 0) part of the shape does not turn with the spin: a tilt moves each sensor's
constant by d^k δθ^k, part of it along the MC directions. The K scalars d^k are learnt from
the cross-sensor residual (I − S S†) z_0, in which the MC motion does not enter
(:meth:`AttitudeStage.correct_rows`), and d^k δθ^k is taken off z_0 before p̂ = S† z_0.
The one combination the residual cannot see, d^k ∝ sin θ^k, is the MC offset along the
spin axis, whose tilt response b ŝ × α is an MC shift: it stays in p̂.

Nothing changes before the learnt signature stands above the noise (:attr:`AttitudeStage.
calibrated`); :class:`AttitudePath` runs the stage in an estimator's MC path from the start
(``"on"``) or from then (``"auto"``, which without a tilt leaves the estimates as they are).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .fir import Decimator, kaiser_lowpass

__all__ = ["AttitudePath", "AttitudeStage", "TiltGeometry", "attitude_stage", "ridge_inverse", "smoothing_taps",
           "spin_axis"]

_CALIBRATION_BLOCKS = 10  # blocks of phasors before the latitude template is derived, at least
_CALIBRATION_SECONDS = 10.0  # and seconds of them
_SIGNATURE_MISFIT = 5.0  # largest misfit of the longitude condition, relative to the longitude part
_RESTART_CHANGE = 0.3  # relative change of the latitude template that restarts the zonal response
_ZONAL_MEMORY = 1000  # rows: the zonal response's exponential memory (100 s of the Kalman filter's rows)
_WINDOW_BLOCKS = 300  # latest blocks whose phasors the derivation uses
_RECALIBRATE_EVERY = 3  # template updates between derivations once the window has filled
_RIDGE = 1e-9  # relative ridge of the per-sample normal equations
_ZONAL_ROWS = 100  # rows (10 s of the Kalman filter's) learnt before the zonal response is applied
_ZONAL_EVERY = 10  # calls between re-solves of the zonal response, once it is applied
_SMOOTH_ATTENUATION = 30.0  # dB, of the per-sample fit's low-pass
_SMOOTH_STOP = 2.5  # its stop band from this times its pass band's edge


def spin_axis(first_cos: np.ndarray, first_sin: np.ndarray, s_pinv: np.ndarray) -> np.ndarray:
    """The spin axis ŝ (3,) [1] of a template's first harmonic (cos and sin rows, (K,)):
    the MC's offset across the spin axis turns in the plane its two phasors span,
    S†a × S†b, right-handed with the phase."""
    axis = np.cross(s_pinv @ first_cos, s_pinv @ first_sin)
    norm = float(np.linalg.norm(axis))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError("attitude: the first harmonic gives no spin axis (no MC offset across it)")
    return axis / norm


@dataclass(frozen=True)
class TiltGeometry:
    """The rotation axes (columns e_1, e_2 ⊥ ŝ, then ŝ) and each sensor's longitude and
    latitude change per unit rotation about them, ``lon`` and ``lat`` (K, 3) [1]."""

    axes: np.ndarray
    lon: np.ndarray
    lat: np.ndarray

    @classmethod
    def of(cls, sensor_direction: np.ndarray, axis: np.ndarray) -> TiltGeometry:
        s = np.asarray(sensor_direction, dtype=float)
        a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        helper = np.eye(3)[int(np.argmin(np.abs(a)))]
        e1 = np.cross(a, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        axes = np.column_stack([e1, e2, a])
        cos = s @ a
        sin2 = np.maximum(1.0 - cos**2, 1e-12)
        lon = ((a[None, :] - cos[:, None] * s) / sin2[:, None]) @ axes
        lat = -(np.cross(s, a) / np.sqrt(sin2)[:, None]) @ axes
        return cls(axes, lon, lat)


class AttitudeStage:
    """The streaming attitude stage of one estimator (see the module notes).

    Parameters
    ----------
    geometry : TiltGeometry
    sensor_direction : numpy.ndarray
        ŝ^k (K, 3) [1].
    n_harmonics : int
    taps : numpy.ndarray
        The smoothing low-pass of the per-sample normal equations (odd length, unit sum).
    zonal_rows : int
        Rows learnt before the zonal response is taken off [1].
    step : int
        Samples between the solves of the smoothed fit, linear between [1].
    min_blocks : int
        Blocks of phasors before the latitude template is first derived [1].
    zonal_memory : int
        Rows of the zonal response's exponential memory [1].
    restart_change : float
        Relative change of the latitude template between derivations that restarts the
        zonal response [1] (inf: never).
    """

    def __init__(self, geometry: TiltGeometry, sensor_direction: np.ndarray, n_harmonics: int, taps: np.ndarray,
                 zonal_rows: int = _ZONAL_ROWS, step: int = 1, min_blocks: int = _CALIBRATION_BLOCKS,
                 zonal_memory: int = _ZONAL_MEMORY, restart_change: float = _RESTART_CHANGE) -> None:
        self.geometry = geometry
        n2, k = 2 * n_harmonics, sensor_direction.shape[0]
        self.latitude = np.zeros((n2, k))  # Λ^k, as the template (2N, K)
        self._min_blocks = max(_CALIBRATION_BLOCKS, int(min_blocks))
        self._phasors: deque[np.ndarray] = deque(maxlen=max(_WINDOW_BLOCKS, 3 * self._min_blocks))  # whitened
        self._mixing: np.ndarray | None = None  # M and κ of the last derivation (6,)
        self._updates = 0
        self.taps = np.asarray(taps, dtype=float)
        self.half = (self.taps.size - 1) // 2
        self.step = max(1, step)  # samples between the per-sample fit's solves
        self._tail_ab = np.zeros((2 * self.half, 12))  # normal equations of the samples before
        self._pending_u = np.zeros((self.half, k))  # residuals still waiting for their α̂
        self._pending_v = np.zeros((self.half, 3 * k))  # and their gradients
        self._before = self.half  # samples still to come out that precede the record
        self._zonal_gram = np.zeros((2 * k, 2 * k))
        self._zonal_rhs = np.zeros(2 * k)
        self._zonal_rows = 0
        self._residual_map = np.eye(k) - sensor_direction @ np.linalg.pinv(sensor_direction)  # I − S S†
        self._zonal_min = int(zonal_rows)
        self._zonal_memory = float(zonal_memory)
        self._restart = float(restart_change)
        self._zonal_updates = 0
        self.zonal = np.zeros(k)  # d^k: each sensor's zonal term per rad of its latitude [m/rad]
        self.information = np.zeros((3, 3))  # mean per-sample A of the last block [1/rad²]

    @property
    def calibrated(self) -> bool:
        """Whether the latitude template has been derived (the tilt is to scale): before,
        the stage reports its longitude-only α̂ and changes nothing else."""
        return self._mixing is not None

    # ------------------------------------------------------------------ harmonic model
    def gradients(self, coef_d: np.ndarray) -> np.ndarray:
        """The three rotations' coefficients (2N, 3K) for a template's derivative ``coef_d``
        (2N, K): −δφ^k ∂T/∂φ + δθ^k Λ^k per axis, axis-major."""
        g = self.geometry
        return np.hstack([-coef_d * g.lon[:, a] + self.latitude * g.lat[:, a] for a in range(3)])

    def normal_equations(self, values: np.ndarray, v: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """Per-sample normal equations (M, 12): A_t (3×3, row-major) then b_t, of the residual
        ``v`` (M, K) on the gradients' ``values`` (M, 3K), weights (K,) [1/m²]."""
        m, k = v.shape
        g = values.reshape(m, 3, k)
        gw = g * weight[None, None, :]
        out = np.empty((m, 12))
        for a in range(3):
            for b in range(a, 3):
                out[:, 3 * a + b] = np.einsum("tk,tk->t", gw[:, a], g[:, b])
                out[:, 3 * b + a] = out[:, 3 * a + b]
            out[:, 9 + a] = np.einsum("tk,tk->t", gw[:, a], v)
        return out

    def push(self, u: np.ndarray, values: np.ndarray, ab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A block's residual ``u`` (M, K), gradient values (M, 3K) and normal equations
        (M, 12) in; out the residual of the samples whose smoothed α̂ is complete, with the
        rotations' modulation subtracted, and that α̂ (M, 3) on the axes [rad]. The first
        ``half`` samples out precede the record and are not returned."""
        m, k = u.shape
        h = self.half
        self.information = ab[:, :9].mean(axis=0).reshape(3, 3)
        if h == 0:
            alpha = _solve(ab)
            if not self.calibrated:
                return u, alpha
            return u - np.einsum("tak,ta->tk", values.reshape(m, 3, k), alpha), alpha
        stacked = np.concatenate([self._tail_ab, ab])
        self._tail_ab = stacked[-2 * h:]
        alpha = self._smoothed(stacked, m)  # samples [start − h, start + M − h)
        uu = np.concatenate([self._pending_u, u])
        vv = np.concatenate([self._pending_v, values])
        self._pending_u, self._pending_v = uu[m:].copy(), vv[m:].copy()
        ready_u, ready_v = uu[:m], vv[:m]
        out_u = ready_u - np.einsum("tak,ta->tk", ready_v.reshape(m, 3, k), alpha) if self.calibrated else ready_u
        drop = min(self._before, m)  # the first h samples out precede the record: they do not exist
        self._before -= drop
        return out_u[drop:], alpha[drop:]

    def _smoothed(self, stacked: np.ndarray, m: int) -> np.ndarray:
        """α̂ (m, 3) of the smoothed normal equations of ``stacked`` (m + 2h, 12): solved every
        ``step``-th sample (the smoothing's pass band is far below their Nyquist) and
        interpolated linearly between."""
        at, lower, frac = _interpolation(m, self.step)
        alpha = _solve(_convolve_valid(stacked, self.taps)[at])
        return alpha[lower] * (1.0 - frac)[:, None] + alpha[np.minimum(lower + 1, at.size - 1)] * frac[:, None]

    def block(self, u: np.ndarray, design, v: np.ndarray, rho: np.ndarray, coef_d: np.ndarray,
              weight: np.ndarray, phasor_weight: np.ndarray, deriv: np.ndarray | None = None) -> np.ndarray:
        """One block of an estimator's MC path: its residual ``u`` (M, K) and, projected,
        ``v``, its design, phase-corrected phasors ``rho`` (2N, K), the template's derivative
        (and its values over the block (M, K), when the caller has them), the sensors'
        weights (K,) and the phasors' (2N, K) [1/m²]. Adds the phasors to the
        latitude template's statistics; returns the ready samples' residual with the rotations'
        modulation subtracted, beside their α̂ on the axes: (M', K + 3)."""
        g = self.geometry
        if deriv is None:
            deriv = design.values(coef_d)
        lat = design.values(self.latitude) if self.calibrated else np.zeros_like(deriv)
        # −δφ^k ∂T/∂φ + δθ^k Λ^k per axis, from the two time series (M, K) at once
        values = np.concatenate([-deriv * g.lon[None, :, a] + lat * g.lat[None, :, a] for a in range(3)], axis=1)
        ab = self.normal_equations(values, v, weight)
        self.learn_block(rho, phasor_weight)
        out, alpha = self.push(u, values, ab)
        return np.hstack([out, alpha])

    def rows(self, z0: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Output rows of the MC path, z_0 (r, K) and α̂ (r, 3) on the axes, as z_0 less the
        zonal response and the tilt in housing axes (r, 3) [rad]."""
        return self.correct_rows(z0, alpha), self.housing(alpha)

    def row_covariance(self, taps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The covariance (3, 3) [rad²] of a row's tilt through the output filter ``taps``
        (Σh² times the per-sample covariance of the last block), NaN along the spin axis,
        and the standard deviations (3,) [rad] of the reported vector's components."""
        cov = ridge_inverse(self.information)[:2, :2] * float(np.sum(taps**2))
        return self.housing_covariance(cov), self.housing_std(cov)

    def learn_block(self, rho: np.ndarray, weight: np.ndarray) -> None:
        """Keep a block's phase-corrected residual phasors ``rho`` (2N, K), whitened by the
        noise weights (2N, K) [1/m²], among the latest ``_WINDOW_BLOCKS`` (the tilts'
        signature spans the leading directions of their second moment)."""
        self._phasors.append((rho * np.sqrt(weight)).ravel())

    def update(self, coef_d: np.ndarray, weight: np.ndarray, block_samples: int) -> None:
        """Re-derive the latitude template from the phasors' second moment (weights (2N, K)
        [1/m²], the template's derivative ``coef_d``): its two leading directions U, once the
        common phase rotation ĉ is projected out, are the tilts' signature mixed by an unknown
        2×2 M and a common-phase part κ, U_k = (−ĉ_k δφ^kᵀ + Λ̂_k δθ^kᵀ) M − ĉ_k κᵀ. The known
        longitude part fixes M and κ (variable projection: Λ̂_k eliminated per sensor, the
        rest by least squares, U the observations); Λ^k is then each sensor's rest.

        Nothing is derived before ``min_blocks`` blocks, nor from a pair whose longitude
        condition does not fit (a misfit over 5 times the longitude part it fixes: a tilt's
        signature fits to 0.1–2, other structure of the phasors, such as a template still
        settling, 12–240), nor while the pair does not stand above the noise: twice the
        largest eigenvalue white phasors give (M/2 per block and direction, B blocks in D
        directions: B·M/2·(1 + √(D/B))²)."""
        blocks = len(self._phasors)
        self._updates += 1
        settled = self.calibrated and blocks == self._phasors.maxlen
        if blocks < self._min_blocks or (settled and self._updates % _RECALIBRATE_EVERY):
            return
        root = np.sqrt(weight)
        c_w = coef_d * root
        values, vectors = _leading_pair(np.array(self._phasors), c_w.ravel())
        edge = blocks * 0.5 * block_samples * (1.0 + np.sqrt(c_w.size / blocks)) ** 2
        if values.min() < 2.0 * edge:
            return
        u = vectors.reshape(*coef_d.shape, 2)
        fit = _fit_mixing(u, c_w, self.geometry.lon[:, :2], self.geometry.lat[:, :2])
        if fit is None:
            return
        self._mixing, latitude = fit
        previous, self.latitude = self.latitude, latitude / root
        change = np.linalg.norm(self.latitude - previous) / max(float(np.linalg.norm(self.latitude)), 1e-300)
        if change > self._restart:  # a template far from the last (the first ones, from few blocks):
            self._zonal_gram[:] = 0.0  # the rows' tilt was not to scale, the zonal response starts anew
            self._zonal_rhs[:] = 0.0
            self._zonal_rows = 0

    # ------------------------------------------------------------------ zonal response
    def correct_rows(self, z0: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """z_0 rows (r, K) less the zonal response of the rows' tilt ``alpha`` (r, 3) on the
        axes, with the response as learnt before these rows; then learn it from the rows
        (complete ones only).

        Each sensor's zonal term moves with its own latitude, d^k δθ^k(α): K scalars d^k,
        learnt from the cross-sensor residual (I − S S†) z_0, in which the MC motion does
        not enter, by least squares on the rows with a constant per sensor (the static
        offsets). The one combination the residual cannot see, d^k ∝ sin θ^k (the MC
        offset along the spin axis, whose response is an MC shift), is left at zero.
        """
        beta = alpha[:, :2] @ self.geometry.lat[:, :2].T  # δθ^k of each row (r, K)
        out = z0.copy()
        if self._zonal_rows >= self._zonal_min:
            known = np.all(np.isfinite(beta), axis=1)
            out[known] -= beta[known] * self.zonal[None, :]
        if not self.calibrated:  # no latitude template yet: the tilt is not yet to scale
            return out
        good = np.all(np.isfinite(z0), axis=1) & np.all(np.isfinite(beta), axis=1)
        if good.any():
            k = z0.shape[1]
            r = self._residual_map
            b, z = beta[good], z0[good]
            # Σ_t x_tᵀ R x_t and Σ_t x_tᵀ R z_t for x_t = [diag(δθ_t), I] (d^k δθ^k plus a
            # constant per sensor), in closed form
            sb = b.sum(axis=0)
            forget = math.exp(-b.shape[0] / self._zonal_memory)  # the first rows' tilt, at a less
            self._zonal_gram *= forget                             # settled scale, fades
            self._zonal_rhs *= forget
            self._zonal_gram[:k, :k] += (b.T @ b) * r
            self._zonal_gram[:k, k:] += sb[:, None] * r
            self._zonal_gram[k:, :k] += r * sb[None, :]
            self._zonal_gram[k:, k:] += b.shape[0] * r
            rz = z @ r.T
            self._zonal_rhs[:k] += np.sum(b * rz, axis=0)
            self._zonal_rhs[k:] += rz.sum(axis=0)
            self._zonal_rows += int(good.sum())
            self._zonal_updates += 1
            if self._zonal_updates % _ZONAL_EVERY == 1 or self._zonal_rows < 2 * self._zonal_min:
                self.zonal = np.linalg.lstsq(self._zonal_gram, self._zonal_rhs, rcond=1e-10)[0][:k]
        return out

    def housing(self, alpha: np.ndarray) -> np.ndarray:
        """Rows of α̂ on the axes (r, 3) as the rotation vector across the spin axis in
        housing axes (r, 3) [rad]."""
        return alpha[:, :2] @ self.geometry.axes[:, :2].T

    def housing_std(self, cov: np.ndarray) -> np.ndarray:
        """The standard deviations (3,) [rad] of the reported vector's housing components for
        a tilt covariance on e_1, e_2 (2, 2): the vector lies across the spin axis, so these
        are finite (the rotation about the axis is not in the vector, nor its doubt)."""
        e = self.geometry.axes[:, :2]
        return np.sqrt(np.maximum(np.einsum("ia,ab,ib->i", e, cov, e), 0.0))

    def housing_covariance(self, cov: np.ndarray) -> np.ndarray:
        """A tilt covariance on e_1, e_2 (2, 2) [rad²] in housing axes (3, 3), NaN in the
        entries the spin axis enters (|ŝ_i ŝ_j| > 1e-3: the rotation about it is not in the
        data), so for a spin along a housing axis, that axis's variance."""
        e = self.geometry.axes[:, :2]
        out = e @ cov @ e.T
        spin = self.geometry.axes[:, 2]
        out[np.abs(np.outer(spin, spin)) > 1e-3] = np.nan
        return out


def ridge_inverse(information: np.ndarray) -> np.ndarray:
    """The inverse (3, 3) of a rotation's information (3, 3) with the stage's small relative
    ridge (the rotations' covariance)."""
    return np.linalg.solve(information + _RIDGE * np.trace(information) * np.eye(3), np.eye(3))


def _solve(ab: np.ndarray) -> np.ndarray:
    """α (M, 3) of per-sample normal equations (M, 12), a small ridge for conditioning."""
    a = ab[:, :9].reshape(-1, 3, 3)
    ridge = _RIDGE * np.trace(a, axis1=1, axis2=2)[:, None, None] * np.eye(3)[None]
    return np.linalg.solve(a + ridge, ab[:, 9:, None])[:, :, 0]


def _convolve_valid(x: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """Each column of ``x`` (n, c) filtered by ``taps``, the fully overlapped part."""
    from scipy.signal import oaconvolve

    return oaconvolve(x, taps[:, None], mode="valid", axes=0)


def attitude_stage(*, coef: np.ndarray, n_harmonics: int, s_pinv: np.ndarray, sensor_direction: np.ndarray,
                   sample_rate: float, bandwidth: float, block_duration: float) -> AttitudeStage:
    """The stage for a template ``coef`` (2N, K): its spin axis from the first harmonic, its
    per-sample fit smoothed to ``bandwidth`` [Hz], its latitude template first derived
    after 10 s of blocks of ``block_duration`` [s] (and at least 10 blocks)."""
    n = n_harmonics
    axis = spin_axis(coef[0], coef[n], s_pinv)
    stop = min(bandwidth * _SMOOTH_STOP, 0.5 * sample_rate)
    step = max(1, int(sample_rate / (8.0 * stop)))  # 8 solves a period of the stop band's edge
    return AttitudeStage(TiltGeometry.of(sensor_direction, axis), sensor_direction, n,
                         smoothing_taps(sample_rate, bandwidth), step=step,
                         min_blocks=math.ceil(_CALIBRATION_SECONDS / block_duration - 1e-9))


def smoothing_taps(sample_rate: float, bandwidth: float) -> np.ndarray:
    """The low-pass (odd length, unit sum) of the Kalman stage's per-sample fit for a pass
    band to ``bandwidth`` [Hz] (stop band from 2.5 times it, 30 dB): the stage holds the MC
    path back by half its length."""
    stop = min(bandwidth * _SMOOTH_STOP, 0.5 * sample_rate)
    return np.ones(1) if stop <= bandwidth else kaiser_lowpass(sample_rate, bandwidth, stop, _SMOOTH_ATTENUATION)


class AttitudePath:
    """The attitude stage in an estimator's MC path: acting from the start (``"on"``) or
    from the first block at which its latitude template stands above the noise (``"auto"``:
    before, it only gathers the phasors' statistics and the path is as without it). Its α̂
    goes through the MC's own output filter (``taps``, every ``step``-th sample) beside z_0.

    Parameters
    ----------
    stage : AttitudeStage
    taps : numpy.ndarray
        The MC output filter [1].
    step : int
        Its decimation [1].
    acting : bool
        Act from the first block.
    """

    def __init__(self, stage: AttitudeStage, taps: np.ndarray, step: int, *, acting: bool) -> None:
        self.stage = stage
        self._taps = np.asarray(taps, dtype=float)
        self._step = int(step)
        self.acting = bool(acting)
        self._fir = Decimator(self._taps, self._step, 3) if acting else None
        self._start = 0  # first sample with an α̂
        self._rows: list[np.ndarray] = []

    @property
    def delay_samples(self) -> int:
        """Samples by which the path holds the residual back while acting [1]."""
        return self.stage.half if self.acting else 0

    def block(self, u: np.ndarray, design, v: np.ndarray, rho: np.ndarray, coef_d: np.ndarray, weight: np.ndarray,
              phasor_weight: np.ndarray, deriv: np.ndarray | None = None) -> np.ndarray:
        """A block of the MC path (as :meth:`AttitudeStage.block`); returns the residual to
        filter for z_0."""
        if not self.acting:
            self.stage.learn_block(rho, phasor_weight)
            return u
        k = u.shape[1]
        out = self.stage.block(u, design, v, rho, coef_d, weight, phasor_weight, deriv)
        self._rows.append(self._fir.push(np.ascontiguousarray(out[:, k:]))[1])
        return out[:, :k]

    def update(self, coef_d: np.ndarray, weight: np.ndarray, block_samples: int, pushed: int) -> None:
        """At a template update: re-derive the latitude template and, in ``"auto"``, start
        acting once it stands (``pushed``: samples the MC filter has had)."""
        self.stage.update(coef_d, weight, block_samples)
        if not self.acting and self.stage.calibrated:
            self.acting = True
            self._fir = Decimator(self._taps, self._step, 3)
            self._fir.push(np.zeros((pushed, 3)))  # rows already given without a tilt
            self._start = pushed

    def rows(self, z0: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A block's z_0 rows (r, K) at sample ``centres`` as corrected, their tilt (r, 3)
        [rad] in housing axes, its covariance (3, 3) [rad²] and its components' standard
        deviations (3,) [rad] (NaN before the stage acts)."""
        if not self._rows:
            return z0, np.full((z0.shape[0], 3), np.nan), np.full((3, 3), np.nan), np.full(3, np.nan)
        alpha = np.concatenate(self._rows)
        self._rows = []
        alpha[centres - (self._taps.size - 1) // 2 < self._start] = np.nan
        z0c, tilt = self.stage.rows(z0, alpha)
        return (z0c, tilt, *self.stage.row_covariance(self._taps))


def _leading_pair(rows: np.ndarray, common: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two leading eigenvalues (2,) and eigenvectors (D, 2) of the second moment of
    ``rows`` (B, D) with the direction ``common`` (D,) projected out."""
    from scipy.sparse.linalg import LinearOperator, eigsh

    unit = common / np.linalg.norm(common)

    def apply(x: np.ndarray) -> np.ndarray:
        x = x - unit * (unit @ x)
        y = rows.T @ (rows @ x)
        return y - unit * (unit @ y)

    d = rows.shape[1]
    op = LinearOperator((d, d), matvec=apply, dtype=float)
    start = np.full(d, 1.0 / np.sqrt(d))
    values, vecs = eigsh(op, k=2, which="LA", v0=start, tol=1e-10)
    return values, vecs


def _fit_mixing(u: np.ndarray, c_w: np.ndarray, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """M, κ (6,) and Λ̂ (2N, K) of the leading pair ``u`` (2N, K, 2) (see
    :meth:`AttitudeStage.update`): a first guess from the longitude condition with U as
    regressors, then variable projection with U as the observations; None when it fails."""
    from scipy.optimize import least_squares

    n2, k, _ = u.shape
    turn = np.array([[0.0, -1.0], [1.0, 0.0]])

    def parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = x[:4].reshape(2, 2)
        b = lat @ m  # δθ^kᵀ M
        across = b @ turn.T
        across /= np.linalg.norm(across, axis=1)[:, None]
        full = u + c_w[:, :, None] * (lon @ m + x[4:][None, :])[None]
        return full, b, across

    def residual(x: np.ndarray) -> np.ndarray:
        full, _, across = parts(x)
        return np.einsum("nkj,kj->nk", full, across).ravel()

    across = np.column_stack([-lat[:, 1], lat[:, 0]]) / np.linalg.norm(lat, axis=1)[:, None]
    design = np.concatenate([(u[:, :, :, None] * across[None, :, None, :]).reshape(n2 * k, 4),
                             (c_w[:, :, None] * across[None, :, :]).reshape(n2 * k, 2)], axis=1)
    target = (-c_w * np.einsum("kj,kj->k", lon, across)[None, :]).ravel()
    sol = np.linalg.lstsq(design, target, rcond=None)[0]
    try:
        m0 = np.linalg.solve(sol[:4].reshape(2, 2), np.eye(2))
    except np.linalg.LinAlgError:
        return None
    fit = least_squares(residual, np.concatenate([m0.ravel(), -sol[4:] @ m0]), method="lm")
    if not fit.success or not np.all(np.isfinite(fit.x)):
        return None
    full, b, across = parts(fit.x)
    known = np.einsum("nk,kj->nk", c_w, (lon @ fit.x[:4].reshape(2, 2) + fit.x[4:][None, :]) * across)
    if np.linalg.norm(residual(fit.x)) > _SIGNATURE_MISFIT * np.linalg.norm(known):
        return None  # the pair is not a tilt's signature (its longitude part does not fit)
    return fit.x, np.einsum("nkj,kj->nk", full, b) / np.einsum("kj,kj->k", b, b)[None, :]


@functools.lru_cache(maxsize=8)
def _interpolation(m: int, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples solved (every ``step``-th and the last of ``m``), and for every sample the
    solved one below it and its fraction of the way to the next."""
    at = np.unique(np.append(np.arange(0, m, step), m - 1))
    index = np.arange(m)
    lower = np.minimum(np.searchsorted(at, index, side="right") - 1, at.size - 1)
    upper = np.minimum(lower + 1, at.size - 1)
    span = np.where(upper > lower, at[upper] - at[lower], 1)
    frac = np.where(upper > lower, (index - at[lower]) / span, 0.0)
    for a in (at, lower, frac):
        a.setflags(write=False)
    return at, lower, frac
