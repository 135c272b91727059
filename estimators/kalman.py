"""Kalman-filter estimator of the spin phase, spin frequency and MC position (issue 4).

The batch estimator (Sec. VII) differences the first-harmonic phase of consecutive batches
(Eq. 26–27), which stops near 1e-6 relative; the information about the spin frequency is
in the phase of *every* harmonic, weighted n² (the bound of
:func:`estimators.metrics.spin_frequency_crlb`). This estimator tracks one spin phase
with all harmonics of all sensors, and learns the harmonic signature of each sensor
(Eq. 20–21: z^k = Σ_n H_n^k e^{−inφ_s} + c.c.) as it goes.

Model
-----
Sensor k (simplified model, Eq. 20–21, with the MC term of Eq. 24)::

    z^k(t) = ŝ^k·p(t) + z_c^k + T^k(φ(t)) + noise,   T^k(φ) = Σ_{n=1}^{N} α_n^k cos nφ + β_n^k sin nφ

with φ(t) = Φ_ref(t) + θ(t): Φ_ref = 2π f_0 (t − t_ref) an exact reference
(:func:`models.phase.wrapped_phase`, cycles counted in integers, no precision loss at
1e5 s) and θ a small correction. The template (α, β) is the Eq. 22 fit generalised to the
tracked phase.

States and filters (filterpy ``KalmanFilter``)
----------------------------------------------
- Constant-spin model: x = [θ, δω] (rad, rad/s) about the reference, F = [[1, Δt], [0, 1]],
  process noise from ``frequency_noise`` (a random walk of the frequency, default none).
- Spin-down model: x = [θ, δω, ω̇], F the constant-acceleration matrix, prior
  σ(ω̇) = 2π·``drift_prior``.
- ``spin_model="auto"`` (default) runs both on the same measurements and weights them by
  their likelihoods (multiple-model adaptive estimation, static models): for a constant
  spin the Occam factor of the drift prior keeps the constant model's end-point error,
  at the Cramér–Rao bound; a real spin-down takes over as soon as the data show it. The
  stated covariance includes the spread between the models.

Measurement (one per block, default 1 s)
----------------------------------------
With the phase predicted by the filter over the block, the residual r = z − T(φ̂) is linear
in the phase error: r ≈ D δθ + (low-frequency MC motion) + noise, D = ∂T/∂φ. A low-frequency
subspace (discrete prolate spheroidal sequences of bandwidth W ≈ 2× the MC band, which
contains the constant and the slope of Eq. 22's z_0) is projected out of every sensor, so
the drag-free motion and science signals do not leak into the phase. A block shorter than
1/(2W) (Shannon number 2WT < 1, e.g. the drag-free loop's 0.1 s) keeps the constant only:
over a few spin periods a slope is nearly a sum of harmonics (a sawtooth), and projecting
it out would leave the template singular in that direction. In the harmonic
coordinates of the block (phasors ρ = Xᵀr̃, Gram G̃ = X̃ᵀX̃, computed in closed form)::

    δθ = Σ_k c_Dᵀ W_k ρ_k / Σ_k c_Dᵀ W_k G̃ c_D,   R = 1 / Σ_k c_Dᵀ W_k G̃ c_D

W_k = diag(1/σ²_{n,k}): the noise of each harmonic of each sensor is estimated from the
scatter of the residual phasors (exponential memory ``noise_memory``), so coloured noise,
the anti-alias roll-off and drag-free motion at the spin harmonics are weighted as they
are. For white noise this is the least-squares phase of all harmonics, whose information
is the Cramér–Rao information. The filter update takes θ̂⁻ + δθ as the measurement of θ at
the block centre (H = [1, 0(, 0)]).

Phase wrapping and cycle counts: none are needed beyond the reference's integer cycles:
θ stays a small real number (the filter's frequency error times the elapsed time), and
the measurement is a linearisation about the predicted phase, valid while n_max·|δθ| ≪ 1
(it is ~1e-6 rad after acquisition).

Template learning
-----------------
The normal equations Σ_b G̃_b c = Σ_b X_bᵀ z̃_b are accumulated over all blocks with the
tracked phase and re-solved every ``template_interval``. Learning and tracking are
decoupled by freezing the one direction of the template that is a common phase rotation
(the coefficients' derivative c_D): a re-solved template keeps the rotation of the one
before it, so the filter's own phase errors cannot be absorbed into the template and fed
back as "measurements". Everything else (amplitudes and the relative phases of all
harmonics and sensors) keeps learning as 1/√T.

Acquisition
-----------
The first ``acquisition_duration`` of data give f_0 (:func:`estimators.spectral.initial_spin_frequency`,
harmonic-aware 3-bin interpolation), a first template at f_0 and white noise levels; then
the buffered data are run through the filter, so estimates start at the first sample.

MC position (Eq. 24–25)
-----------------------
The template-free residual u = z − T(φ̂⁺) of each sensor goes through a linear-phase FIR
low-pass (Kaiser window: flat to ``band_edge`` within ``10^(−attenuation/20)``, stop band
from min(f_spin, output_rate) − band_edge) and is decimated to ``output_rate``; the
outputs are z_0^k and p̂ = S† z_0 (S† the pseudo-inverse of Eq. 25). The output time is
the FIR centre minus the readout's anti-alias delay. The covariance is S† Σ S†ᵀ with Σ the
in-band noise of z_0, estimated from the cross-sensor residual z_0 − S p̂ (K − 3 degrees of
freedom per output; relative sensor levels from the block residuals; with K = 3 the
white-noise value σ_k²·Σh² is used).

Output rows (every 1/``output_rate``): time, p, Cov p, the spin frequency and its
standard deviation at that time (from the latest filter state), the spin-down rate, the
drift model's probability, z_0 and, for paired layouts, the science and calibration modes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np
import scipy.signal
from filterpy.kalman import KalmanFilter
from scipy.signal.windows import dpss

from models.phase import wrapped_phase
from models.sensors import calibration_mode, opposing_pairs, pseudo_inverse, science_mode

from ._fir import Decimator as _Decimator
from ._inputs import check_directions, check_sample_rate, check_samples, check_time
from ._threads import one_blas_thread
from ._robust import mark_spikes
from ._fir import lowpass as _lowpass
from .spectral import initial_spin_frequency

__all__ = ["KalmanConfig", "KalmanEstimates", "KalmanEstimator", "output_filter_taps"]

_TWO_PI = 2.0 * math.pi
_MODELS = ("auto", "constant", "drift")


@dataclass(frozen=True)
class KalmanConfig:
    """Settings of the Kalman-filter estimator (see the module notes for their roles).

    block_duration : phase-measurement block [s]; output_rate : rate of the output rows
    [Hz]; acquisition_duration : data used for the initial frequency and template [s];
    n_harmonics : harmonics of the template (None: all below Nyquist);
    spin_model : "auto", "constant" or "drift"; drift_prior : 1σ prior of the spin-down
    rate [Hz/s]; drift_model_probability : prior probability of the spin-down model in
    "auto" [1]; frequency_noise : random-walk density of the spin frequency
    [Hz/√s] (0: none); band_edge : upper edge of the MC band where the transfer is flat
    [Hz]; attenuation : FIR stop-band attenuation and pass-band ripple [dB];
    template_interval : time between template re-solves [s]; noise_memory : memory of the
    noise estimates [s]; initial_frequency : skip the FFT acquisition and start here [Hz].
    """

    block_duration: float = 1.0
    output_rate: float = 10.0
    acquisition_duration: float = 3.0
    n_harmonics: int | None = None
    spin_model: str = "auto"
    drift_prior: float = 1e-8
    drift_model_probability: float = 0.1
    frequency_noise: float = 0.0
    band_edge: float = 1.0
    attenuation: float = 100.0
    template_interval: float = 10.0
    noise_memory: float = 200.0
    initial_frequency: float | None = None

    def __post_init__(self) -> None:
        for name in ("block_duration", "output_rate", "acquisition_duration", "band_edge", "attenuation",
                     "template_interval", "noise_memory"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.n_harmonics is not None and (int(self.n_harmonics) != self.n_harmonics or self.n_harmonics < 1):
            raise ValueError(f"n_harmonics must be an integer >= 1 or None, got {self.n_harmonics!r}")
        if self.spin_model not in _MODELS:
            raise ValueError(f"spin_model must be one of {', '.join(_MODELS)}, got {self.spin_model!r}")
        if not (math.isfinite(self.drift_prior) and self.drift_prior > 0):
            raise ValueError(f"drift_prior must be > 0 Hz/s, got {self.drift_prior!r}")
        if not 0.0 < self.drift_model_probability < 1.0:
            raise ValueError(f"drift_model_probability must be in (0, 1), got {self.drift_model_probability!r}")
        if not (math.isfinite(self.frequency_noise) and self.frequency_noise >= 0):
            raise ValueError(f"frequency_noise must be >= 0 Hz/sqrt(s), got {self.frequency_noise!r}")
        if self.initial_frequency is not None and not (self.initial_frequency > 0):
            raise ValueError(f"initial_frequency must be > 0 Hz or None, got {self.initial_frequency!r}")
        if self.acquisition_duration < self.block_duration:
            raise ValueError(f"acquisition_duration must be >= block_duration ({self.block_duration:g} s), "
                             f"got {self.acquisition_duration!r}")

    @classmethod
    def from_dict(cls, values: dict) -> "KalmanConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown Kalman setting {unknown[0]!r}; expected one of {', '.join(sorted(known))}")
        return cls(**values)


@dataclass(frozen=True)
class KalmanEstimates:
    """Output rows (arrays along the row axis; SI units).

    time (m,) [s]; p (m, 3) [m]; p_covariance (m, 3, 3) [m²]; spin_frequency (m,) [Hz];
    spin_frequency_std (m,) [Hz]; spin_drift (m,) and spin_drift_std (m,) [Hz/s];
    drift_probability (m,) [1]; spin_phase (m,) wrapped to [−π, π) [rad]; z0 (m, K) [m];
    science and calibration (m, K/2) [m] (empty without opposing pairs).
    """

    time: np.ndarray
    p: np.ndarray
    p_covariance: np.ndarray
    spin_frequency: np.ndarray
    spin_frequency_std: np.ndarray
    spin_drift: np.ndarray
    spin_drift_std: np.ndarray
    drift_probability: np.ndarray
    spin_phase: np.ndarray
    z0: np.ndarray
    science: np.ndarray
    calibration: np.ndarray

    @staticmethod
    def empty(n_sensors: int, n_pairs: int) -> "KalmanEstimates":
        z = np.zeros(0)
        return KalmanEstimates(z, np.zeros((0, 3)), np.zeros((0, 3, 3)), z, z, z, z, z, z,
                               np.zeros((0, n_sensors)), np.zeros((0, n_pairs)), np.zeros((0, n_pairs)))

    @staticmethod
    def concatenate(parts: list["KalmanEstimates"], n_sensors: int, n_pairs: int) -> "KalmanEstimates":
        parts = [p for p in parts if p.time.size]
        if not parts:
            return KalmanEstimates.empty(n_sensors, n_pairs)
        if len(parts) == 1:
            return parts[0]
        return KalmanEstimates(*(np.concatenate([getattr(p, f.name) for p in parts])
                                 for f in fields(KalmanEstimates)))

    def extras(self) -> dict[str, np.ndarray]:
        """Datasets of an estimate file beyond the interchange format's."""
        out = {"z0": self.z0, "spin_drift": self.spin_drift, "spin_drift_std": self.spin_drift_std,
               "drift_probability": self.drift_probability, "spin_phase": self.spin_phase}
        if self.science.shape[1]:
            out.update(science=self.science, calibration=self.calibration)
        return out


# ---------------------------------------------------------------------------- pieces
def output_filter_taps(sample_rate: float, config: KalmanConfig, spin_frequency: float) -> np.ndarray:
    """Taps of the MC output filter: flat to ``band_edge``, stop band from
    min(spin frequency, output rate) − band_edge [Hz] (see the module notes)."""
    stop = min(spin_frequency, config.output_rate) - config.band_edge
    if stop <= config.band_edge:
        raise ValueError(f"band_edge {config.band_edge:g} Hz leaves no transition band below the spin frequency "
                         f"{spin_frequency:g} Hz and the output rate {config.output_rate:g} Hz")
    return _lowpass(sample_rate, config.band_edge, stop, config.attenuation)


class _Model:
    """One filterpy KalmanFilter on [θ, δω(, ω̇)] with its accumulated log likelihood."""

    def __init__(self, dim: int, p0: np.ndarray, q_frequency: float, log_prior: float) -> None:
        kf = KalmanFilter(dim_x=dim, dim_z=1)
        kf.x = np.zeros((dim, 1))
        kf.P = p0[:dim, :dim].copy()
        kf.H = np.zeros((1, dim))
        kf.H[0, 0] = 1.0
        self.kf = kf
        self.dim = dim
        self.q = q_frequency  # (rad/s)²/s
        self.log_weight = log_prior

    def predict(self, dt: float) -> None:
        kf = self.kf
        f = np.eye(self.dim)
        f[0, 1] = dt
        if self.dim == 3:
            f[0, 2] = 0.5 * dt * dt
            f[1, 2] = dt
        q = np.zeros((self.dim, self.dim))
        if self.q:
            q[:2, :2] = self.q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        kf.predict(F=f, Q=q)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(3)
        p = np.zeros((3, 3))
        x[: self.dim] = self.kf.x[:, 0]
        p[: self.dim, : self.dim] = self.kf.P
        return x, p


class _ModelBank:
    """The constant-spin and spin-down filters, weighted by their likelihoods."""

    def __init__(self, spin_model: str, p0: np.ndarray, q_frequency: float, drift_probability: float) -> None:
        dims = {"constant": (2,), "drift": (3,), "auto": (2, 3)}[spin_model]
        priors = {2: math.log(1.0 - drift_probability), 3: math.log(drift_probability)} if len(dims) > 1 else {dims[0]: 0.0}
        self.models = [_Model(d, p0, q_frequency, priors[d]) for d in dims]
        self.time: float | None = None

    def predict(self, t: float) -> None:
        if self.time is not None:
            for m in self.models:
                m.predict(t - self.time)
        self.time = t

    def update(self, z: float, r: float) -> None:
        for m in self.models:
            m.kf.update(np.array([[z]]), R=np.array([[r]]))
        if len(self.models) > 1:
            for m in self.models:
                # Scalar innovation: log N(y; 0, S), as filterpy's log_likelihood.
                y, s = float(m.kf.y[0, 0]), float(m.kf.S[0, 0])
                m.log_weight += -0.5 * (math.log(_TWO_PI * s) + y * y / s)
            top = max(m.log_weight for m in self.models)
            for m in self.models:
                # Renormalise; a floor keeps a model able to come back.
                m.log_weight = max(m.log_weight - top, math.log(1e-12))
            total = math.log(sum(math.exp(m.log_weight) for m in self.models))
            for m in self.models:
                m.log_weight -= total

    def combined(self) -> tuple[np.ndarray, np.ndarray, float]:
        """State and covariance of the more probable model, and the drift model's probability."""
        if len(self.models) == 1:
            x, p = self.models[0].state()
            return x, p, float(self.models[0].dim == 3)
        w = np.array([math.exp(m.log_weight) for m in self.models])
        w /= w.sum()
        x, p = self.models[int(np.argmax(w))].state()
        return x, p, float(w[-1])


@functools.lru_cache(maxsize=8)
def _gram_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.arange(1, n + 1)
    diff = k[:, None] - k[None, :]
    return np.abs(diff), diff < 0, k[:, None] + k[None, :]


def _phase_gram(phi0: float, delta: float, m: int, n: int) -> np.ndarray:
    """XᵀX of the block design X = [cos kφ_j, sin kφ_j]_{k=1..n}, φ_j = φ0 + Δ j, j < m,
    from closed-form sums S_q = Σ_j e^{iqφ_j}, q = 0 … 2n."""
    q = np.arange(2 * n + 1)
    step = np.exp(1j * q * delta)
    den = 1.0 - step
    small = np.abs(den) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        geo = np.where(small, m, (1.0 - np.exp(1j * q * delta * m)) / np.where(small, 1.0, den))
    if np.any(small & (q > 0)):  # q·Δ a multiple of 2π: sum directly
        j = np.arange(m)
        for i in np.flatnonzero(small & (q > 0)):
            geo[i] = np.exp(1j * q[i] * delta * j).sum()
    s = np.exp(1j * q * phi0) * geo
    absdiff, negative, total = _gram_indices(n)
    d_re = s.real[absdiff]
    d_im = s.imag[absdiff]
    d_im[negative] *= -1.0  # S_{−q} = conj S_q
    t_re = s.real[total]
    t_im = s.imag[total]
    out = np.empty((2 * n, 2 * n))
    out[:n, :n] = 0.5 * (d_re + t_re)
    out[n:, n:] = 0.5 * (d_re - t_re)
    cs = 0.5 * (t_im - d_im)  # Σ cos(kφ) sin(lφ), rows k, columns l
    out[:n, n:] = cs
    out[n:, :n] = cs.T
    return out


def _refine_frequency(z: np.ndarray, fs: float, f0: float, f0_std: float, n: int,
                      iterations: int = 3) -> tuple[float, float]:
    """Gauss–Newton steps of the multi-harmonic fit (Eq. 22 with all N harmonics, a cubic
    for the MC drift) on the frequency, common to all sensors with complete data.

    Returns the refined frequency and its standard deviation [Hz]; the input unchanged if
    a step is not smaller than the stated uncertainty allows.
    """
    good = np.all(np.isfinite(z), axis=0)
    if not good.any():
        return f0, f0_std
    zg = z[:, good]
    m = z.shape[0]
    t = (np.arange(m) - 0.5 * (m - 1)) / fs
    poly = np.vander(t / max(abs(t[0]), 1e-300), 4, increasing=True)
    h = np.arange(1, n + 1)
    f = f0
    std = f0_std
    for _ in range(iterations):
        arg = _TWO_PI * np.outer(f * t, h)
        cos, sin = np.cos(arg), np.sin(arg)
        x = np.hstack([poly, cos, sin])
        coef, *_ = np.linalg.lstsq(x, zg, rcond=None)
        resid = zg - x @ coef
        sigma2 = np.einsum("ij,ij->j", resid, resid) / (m - x.shape[1])
        a, b = coef[4 : 4 + n], coef[4 + n :]
        # ∂z/∂f = 2π t Σ n (−a sin + b cos), projected off the design.
        g = _TWO_PI * t[:, None] * ((-sin * h) @ a + (cos * h) @ b)
        q, _ = np.linalg.qr(x)
        g_perp = g - q @ (q.T @ g)
        r_perp = resid  # already orthogonal to the design
        info = float(np.sum(np.einsum("ij,ij->j", g_perp, g_perp) / sigma2))
        if not info > 0:
            break
        step = float(np.sum(np.einsum("ij,ij->j", g_perp, r_perp) / sigma2)) / info
        std = 1.0 / math.sqrt(info)
        if abs(step) > 5.0 * max(f0_std, std) + 0.5 / (m / fs):
            return f0, f0_std  # not converging: keep the interpolated estimate
        f += step
        if abs(step) < 0.01 * std:
            break
    return f, std


_SLOPE_TOLERANCE = 1e-6  # rad, see KalmanEstimator._design


class _BlockDesign:
    """X = X_b·R and G̃ = Rᵀ G̃_b R for R the per-harmonic rotation by nφ_c
    (cos nφ_c, sin nφ_c = ``c``, ``s``), applied without forming X."""

    __slots__ = ("base", "c", "s", "_gram_base", "_gram")

    def __init__(self, base: np.ndarray, gram_base: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
        self.base = base
        self._gram_base = gram_base
        self.c = c[:, None]
        self.s = s[:, None]
        self._gram: np.ndarray | None = None

    def _rt(self, y: np.ndarray) -> np.ndarray:
        """Rᵀ y for y (2N, ·): [c·a − s·b; s·a + c·b]."""
        n = self.c.shape[0]
        a, b = y[:n], y[n:]
        return np.vstack([self.c * a - self.s * b, self.s * a + self.c * b])

    def _r(self, y: np.ndarray) -> np.ndarray:
        """R y: [c·a + s·b; −s·a + c·b]."""
        n = self.c.shape[0]
        a, b = y[:n], y[n:]
        return np.vstack([self.c * a + self.s * b, self.c * b - self.s * a])

    def rhs(self, zp: np.ndarray) -> np.ndarray:
        """Xᵀ zp (2N, K)."""
        return self._rt(self.base.T @ zp)

    def values(self, coef: np.ndarray) -> np.ndarray:
        """X coef (M, ·)."""
        return self.base @ self._r(coef)

    @property
    def gram(self) -> np.ndarray:
        if self._gram is None:
            self._gram = self._rt(self._rt(self._gram_base).T)  # Rᵀ G_b R (G_b symmetric)
        return self._gram


# ---------------------------------------------------------------------------- estimator
class KalmanEstimator:
    """Streaming Kalman-filter estimator (see the module notes).

    Parameters
    ----------
    sample_rate : float
        fs [Hz].
    sensor_direction : ndarray, shape (K, 3)
        Unit vectors ŝ^k in the frame of p [1].
    config : KalmanConfig, optional
    delay : float
        Readout delay of the data (anti-alias group delay) [s], subtracted from the times.
    start_time : float
        Time of the first sample that will be passed [s].

    Raises
    ------
    ValueError
        ``sample_rate`` not a finite number > 0; ``sensor_direction`` not a finite
        (K >= 3, 3) array spanning 3-D; ``delay`` or ``start_time`` not finite; a block
        shorter than 16 samples, an output_rate not dividing the sample rate.

    :meth:`step` takes consecutive samples (any chunking) and returns the output rows
    completed by them.
    """

    def __init__(self, sample_rate: float, sensor_direction: np.ndarray, *, config: KalmanConfig | None = None,
                 delay: float = 0.0, start_time: float = 0.0) -> None:
        self.config = config or KalmanConfig()
        self.sample_rate = check_sample_rate(sample_rate)
        self.directions = check_directions(sensor_direction)
        self.n_sensors = self.directions.shape[0]
        self.delay = check_time("delay", delay)
        self.start_time = check_time("start_time", start_time)
        fs = self.sample_rate
        self.block_samples = int(round(self.config.block_duration * fs))
        if self.block_samples < 16:
            raise ValueError(f"block_duration gives {self.block_samples} samples per block; at least 16 are needed")
        self.decimation = int(round(fs / self.config.output_rate))
        if self.decimation < 1 or abs(fs / self.decimation - self.config.output_rate) > 1e-9 * fs:
            raise ValueError(f"output_rate must divide the sample rate {fs:g} Hz, got {self.config.output_rate!r}")
        if self.config.band_edge >= 0.5 * self.config.output_rate:
            raise ValueError(f"band_edge must be below half the output rate ({0.5 * self.config.output_rate:g} Hz), "
                             f"got {self.config.band_edge!r}")
        self.acquisition_samples = self.block_samples * int(math.ceil(
            self.config.acquisition_duration * fs / self.block_samples - 1e-9))
        self.s_pinv = pseudo_inverse(self.directions)
        try:
            self.pairs = opposing_pairs(self.directions)
        except ValueError:
            self.pairs = np.zeros((0, 2), dtype=int)
        self._buffer = np.zeros((0, self.n_sensors))
        self._collected: list[tuple] = []
        self._started = False
        self._next_index = 0  # global index of the next block's first sample
        self._last_row: np.ndarray | None = None  # last sample of the previous block (glitch test)
        self.frequency0: float | None = None
        self.n_harmonics = 0
        self.template_solves = 0
        self.base_builds = 0
        self._base: tuple[np.ndarray, np.ndarray] | None = None
        self._base_delta = 0.0

    # ------------------------------------------------------------------ set-up
    def _start(self, acquisition: np.ndarray) -> None:
        cfg = self.config
        fs = self.sample_rate
        m = self.block_samples
        if cfg.initial_frequency is not None:
            # A guess, checked against the data: the spectrum's line within one block
            # resolution of it (a guess off by ±0.4/T_block still converges); if the
            # acquisition finds no line there, the guess is used as given.
            f0 = float(cfg.initial_frequency)
            f0_std = 1.0 / (acquisition.shape[0] / fs)
            width = 1.0 / cfg.block_duration
            try:
                found = initial_spin_frequency(acquisition, fs, f_min=max(f0 - width, 5.0 * fs / acquisition.shape[0]),
                                               f_max=f0 + width)
                f0, f0_std = found.frequency, max(found.uncertainty, 1e-9 * found.frequency)
            except ValueError:
                pass
        else:
            guess = initial_spin_frequency(acquisition, fs)
            f0 = guess.frequency
            f0_std = max(guess.uncertainty, 1e-9 * f0)
        nyquist = int(math.floor((0.5 * fs - 1.0 / cfg.block_duration) / f0))
        n = nyquist if cfg.n_harmonics is None else min(int(cfg.n_harmonics), nyquist)
        if n < 1:
            raise ValueError(f"spin frequency {f0:g} Hz leaves no harmonic below Nyquist at {fs:g} Hz")
        f0, f0_std = _refine_frequency(acquisition, fs, f0, f0_std, n)
        self.frequency0 = f0
        self.n_harmonics = n
        self._harmonic = np.arange(1, n + 1, dtype=float)
        # Reference phase: zero at the acquisition centre, in cycles per sample.
        self._rate = f0 / fs
        i_ref = 0.5 * (acquisition.shape[0] - 1)
        self._ref_offset = -math.fmod(self._rate * i_ref, 1.0)
        self._unit_index = np.arange(m, dtype=float)
        self._tau = (self._unit_index - 0.5 * (m - 1)) / fs
        # Low-frequency subspace projected out of every block.
        band = min(2.0 * cfg.band_edge, 0.4 * f0)
        nw = band * cfg.block_duration
        if 2.0 * nw < 1.0:
            # A block shorter than 1/(2W) holds less than one degree of freedom of the band
            # (Shannon number 2WT < 1): the constant alone. A slope or a taper would lie
            # almost inside the span of the harmonics of a block a few spin periods long
            # (a ramp over one period is a sawtooth) and leave the template's normal
            # equations singular in that direction, for ever at a whole number of periods.
            self._basis = np.full((m, 1), 1.0 / math.sqrt(m))
        else:
            count = max(2, int(math.ceil(2.0 * nw)) + 1)
            basis = dpss(m, max(nw, 0.5), Kmax=count, sym=False).T
            self._basis, _ = np.linalg.qr(np.column_stack([np.ones(m), self._tau, basis]))
        # MC low-pass and decimation.
        self._taps = output_filter_taps(fs, cfg, f0)
        self._decimator = _Decimator(self._taps, self.decimation, self.n_sensors)
        self.fir_delay = 0.5 * (self._taps.size - 1) / fs
        # Template from the acquisition blocks at the reference phase.
        k = self.n_sensors
        self._gram_sum = np.zeros((2 * n, 2 * n))
        self._rhs_sum = np.zeros((2 * n, k))
        self._gram_missing: dict[int, np.ndarray] = {}
        blocks = acquisition.reshape(-1, m, k)
        good = np.all(np.isfinite(blocks), axis=1)
        for b, zb in enumerate(blocks):
            design = self._design(self._centre_phase(b * m), _TWO_PI * self._rate)
            self._accumulate(design, np.where(good[b], zb, 0.0), good[b])
        coef = self._solve_template()
        if coef is None:
            raise ValueError("acquisition data have no sensor without missing samples")
        self._coef = coef
        # The filter runs over the same blocks again: learning restarts with its phase.
        self._gram_sum[:] = 0.0
        self._rhs_sum[:] = 0.0
        self._gram_missing = {}
        # White noise level per sensor from the acquisition residuals (block-projected).
        resid = np.zeros(k)
        count_b = np.zeros(k)
        for b, zb in enumerate(blocks):
            design = self._design(self._centre_phase(b * m), _TWO_PI * self._rate)
            r = self._project(np.where(good[b], zb, 0.0) - design.values(coef))
            resid += np.where(good[b], np.einsum("ij,ij->j", r, r), 0.0)
            count_b += good[b]
        dof = m - self._basis.shape[1] - 2 * n
        sigma2 = resid / np.maximum(count_b * dof, 1)
        sigma2 = np.where(sigma2 > 0, sigma2, np.nanmax(sigma2[sigma2 > 0]) if np.any(sigma2 > 0) else 1.0)
        self._sigma2 = sigma2  # broadband per-sample variance (relative levels for the MC noise)
        self._harm_var = np.broadcast_to(sigma2, (n, k)).copy()  # per harmonic and sensor
        self._harm_mean = np.zeros((2 * n, k), dtype=float)
        self._harm_count = np.full((n, k), 2.0)  # prior weight in blocks
        # MC noise scale (cross-sensor residual) with a white-noise prior.
        self._band_var = sigma2 * float(np.sum(self._taps**2))
        self._hat_residual = np.eye(k) - self.directions @ self.s_pinv
        self._mc_scale = 1.0
        self._mc_count = 10.0
        self._mc_mean = np.zeros(k)
        self._mc_first = True
        self._partial_hat: dict[bytes, np.ndarray] = {}  # H_U of each set U of sensors with data
        self._mc_trace = float(np.trace(self._hat_residual @ np.diag(self._band_var) @ self._hat_residual.T
                                        @ np.diag(1.0 / self._band_var)))
        # Filters.
        t_acq = acquisition.shape[0] / fs
        sw = _TWO_PI * f0_std * 3.0
        p0 = np.diag([(sw * t_acq) ** 2 + 1e-6, sw**2, (_TWO_PI * cfg.drift_prior) ** 2])
        q = (_TWO_PI * cfg.frequency_noise) ** 2
        self._bank = _ModelBank(cfg.spin_model, p0, q, cfg.drift_model_probability)
        self._blocks_since_solve = 0
        self._solve_every = max(1, int(round(cfg.template_interval / cfg.block_duration)))
        self._noise_blocks = max(1.0, cfg.noise_memory / cfg.block_duration)
        self._mc_outputs = max(1.0, cfg.noise_memory * cfg.output_rate)
        self._started = True

    # ------------------------------------------------------------------ block algebra
    def _exp(self, phi0: float, delta: float) -> np.ndarray:
        """Real block design X = [cos nφ_j | sin nφ_j]_{n=1..N} (M, 2N), φ_j = φ0 + Δ j.

        Built by doubling, e^{i(n+k)φ} = e^{inφ}·e^{ikφ}: log₂N vector products."""
        n = self.n_harmonics
        e = np.empty((self.block_samples, n), dtype=complex)
        e[:, 0] = np.exp(1j * (phi0 + delta * self._unit_index))
        k = 1
        while k < n:
            take = min(k, n - k)
            np.multiply(e[:, :take], e[:, k - 1 : k], out=e[:, k : k + take])
            k += take
        x = np.empty((self.block_samples, 2 * n))
        x[:, :n] = e.real
        x[:, n:] = e.imag
        return x

    def _project(self, x: np.ndarray) -> np.ndarray:
        q = self._basis
        return x - q @ (q.T @ x)

    def _centre_phase(self, i0: int) -> float:
        """Reference phase at the centre of the block starting at sample ``i0`` [rad]."""
        return float(wrapped_phase(np.array([i0]), self._rate, offset=self._ref_offset)[0]) \
            + _TWO_PI * self._rate * 0.5 * (self.block_samples - 1)

    def _design(self, phi_c: float, delta: float) -> "_BlockDesign":
        """The block design for the phase φ_c + Δ·(j − (M−1)/2), j < M.

        X and its projected Gram G̃ = X̃ᵀX̃ are those of a cached base (centre phase 0,
        slope Δ_c) rotated per harmonic by nφ_c: X = X_b·R, G̃ = Rᵀ G̃_b R. The base is rebuilt
        when n_max·|Δ − Δ_c|·M/2 exceeds ``_SLOPE_TOLERANCE`` rad: the slope error is odd about
        the block centre, which the centred phase measurement does not see at first order.
        """
        m = self.block_samples
        n = self.n_harmonics
        if self._base is None or n * abs(delta - self._base_delta) * 0.5 * m > _SLOPE_TOLERANCE:
            start = -delta * 0.5 * (m - 1)
            x = self._exp(start, delta)
            xq = x.T @ self._basis
            gram = _phase_gram(start, delta, m, n) - xq @ xq.T
            self._base = (x, gram)
            self._base_delta = delta
            self.base_builds += 1
        arg = phi_c * self._harmonic
        return _BlockDesign(self._base[0], self._base[1], np.cos(arg), np.sin(arg))

    def _accumulate(self, design: "_BlockDesign", z: np.ndarray, good: np.ndarray) -> np.ndarray:
        """Add a block to the template's normal equations; return Xᵀz̃ (2N, K)."""
        rhs = design.rhs(self._project(z))
        gram = design.gram
        self._gram_sum += gram
        for j in np.flatnonzero(~good):
            self._gram_missing[j] = self._gram_missing.get(j, 0.0) + gram
        self._rhs_sum += np.where(good[None, :], rhs, 0.0)
        return rhs

    def _solve_template(self) -> np.ndarray | None:
        k = self.n_sensors
        coef = np.zeros((2 * self.n_harmonics, k))
        try:
            coef[:] = np.linalg.solve(self._gram_sum, self._rhs_sum)
            for j, missing in self._gram_missing.items():
                coef[:, j] = np.linalg.solve(self._gram_sum - missing, self._rhs_sum[:, j])
        except np.linalg.LinAlgError:
            return None
        self.template_solves += 1
        return coef

    def _derivative(self, coef: np.ndarray) -> np.ndarray:
        """Coefficients of ∂T/∂φ: (α, β)_n → (nβ, −nα)_n."""
        n = self.n_harmonics
        h = self._harmonic[:, None]
        return np.vstack([h * coef[n:], -h * coef[:n]])

    def _refresh_band_levels(self) -> None:
        """Relative in-band noise of the sensors: the median over harmonics of the harmonic
        noise (free of the MC motion, which the broadband residual contains)."""
        level = np.median(self._harm_var, axis=0) * float(np.sum(self._taps**2))
        if not np.all(level > 0):
            return
        # Keep the absolute in-band level: rescale the learnt factor to the new levels.
        ratio = float(np.mean(self._band_var / level))
        self._band_var = level
        self._mc_scale *= ratio
        self._mc_trace = float(np.trace(self._hat_residual @ np.diag(level) @ self._hat_residual.T
                                        @ np.diag(1.0 / level)))

    def _update_template(self) -> None:
        self._refresh_band_levels()
        new = self._solve_template()
        if new is None:
            return
        old = self._coef
        v = self._derivative(old)
        w = 1.0 / np.vstack([self._harm_var, self._harm_var])
        change = new - old
        vv = float(np.sum(w * v * v))
        if vv > 0:
            change -= v * (float(np.sum(w * v * change)) / vv)  # keep the common rotation
        self._coef = old + change

    # ------------------------------------------------------------------ streaming
    @one_blas_thread
    def step(self, z: np.ndarray) -> KalmanEstimates:
        """Feed the next samples (n, K) [m], NaN for a missing sample; return the output
        rows they complete.

        Raises
        ------
        ValueError
            ``z`` is not an (n, K) array of real numbers, or holds ±inf.
        """
        z = check_samples(z, self.n_sensors)
        self._buffer = np.concatenate([self._buffer, z]) if self._buffer.size else z.copy()
        m = self.block_samples
        if not self._started:
            if self._buffer.shape[0] < self.acquisition_samples:
                return KalmanEstimates.empty(self.n_sensors, self.pairs.shape[0])
            acq = self._buffer[: self.acquisition_samples]
            self._start(acq)
        blocks = self._buffer.shape[0] // m
        for b in range(blocks):
            self._block(self._buffer[b * m : (b + 1) * m])
        self._buffer = self._buffer[blocks * m :].copy()
        return self._emit()

    def _block(self, zb: np.ndarray) -> None:
        # Single-sample glitches become missing samples: that sensor sits out the block's
        # phase measurement, and its z0 rows around the glitch (offset-corrected S†).
        zb, self._last_row = mark_spikes(zb, self._last_row), zb[-1].copy()
        fs = self.sample_rate
        m = self.block_samples
        n = self.n_harmonics
        i0 = self._next_index
        self._next_index += m
        t_centre = (i0 + 0.5 * (m - 1)) / fs
        bank = self._bank
        bank.predict(t_centre)
        x, _, _ = bank.combined()
        theta, domega = float(x[0]), float(x[1])
        delta = _TWO_PI * self._rate + domega / fs
        good = np.all(np.isfinite(zb), axis=0)
        zg = np.where(good[None, :], zb, 0.0)
        design = self._design(self._centre_phase(i0) + theta, delta)
        gram = design.gram
        coef = self._coef
        rhs = self._accumulate(design, zg, good)
        # Residual phasors and the phase measurement (harmonic domain).
        rho = rhs - gram @ coef
        c_d = self._derivative(coef)
        w = 1.0 / np.vstack([self._harm_var, self._harm_var])
        g_cd = gram @ c_d
        num = np.sum(np.where(good[None, :], w * c_d * rho, 0.0))
        den = np.sum(np.where(good[None, :], w * c_d * g_cd, 0.0))
        if den > 0:
            y = num / den
            bank.update(theta + y, 1.0 / den)
            # Noise of each harmonic from the scatter of the phase-corrected phasors.
            resid = rho - g_cd * y
            self._learn_noise(resid, good)
        x_post, _, _ = bank.combined()
        # Template-free residual with the updated phase (first order) for the MC path.
        both = design.values(np.hstack([coef, c_d]))
        template, deriv = both[:, : self.n_sensors], both[:, self.n_sensors :]
        correction = (x_post[0] - theta) + (x_post[1] - domega) * self._tau
        u = zb - template - deriv * correction[:, None]
        self._blocks_since_solve += 1
        if self._blocks_since_solve >= self._solve_every:
            self._update_template()
            self._blocks_since_solve = 0
        centres, z0 = self._decimator.push(u)
        self._collect(centres, z0, t_centre)

    def _learn_noise(self, resid: np.ndarray, good: np.ndarray) -> None:
        n = self.n_harmonics
        scale = 0.5 * self.block_samples
        count = self._harm_count
        gain = 1.0 / np.minimum(count + 1.0, self._noise_blocks)
        gain2 = np.vstack([gain, gain])
        dev = resid - self._harm_mean
        self._harm_mean = np.where(good[None, :], self._harm_mean + gain2 * dev, self._harm_mean)
        power = 0.5 * (dev[:n] ** 2 + dev[n:] ** 2) / scale
        new = (1.0 - gain) * self._harm_var + gain * power
        self._harm_var = np.where(good[None, :], new, self._harm_var)
        self._harm_count = np.where(good[None, :], count + 1.0, count)

    def _collect(self, centres: np.ndarray, z0: np.ndarray, t_block: float) -> None:
        """Keep the FIR outputs of a block with the filter state they are reported with."""
        if centres.size == 0:
            return
        full = np.all(np.isfinite(z0), axis=1)
        partial = self._partial_energies(z0[~full]) if not full.all() else None
        if full.any() or (partial is not None and partial.size):
            self._learn_mc_noise(z0[full] - (z0[full] @ self.s_pinv.T) @ self.directions.T, partial)
        x, p, drift_prob = self._bank.combined()
        # The sensor offsets (for rows without some sensor) and noise levels as learnt up to
        # this block: taken at the block, not at the emit, so no row depends on the chunking.
        offsets = np.zeros(self.n_sensors) if self._mc_first else self._mc_mean.copy()
        self._collected.append((centres, z0, t_block, x, p, drift_prob, self._mc_scale, offsets,
                                self._band_var.copy()))

    def _emit(self) -> KalmanEstimates:
        """Output rows of everything collected since the last call (vectorised)."""
        if not self._collected:
            return KalmanEstimates.empty(self.n_sensors, self.pairs.shape[0])
        parts, self._collected = self._collected, []
        counts = [c[0].size for c in parts]
        centres = np.concatenate([c[0] for c in parts])
        z0 = np.concatenate([c[1] for c in parts])
        t_block = np.repeat([c[2] for c in parts], counts)
        x = np.repeat(np.array([c[3] for c in parts]), counts, axis=0)
        p = np.repeat(np.array([c[4] for c in parts]), counts, axis=0)
        drift_prob = np.repeat([c[5] for c in parts], counts)
        scale = np.repeat([c[6] for c in parts], counts)
        offsets = np.repeat(np.array([c[7] for c in parts]), counts, axis=0)
        band_var = np.repeat(np.array([c[8] for c in parts]), counts, axis=0)
        fs = self.sample_rate
        rows = centres.size
        t_data = centres / fs
        dt = t_data - t_block
        # Frequency at each row time and its variance, from the state after the block.
        h = np.stack([np.zeros(rows), np.ones(rows), dt], axis=1) / _TWO_PI
        f = self.frequency0 + np.einsum("ri,ri->r", h, x)
        f_var = np.einsum("ri,rij,rj->r", h, p, h)
        phase = wrapped_phase(centres, self._rate, offset=self._ref_offset) \
            + (x[:, 0] + x[:, 1] * dt + 0.5 * x[:, 2] * dt * dt)
        phase = np.mod(phase + math.pi, _TWO_PI) - math.pi
        # MC position (Eq. 24-25) from the sensors with data.
        good = np.isfinite(z0)
        full = good.all(axis=1)
        p_hat = np.full((rows, 3), np.nan)
        p_cov = np.full((rows, 3, 3), np.nan)
        if full.any():
            # Row by row in a fixed order (a matrix product's rounding depends on how many
            # rows it is given at once, and so would p̂ on the chunking).
            p_hat[full] = np.sum(z0[full][:, None, :] * self.s_pinv[None, :, :], axis=2)
            unit = np.sum(self.s_pinv[None, :, None, :] * band_var[full, None, None, :] * self.s_pinv[None, None, :, :],
                          axis=3)
            p_cov[full] = scale[full, None, None] * unit
        # A row without some sensors: their static offsets (the mean cross-sensor residual,
        # which S† of all sensors ignores) are taken off the others first, so losing a
        # sensor does not step p̂.
        for r in np.flatnonzero(~full):
            use = good[r]
            if use.sum() < 3 or np.linalg.matrix_rank(self.directions[use]) < 3:
                continue  # no 3-D solution from these sensors: the row stays NaN
            pinv = pseudo_inverse(self.directions[use])
            p_hat[r] = pinv @ (z0[r, use] - offsets[r, use])
            p_cov[r] = (pinv * (scale[r] * band_var[r, use])[None, :]) @ pinv.T
        science = science_mode(z0, self.pairs) if self.pairs.size else np.zeros((rows, 0))
        calibration = calibration_mode(z0, self.pairs) if self.pairs.size else np.zeros((rows, 0))
        return KalmanEstimates(
            time=self.start_time + t_data - self.delay, p=p_hat, p_covariance=p_cov,
            spin_frequency=f, spin_frequency_std=np.sqrt(np.maximum(f_var, 0.0)),
            spin_drift=x[:, 2] / _TWO_PI, spin_drift_std=np.sqrt(np.maximum(p[:, 2, 2], 0.0)) / _TWO_PI,
            drift_probability=drift_prob, spin_phase=phase, z0=z0,
            science=science, calibration=calibration,
        )

    def _learn_mc_noise(self, e: np.ndarray, partial: np.ndarray | None = None) -> None:
        """Scale of the in-band noise of z_0 from the cross-sensor residuals e = z_0 − S p̂
        (the rows of one block with all sensors, taken as one step of the exponential
        average), and from ``partial``: the normalised residual energies of the block's rows
        without some sensor (:meth:`_partial_energies`), so that the scale goes on learning
        while a sensor is out or after it died. The sensor offsets learn from full rows only."""
        if self.n_sensors <= 3 or self._mc_trace <= 0:
            return
        if self._mc_first and e.shape[0]:
            self._mc_mean = e[0].copy()  # sensor offsets (shape terms) are constant
            self._mc_first = False
            e = e[1:]
        extra = partial if partial is not None and partial.size else None
        rows = e.shape[0] + (extra.size if extra is not None else 0)
        if rows == 0:
            return
        gain = rows / min(self._mc_count + rows, self._mc_outputs)
        if e.shape[0]:
            dev = e - self._mc_mean
            energy = np.einsum("ij,ij->i", dev, dev / self._band_var)
            self._mc_mean = self._mc_mean + e.shape[0] / min(self._mc_count + e.shape[0], self._mc_outputs) \
                * dev.mean(axis=0)
        if extra is None:
            sample = float(np.mean(energy)) / self._mc_trace
        elif e.shape[0]:
            sample = float(np.mean(np.concatenate([energy / self._mc_trace, extra])))
        else:
            sample = float(np.mean(extra))
        self._mc_scale += gain * (sample - self._mc_scale)
        self._mc_count += rows

    def _partial_energies(self, z0: np.ndarray) -> np.ndarray:
        """For rows without some sensor: the residual energy of the sensors with data after
        their offsets and their own least-squares p̂, Σ_U e²/band, over its expectation for
        unit scale, trace(H_U diag(band_U) H_Uᵀ diag(1/band_U)) with H_U = I − S_U S_U†.
        Rows with fewer than 4 sensors, or not spanning 3-D, have no residual and are left out."""
        if self._mc_first or z0.shape[0] == 0:
            return np.zeros(0)
        good = np.isfinite(z0)
        out = []
        for use in np.unique(good, axis=0):
            if use.sum() < 4:
                continue
            key = use.tobytes()
            hat = self._partial_hat.get(key)
            if hat is None:
                s_use = self.directions[use]
                if np.linalg.matrix_rank(s_use) < 3:
                    continue
                hat = np.eye(int(use.sum())) - s_use @ pseudo_inverse(s_use)
                self._partial_hat[key] = hat
            band = self._band_var[use]
            trace = float(np.trace(hat @ np.diag(band) @ hat.T @ np.diag(1.0 / band)))
            rows = np.all(good == use, axis=1)
            res = (z0[rows][:, use] - self._mc_mean[use]) @ hat.T
            out.append(np.einsum("ij,ij->i", res, res / band) / trace)
        return np.concatenate(out) if out else np.zeros(0)

    # ------------------------------------------------------------------ info
    @property
    def output_delay(self) -> float:
        """Latency of an output row behind its data (FIR half-length) [s]; 0 before acquisition."""
        return getattr(self, "fir_delay", 0.0)
