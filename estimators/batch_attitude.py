"""The batch estimator's attitude stage (:class:`BatchAttitude`): the machinery of
:mod:`estimators.attitude_stage` fed batch by batch, from the batches' harmonic fits."""

from __future__ import annotations

import math

import numpy as np

from ._template import derivative
from .attitude_stage import AttitudeStage, TiltGeometry, ridge_inverse, spin_axis

__all__ = ["BatchAttitude"]


class BatchAttitude:
    """The attitude stage of the batch estimator, batch by batch.

    Each batch's harmonic coefficients (Eq. 22, at the batch's phase reference) are turned
    to a common spin phase (the rotation that best matches their first harmonic to the
    template's), the template is their running mean, and the deviations from it are the
    stage's phasors (:meth:`AttitudeStage.learn_block`). Once the latitude template stands
    (:attr:`AttitudeStage.calibrated`), the batch's rotation is the weighted least-squares
    fit of its deviation by the three rotations' gradients, and its zonal response is taken
    off the batch's z_0 (:meth:`AttitudeStage.correct_rows`). A batch's tilt is the mean over
    the batch, as its z_0 is; the tilt within a batch (whose lines near the harmonics alias
    onto the MC band) is not followed.

    Parameters
    ----------
    sensor_direction : numpy.ndarray
        ŝ^k (K, 3) [1].
    s_pinv : numpy.ndarray
        S† (3, K).
    update_batches : int
        Batches between derivations of the latitude template [1].
    """

    def __init__(self, sensor_direction: np.ndarray, s_pinv: np.ndarray, update_batches: int = 10) -> None:
        self._directions = np.asarray(sensor_direction, dtype=float)
        self._s_pinv = s_pinv
        self._every = int(update_batches)
        self.stage: AttitudeStage | None = None
        self._sum: np.ndarray | None = None  # Σ of the turned coefficients (N, K) complex
        self._count = 0
        self._since = 0

    def batch(self, coef: np.ndarray, resid: np.ndarray, good: np.ndarray, batch_samples: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A batch's fit ``coef`` (2N+1, K) (z_0, A_n, B_n), residual variances (K,) [m²]
        and sensors with data: its z_0 (K,) less the zonal response, its tilt (3,) [rad] in
        housing axes, that tilt's covariance (3, 3) [rad²] and its components' standard
        deviations (3,) [rad] (NaN before the stage stands)."""
        n = (coef.shape[0] - 1) // 2
        z0 = coef[0].copy()
        nan = (np.full(3, np.nan), np.full((3, 3), np.nan), np.full(3, np.nan))
        c = coef[1: n + 1] + 1j * coef[n + 1:]  # C_n = (α + iβ) e^{−inΘ}
        if self._sum is None or self._sum.shape != c.shape:
            self.stage = AttitudeStage(TiltGeometry.of(self._directions, spin_axis(coef[1], coef[1 + n], self._s_pinv)),
                                       self._directions, n, np.ones(1), zonal_rows=10, zonal_memory=100,
                                       restart_change=math.inf)
            self._sum, self._count, self._since = np.where(good[None, :], c, 0.0), 1, 0
            return z0, *nan
        template = self._sum / self._count
        w = np.where(good, 1.0 / np.maximum(resid, 1e-300), 0.0)
        turn = np.angle(np.sum(w * c[0] * np.conj(template[0])))  # −Θ of the batch
        harmonic = np.arange(1, n + 1)[:, None]
        aligned = c * np.exp(-1j * harmonic * turn)
        dev = np.where(good[None, :], aligned - template, 0.0)
        self._sum += np.where(good[None, :], aligned, template)
        self._count += 1
        stage = self.stage
        real = np.vstack([template.real, template.imag])
        coef_d = derivative(real, harmonic[:, 0].astype(float))  # ∂T/∂φ
        weight = np.broadcast_to(w, real.shape)
        stage.learn_block(0.5 * batch_samples * np.vstack([dev.real, dev.imag]), weight)
        self._since += 1
        if self._since >= self._every:
            stage.update(coef_d, weight, batch_samples)
            self._since = 0
        if not stage.calibrated:
            return z0, *nan
        g = stage.gradients(coef_d).reshape(2 * n, 3, -1)
        gw = g * w[None, None, :]
        info = np.einsum("nak,nbk->ab", gw, g)
        rhs = np.einsum("nak,nk->a", gw, np.vstack([dev.real, dev.imag]))
        cov = ridge_inverse(info)
        alpha = cov @ rhs
        corrected = stage.correct_rows(np.where(good, z0, np.nan)[None], alpha[None])[0]
        return (np.where(good, corrected, z0), stage.housing(alpha[None])[0], stage.housing_covariance(cov[:2, :2]),
                stage.housing_std(cov[:2, :2]))
