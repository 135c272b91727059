"""The Kalman estimator's spin models: constant spin and spin-down, each a linear filter on
the phase correction, weighted by their likelihoods (multiple-model adaptive estimation
with static models). Their arithmetic is filterpy's function form (``predict``, ``update``):
:func:`kf_predict` and :func:`kf_update` form its products in its order, so their numbers are
filterpy's bit for bit (``tests/test_kalman.py`` checks), without its argument handling,
which would dominate the time of such small matrices.

States ``(n,)`` column vectors ``(n, 1)`` as filterpy keeps them: θ [rad], δω [rad/s] and,
for the spin-down model, ω̇ [rad/s²].
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ModelBank", "kf_predict", "kf_update", "process_noise", "transition"]

_TWO_PI = 2.0 * math.pi
_WEIGHT_FLOOR = math.log(1e-12)  # a model's least log weight: it can always come back
_EYE = {n: np.eye(n) for n in (2, 3)}
_FIRST = {n: np.eye(1, n) for n in (2, 3)}  # H = [1, 0, …]: the filters measure θ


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


def kf_predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``filterpy.kalman.predict(x, P, F=f, Q=q)`` [x (n, 1), P (n, n)]: x' = Fx + 0 (its
    control term B·u with the defaults B = 1, u = 0) and P' = FPFᵀ + Q (its fading factor
    α² = 1 multiplies by one, which changes no bit)."""
    return np.dot(f, x) + 0, np.dot(np.dot(f, p), f.T) + q


def kf_update(x: np.ndarray, p: np.ndarray, z: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """``filterpy.kalman.update(x, P, [[z]], [[r]], H)`` for a measurement ``z`` of the first
    state of variance ``r``, H = [1, 0, …] [x (n, 1), P (n, n)].

    filterpy forms Hx, HPHᵀ and PHᵀ as products with H: each is one element of x or P plus
    exact zeros, taken here directly; S⁻¹ of the 1 × 1 S is 1/S (an LU solve of a 1 × 1
    system against 1 gives 1/S exactly); K·y, K·H and K·R·Kᵀ are products of single terms,
    rounded once whichever way they are formed. The one product with sums, (I − KH)P(I − KH)ᵀ,
    is filterpy's, in its order and layouts.
    """
    n = x.shape[0]
    k = p[:, :1] * (1.0 / (float(p[0, 0]) + r))
    x = x + k * (z - float(x[0, 0]))
    i_kh = _EYE[n] - k * _FIRST[n]
    return x, np.dot(np.dot(i_kh, p), i_kh.T) + (k * r) * k.T


class _Model:
    """One filter on [θ, δω(, ω̇)] with its accumulated log likelihood."""

    def __init__(self, dim: int, p0: np.ndarray, q_frequency: float, log_prior: float) -> None:
        self.dim = dim
        self.x = np.zeros((dim, 1))
        self.P = p0[:dim, :dim].copy()
        self.q = q_frequency  # (rad/s)²/s
        self.log_weight = log_prior
        self._step: tuple[float, np.ndarray, np.ndarray] | None = None  # (dt, F, Q) of the last predict

    def predict(self, dt: float) -> None:
        step = self._step
        if step is None or step[0] != dt:  # the blocks are evenly spaced: F and Q are built once
            step = self._step = (dt, transition(self.dim, dt), process_noise(self.dim, dt, self.q))
        self.x, self.P = kf_predict(self.x, self.P, step[1], step[2])

    def update(self, z: float, r: float) -> tuple[float, float]:
        """Update with the measurement ``z`` of θ of variance ``r``; return the innovation and
        its variance.

        The innovation y = z − Hx and its variance S = HPHᵀ + R are the numbers filterpy's
        ``update`` forms (:func:`kf_update`): H = [1, 0(, 0)] picks θ, and its products with
        finite x and P add exact zeros to x₀ and P₀₀. Its log density, which filterpy's
        ``return_all`` evaluates through scipy, is the bank's own scalar one.
        """
        y = z - float(self.x[0, 0])
        s = float(self.P[0, 0]) + r
        self.x, self.P = kf_update(self.x, self.P, z, r)
        return y, s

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
        self._combined: tuple[np.ndarray, np.ndarray, float] | None = None  # until the next predict/update

    def predict(self, t: float) -> None:
        """Propagate every model to time ``t`` [s]."""
        if self.time is not None:
            for m in self.models:
                m.predict(t - self.time)
            self._combined = None
        self.time = t

    def update(self, z: float, r: float) -> None:
        """Update every model with the measurement ``z`` of θ [rad] of variance ``r`` [rad²],
        and re-weight them by the likelihood of their innovations."""
        self._combined = None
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
        model's spread is not added), and the spin-down model's probability [1].

        The arrays are shared by the calls until the next :meth:`predict` or :meth:`update`:
        read them, do not write into them.
        """
        if self._combined is None:
            self._combined = self._combine()
        return self._combined

    def _combine(self) -> tuple[np.ndarray, np.ndarray, float]:
        if len(self.models) == 1:
            x, p = self.models[0].state()
            return x, p, float(self.models[0].dim == 3)
        e = [math.exp(m.log_weight) for m in self.models]
        total = e[0]
        for v in e[1:]:
            total += v
        w = [v / total for v in e]  # the probabilities, as a sum and quotients of arrays would give them
        best = max(range(len(w)), key=w.__getitem__)  # the first of equal ones, as argmax
        x, p = self.models[best].state()
        return x, p, w[-1]
