"""In-band noise of the Kalman estimator's z_0 outputs, which gives the covariance of p̂.

The covariance of p̂ = S† z_0 is S† Σ S†ᵀ with Σ = scale · diag(band_var): ``band_var`` (K,)
[m²] the relative in-band noise of the sensors (from the harmonic noise, free of the MC
motion), ``scale`` [1] learnt from the cross-sensor residual e = z_0 − S p̂, whose expected
energy Σ e²/band_var is ``scale`` · trace(H diag(band_var) Hᵀ diag(1/band_var)),
H = I − S S†, with K − 3 degrees of freedom per output (exponential memory). With K = 3 there
is no residual and the white-noise prior (scale 1) stays. The mean residual of the first
rows is the sensors' static offsets, which S† of all sensors ignores and S† of a subset
must not.
"""

from __future__ import annotations

import numpy as np

from models.sensors import pseudo_inverse

__all__ = ["McNoise", "mc_positions"]


class McNoise:
    """The learnt in-band noise of z_0 (see the module notes).

    Parameters
    ----------
    sigma2 : numpy.ndarray
        ``(K,)`` broadband per-sample noise variance of the sensors [m²] (the prior).
    taps : numpy.ndarray
        Taps of the output FIR [1].
    sensor_direction : numpy.ndarray
        ``(K, 3)`` ŝ^k [1].
    s_pinv : numpy.ndarray
        ``(3, K)`` S† (Eq. 25).
    outputs : float
        Memory of the average [outputs].

    Attributes
    ----------
    band_var : numpy.ndarray
        ``(K,)`` relative in-band noise variance [m²].
    scale : float
        Its learnt scale [1].
    mean : numpy.ndarray
        ``(K,)`` mean cross-sensor residual: the sensors' static offsets [m].
    first : bool
        No full row seen yet (``mean`` not set).
    trace : float
        Expected residual energy for unit scale [1].
    """

    def __init__(self, sigma2: np.ndarray, taps: np.ndarray, sensor_direction: np.ndarray, s_pinv: np.ndarray,
                 outputs: float) -> None:
        k = sensor_direction.shape[0]
        self._n_sensors = k
        self._sensor_direction = sensor_direction
        self._outputs = outputs
        self.band_var = sigma2 * float(np.sum(taps**2))
        self._hat = np.eye(k) - sensor_direction @ s_pinv
        self.scale = 1.0
        self._count = 10.0
        self.mean = np.zeros(k)
        self.first = True
        self._partial_hat: dict[bytes, np.ndarray] = {}  # H_U of each set U of sensors with data
        self.trace = float(np.trace(self._hat @ np.diag(self.band_var) @ self._hat.T @ np.diag(1.0 / self.band_var)))

    def refresh_levels(self, harmonic_variance: np.ndarray, taps: np.ndarray) -> None:
        """Relative in-band noise of the sensors from ``harmonic_variance`` (N, K) [m²]: the
        median over harmonics (free of the MC motion, which the broadband residual contains)
        times Σh² of the output ``taps``."""
        level = np.median(harmonic_variance, axis=0) * float(np.sum(taps**2))
        if not np.all(level > 0):
            return
        # Keep the absolute in-band level: rescale the learnt factor to the new levels.
        ratio = float(np.mean(self.band_var / level))
        self.band_var = level
        self.scale *= ratio
        self.trace = float(np.trace(self._hat @ np.diag(level) @ self._hat.T @ np.diag(1.0 / level)))

    def learn(self, e: np.ndarray, partial: np.ndarray | None = None) -> None:
        """Scale of the in-band noise of z_0 from the cross-sensor residuals e = z_0 − S p̂
        (the rows of one block with all sensors, taken as one step of the exponential
        average), and from ``partial``: the normalised residual energies of the block's rows
        without some sensor (:meth:`partial_energies`), so that the scale goes on learning
        while a sensor is out or after it died. The sensor offsets learn from full rows only."""
        if self._n_sensors <= 3 or self.trace <= 0:
            return
        if self.first and e.shape[0]:
            self.mean = e[0].copy()  # sensor offsets (shape terms) are constant
            self.first = False
            e = e[1:]
        extra = partial if partial is not None and partial.size else None
        rows = e.shape[0] + (extra.size if extra is not None else 0)
        if rows == 0:
            return
        gain = rows / min(self._count + rows, self._outputs)
        if e.shape[0]:
            dev = e - self.mean
            energy = np.einsum("ij,ij->i", dev, dev / self.band_var)
            # Means as sums over counts: what np.mean computes, without its wrapper.
            self.mean = self.mean + e.shape[0] / min(self._count + e.shape[0], self._outputs) \
                * (np.add.reduce(dev, axis=0) / e.shape[0])
        if extra is None:
            sample = float(np.add.reduce(energy)) / energy.size / self.trace
        elif e.shape[0]:
            sample = float(np.mean(np.concatenate([energy / self.trace, extra])))
        else:
            sample = float(np.mean(extra))
        self.scale += gain * (sample - self.scale)
        self._count += rows

    def partial_energies(self, z0: np.ndarray) -> np.ndarray:
        """For rows without some sensor: the residual energy of the sensors with data after
        their offsets and their own least-squares p̂, Σ_U e²/band, over its expectation for
        unit scale, trace(H_U diag(band_U) H_Uᵀ diag(1/band_U)) with H_U = I − S_U S_U†.
        Rows with fewer than 4 sensors, or not spanning 3-D, have no residual and are left out."""
        if self.first or z0.shape[0] == 0:
            return np.zeros(0)
        good = np.isfinite(z0)
        out = []
        for use in np.unique(good, axis=0):
            if use.sum() < 4:
                continue
            key = use.tobytes()
            hat = self._partial_hat.get(key)
            if hat is None:
                s_use = self._sensor_direction[use]
                if np.linalg.matrix_rank(s_use) < 3:
                    continue
                hat = np.eye(int(use.sum())) - s_use @ pseudo_inverse(s_use)
                self._partial_hat[key] = hat
            band = self.band_var[use]
            trace = float(np.trace(hat @ np.diag(band) @ hat.T @ np.diag(1.0 / band)))
            rows = np.all(good == use, axis=1)
            res = (z0[rows][:, use] - self.mean[use]) @ hat.T
            out.append(np.einsum("ij,ij->i", res, res / band) / trace)
        return np.concatenate(out) if out else np.zeros(0)


def mc_positions(z0: np.ndarray, s_pinv: np.ndarray, sensor_direction: np.ndarray, scale: np.ndarray,
                 band_var: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p̂ = S† z_0 (Eq. 25) and its covariance S† Σ S†ᵀ for output rows, from the sensors
    with data in each row.

    Parameters
    ----------
    z0 : numpy.ndarray
        ``(r, K)`` z_0 [m], NaN for a sensor without data.
    s_pinv : numpy.ndarray
        ``(3, K)`` S† of all sensors.
    sensor_direction : numpy.ndarray
        ``(K, 3)`` ŝ^k [1].
    scale, band_var, offsets : numpy.ndarray
        ``(r,)`` noise scale [1], ``(r, K)`` relative in-band noise [m²] and static sensor
        offsets [m] of each row (as learnt at its block).

    Returns
    -------
    p_hat : numpy.ndarray
        ``(r, 3)`` [m]; NaN where the sensors with data do not span 3-D.
    p_cov : numpy.ndarray
        ``(r, 3, 3)`` [m²].
    """
    rows = z0.shape[0]
    good = np.isfinite(z0)
    full = good.all(axis=1)
    p_hat = np.full((rows, 3), np.nan)
    p_cov = np.full((rows, 3, 3), np.nan)
    if full.any():
        # Row by row in a fixed order (a matrix product's rounding depends on how many
        # rows it is given at once, and so would p̂ on the chunking).
        p_hat[full] = np.sum(z0[full][:, None, :] * s_pinv[None, :, :], axis=2)
        unit = np.sum(s_pinv[None, :, None, :] * band_var[full, None, None, :] * s_pinv[None, None, :, :],
                      axis=3)
        p_cov[full] = scale[full, None, None] * unit
    # A row without some sensors: their static offsets (the mean cross-sensor residual,
    # which S† of all sensors ignores) are taken off the others first, so losing a
    # sensor does not step p̂.
    for r in np.flatnonzero(~full):
        use = good[r]
        if use.sum() < 3 or np.linalg.matrix_rank(sensor_direction[use]) < 3:
            continue  # no 3-D solution from these sensors: the row stays NaN
        pinv = pseudo_inverse(sensor_direction[use])
        p_hat[r] = pinv @ (z0[r, use] - offsets[r, use])
        p_cov[r] = (pinv * (scale[r] * band_var[r, use])[None, :]) @ pinv.T
    return p_hat, p_cov
