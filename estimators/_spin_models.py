"""The Kalman estimator's spin models: constant spin and spin-down, each a linear filter on
the phase correction, weighted by their likelihoods (multiple-model adaptive estimation
with static models). Built on filterpy's function form (``predict``, ``update``).

States ``(n,)`` column vectors ``(n, 1)`` as filterpy keeps them: θ [rad], δω [rad/s] and,
for the spin-down model, ω̇ [rad/s²].
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import predict, update

__all__ = ["ModelBank", "process_noise", "transition"]

_TWO_PI = 2.0 * math.pi
_WEIGHT_FLOOR = math.log(1e-12)  # a model's least log weight: it can always come back


def transition(dim: int, dt: float) -> np.ndarray:
    """F of the constant-spin (dim 2) or constant-acceleration (dim 3) model over ``dt`` [s]."""
    f = np.eye(dim)
    f[0, 1] = dt
    if dim == 3:
        f[0, 2] = 0.5 * dt * dt
        f[1, 2] = dt
    return f


def process_noise(dim: int, dt: float, q_frequency: float) -> np.ndarray:
    """Q of a random walk of the spin rate of density ``q_frequency`` [(rad/s)²/s] over ``dt`` [s]."""
    q = np.zeros((dim, dim))
    if q_frequency:
        q[:2, :2] = q_frequency * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return q


class _Model:
    """One filter on [θ, δω(, ω̇)] with its accumulated log likelihood."""

    def __init__(self, dim: int, p0: np.ndarray, q_frequency: float, log_prior: float) -> None:
        self.dim = dim
        self.x = np.zeros((dim, 1))
        self.P = p0[:dim, :dim].copy()
        self.H = np.zeros((1, dim))
        self.H[0, 0] = 1.0
        self.q = q_frequency  # (rad/s)²/s
        self.log_weight = log_prior

    def predict(self, dt: float) -> None:
        self.x, self.P = predict(self.x, self.P, F=transition(self.dim, dt),
                                 Q=process_noise(self.dim, dt, self.q))

    def update(self, z: float, r: float) -> tuple[float, float]:
        """Update with the measurement ``z`` of θ of variance ``r``; return the innovation and
        its variance."""
        self.x, self.P, y, _, s, _ = update(self.x, self.P, np.array([[z]]), np.array([[r]]), self.H,
                                            return_all=True)
        return float(y[0, 0]), float(s[0, 0])

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(3)
        p = np.zeros((3, 3))
        x[: self.dim] = self.x[:, 0]
        p[: self.dim, : self.dim] = self.P
        return x, p


class ModelBank:
    """The constant-spin and spin-down filters, weighted by their likelihoods.

    Parameters
    ----------
    spin_model : str
        ``"constant"``, ``"drift"`` or ``"auto"`` (both).
    p0 : numpy.ndarray
        ``(3, 3)`` prior covariance of [θ, δω, ω̇].
    q_frequency : float
        Random-walk density of the spin rate [(rad/s)²/s].
    drift_probability : float
        Prior probability of the spin-down model in ``"auto"`` [1].
    """

    def __init__(self, spin_model: str, p0: np.ndarray, q_frequency: float, drift_probability: float) -> None:
        dims = {"constant": (2,), "drift": (3,), "auto": (2, 3)}[spin_model]
        if len(dims) > 1:
            priors = {2: math.log(1.0 - drift_probability), 3: math.log(drift_probability)}
        else:
            priors = {dims[0]: 0.0}
        self.models = [_Model(d, p0, q_frequency, priors[d]) for d in dims]
        self.time: float | None = None

    def predict(self, t: float) -> None:
        """Propagate every model to time ``t`` [s]."""
        if self.time is not None:
            for m in self.models:
                m.predict(t - self.time)
        self.time = t

    def update(self, z: float, r: float) -> None:
        """Update every model with the measurement ``z`` of θ [rad] of variance ``r`` [rad²],
        and re-weight them by the likelihood of their innovations."""
        innovations = [m.update(z, r) for m in self.models]
        if len(self.models) > 1:
            for m, (y, s) in zip(self.models, innovations):
                # Scalar innovation: log N(y; 0, S).
                m.log_weight += -0.5 * (math.log(_TWO_PI * s) + y * y / s)
            top = max(m.log_weight for m in self.models)
            for m in self.models:
                m.log_weight = max(m.log_weight - top, _WEIGHT_FLOOR)
            total = math.log(sum(math.exp(m.log_weight) for m in self.models))
            for m in self.models:
                m.log_weight -= total

    def combined(self) -> tuple[np.ndarray, np.ndarray, float]:
        """State ``(3,)`` and covariance ``(3, 3)`` of the more probable model (the other
        model's spread is not added), and the spin-down model's probability [1]."""
        if len(self.models) == 1:
            x, p = self.models[0].state()
            return x, p, float(self.models[0].dim == 3)
        w = np.array([math.exp(m.log_weight) for m in self.models])
        w /= w.sum()
        x, p = self.models[int(np.argmax(w))].state()
        return x, p, float(w[-1])
