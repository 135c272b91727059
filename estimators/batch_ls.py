"""The paper's batch least-squares estimator of the MC position and spin (Sec. VII).

The combined algorithm of Sec. VII.C, streamed batch by batch (default 1 s at 1 kHz):

0. Acquisition (Sec. VII.B): the first ``acquisition_batches`` batches give an initial spin
   frequency by FFT-peak interpolation (:mod:`estimators.spin_acquisition`); its error must be
   below 1/(2 T) (T = ``block_duration``, the batch length) for the cycle count of step 4.
1. Harmonic fit (Eq. 22) of every sensor's batch at the current spin frequency f̂:
   z^k ≈ z_0^k + Σ_{n=1}^{N} A_n^k cos(nφ) + B_n^k sin(nφ), φ = 2π f̂ (t − t_ref), all K
   sensors in one solve with a precomputed QR factorisation of the (M × 2N+1) design.
2. MC estimate p̂ = S† z_0 (Eq. 24–25, :func:`estimators.equations.mass_centre`), S†
   precomputed; covariance from the residuals: var z_0^k = s_k² [(XᵀX)⁻¹]_00 with s_k² the
   residual variance, Cov p̂ = c·S† diag(var z_0) S†ᵀ, c the in-band scale learnt from the
   cross-sensor residual (below).
3. Spin phase of each sensor at t_ref from its first harmonic, ϑ^k = −atan2(−A_1^k, B_1^k)
   (Eq. 28, :func:`estimators.equations.first_harmonic_phase`, where the sign is explained;
   ϑ^k is φ_s(t_ref) plus a constant of the sensor, which cancels below).
4. Phase differencing (Eq. 26–27, :func:`estimators.equations.elapsed_phase` and
   :func:`~estimators.equations.spin_rate`) between consecutive batches, with the integer
   cycle count from the previous estimate, gives one frequency per sensor; their average
   weighted by the inverse phase variance (first-harmonic SNR²) is f̂ for this batch, and the standard
   error of that weighted mean over the sensors is its stated uncertainty. Sensors whose
   first harmonic is too weak for a phase (near the spin axis: SNR below ``min_snr``) are
   left out of steps 3–4 and still used in step 2.

Design choices beyond the paper (the figures behind them: the documentation's notes on
the estimators):

- The fit frequency of step 1 is the long-baseline estimate (Θ_i − Θ_first)/(t_i −
  t_first) from the same unwrapped phases (the mean of all Eq. 27 estimates), and the QR
  factorisation is redone only when it moves by more than ``refit_tolerance`` (relative):
  a wrong fit frequency δ leaks about A_1·δ/f into z_0, and a fixed factorisation is what
  makes the estimator fast.
- ``phase_reference``: the paper references the phase at the batch start; the default is
  the batch middle, where the fitted phase does not depend on the fit frequency.
- ``n_harmonics``: by default every harmonic below Nyquist (n f̂ < fs/2 − 1/T), not only
  those below the anti-alias cut-off: a Butterworth filter passes lines between its cut-off
  and Nyquist, and leaving them out of Eq. 22 leaks them into z_0.
- The in-band scale c of Cov p̂: the residual variance s_k² holds everything the fit
  leaves, at every frequency, while z_0 sees only the noise near 0 Hz (spin lines above
  Nyquist aliased between the fitted harmonics are in s_k² and not in z_0). With K > 3
  sensors the cross-sensor residual e = z_0 − S p̂ of a batch, about the sensors' static
  offsets (of the sensors with data when some have none), is the noise of z_0 alone (the
  MC motion drops out): its energy Σ e_k²/var z_0^k has expectation
  c·trace(H diag(var z_0) Hᵀ diag(1/var z_0)), H = I − S S†, K − 3 degrees of freedom a
  batch; c is their average with the residual statement (c = 1) as one batch's prior and an
  exponential memory of ``noise_memory``. Coloured noise, whose level near 0 Hz exceeds
  the broadband residual's, gives c > 1 the same way. The estimates themselves do not
  depend on c.
- The stated σ of Eq. 27's f̂: the scatter of the sensors' rates about their weighted mean
  misses the part of the phase error the sensors share (the MC motion at the spin
  harmonics, such as a drag-free residual). Each f̂_i is a difference of two batch phases
  fitted on disjoint data, so its error correlates with the next one's and no other
  (ρ = −½ for independent batch phases), and consecutive estimates differ by
  d_i = f̂_i − f̂_{i−1} with var f̂ = var d + cov(d_i, d_{i−1}): var d / 3 at ρ = −½. The
  batch phases are not quite independent (the MC motion and the lines aliased between the
  fitted harmonics carry over), so ρ is learnt: the statement is the running mean of
  (d_i − d̄)² (d̄, the spin-down's step over the batches before, with the same memory)
  times 1/3 + x̄ / that mean, x̄ the mean of x_i = (d_i − d̄) (d_{i−1} − d̄) + ⅔ (d_i − d̄)²
  (0 at ρ = −½), the factor held in [1/3, 1] (ρ from −½ to ½). x̄ has the memory of
  ``noise_memory`` from 0, so the statement begins at ρ = −½ and learns ρ over that memory;
  the mean of (d_i − d̄)² has the same memory with the first cross-sensor statement as one
  batch's prior. Only batches at the batch cadence count; a batch after a gap of k batch
  lengths states σ/k (the phase errors divided by a k times longer baseline).
- The estimate time is the batch mid-time minus the readout's anti-alias group delay when
  the data file states it (attribute ``antialias_group_delay``), so p̂ refers to the instant
  whose p it measures.

Each batch gives one row of :class:`~estimators.base.Estimates` with the extras ``z0`` (K,)
[m], ``fit_frequency`` [Hz] (the frequency of the fit), ``first_harmonic`` (K,) √(A_1² + B_1²)
[m] (NaN for a sensor without data) and, for opposing pairs, the science and calibration
modes (Sec. V.A) ½(z_0^a − z_0^b) and ½(z_0^a + z_0^b) [m].
"""


from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from models.validation import choice, integer, non_negative, positive

from ._batch_steps import (
    NoiseScale,
    SpinScatter,
    UnwrappedPhases,
    batch_centre,
    learn_noise_scale,
    phase_rates,
    spin_scatter,
)
from ._inputs import check_block, check_samples
from ._robust import screen_blocks
from ._threads import one_blas_thread
from .batch_attitude import BatchAttitude
from .base import Estimates, SensorLayout
from .choices import ATTITUDE_MODES
from .equations import first_harmonic_phase, harmonic_design
from .spin_acquisition import initial_spin_frequency

__all__ = [
    "BatchLSConfig",
    "BatchLSEstimator",
    "HarmonicFit",
]


@dataclass(frozen=True)
class BatchLSConfig:
    """Settings of the batch least-squares estimator (see the module notes for their roles).

    Attributes
    ----------
    block_duration : float
        Batch length T [s].
    n_harmonics : int or None
        N of Eq. 22 [1]; None: all below Nyquist.
    phase_reference : str
        ``"middle"`` or ``"start"`` of the batch: where the phase of Eq. 28 is taken.
    acquisition_batches : int
        Batches used for the initial FFT estimate [1].
    refit_tolerance : float
        Relative change of the fit frequency that triggers a new factorisation [1].
    min_snr : float
        First-harmonic amplitude over its standard error below which a sensor gives no
        phase [1].
    initial_frequency : float or None
        Skip the acquisition and start from this spin frequency [Hz].
    fit_frequency : str
        ``"long_baseline"`` (default, see the module notes) or ``"batch"`` (the paper's
        literal step 1: the fit uses the latest Eq. 27 estimate).
    noise_memory : float
        Memory of the in-band noise scale of Cov p̂ and of the stated σ of f̂ (see the
        module notes) [s].
    attitude : str
        The attitude stage (:class:`estimators.batch_attitude.BatchAttitude`): ``"off"``,
        or ``"on"``/``"auto"`` (both act once the tilt's signature stands above the noise,
        the estimates those of ``"off"`` until then and without a tilt).

    Raises
    ------
    InputError
        A setting outside its domain, named with what was expected.
    """

    block_duration: float = 1.0
    n_harmonics: int | None = None
    phase_reference: str = "middle"
    acquisition_batches: int = 1
    refit_tolerance: float = 1e-8
    min_snr: float = 30.0
    initial_frequency: float | None = None
    fit_frequency: str = "long_baseline"
    noise_memory: float = 200.0
    attitude: str = "off"

    def __post_init__(self) -> None:
        positive("block_duration", self.block_duration, "s")
        choice("attitude", self.attitude, ATTITUDE_MODES)
        if self.n_harmonics is not None:
            integer("n_harmonics", self.n_harmonics, minimum=1)
        choice("phase_reference", self.phase_reference, ("middle", "start"))
        integer("acquisition_batches", self.acquisition_batches, minimum=1)
        non_negative("refit_tolerance", self.refit_tolerance)
        positive("min_snr", self.min_snr)
        choice("fit_frequency", self.fit_frequency, ("long_baseline", "batch"))
        positive("noise_memory", self.noise_memory, "s")
        if self.initial_frequency is not None:
            positive("initial_frequency", self.initial_frequency, "Hz")


@dataclass(frozen=True, eq=False)
class HarmonicFit:
    """A factorised design of Eq. 22 at one frequency, applied to many batches.

    With X = QR: coefficients c = R⁻¹QᵀZ (one precomputed (2N+1) × M matrix, applied to
    all K sensors at once); residual variances from ‖Z‖² − ‖Rc‖² (= ‖Z‖² − ‖QᵀZ‖²);
    var z_0 = s² [(XᵀX)⁻¹]_00.

    Attributes
    ----------
    frequency : float
        Spin frequency of the fit [Hz].
    n_harmonics : int
        N [1].
    pinv : numpy.ndarray
        ``(2N+1, M)`` R⁻¹Qᵀ.
    r : numpy.ndarray
        ``(2N+1, 2N+1)`` R.
    c00 : float
        [(XᵀX)⁻¹]_00 [1].
    c11 : float
        Mean of the first harmonic's cos and sin diagonal terms of (XᵀX)⁻¹ [1].
    """

    frequency: float
    n_harmonics: int
    pinv: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    c00: float
    c11: float

    @classmethod
    def build(cls, n_samples: int, sample_rate: float, frequency: float, n_harmonics: int,
              reference: float) -> HarmonicFit:
        """Factorise the design of :func:`~estimators.equations.harmonic_design` (same arguments)."""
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


class BatchLSEstimator(SensorLayout):
    """Streaming batch least-squares estimator (paper Sec. VII.C), an
    :class:`~estimators.base.Estimator`.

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
    InputError
        ``sample_rate`` not a finite number > 0; ``sensor_direction`` not a finite
        (K >= 3, 3) array spanning 3-D; ``delay`` or ``start_time`` not finite; a batch
        shorter than 16 samples.

    Use :meth:`step` with consecutive samples (any chunking); each completed batch yields
    one estimate.
    """

    def __init__(self, sample_rate: float, sensor_direction: np.ndarray, *, config: BatchLSConfig | None = None,
                 delay: float = 0.0, start_time: float = 0.0) -> None:
        super().__init__(sample_rate, sensor_direction, delay, start_time)
        self.config = config or BatchLSConfig()
        self.batch_samples = check_block(self.config.block_duration, self.sample_rate)
        self._buffer = np.zeros((0, self.n_sensors))
        self._batch_index = 0
        self._pending: list[np.ndarray] = []  # batches kept for acquisition
        self._fit: HarmonicFit | None = None
        self._frequency: float | None = self.config.initial_frequency
        self._track: UnwrappedPhases | None = None
        self._fit_frequency: float | None = self._frequency
        self._offset_mean = np.zeros(self.n_sensors)
        self._offset_count = 0
        # In-band scale of Cov p̂ (module notes): the residual statement as one batch's prior.
        hat = np.eye(self.n_sensors) - self.sensor_direction @ self.s_pinv
        self._hat_squared = hat * hat
        self._noise = NoiseScale()
        self._noise_memory_batches = max(1.0, self.config.noise_memory / self.block_duration)
        # Stated σ of f̂ (module notes): the running moments of consecutive differences.
        self._spin = SpinScatter()
        self._last_row: np.ndarray | None = None
        self.refits = 0
        self._attitude = None if self.config.attitude == "off" else BatchAttitude(self.sensor_direction, self.s_pinv)

    # ------------------------------------------------------------------ contract
    @property
    def block_duration(self) -> float:
        """Batch length T, whole samples [s]."""
        return self.batch_samples / self.sample_rate

    @property
    def n_harmonics(self) -> int:
        """N of the current fit [1]; 0 before the first."""
        return self._fit.n_harmonics if self._fit else 0

    @property
    def output_filter(self) -> np.ndarray:
        """The batch's boxcar (M taps of 1/M) [1]: a batch's z_0 is the mean of p over it."""
        m = self.batch_samples
        return np.full(m, 1.0 / m)

    @property
    def latency(self) -> float:
        """Half a batch [s]: from the batch's mid-time to its last sample."""
        return 0.5 * (self.batch_samples - 1) / self.sample_rate

    @property
    def samples_needed(self) -> int:
        """Samples of the acquisition batches (one batch with ``initial_frequency``) [1]."""
        batches = 1 if self.config.initial_frequency is not None else self.config.acquisition_batches
        return batches * self.batch_samples

    @property
    def attributes(self) -> dict[str, Any]:
        """Settings of the run as an estimate file's root attributes."""
        return {
            "block_duration": self.block_duration,
            "phase_reference": self.config.phase_reference,
            "n_harmonics": self.n_harmonics,
            "output_filter": self.output_filter,
            "config": str(asdict(self.config)),
        }

    def _empty(self) -> Estimates:
        k = self.n_sensors
        shapes = {"z0": (k,), "fit_frequency": (), "first_harmonic": (k,), **self.mode_shapes()}
        if self._attitude is not None:
            shapes.update(attitude=(3,), attitude_covariance=(3, 3), attitude_std=(3,))
        return Estimates.empty(shapes, self.attributes)

    def finish(self) -> Estimates:
        """End of the record: no estimate (a partial batch gives none), the final attributes."""
        return self._empty()

    # ------------------------------------------------------------------ helpers
    def _reference(self) -> float:
        """Time of the phase reference after the batch's first sample [s]."""
        if self.config.phase_reference == "middle":
            return 0.5 * (self.batch_samples - 1) / self.sample_rate
        return 0.0

    def _harmonics_at(self, frequency: float) -> int:
        if self.config.n_harmonics is not None:
            n = int(self.config.n_harmonics)
        else:
            n = math.floor((0.5 * self.sample_rate - 1.0 / self.block_duration) / frequency)
        return max(1, min(n, (self.batch_samples - 2) // 2))

    def _ensure_fit(self, frequency: float) -> HarmonicFit:
        fit = self._fit
        if fit is None or abs(frequency - fit.frequency) > self.config.refit_tolerance * fit.frequency:
            fit = HarmonicFit.build(self.batch_samples, self.sample_rate, frequency,
                                    self._harmonics_at(frequency), self._reference())
            self._fit = fit
            self.refits += 1
        return fit

    # ------------------------------------------------------------------ streaming
    @one_blas_thread
    def step(self, z: np.ndarray) -> Estimates:
        """Feed the next samples (n, K) [m], NaN for a missing sample; return the estimates
        of the batches completed.

        Raises
        ------
        InputError
            ``z`` is not an (n, K) array of real numbers, or holds ±inf.
        """
        z = check_samples(z, self.n_sensors)
        # The batches are read from the caller's array where they lie in it (C order, as a
        # copy would be: the products' rounding depends on the layout); only the samples
        # left over are kept, as a copy.
        data = np.concatenate([self._buffer, z]) if self._buffer.size else np.ascontiguousarray(z)
        m = self.batch_samples
        rows: list[tuple] = []
        batches = data.shape[0] // m
        # Single-sample glitches become missing samples: that sensor sits out the batch.
        for batch, good in screen_blocks(data, m, self._last_row):
            self._batch(batch, good, rows)
        if batches:
            self._last_row = data[batches * m - 1].copy()
        self._buffer = data[batches * m :].copy()
        return self._estimates(rows)

    def _estimates(self, rows: list[tuple]) -> Estimates:
        """The rows of :meth:`_process` as one :class:`Estimates` (each field stacked once)."""
        if not rows:
            return self._empty()
        columns = [np.array(c) for c in zip(*rows)]
        t, p, p_cov, f, f_std, z0, fit_f, amp = columns[:8]
        extras = {"z0": z0, "fit_frequency": fit_f, "first_harmonic": amp, **self.mode_extras(z0)}
        if self._attitude is not None:
            extras.update(attitude=columns[8], attitude_covariance=columns[9], attitude_std=columns[10])
        return Estimates(t, p, p_cov, f, f_std, extras, self.attributes)

    def _batch(self, batch: np.ndarray, good: np.ndarray, rows: list[tuple]) -> None:
        """One batch (M, K) [m], screened (``good``: the sensors with every sample)."""
        if self._frequency is None:
            self._pending.append((batch.copy(), good))  # held past this call: a copy
            if len(self._pending) < self.config.acquisition_batches:
                return
            stack = np.concatenate([b for b, _ in self._pending])
            guess = initial_spin_frequency(stack, self.sample_rate)
            self._frequency = guess.frequency
            self._fit_frequency = guess.frequency
            pending, self._pending = self._pending, []
            for b, g in pending:
                rows.append(self._process(b, g))
            return
        if not good.any() and not np.isfinite(batch).any(axis=0).any():
            self._batch_index += 1  # a gap in the data: no estimate; the phase is carried on
            return
        rows.append(self._process(batch, good))

    def _process(self, batch: np.ndarray, good: np.ndarray) -> tuple:
        """One batch's estimate: (time, p, Cov p, f, f std, z0, fit frequency, first harmonic)."""
        i = self._batch_index
        self._batch_index += 1
        t0 = self.start_time + i * self.batch_samples / self.sample_rate
        t_ref = t0 + self._reference()
        t_mid = t0 + 0.5 * (self.batch_samples - 1) / self.sample_rate
        fit = self._ensure_fit(self._fit_frequency)
        complete = bool(good.all())
        zb = batch if complete else np.where(good[None, :], batch, 0.0)
        coef, resid = fit.solve(zb)
        n = fit.n_harmonics
        tilt = ()
        if self._attitude is not None:
            z0_tilt, *tilt = self._attitude.batch(coef, resid, good, self.batch_samples)
            coef = np.vstack([z0_tilt[None], coef[1:]])
        z0 = coef[0].copy() if complete else np.where(good, coef[0], np.nan)
        var_z0 = resid * fit.c00
        centre = batch_centre(coef[0], var_z0, good, self.sensor_direction, self.s_pinv, self._hat_squared,
                              self._offset_mean, t0)
        # The in-band scale as the batches before this one left it: a batch's statement does
        # not depend on its own residual. Then this batch's residual into the scale and the offsets.
        s_pinv = centre.s_pinv
        p_cov = self._noise.scale * ((s_pinv * centre.var_z0[None, :]) @ s_pinv.T)
        self._noise = learn_noise_scale(self._noise, centre.dev, centre.var_z0, centre.hat_squared,
                                        self._offset_count, self._noise_memory_batches)
        if complete:
            self._offset_count += 1
            self._offset_mean += centre.dev / self._offset_count  # dev = resid0 − the mean before
        # Spin phase per sensor from the first harmonic, at t_ref.
        a1, b1 = coef[1], coef[1 + n]
        amp = np.hypot(a1, b1)
        amp_std = np.sqrt(resid * fit.c11)
        snr = amp / np.maximum(amp_std, 1e-300)
        if not complete:
            snr = np.where(good, snr, 0.0)
            amp = np.where(good, amp, np.nan)
        phase = first_harmonic_phase(a1, b1)
        f_batch, f_std = self._frequency_update(phase, snr, t_ref)
        return (t_mid - self.delay, centre.p, p_cov, f_batch, f_std, z0, fit.frequency, amp, *tilt)

    def _frequency_update(self, phase: np.ndarray, snr: np.ndarray, t_ref: float) -> tuple[float, float]:
        """Eq. 26–27 between this batch and the previous one, averaged over the sensors."""
        use = snr >= self.config.min_snr
        if not use.any():
            raise ValueError("no sensor has a first spin harmonic strong enough for a phase "
                             f"(largest SNR {snr.max():.3g}, min_snr {self.config.min_snr:g}) at the fit "
                             f"frequency {self._fit_frequency:.6g} Hz: the spin is not there (an initial_frequency "
                             f"off by more than ~0.4/block_duration = {0.4 / self.block_duration:g} Hz, or no spin "
                             "signal)")
        f_prev = self._frequency
        track = self._track
        if track is None:
            self._track = UnwrappedPhases(phase, t_ref)
            return f_prev, 1.0 / (2.0 * self.block_duration)  # acquisition: within 1/(2T)
        dt = t_ref - track.previous_time
        advance, mean, f_std, w = phase_rates(track, phase, snr, use, f_prev, dt)
        track.advance(advance, phase, use, mean, dt, t_ref)
        f_batch = mean / (2.0 * np.pi)
        self._frequency = f_batch
        self._spin, f_std = spin_scatter(self._spin, f_batch, f_std, dt / self.block_duration,
                                         self._noise_memory_batches)
        # Fit frequency: it converges as T^-3/2 and moves little from batch to batch, so the
        # factorisation of step 1 is rarely redone.
        self._fit_frequency = track.fit_frequency(t_ref, w if use.all() else np.where(use, snr**2, 0.0))
        if self.config.fit_frequency == "batch":
            self._fit_frequency = f_batch
        return f_batch, f_std
