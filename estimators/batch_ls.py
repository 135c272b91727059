"""The paper's batch least-squares estimator of the MC position and spin (Sec. VII).

The combined algorithm of Sec. VII.C, streamed batch by batch (default 1 s at 1 kHz):

0. Acquisition (Sec. VII.B): the first ``acquisition_batches`` batches give an initial spin
   frequency by FFT-peak interpolation (:mod:`estimators.spectral`); its error must be
   below 1/(2 T_batch) for the cycle count of step 4.
1. Harmonic fit (Eq. 22) of every sensor's batch at the current spin frequency f̂:
   z^k ≈ z_0^k + Σ_{n=1}^{N} A_n^k cos(nφ) + B_n^k sin(nφ), φ = 2π f̂ (t − t_ref), all K
   sensors in one solve with a precomputed QR factorisation of the (M × 2N+1) design.
2. MC estimate p̂ = S† z_0 (Eq. 24–25), S† precomputed; covariance from the residuals:
   var z_0^k = s_k² [(XᵀX)⁻¹]_00 with s_k² the residual variance, Cov p̂ = S† diag(var z_0) S†ᵀ.
3. Spin phase of each sensor at t_ref from its first harmonic, ϑ^k = −atan2(−A_1^k, B_1^k)
   (Eq. 28; with the sign convention of Eq. 20, z ∝ −H_1 e^{−iφ_s} + c.c., the paper's
   arctan(−A/B) decreases as φ_s grows, hence the minus; ϑ^k is φ_s(t_ref) plus a constant
   of the sensor, which cancels below).
4. Phase differencing (Eq. 26–27) between consecutive batches, with the integer cycle count
   from the previous estimate, gives one frequency per sensor; their average weighted by
   the inverse phase variance (first-harmonic SNR²) is f̂ for this batch, and the standard
   error of that weighted mean over the sensors is its stated uncertainty. Sensors whose
   first harmonic is too weak for a phase (near the spin axis: SNR below ``min_snr``) are
   left out of steps 3–4 and still used in step 2.

Design choices beyond the paper, with the reasons measured in ``scenarios/paper_fig4.py``:

- The fit frequency of step 1 is the long-baseline estimate (Θ_i − Θ_first)/(t_i −
  t_first) from the same unwrapped phases (the mean of all Eq. 27 estimates), and the QR
  factorisation is redone only when it moves by more than ``refit_tolerance`` (relative):
  a wrong fit frequency δ leaks about A_1·δ/f into z_0 (0.1 pm for δ/f = 1e-6), and a
  fixed factorisation is what makes the estimator fast.
- ``phase_reference``: the paper references the phase at the batch start; the default is
  the batch middle, where the fitted phase does not depend on the fit frequency.
- ``n_harmonics``: by default every harmonic below Nyquist (n f̂ < fs/2 − 1/T), not only
  those below the anti-alias cut-off: a Butterworth filter passes lines between its cut-off
  and Nyquist at up to nanometres, and leaving them out of Eq. 22 leaks them into z_0.
- The estimate time is the batch mid-time minus the readout's anti-alias group delay when
  the data file states it (attribute ``antialias_group_delay``), so p̂ refers to the instant
  whose p it measures.

Science and calibration modes (Sec. V.A) are reported for opposing pairs as
½(z_0^a − z_0^b) and ½(z_0^a + z_0^b).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from models.sensors import calibration_mode, opposing_pairs, pseudo_inverse, science_mode

from ._inputs import check_directions, check_sample_rate, check_samples, check_time
from ._threads import one_blas_thread
from ._robust import mark_spikes
from .spectral import initial_spin_frequency



__all__ = [
    "BatchLSConfig",
    "BatchEstimates",
    "BatchLSEstimator",
    "harmonic_design",
    "HarmonicFit",
]


@dataclass(frozen=True)
class BatchLSConfig:
    """Settings of the batch least-squares estimator.

    batch_duration : batch length T [s]; n_harmonics : N of Eq. 22 (None: all below
    Nyquist); phase_reference : "middle" or "start" of the batch; acquisition_batches :
    batches used for the initial FFT estimate [1]; refit_tolerance : relative change of the
    fit frequency that triggers a new factorisation [1]; min_snr : first-harmonic amplitude
    over its standard error below which a sensor gives no phase [1];
    initial_frequency : skip acquisition and start from this spin frequency [Hz];
    fit_frequency : "long_baseline" (default, see the module notes) or "batch" (the
    paper's literal step 1: the fit uses the latest Eq. 27 estimate).
    """

    batch_duration: float = 1.0
    n_harmonics: int | None = None
    phase_reference: str = "middle"
    acquisition_batches: int = 1
    refit_tolerance: float = 1e-8
    min_snr: float = 30.0
    initial_frequency: float | None = None
    fit_frequency: str = "long_baseline"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.batch_duration) and self.batch_duration > 0):
            raise ValueError(f"batch_duration must be > 0 s, got {self.batch_duration!r}")
        if self.n_harmonics is not None and (int(self.n_harmonics) != self.n_harmonics or self.n_harmonics < 1):
            raise ValueError(f"n_harmonics must be an integer >= 1 or None, got {self.n_harmonics!r}")
        if self.phase_reference not in ("middle", "start"):
            raise ValueError(f"phase_reference must be 'middle' or 'start', got {self.phase_reference!r}")
        if int(self.acquisition_batches) != self.acquisition_batches or self.acquisition_batches < 1:
            raise ValueError(f"acquisition_batches must be an integer >= 1, got {self.acquisition_batches!r}")
        if not (self.refit_tolerance >= 0):
            raise ValueError(f"refit_tolerance must be >= 0, got {self.refit_tolerance!r}")
        if not (self.min_snr > 0):
            raise ValueError(f"min_snr must be > 0, got {self.min_snr!r}")
        if self.fit_frequency not in ("long_baseline", "batch"):
            raise ValueError(f"fit_frequency must be 'long_baseline' or 'batch', got {self.fit_frequency!r}")
        if self.initial_frequency is not None and not (self.initial_frequency > 0):
            raise ValueError(f"initial_frequency must be > 0 Hz or None, got {self.initial_frequency!r}")


def harmonic_design(n_samples: int, sample_rate: float, frequency: float, n_harmonics: int,
                    reference: float) -> np.ndarray:
    """Design matrix of Eq. 22: columns 1, cos(nφ), sin(nφ) for n = 1 … N.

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
    ndarray, shape (M, 2N + 1)
        Column 0 the constant, then cos for n = 1…N, then sin for n = 1…N.
    """
    tau = np.arange(n_samples) / sample_rate - reference
    # Phase in cycles reduced before multiplying by n keeps n·φ exact enough for N ~ 100.
    cycles = frequency * tau
    n = np.arange(1, n_harmonics + 1)
    arg = 2.0 * np.pi * np.outer(cycles, n)
    return np.hstack([np.ones((n_samples, 1)), np.cos(arg), np.sin(arg)])


@dataclass(frozen=True, eq=False)
class HarmonicFit:
    """A factorised design of Eq. 22 at one frequency, applied to many batches.

    With X = QR: coefficients c = R⁻¹QᵀZ (one precomputed (2N+1) × M matrix, applied to
    all K sensors at once); residual variances from ‖Z‖² − ‖Rc‖² (= ‖Z‖² − ‖QᵀZ‖²);
    var z_0 = s² [(XᵀX)⁻¹]_00.
    """

    frequency: float
    n_harmonics: int
    pinv: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    c00: float
    c11: float

    @classmethod
    def build(cls, n_samples: int, sample_rate: float, frequency: float, n_harmonics: int,
              reference: float) -> "HarmonicFit":
        x = harmonic_design(n_samples, sample_rate, frequency, n_harmonics, reference)
        q, r = np.linalg.qr(x)
        rinv = scipy.linalg.solve_triangular(r, np.eye(r.shape[0]))
        cov = rinv @ rinv.T  # (XᵀX)⁻¹
        # First-harmonic amplitude variance per unit noise: mean of its cos and sin terms.
        c11 = 0.5 * (cov[1, 1] + cov[1 + n_harmonics, 1 + n_harmonics])
        return cls(frequency, n_harmonics, np.ascontiguousarray(rinv @ q.T), r, float(cov[0, 0]), float(c11))

    def solve(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (2N+1, K) and residual variances (K,) for a batch z (M, K)."""
        coef = self.pinv @ z
        qtz = self.r @ coef
        dof = z.shape[0] - self.r.shape[0]
        resid = np.maximum(np.einsum("ij,ij->j", z, z) - np.einsum("ij,ij->j", qtz, qtz), 0.0) / dof
        return coef, resid


@dataclass(frozen=True)
class BatchEstimates:
    """Estimates of one or more batches (arrays along the batch axis; SI units).

    time (m,) [s] : batch mid-time minus the readout delay; p (m, 3) [m];
    p_covariance (m, 3, 3) [m²]; spin_frequency (m,) [Hz] (Eq. 27, this batch);
    spin_frequency_std (m,) [Hz]; fit_frequency (m,) [Hz] (long-baseline estimate used by
    the fit); z0 (m, K) [m]; first_harmonic (m, K) amplitude √(A_1² + B_1²) [m]; science (m, K/2) and
    calibration (m, K/2) [m] (empty when the layout has no opposing pairs).
    """

    time: np.ndarray
    p: np.ndarray
    p_covariance: np.ndarray
    spin_frequency: np.ndarray
    spin_frequency_std: np.ndarray
    fit_frequency: np.ndarray
    z0: np.ndarray
    first_harmonic: np.ndarray
    science: np.ndarray
    calibration: np.ndarray

    @staticmethod
    def concatenate(parts: list["BatchEstimates"], n_sensors: int, n_pairs: int) -> "BatchEstimates":
        if not parts:
            k, h = n_sensors, n_pairs
            return BatchEstimates(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(0),
                                  np.zeros(0), np.zeros((0, k)), np.zeros((0, k)), np.zeros((0, h)),
                                  np.zeros((0, h)))
        return BatchEstimates(*(np.concatenate([getattr(p, f) for p in parts]) for f in BatchEstimates.__dataclass_fields__))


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


class BatchLSEstimator:
    """Streaming batch least-squares estimator (paper Sec. VII.C).

    Parameters
    ----------
    sample_rate : float
        fs [Hz].
    sensor_direction : ndarray, shape (K, 3)
        Unit vectors ŝ^k in the frame of p [1].
    config : BatchLSConfig, optional
    delay : float
        Readout delay of the data (anti-alias group delay) [s], subtracted from the times.
    start_time : float
        Time of the first sample that will be passed [s].

    Raises
    ------
    ValueError
        ``sample_rate`` not a finite number > 0; ``sensor_direction`` not a finite
        (K >= 3, 3) array spanning 3-D; ``delay`` or ``start_time`` not finite; a batch
        shorter than 16 samples.

    Use :meth:`step` with consecutive samples (any chunking); each completed batch yields
    one estimate.
    """

    def __init__(self, sample_rate: float, sensor_direction: np.ndarray, *, config: BatchLSConfig | None = None,
                 delay: float = 0.0, start_time: float = 0.0) -> None:
        self.config = config or BatchLSConfig()
        self.sample_rate = check_sample_rate(sample_rate)
        self.directions = check_directions(sensor_direction)
        self.n_sensors = self.directions.shape[0]
        self.batch_samples = int(round(self.config.batch_duration * self.sample_rate))
        if self.batch_samples < 16:
            raise ValueError(f"batch_duration gives {self.batch_samples} samples per batch; at least 16 are needed")
        self.delay = check_time("delay", delay)
        self.start_time = check_time("start_time", start_time)
        self.s_pinv = pseudo_inverse(self.directions)
        try:
            self.pairs = opposing_pairs(self.directions)
        except ValueError:
            self.pairs = np.zeros((0, 2), dtype=int)
        self._buffer = np.zeros((0, self.n_sensors))
        self._batch_index = 0
        self._pending: list[np.ndarray] = []  # batches kept for acquisition
        self._fit: HarmonicFit | None = None
        self._frequency: float | None = self.config.initial_frequency
        self._phase_prev: np.ndarray | None = None
        self._unwrapped: np.ndarray | None = None
        self._first_unwrapped: np.ndarray | None = None
        self._first_time: float | None = None
        self._prev_time: float | None = None
        self._fit_frequency: float | None = self._frequency
        self._offset_mean = np.zeros(self.n_sensors)
        self._offset_count = 0
        self._last_row: np.ndarray | None = None
        self.refits = 0

    # ------------------------------------------------------------------ helpers
    @property
    def batch_duration(self) -> float:
        return self.batch_samples / self.sample_rate

    def _reference(self) -> float:
        """Time of the phase reference after the batch's first sample [s]."""
        if self.config.phase_reference == "middle":
            return 0.5 * (self.batch_samples - 1) / self.sample_rate
        return 0.0

    def _n_harmonics(self, frequency: float) -> int:
        if self.config.n_harmonics is not None:
            n = int(self.config.n_harmonics)
        else:
            n = int(math.floor((0.5 * self.sample_rate - 1.0 / self.batch_duration) / frequency))
        return max(1, min(n, (self.batch_samples - 2) // 2))

    def _ensure_fit(self, frequency: float) -> HarmonicFit:
        fit = self._fit
        if fit is None or abs(frequency - fit.frequency) > self.config.refit_tolerance * fit.frequency:
            fit = HarmonicFit.build(self.batch_samples, self.sample_rate, frequency,
                                    self._n_harmonics(frequency), self._reference())
            self._fit = fit
            self.refits += 1
        return fit

    # ------------------------------------------------------------------ streaming
    @one_blas_thread
    def step(self, z: np.ndarray) -> BatchEstimates:
        """Feed the next samples (n, K) [m], NaN for a missing sample; return the estimates
        of the batches completed.

        Raises
        ------
        ValueError
            ``z`` is not an (n, K) array of real numbers, or holds ±inf.
        """
        z = check_samples(z, self.n_sensors)
        self._buffer = np.concatenate([self._buffer, z]) if self._buffer.size else z.copy()
        out = []
        m = self.batch_samples
        while self._buffer.shape[0] >= m:
            batch, self._buffer = self._buffer[:m], self._buffer[m:]
            out.extend(self._batch(batch))
        return BatchEstimates.concatenate(out, self.n_sensors, self.pairs.shape[0])

    def _batch(self, batch: np.ndarray) -> list[BatchEstimates]:
        # Single-sample glitches become missing samples: that sensor sits out the batch.
        batch, self._last_row = mark_spikes(batch, self._last_row), batch[-1].copy()
        if self._frequency is None:
            self._pending.append(batch)
            if len(self._pending) < self.config.acquisition_batches:
                return []
            stack = np.concatenate(self._pending)
            guess = initial_spin_frequency(stack, self.sample_rate)
            self._frequency = guess.frequency
            self._fit_frequency = guess.frequency
            pending, self._pending = self._pending, []
            return [self._process(b) for b in pending]
        if not np.isfinite(batch).any(axis=0).any():
            self._batch_index += 1  # a gap in the data: no estimate; the phase is carried on
            return []
        return [self._process(batch)]

    def _process(self, batch: np.ndarray) -> BatchEstimates:
        i = self._batch_index
        self._batch_index += 1
        t0 = self.start_time + i * self.batch_samples / self.sample_rate
        t_ref = t0 + self._reference()
        t_mid = t0 + 0.5 * (self.batch_samples - 1) / self.sample_rate
        fit = self._ensure_fit(self._fit_frequency)
        good = np.all(np.isfinite(batch), axis=0)
        zb = np.where(good[None, :], batch, 0.0)
        coef, resid = fit.solve(zb)
        n = fit.n_harmonics
        z0 = np.where(good, coef[0], np.nan)
        var_z0 = resid * fit.c00
        # MC estimate from the sensors with data in this batch. With all of them, the
        # cross-sensor residual z0 − S p̂ (the sensors' static offsets, which S† ignores) is
        # averaged; without some, that average is taken off the others first, so losing a
        # sensor does not step p̂.
        if good.all():
            s_pinv = self.s_pinv
            p = s_pinv @ coef[0]
            resid0 = coef[0] - self.directions @ p
            self._offset_count += 1
            self._offset_mean += (resid0 - self._offset_mean) / self._offset_count
        else:
            if good.sum() < 3 or np.linalg.matrix_rank(self.directions[good]) < 3:
                raise ValueError(f"batch at {t0:g} s: the sensors with data ({int(good.sum())} of "
                                 f"{self.n_sensors}) do not span 3-D; expected at least 3 independent directions")
            s_pinv = pseudo_inverse(self.directions[good])
            p = s_pinv @ (coef[0, good] - self._offset_mean[good])
        p_cov = (s_pinv * var_z0[good][None, :]) @ s_pinv.T
        # Spin phase per sensor from the first harmonic (Eq. 28), at t_ref.
        a1, b1 = coef[1], coef[1 + n]
        amp = np.hypot(a1, b1)
        amp_std = np.sqrt(resid * fit.c11)
        snr = np.where(good, amp / np.maximum(amp_std, 1e-300), 0.0)
        phase = -np.arctan2(-a1, b1)  # Eq. 28, signed so that it advances with φ_s of Eq. 20
        f_batch, f_std = self._frequency_update(phase, snr, t_ref)
        science = science_mode(z0[None, :], self.pairs)[0] if self.pairs.size else np.zeros(0)
        calibration = calibration_mode(z0[None, :], self.pairs)[0] if self.pairs.size else np.zeros(0)
        return BatchEstimates(
            time=np.array([t_mid - self.delay]), p=p[None, :], p_covariance=p_cov[None],
            spin_frequency=np.array([f_batch]), spin_frequency_std=np.array([f_std]),
            fit_frequency=np.array([fit.frequency]), z0=z0[None, :],
            first_harmonic=np.where(good, amp, np.nan)[None, :],
            science=science[None, :], calibration=calibration[None, :],
        )

    def _frequency_update(self, phase: np.ndarray, snr: np.ndarray, t_ref: float) -> tuple[float, float]:
        """Eq. 26–27 between this batch and the previous one, averaged over the sensors."""
        use = snr >= self.config.min_snr
        if not use.any():
            raise ValueError("no sensor has a first spin harmonic strong enough for a phase "
                             f"(largest SNR {snr.max():.3g}, min_snr {self.config.min_snr:g}) at the fit "
                             f"frequency {self._fit_frequency:.6g} Hz: the spin is not there (an initial_frequency "
                             f"off by more than ~0.4/batch_duration = {0.4 / self.batch_duration:g} Hz, or no spin "
                             "signal)")
        f_prev = self._frequency
        if self._phase_prev is None:
            self._phase_prev = phase
            self._unwrapped = phase.copy()
            self._first_unwrapped = phase.copy()
            self._weight_sum = np.zeros_like(phase)
            self._line = _RunningLine(phase.size)
            self._line.update(0.0, np.zeros_like(phase))
            self._first_time = t_ref
            self._prev_time = t_ref
            return f_prev, 1.0 / (2.0 * self.batch_duration)  # acquisition: within 1/(2T)
        dt = t_ref - self._prev_time
        predicted = 2.0 * np.pi * f_prev * dt
        step = phase - self._phase_prev
        cycles = np.round((predicted - step) / (2.0 * np.pi))
        advance = step + 2.0 * np.pi * cycles  # Eq. 26 with the integer count n
        omega = advance[use] / dt  # Eq. 27 per sensor [rad/s]
        w = snr[use] ** 2  # inverse phase variance
        mean = float(np.sum(w * omega) / np.sum(w))
        # A sensor without a phase in this batch (missing samples, or too weak) is carried
        # at the consensus advance, so its unwrapped phase and the long-baseline fit stay
        # consistent and its cycle count is right when its data return.
        advance = np.where(use, advance, mean * dt)
        self._unwrapped = self._unwrapped + advance
        carried = np.mod(self._phase_prev + mean * dt + np.pi, 2.0 * np.pi) - np.pi
        self._phase_prev = np.where(use, phase, carried)
        self._prev_time = t_ref
        f_batch = mean / (2.0 * np.pi)
        if use.sum() > 1:
            # Standard error of an inverse-variance weighted mean, the common scale of
            # the variances estimated from the scatter over the sensors.
            scatter = np.sum(w * (omega - mean) ** 2) / (use.sum() - 1)
            f_std = math.sqrt(scatter / np.sum(w)) / (2.0 * np.pi)
        else:
            f_std = math.sqrt(2.0) / (snr[use][0] * dt) / (2.0 * np.pi)
        self._frequency = f_batch
        # Fit frequency: slope of a straight-line fit to each sensor's unwrapped phase over
        # all batches so far (running, centred sums), the sensors weighted by their
        # accumulated SNR². It converges as T^-3/2 and moves little from batch to batch, so
        # the factorisation of step 1 is rarely redone.
        self._line.update(t_ref - self._first_time, self._unwrapped - self._first_unwrapped)
        self._weight_sum = self._weight_sum + np.where(use, snr**2, 0.0)
        slope = self._line.slope()
        acc = self._weight_sum > 0
        self._fit_frequency = float(np.sum(self._weight_sum[acc] * slope[acc]) / np.sum(self._weight_sum[acc])) / (2.0 * np.pi)
        if self.config.fit_frequency == "batch":
            self._fit_frequency = f_batch
        return f_batch, f_std
